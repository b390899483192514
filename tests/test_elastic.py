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


FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
WORM = FIXTURES / "characters" / "worm.glb"
ELASTIC = FIXTURES / "strokes" / "worm_elastic.json"


def _plain(tmp_path: Path, **first_key: object) -> Path:
    """worm_elastic.json without its elastic fields (plus ``first_key``'s on its first key)."""
    doc = json.loads(ELASTIC.read_text(encoding="utf-8"))
    for stroke in doc["strokes"]:
        for name in ("interpolation", "stiffness", "damping"):
            stroke.pop(name, None)
    doc["strokes"][0].update(first_key)
    # the animation is named after the file's stem: the same one as the fixture's
    folder = tmp_path / f"plain{len(list(tmp_path.glob('plain*')))}"
    folder.mkdir()
    path = folder / ELASTIC.name
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def _convert(strokes: Path, out: Path, *options: str) -> bytes:
    from click.testing import CliRunner

    from sketchanim.cli.main import cli

    args = ["convert", str(strokes), "-c", str(WORM), "-o", str(out), "-q", *options]
    result = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return out.read_bytes()


def test_convert_elastic_fixture_is_deterministic_and_moves_otherwise(tmp_path: Path) -> None:
    first = _convert(ELASTIC, tmp_path / "a.glb")
    assert _convert(ELASTIC, tmp_path / "b.glb") == first
    plain = _plain(tmp_path)
    polar = _convert(plain, tmp_path / "polar.glb")
    assert polar != first
    # without the field, and with --interpolation polar, today's output bit for bit
    assert _convert(plain, tmp_path / "polar2.glb", "--interpolation", "polar") == polar
    assert _convert(_plain(tmp_path, interpolation="polar"), tmp_path / "p3.glb") == polar
    # the option is the field's default: the fixture's spring given on the first key
    spring = _plain(tmp_path, stiffness=60, damping=3)
    assert _convert(spring, tmp_path / "opt.glb", "--interpolation", "elastic") == first
    # a key's own field wins over the option
    assert _convert(ELASTIC, tmp_path / "own.glb", "--interpolation", "polar") == first


def test_pipeline_lines_meet_the_keys(tmp_path: Path) -> None:
    """Through the whole pipeline: at each key time the elastic dynamic line is the polar
    one (both are the key's line), and between keys it is not."""
    from sketchanim.engine.options import DEFAULT_LINE_SAMPLES
    from sketchanim.engine.pipeline import build_dynamic_lines, convert_sketch
    from sketchanim.formats.registry import read_character, read_sketch

    skeleton = read_character(WORM).skeleton
    elastic = convert_sketch(read_sketch(ELASTIC), skeleton)
    polar = convert_sketch(read_sketch(_plain(tmp_path)), skeleton)
    key_times = np.array([float(k.key_time or 0.0) for k in elastic.lines[0].keys])
    between = key_times[:-1] + 0.3
    lines = [
        build_dynamic_lines(
            r.lines, np.concatenate([key_times, between]), line_samples=DEFAULT_LINE_SAMPLES
        )[0].points
        for r in (elastic, polar)
    ]
    np.testing.assert_allclose(lines[0][:4], lines[1][:4], rtol=0, atol=1e-9)
    assert np.max(np.abs(lines[0][4:] - lines[1][4:])) > 5.0  # pixels


def test_a_looping_line_cannot_be_elastic(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from sketchanim.cli.main import cli

    strokes = _plain(tmp_path, interpolation="elastic", loop=True)
    args = ["convert", str(strokes), "-c", str(WORM), "-o", str(tmp_path / "x.glb")]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 3
    assert "a looping body line cannot be elastic" in result.output
    assert not (tmp_path / "x.glb").exists()


def test_svg_attributes_and_schema() -> None:
    import jsonschema

    from sketchanim.formats.strokes_json import stroke_schema
    from sketchanim.formats.strokes_svg import decode_sketch_svg

    svg = (
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000">'
        '<path id="p" d="M 500 800 L 500 400" data-kind="key" data-key-time="0" '
        'data-interpolation=" elastic" data-stiffness="120" data-damping="2.5"/></svg>'
    )
    stroke = decode_sketch_svg(svg).strokes[0]
    assert (stroke.interpolation, stroke.stiffness, stroke.damping) == ("elastic", 120.0, 2.5)
    with pytest.raises(InputError) as err:
        decode_sketch_svg(svg.replace('"120"', '"stiff"'))
    assert str(err.value).endswith("data-stiffness): must be a finite number")

    validator = jsonschema.Draft202012Validator(stroke_schema())
    doc = json.loads(ELASTIC.read_text(encoding="utf-8"))
    validator.validate(doc)
    for bad in ({"interpolation": "springy"}, {"stiffness": 0}, {"damping": -1}):
        broken = json.loads(json.dumps(doc))
        broken["strokes"][0].update(bad)
        assert not validator.is_valid(broken), bad


@pytest.mark.parametrize(
    ("stiffness", "damping", "dt"),
    [(90, 5, 0.0128), (1e6, 0, 0.3), (100, 20, 0.1), (4, 4, 0.5), (1e6, 1e4, 1e-4)],
)
def test_step_matrix_is_the_matrix_exponential(stiffness: float, damping: float, dt: float) -> None:
    """Underdamped, undamped, overdamped, critically damped: scipy's expm agrees."""
    from scipy.linalg import expm

    from sketchanim.engine.elastic import step_matrix

    expected = expm(np.array([[0.0, 1.0], [-stiffness, -damping]]) * dt)
    np.testing.assert_allclose(step_matrix(stiffness, damping, dt), expected, rtol=1e-9, atol=1e-12)


def test_any_stiffness_and_spacing_stays_finite() -> None:
    """The steps are exact, so the stiffest spring over keys a billion seconds apart neither
    blows up nor takes long (no sub-steps)."""
    key_times = np.array([0.0, 1e-3, 1.0, 1e9, 2e9])
    lines = interpolate_elastic_key_lines(
        key_times, KEYS[[0, 1, 2, 3, 0]], np.linspace(0, 2e9, 50), stiffness=1e6, damping=0.0
    )
    assert np.all(np.isfinite(lines))
    exact = interpolate_elastic_key_lines(key_times, KEYS[[0, 1, 2, 3, 0]], key_times)
    np.testing.assert_allclose(exact, KEYS[[0, 1, 2, 3, 0]], atol=1e-6)


def test_keys_over_a_curve_ignore_elastic_with_a_warning() -> None:
    from sketchanim.engine.pipeline import convert_sketch
    from sketchanim.formats.registry import read_character
    from sketchanim.formats.strokes_json import decode_sketch_json

    lamp = read_character(FIXTURES / "characters" / "lamp.glb").skeleton
    doc = json.loads((FIXTURES / "strokes" / "lamp_hops_tuck.json").read_text(encoding="utf-8"))
    plain = convert_sketch(decode_sketch_json(json.dumps(doc)), lamp)
    keys = [s for s in doc["strokes"] if s.get("kind") == "key"]
    assert keys
    for stroke in keys:
        stroke["interpolation"] = "elastic"
    elastic = convert_sketch(decode_sketch_json(json.dumps(doc)), lamp)
    assert elastic.clip.rotations.tobytes() == plain.clip.rotations.tobytes()
    new = [w for w in elastic.warnings if w not in plain.warnings]
    assert len(new) == 1
    assert new[0].endswith(
        "keys drawn over its space-time curve blend into the curve's motion; interpolation "
        "'elastic' applies to key lines alone and is ignored there"
    )
