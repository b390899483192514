"""Wave curves (§5.3.2, eq 5.9) layered on keys, paths, bounces and the rest pose, and the
space-time parameterisation option ``speed`` (§5.2.2)."""

from __future__ import annotations

import dataclasses
import json

import jsonschema
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES
from support import (
    bend_polyline,
    curve_stroke,
    joint_positions,
    key_stroke,
    rest_line_pixels,
    timed,
)

from sketchanim.cli.main import cli
from sketchanim.engine.body_line import resolve_path
from sketchanim.engine.errors import InputError
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import build_dynamic_lines, convert_sketch
from sketchanim.engine.polar import decompose_polar
from sketchanim.engine.sketch import BodyLineRef, Sketch, Stroke
from sketchanim.engine.tolerances import DEFAULT_STRETCH_LIMITS
from sketchanim.engine.view import View, framing_view
from sketchanim.engine.wave import wave_offsets
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import decode_sketch_json, read_sketch_json, stroke_schema
from sketchanim.formats.strokes_svg import decode_sketch_svg

CHARACTERS = FIXTURES / "characters"
STROKES = FIXTURES / "strokes"
SAMPLES = ConvertOptions().line_samples


def worm():
    return read_character_gltf(CHARACTERS / "worm.glb").skeleton


def sine_wave(first, last, amplitude, n=401, *, turns=1.0):
    """``turns`` periods of a sine across the chord ``first -> last`` (canvas pixels), drawn
    at constant speed along the chord: ``c(w) = first + w·(last − first) + A·sin(2π·turns·w)·n̂``
    with n̂ the chord's normal."""
    first, last = np.asarray(first, float), np.asarray(last, float)
    w = np.linspace(0.0, 1.0, n)
    return analytic(first, last, amplitude, w, turns)


def analytic(first, last, amplitude, w, turns=1.0):
    chord = last - first
    normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
    return (
        first + w[..., None] * chord + amplitude * np.sin(2 * np.pi * turns * w)[..., None] * normal
    )


def wave_stroke(points, *, duration=0.8, start_time=5.0, line=("Worm0", "Worm9"), **extra):
    return Stroke(
        id="w",
        kind="wave",
        points=points,
        times=np.linspace(start_time, start_time + duration, len(points)),
        body_line=BodyLineRef(from_joint=line[0], to_joint=line[1]),
        **extra,
    )


def with_stroke(sketch: Sketch, stroke: Stroke) -> Sketch:
    return dataclasses.replace(sketch, strokes=(*sketch.strokes, stroke))


def dynamic(result, times, lines=None, limits=None):
    return build_dynamic_lines(
        lines or result.lines, times, line_samples=SAMPLES, stretch_limits=limits
    )


def wrapped(angles):
    return (angles + np.pi) % (2 * np.pi) - np.pi


def worm_keys() -> Sketch:
    """The worm keyed at 0 s and 1 s, bent two ways."""
    skeleton = worm()
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    _, rest_px = rest_line_pixels(skeleton, list(range(10)), view)
    keys = [
        key_stroke("k0", bend_polyline(rest_px, curl=0.8), 0.0, start="Worm0", end="Worm9"),
        key_stroke(
            "k1", bend_polyline(rest_px, curl=-0.6, tilt=0.3), 1.0, start="Worm0", end="Worm9"
        ),  # fmt: skip
    ]
    return Sketch(strokes=tuple(keys))


def worm_wave(**extra) -> Stroke:
    return wave_stroke(sine_wave((480, 800), (520, 200), 60.0), **extra)


def drawn_wave(line, view, **extra) -> Stroke:
    return wave_stroke(sine_wave((300, 700), (300, 300), 40.0), line=line, view=view, **extra)


def dragon_base() -> tuple[Sketch, Stroke]:
    """The tail-wave fixture split into the flight below and its tail wave."""
    sketch = read_sketch_json(STROKES / "dragon_tail_wave.json")
    flight, wave = sketch.strokes
    return dataclasses.replace(sketch, strokes=(flight,)), wave


def layered_cases():
    """(name, skeleton, sketch below, wave stroke) for a wave on keys, a path, a bounce
    and a roll."""
    dragon = read_character_gltf(CHARACTERS / "dragon.glb").skeleton
    lamp = read_character_gltf(CHARACTERS / "lamp.glb").skeleton
    hops = read_sketch_json(STROKES / "lamp_hops.json")
    roll = read_sketch_json(STROKES / "worm_roll.json")
    flight, tail = dragon_base()
    return [
        ("keys", worm(), worm_keys(), worm_wave()),
        ("path", dragon, flight, tail),
        ("bounce", lamp, hops, drawn_wave(("Base", "HeadTip"), "side")),
        ("roll", worm(), roll, drawn_wave(("Worm0", "Worm9"), "wide", period=0.4)),
    ]


CASES = layered_cases()
IDS = [c[0] for c in CASES]


@pytest.mark.parametrize("name, skeleton, below, wave", CASES, ids=IDS)
def test_a_wave_of_zero_gain_leaves_the_clip_bit_for_bit(name, skeleton, below, wave):
    plain = convert_sketch(below, skeleton).clip
    silent = convert_sketch(with_stroke(below, dataclasses.replace(wave, gain=0.0)), skeleton).clip
    for field in ("times", "rotations", "translations", "scales"):
        assert np.array_equal(getattr(plain, field), getattr(silent, field)), field


@pytest.mark.parametrize("name, skeleton, below, wave", CASES, ids=IDS)
def test_a_wave_adds_its_angles_to_the_motion_below_and_removing_it_gives_that_back(
    name, skeleton, below, wave
):
    """The line with the wave is the line below with each segment turned by the wave's
    offsets (eq 5.3 with b_wave = 1): the same lengths, one point (its anchor) unmoved; and
    the lines the wave rides on, without it, are the motion below bit for bit."""
    base = convert_sketch(below, skeleton)
    waved = convert_sketch(with_stroke(below, wave), skeleton)
    times = base.clip.times
    assert [p.line.label for p in waved.lines] == [p.line.label for p in base.lines]
    stripped = [dataclasses.replace(p, waves=()) for p in waved.lines]
    for a, b in zip(dynamic(base, times), dynamic(waved, times, stripped), strict=True):
        assert np.array_equal(a.points, b.points)

    planned = next(p for p in waved.lines if p.waves)
    index = list(waved.lines).index(planned)
    for limits in (None, DEFAULT_STRETCH_LIMITS):  # the body's stretch is the motion below's
        under = dynamic(base, times, limits=limits)[index]
        over = dynamic(waved, times, limits=limits)[index]
        offsets = sum(wave_offsets(layer, over.s, times) for layer in planned.waves)
        assert np.abs(offsets).max() > 0.3  # the wave turns the line, visibly
        theta_u, length_u, _ = decompose_polar(under.points)
        theta_o, length_o, _ = decompose_polar(over.points)
        seen = length_u > 1e-6 * length_u.max()
        assert np.allclose(length_o, length_u, rtol=1e-9, atol=1e-9)
        assert np.abs(wrapped(theta_o - offsets - theta_u))[seen].max() < 1e-9
        unmoved = np.all(np.abs(over.points - under.points) < 1e-9, axis=(0, 2))
        assert unmoved.any()
    assert np.all(np.isfinite(waved.clip.rotations))
    # (the wave may turn the body fast enough for samples to be added between frames)
    same_frames = waved.clip.n_frames == base.clip.n_frames
    assert not same_frames or not np.allclose(waved.clip.rotations, base.clip.rotations)


def test_a_wave_on_a_straight_line_travels_through_it_at_its_period():
    """A sine drawn along the straight worm: at time t, the line's angles relative to the
    line below are the stroke's relative angles (eq 5.9) at σ − t/period, the sine read
    off the exact curve the stroke samples.

    Tolerance: the stroke is a polyline of 401 samples of the sine, within
    δ = A·(2π/400)²/8 px of it, so the angle of its chord between two line samples ``h`` px
    apart is off by at most 2δ/h from the curve's chord there. Where ``h`` is under a few
    stroke samples (the line is sampled at its joints too), the chord lies along one or two
    polyline segments, each along the curve's tangent somewhere within it: off by at most
    the polyline's largest turn between two samples."""
    skeleton = worm()
    key = key_stroke("k", np.array([[500.0, 833.0], [500.0, 167.0]]), 0.0, start="Worm0",
                     end="Worm9")  # fmt: skip
    first, last, amplitude, period = np.array([480.0, 800.0]), np.array([480.0, 200.0]), 60.0, 2.0
    wave = wave_stroke(sine_wave(first, last, amplitude), period=period, start=0.25)
    result = convert_sketch(Sketch(strokes=(key, wave)), skeleton)
    assert result.clip.duration == pytest.approx(period)  # nothing else spans time
    times = np.array([0.25, 0.6, 1.1, 1.7, 2.25])
    line = dynamic(result, times)[0]
    below = dynamic(result, times, [dataclasses.replace(result.lines[0], waves=())])[0]
    theta, lengths, _ = decompose_polar(line.points)
    theta_below, _, _ = decompose_polar(below.points)
    shift = (times - 0.25) / period
    w = line.s[None, :] - shift[:, None]
    ends = analytic(first, last, amplitude, w - np.floor(w)) + np.floor(w)[..., None] * (
        last - first
    )
    chord = np.diff(ends, axis=1)
    ref = last - first
    expected = np.arctan2(
        ref[0] * chord[..., 1] - ref[1] * chord[..., 0],
        ref[0] * chord[..., 0] + ref[1] * chord[..., 1],
    )
    error = np.abs(wrapped(theta - theta_below - expected))
    delta = amplitude * (2 * np.pi / 400) ** 2 / 8
    spacing = np.linalg.norm(last - first) / 400
    long = lengths >= 3 * spacing
    assert long.mean() > 0.85  # all but the samples beside the joints
    assert np.all(error[long] < (2 * delta / lengths)[long])
    drawn, _, _ = decompose_polar(wave.points)
    assert error.max() < np.abs(np.diff(drawn)).max() < 0.011
    # the skeleton follows: its joints project onto the waved line at their parameters
    clip_line = dynamic(result, result.clip.times)[0]
    planned = result.lines[0]
    joints = joint_positions(skeleton, result.clip)[:, [g[0] for g in planned.line.groups]]
    drawn_at = planned.view.project(joints.reshape(-1, 3)).reshape(*joints.shape[:2], 2)
    assert np.abs(drawn_at - clip_line.at(planned.line.s)).max() < 1e-6
    # one period later the line is as it was, and half way it is the sine's other half
    assert np.allclose(line.points[0], line.points[-1], atol=1e-9)
    assert np.abs(wrapped(theta[2] - theta[0])).max() > 0.5


def test_a_wave_travels_the_way_it_was_drawn():
    """Drawn tip to base, the same shape read end for end travels from the tip down."""
    skeleton = worm()
    key = key_stroke("k", np.array([[500.0, 833.0], [500.0, 167.0]]), 0.0, start="Worm0",
                     end="Worm9")  # fmt: skip
    up = sine_wave((480, 800), (480, 200), 60.0)
    times = np.array([0.0, 0.2])
    offsets = []
    for points in (up, up[::-1]):
        result = convert_sketch(Sketch(strokes=(key, wave_stroke(points, period=1.0))), skeleton)
        line = dynamic(result, times)[0]
        offsets.append(wave_offsets(result.lines[0].waves[0], line.s, times))
    drawn_up, drawn_down = offsets
    assert np.allclose(drawn_up[0], drawn_down[0], atol=1e-12)  # the same shape at phase 0
    # a feature that moved up the line (s grows) in one moved down in the other
    s = dynamic(result, times)[0].s
    mid = 0.5 * (s[1:] + s[:-1])
    peak0 = mid[np.argmax(drawn_up[0])]

    def moved(offsets):  # how far the crest went along the line, on the circle of phases
        return (mid[np.argmax(offsets)] - peak0 + 0.5) % 1.0 - 0.5

    assert moved(drawn_up[1]) == pytest.approx(0.2, abs=0.03)
    assert moved(drawn_down[1]) == pytest.approx(-0.2, abs=0.03)


def test_a_wave_alone_moves_the_rest_pose_for_one_period():
    skeleton = worm()
    result = convert_sketch(Sketch(strokes=(worm_wave(),)), skeleton)
    assert result.clip.duration == pytest.approx(0.8)  # its drawing duration
    line = dynamic(result, result.clip.times)[0]
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    _, rest_px = rest_line_pixels(skeleton, list(range(10)), view)
    anchor = line.points[:, 0]  # Worm0 is the root
    assert np.allclose(anchor, rest_px[0], atol=1e-9)
    assert np.allclose(line.points[0], line.points[-1], atol=1e-9)  # one whole period
    bend = np.abs(line.points[:, :, 0] - 500.0).max()
    assert bend > 30


def test_a_wave_needs_a_reference_and_a_period():
    skeleton = worm()
    loop = np.array([[500.0, 500.0], [600.0, 400.0], [700.0, 500.0], [500.0, 500.0]])
    with pytest.raises(InputError, match="stroke 'w': a wave's two ends are its reference"):
        convert_sketch(Sketch(strokes=(wave_stroke(loop),)), skeleton)
    instant = wave_stroke(sine_wave((480, 800), (480, 200), 60.0), duration=0.0)
    with pytest.raises(InputError, match="stroke 'w': the wave was drawn in no time"):
        convert_sketch(Sketch(strokes=(instant,)), skeleton)
    result = convert_sketch(Sketch(strokes=(dataclasses.replace(instant, period=0.5),)), skeleton)
    assert result.clip.duration == pytest.approx(0.5)


def test_a_wave_in_another_view_than_its_line_is_an_error():
    below = worm_keys()
    side = View("side", (4.0, 0.5, 0.0), (0.0, 0.5, 0.0), (0.0, 1.0, 0.0), "orthographic",
                3.0, None, 1000, 1000)  # fmt: skip
    sketch = dataclasses.replace(with_stroke(below, worm_wave(view="side")), views={"side": side})
    with pytest.raises(InputError, match="is drawn in view 'side'; a wave is drawn in its line"):
        convert_sketch(sketch, worm())


# The space-time parameterisation (§5.2.2) ------------------------------------------------


def worm_far_view(skeleton) -> View:
    v = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    return View("far", v.eye, v.target, v.up, "orthographic", 6 * 1.35, None, 1000, 1000)


def test_speed_uniform_keeps_the_body_length_along_a_curve_drawn_fast_and_slow():
    skeleton = worm()
    view = worm_far_view(skeleton)
    u = np.linspace(0, 1, 400)
    curve = np.stack([100 + 800 * u, 500 + 150 * np.sin(2 * np.pi * u)], axis=1)
    pts, times = timed(curve, lambda x: np.where(x < 0.5, 500.0, 1500.0))
    lengths = {}
    for speed in ("as-drawn", "uniform"):
        stroke = curve_stroke(pts, times, "Worm0", "Worm9", view="far", speed=speed)
        result = convert_sketch(Sketch(strokes=(stroke,), views={"far": view}), skeleton)
        line = dynamic(result, result.clip.times)[0]
        lengths[speed] = np.linalg.norm(np.diff(line.points, axis=1), axis=-1).sum(axis=1)
    body = result.lines[0].line.projected_length
    # uniform: every window spans the body's arc length of the curve, and the line's
    # chords are a hair shorter where it bends (under 0.5 % for this curve at the line's
    # resolution); as drawn, the fast half stretches the body three times the slow half
    assert lengths["uniform"].max() <= body * (1 + 1e-12)
    assert lengths["uniform"].min() > 0.995 * body
    assert lengths["as-drawn"].max() / lengths["as-drawn"].min() > 2.5  # speed -> stretch


def test_speed_as_drawn_is_the_default_byte_for_byte():
    sketch = read_sketch_json(STROKES / "dragon_path.json")
    dragon = read_character_gltf(CHARACTERS / "dragon.glb").skeleton
    default = convert_sketch(sketch, dragon).clip
    strokes = tuple(dataclasses.replace(s, speed="as-drawn") for s in sketch.strokes)
    explicit = convert_sketch(dataclasses.replace(sketch, strokes=strokes), dragon).clip
    for field in ("times", "rotations", "translations", "scales"):
        assert np.array_equal(getattr(default, field), getattr(explicit, field)), field


def test_speed_uniform_on_a_bounce_is_an_error():
    sketch = read_sketch_json(STROKES / "lamp_hops.json")
    lamp = read_character_gltf(CHARACTERS / "lamp.glb").skeleton
    strokes = tuple(dataclasses.replace(s, speed="uniform") for s in sketch.strokes)
    with pytest.raises(InputError, match="stroke 'hops' .*speed 'uniform' applies to paths"):
        convert_sketch(dataclasses.replace(sketch, strokes=strokes), lamp)


# The stroke format ------------------------------------------------------------------------


def wave_doc(**fields):
    stroke = {"id": "w", "kind": "wave", "body_line": {"from": "Worm0", "to": "Worm9"}}
    stroke.update(fields)
    stroke["points"] = [[480, 800, 0.0], [540, 500, 0.4], [480, 200, 0.8]]
    return {"format": "sketchanim.strokes", "version": 1, "strokes": [stroke]}


def test_json_and_svg_read_period_gain_and_speed():
    doc = wave_doc(period=1.5, gain=-0.5, speed="uniform")
    (stroke,) = decode_sketch_json(json.dumps(doc)).strokes
    assert (stroke.kind, stroke.period, stroke.gain, stroke.speed) == ("wave", 1.5, -0.5, "uniform")
    (plain,) = decode_sketch_json(json.dumps(wave_doc())).strokes
    assert (plain.period, plain.gain, plain.speed) == (None, 1.0, "as-drawn")
    svg = (
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000">'
        '<path id="w" d="M480 800 L540 500 L480 200" data-kind="wave" data-body-line="Worm0:Worm9"'
        ' data-times="0 0.4 0.8" data-period="1.5" data-gain="-0.5" data-speed=" uniform"/></svg>'
    )
    (from_svg,) = decode_sketch_svg(svg).strokes
    assert (from_svg.period, from_svg.gain, from_svg.speed) == (1.5, -0.5, "uniform")


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"period": 0}, "stroke 'w' (strokes[0].period): must be positive"),
        ({"gain": 101}, "stroke 'w' (strokes[0].gain): gain must be within ±100 (got 101)"),
        ({"gain": "1"}, "stroke 'w' (strokes[0].gain): must be a finite number"),
        (
            {"speed": "fast"},
            "stroke 'w' (strokes[0].speed): speed must be one of as-drawn, uniform (got 'fast')",
        ),  # fmt: skip
    ],
)
def test_bad_wave_fields_are_refused_by_reader_and_schema(fields, message):
    doc = wave_doc(**fields)
    with pytest.raises(InputError) as info:
        decode_sketch_json(json.dumps(doc))
    assert message in str(info.value)
    assert not jsonschema.Draft202012Validator(stroke_schema()).is_valid(doc)


def test_the_tail_wave_fixture_rides_on_the_flight():
    sketch = read_sketch_json(STROKES / "dragon_tail_wave.json")
    dragon = read_character_gltf(CHARACTERS / "dragon.glb").skeleton
    result = convert_sketch(sketch, dragon)
    (planned,) = result.lines
    assert planned.line.label == "HeadTip:Tail7" and planned.curve.summary == "path"
    (layer,) = planned.waves
    hips = resolve_path(dragon, BodyLineRef(from_joint="HeadTip", to_joint="Hips"), {})
    assert layer.span == (pytest.approx(planned.line.s[len(hips) - 1]), 1.0)
    assert layer.period == pytest.approx(0.75)
    line = dynamic(result, result.clip.times)[0]
    offsets = wave_offsets(layer, line.s, result.clip.times)
    neck = 0.5 * (line.s[1:] + line.s[:-1]) < layer.span[0]
    assert np.all(offsets[:, neck] == 0.0) and np.abs(offsets[:, ~neck]).max() > 0.5


def test_classify_says_what_a_wave_rides_on():
    stroke_file = STROKES / "dragon_tail_wave.json"
    args = ["classify", str(stroke_file), "-c", str(CHARACTERS / "dragon.glb"), "--json"]
    result = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    wave = json.loads(result.output)["strokes"][1]
    assert wave["kind"] == "wave" and wave["body_line"] == "HeadTip:Tail7"
    assert (wave["period_s"], wave["gain"], wave["speed"]) == (0.75, 1.0, "as-drawn")
    assert wave["note"].startswith("a wave of Hips:Tail7 layered on body line HeadTip:Tail7")


def test_a_wave_before_its_line_in_the_file_and_two_waves_on_one_line():
    """Where a wave is in the file does not matter; two waves on one line add their angles."""
    dragon = read_character_gltf(CHARACTERS / "dragon.glb").skeleton
    sketch = read_sketch_json(STROKES / "dragon_tail_wave.json")
    flight, wave = sketch.strokes
    first = convert_sketch(dataclasses.replace(sketch, strokes=(wave, flight)), dragon).clip
    last = convert_sketch(sketch, dragon).clip
    assert np.array_equal(first.rotations, last.rotations)
    halves = (
        dataclasses.replace(wave, id="a", gain=0.25),
        dataclasses.replace(wave, id="b", gain=0.75),
    )
    result = convert_sketch(dataclasses.replace(sketch, strokes=(flight, *halves)), dragon)
    times = result.clip.times
    (planned,) = result.lines
    assert len(planned.waves) == 2
    both = dynamic(result, times)[0].points
    whole = dynamic(convert_sketch(sketch, dragon), times)[0].points
    assert np.abs(both - whole).max() < 1e-9
