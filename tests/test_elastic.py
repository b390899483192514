"""Elastic key lines (§4.2, eqs 4.1–4.2): the line as a simulated chain through its keys."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sketchanim.engine.elastic import (
    DEFAULT_DAMPING,
    DEFAULT_STIFFNESS,
    chain_groups,
    elastic_settings,
    interpolate_elastic_key_lines,
)
from sketchanim.engine.errors import InputError
from sketchanim.engine.keyframes import interpolate_hermite, interpolate_key_lines
from sketchanim.engine.polar import decompose_polar
from sketchanim.engine.sketch import Stroke
from sketchanim.formats.strokes_json import read_sketch_json

S = np.linspace(0.0, 1.0, 33)
KEY_TIMES = np.array([0.0, 0.5, 1.0, 1.5])
TIMES = np.arange(0.0, 2.0 + 1e-9, 1 / 60)


def arc(bend: float, tilt: float = 0.0) -> np.ndarray:
    """An upright line of 32 segments of 10 px curving by ``bend`` radians end to end."""
    angle = bend * (S[:-1] - 0.5) + tilt + np.pi / 2
    steps = 10.0 * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return np.concatenate([[[0.0, 0.0]], np.cumsum(steps, axis=0)])


KEYS = np.stack([arc(0.0), arc(2.0, 0.3), arc(-1.0), arc(0.5)])


def tip_angle(points: np.ndarray) -> np.ndarray:
    """The last segment's angle of each line (radians)."""
    return decompose_polar(points)[0][..., -1]


def test_passes_through_every_key_exactly() -> None:
    for stiffness in (5.0, DEFAULT_STIFFNESS, 1e4):
        lines = interpolate_elastic_key_lines(KEY_TIMES, KEYS, KEY_TIMES, stiffness=stiffness)
        np.testing.assert_allclose(lines, KEYS, rtol=0, atol=1e-9)


def test_holds_the_first_and_last_key_outside_them() -> None:
    times = np.array([-1.0, -0.1, 1.6, 3.0])
    lines = interpolate_elastic_key_lines(KEY_TIMES, KEYS, times)
    np.testing.assert_allclose(lines[:2], KEYS[[0, 0]], atol=1e-9)
    np.testing.assert_allclose(lines[2:], KEYS[[-1, -1]], atol=1e-9)


def test_overshoots_the_keys_when_soft() -> None:
    """At the default stiffness the tip swings beyond every key's tip angle (and beyond the
    polar interpolation's own Catmull-Rom overshoot) by more than 10°."""
    keys = tip_angle(KEYS)
    polar = tip_angle(interpolate_key_lines(KEY_TIMES, KEYS, TIMES))
    elastic = tip_angle(interpolate_elastic_key_lines(KEY_TIMES, KEYS, TIMES))
    assert elastic.min() < min(keys.min(), polar.min()) - np.radians(10)
    assert elastic.max() >= keys.max() - 1e-9


def test_approaches_the_polar_interpolation_as_stiffness_grows() -> None:
    polar = decompose_polar(interpolate_key_lines(KEY_TIMES, KEYS, TIMES))[0]
    gaps = []
    for stiffness in (400.0, 2000.0, 1e4, 1e5):
        lines = interpolate_elastic_key_lines(KEY_TIMES, KEYS, TIMES, stiffness=stiffness)
        gaps.append(float(np.max(np.abs(decompose_polar(lines)[0] - polar))))
    assert all(b < a for a, b in zip(gaps, gaps[1:], strict=False)), gaps
    assert gaps[-1] < np.radians(0.1), gaps


def test_keeps_the_polar_root_and_lengths() -> None:
    """The root (the line's centre) and segment lengths are interpolated as eq 5.3, not
    simulated: with equal-length keys every frame keeps that length."""
    lines = interpolate_elastic_key_lines(KEY_TIMES, KEYS, TIMES)
    np.testing.assert_allclose(decompose_polar(lines)[1], 10.0, atol=1e-9)
    centre = interpolate_hermite(KEY_TIMES, KEYS[:, 16], TIMES)
    np.testing.assert_allclose(lines[:, 16], centre, atol=1e-9)


def test_deterministic() -> None:
    a = interpolate_elastic_key_lines(KEY_TIMES, KEYS, TIMES, stiffness=30.0, damping=1.0)
    b = interpolate_elastic_key_lines(KEY_TIMES, KEYS, TIMES, stiffness=30.0, damping=1.0)
    assert a.tobytes() == b.tobytes()
    assert np.all(np.isfinite(a))


def test_stiffer_spring_and_damping_are_parameters() -> None:
    soft = interpolate_elastic_key_lines(KEY_TIMES, KEYS, TIMES, stiffness=90.0, damping=5.0)
    damped = interpolate_elastic_key_lines(KEY_TIMES, KEYS, TIMES, stiffness=90.0, damping=40.0)
    assert not np.allclose(soft, damped)


def test_single_key_is_held() -> None:
    lines = interpolate_elastic_key_lines(KEY_TIMES[:1], KEYS[:1], TIMES[:5])
    np.testing.assert_allclose(lines, np.broadcast_to(KEYS[0], lines.shape), atol=1e-9)


def test_chain_groups() -> None:
    assert chain_groups(20, 10).tolist() == [i // 2 for i in range(20)]
    assert chain_groups(3, 10).tolist() == [0, 1, 2]
    groups = chain_groups(128, 10)
    assert sorted(set(groups.tolist())) == list(range(10))
    assert np.all(np.diff(groups) >= 0)


def _key(name: str, **fields: object) -> Stroke:
    return Stroke(
        id=name, kind="key", points=[[0, 0], [1, 1]], times=[0, 0.1], where=name, **fields
    )


def test_elastic_settings() -> None:
    assert elastic_settings([_key("a"), _key("b", stiffness=3.0)]) is None
    assert elastic_settings([_key("a", interpolation="elastic")]) == (
        DEFAULT_STIFFNESS,
        DEFAULT_DAMPING,
    )
    keys = [_key("a", interpolation="elastic", damping=2.0), _key("b", stiffness=40.0)]
    assert elastic_settings(keys) == (40.0, 2.0)
    with pytest.raises(InputError) as err:
        elastic_settings(
            [_key("a", interpolation="elastic", stiffness=1.0), _key("b", stiffness=2.0)]
        )
    assert str(err.value) == (
        "b: stiffness 2 differs from 1 given on key 'a' of the same body line "
        "(one elastic line, one stiffness)"
    )


def _write(tmp_path: Path, stroke: dict[str, object]) -> Path:
    doc = {
        "format": "sketchanim.strokes",
        "version": 1,
        "strokes": [{"id": "k", "kind": "key", "points": [[0, 0, 0], [5, 5, 0.1]], **stroke}],
    }
    path = tmp_path / "s.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def test_json_fields(tmp_path: Path) -> None:
    sketch = read_sketch_json(
        _write(tmp_path, {"interpolation": "elastic", "stiffness": 50, "damping": 0})
    )
    stroke = sketch.strokes[0]
    assert (stroke.interpolation, stroke.stiffness, stroke.damping) == ("elastic", 50.0, 0.0)
    plain = read_sketch_json(_write(tmp_path, {})).strokes[0]
    assert (plain.interpolation, plain.stiffness, plain.damping) == (None, None, None)


@pytest.mark.parametrize(
    ("field", "message"),
    [
        (
            {"interpolation": "springy"},
            "interpolation must be one of polar, elastic (got 'springy')",
        ),
        ({"stiffness": 0}, "must be positive"),
        ({"stiffness": 1e7}, "must be at most 1e+06 (got 1e+07)"),
        ({"damping": -1}, "damping must be within 0 to 10000 (got -1)"),
    ],
)
def test_json_field_errors(tmp_path: Path, field: dict[str, object], message: str) -> None:
    with pytest.raises(InputError) as err:
        read_sketch_json(_write(tmp_path, field))
    assert str(err.value).endswith(message)
