import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sketchanim.engine.keyframes import (
    align_windings,
    catmull_rom_tangents,
    hermite_basis,
    interpolate_hermite,
    interpolate_key_lines,
)
from sketchanim.engine.polar import decompose_polar


def arc(n, radius, start_angle, turn, origin=(0.0, 0.0)):
    t = np.linspace(start_angle, start_angle + turn, n)
    return np.stack([origin[0] + radius * np.cos(t), origin[1] + radius * np.sin(t)], axis=1)


def test_hermite_basis_interpolates_ends():
    b = hermite_basis(np.array([0.0, 1.0]))
    assert np.allclose(b[:, 0], [1, 0, 0, 0])
    assert np.allclose(b[:, 1], [0, 0, 1, 0])


def test_catmull_rom_tangents_non_uniform_and_zero_at_the_ends():
    t = np.array([0.0, 1.0, 3.0])
    v = np.array([[0.0], [2.0], [4.0]])
    m = catmull_rom_tangents(t, v)
    assert np.allclose(m[:, 0], [0.0, (4.0 - 0.0) / 3.0, 0.0])


def test_hermite_passes_through_keys_and_holds_outside():
    t = np.array([0.5, 1.0, 2.0])
    v = np.array([[0.0, 1.0], [3.0, -1.0], [1.0, 5.0]])
    got = interpolate_hermite(t, v, np.array([0.0, 0.5, 1.0, 2.0, 3.0]))
    assert np.allclose(got, [v[0], v[0], v[1], v[2], v[2]])


def test_hermite_is_c1_at_inner_keys():
    t = np.array([0.0, 1.0, 1.5, 3.0])
    v = np.array([[0.0], [2.0], [-1.0], [4.0]])
    h = 1e-6
    for tk in t[1:-1]:
        left = (interpolate_hermite(t, v, [tk]) - interpolate_hermite(t, v, [tk - h])) / h
        right = (interpolate_hermite(t, v, [tk + h]) - interpolate_hermite(t, v, [tk])) / h
        assert np.allclose(left, right, atol=1e-4)


def test_key_lines_are_reproduced_at_key_times():
    keys = np.stack([arc(20, 100, 0, 1.0), arc(20, 80, 1.0, -2.0, (50, 30))])
    out = interpolate_key_lines(np.array([0.0, 1.0]), keys, np.array([0.0, 1.0]))
    assert np.allclose(out, keys, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0.1, 3.0), min_size=2, max_size=5),
    st.floats(0.0, 1.0),
    st.integers(0, 2**31 - 1),
)
def test_interpolation_keeps_segment_lengths(gaps, u, seed):
    """Keys with equal segment lengths (any shapes) give in-betweens with those lengths."""
    rng = np.random.default_rng(seed)
    n_keys = len(gaps)
    times = np.cumsum(np.concatenate([[0.0], gaps[:-1]]))
    lengths = rng.uniform(1, 20, size=15)
    keys = []
    for _ in range(n_keys):
        angles = np.cumsum(rng.normal(0, 0.6, size=15)) + rng.uniform(-np.pi, np.pi)
        steps = np.stack([lengths * np.cos(angles), lengths * np.sin(angles)], axis=1)
        keys.append(np.vstack([[0, 0], np.cumsum(steps, axis=0)]) + rng.uniform(-100, 100, 2))
    query = np.array([times[0] + u * (times[-1] - times[0])])
    out = interpolate_key_lines(times, np.stack(keys), query)
    _, got, _ = decompose_polar(out[0])
    assert np.allclose(got, lengths, rtol=1e-9)


def test_the_line_turns_the_short_way_between_keys():
    a = arc(10, 50, 0.0, 0.5)
    b = arc(10, 50, 0.0, 0.5) @ np.array([[np.cos(3.0), np.sin(3.0)], [-np.sin(3.0), np.cos(3.0)]])
    angles = np.stack([decompose_polar(a)[0], decompose_polar(b)[0] + 2 * np.pi])
    aligned = align_windings(angles)
    assert abs(np.mean(aligned[1] - aligned[0])) <= np.pi


def test_single_key_holds_for_every_time():
    key = arc(12, 40, 0.2, 1.2)[None]
    out = interpolate_key_lines(np.array([0.7]), key, np.linspace(0, 2, 5))
    assert out.shape == (5, 12, 2)
    assert np.allclose(out, key[0], atol=1e-9)


@pytest.mark.parametrize("n_keys", [2, 3, 6])
def test_interpolated_lines_are_finite(n_keys):
    rng = np.random.default_rng(n_keys)
    keys = rng.normal(0, 100, size=(n_keys, 30, 2))
    out = interpolate_key_lines(np.arange(n_keys, dtype=float), keys, np.linspace(-1, n_keys, 97))
    assert np.all(np.isfinite(out))
