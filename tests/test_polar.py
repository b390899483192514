import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sketchanim.engine.polar import decompose_polar, reconstruct_polar

coords = st.floats(-2000, 2000, allow_nan=False, allow_infinity=False)


@given(arrays(np.float64, st.tuples(st.integers(2, 40), st.just(2)), elements=coords))
def test_polar_round_trip_is_exact(points):
    angles, lengths, origin = decompose_polar(points)
    back = reconstruct_polar(angles, lengths, origin)
    scale = max(1.0, float(np.abs(points).max()))
    assert np.allclose(back, points, atol=1e-9 * scale * len(points), rtol=0)


def test_polar_angles_and_lengths_of_a_known_polyline():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.0]])
    angles, lengths, origin = decompose_polar(points)
    assert np.allclose(angles, [0.0, np.pi / 2, np.pi])
    assert np.allclose(lengths, [1.0, 2.0, 1.0])
    assert np.allclose(origin, [0.0, 0.0])


def test_angles_unwrap_along_a_spiral():
    t = np.linspace(0, 6 * np.pi, 200)
    spiral = np.stack([t * np.cos(t), t * np.sin(t)], axis=1)
    angles, _, _ = decompose_polar(spiral)
    assert np.all(np.abs(np.diff(angles)) < np.pi)
    assert angles[-1] - angles[0] > 5 * np.pi


def test_zero_length_segments_take_their_neighbours_angle():
    points = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 1.0], [1.0, 1.0]])
    angles, lengths, _ = decompose_polar(points)
    assert np.allclose(lengths, [0.0, 1.0, 0.0, 1.0])
    assert np.allclose(angles, [np.pi / 2, np.pi / 2, np.pi / 2, 0.0])


@settings(max_examples=50)
@given(
    arrays(
        np.float64, st.tuples(st.integers(1, 4), st.integers(2, 12), st.just(2)), elements=coords
    )
)
def test_polar_broadcasts_over_leading_axes(batch):
    angles, lengths, origin = decompose_polar(batch)
    for i in range(batch.shape[0]):
        a, lengths_i, o = decompose_polar(batch[i])
        assert np.allclose(lengths[i], lengths_i)
        assert np.allclose(
            reconstruct_polar(angles[i], lengths[i], origin[i]),
            reconstruct_polar(a, lengths_i, o),
            atol=1e-6,
        )
