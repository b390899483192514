"""Keys over-sketched on a space-time curve and looping secondary lines (§5.3.1)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from support import joint_positions, matched_segment_errors

from sketchanim.cli.main import cli as main
from sketchanim.engine.errors import InputError
from sketchanim.engine.looping import interpolate_looped_key_lines
from sketchanim.engine.matcher import LineTargets, match_skeleton
from sketchanim.engine.overdrawn_keys import (
    OverdrawnKey,
    closest_curve_u,
    key_weights,
    plan_overdrawn_keys,
)
from sketchanim.engine.pipeline import (
    build_dynamic_lines,
    classify_strokes,
    convert_sketch,
    face_travel,
    plan_lines,
    resolve_views,
)
from sketchanim.engine.sketch import Stroke
from sketchanim.engine.space_time import SpaceTimeCurve
from sketchanim.engine.strokes import arc_length_parameter, sample_polyline
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import decode_sketch_json, read_sketch_json
from sketchanim.formats.strokes_svg import decode_sketch_svg

ROOT = Path(__file__).resolve().parents[1]
STROKES = ROOT / "fixtures" / "strokes"
CHARACTERS = ROOT / "fixtures" / "characters"
LAMP = CHARACTERS / "lamp.glb"
DRAGON = CHARACTERS / "dragon.glb"
BASE_TO_TIP = {"from": "Base", "to": "HeadTip"}


@pytest.fixture(scope="module")
def lamp():
    return read_character_gltf(LAMP).skeleton


@pytest.fixture(scope="module")
def dragon():
    return read_character_gltf(DRAGON).skeleton


def lamp_hops() -> dict:
    return json.loads((STROKES / "lamp_hops.json").read_text())


def line_at(doc: dict, skeleton, time: float) -> np.ndarray:
    """The first line's dynamic line at ``time`` at its joint groups, as convert builds it."""
    sketch = decode_sketch_json(json.dumps(doc))
    views, default = resolve_views(sketch, skeleton)
    lines, _ = plan_lines(sketch, sketch.strokes, skeleton, views, default)
    return build_dynamic_lines(lines, np.array([time]), line_samples=64)[0].at(lines[0].line.s)[0]


def with_key(
    doc: dict,
    skeleton,
    time: float,
    *,
    curl: float = -1.5,
    body_line: dict = BASE_TO_TIP,
    view: str = "side",
    **fields,
) -> dict:
    """``doc`` with a key over-sketched on its curve: the line at ``time`` bent by ``curl``
    radians along it, drawn from its ``from`` end (where the body is at that moment)."""
    line = line_at(doc, skeleton, time)
    seg = np.diff(line, axis=0)
    length = np.linalg.norm(seg, axis=1)
    mid = (np.cumsum(length) - 0.5 * length) / length.sum()
    angles = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0])) + curl * mid
    steps = np.stack([np.cos(angles), np.sin(angles)], 1) * length[:, None]
    points = np.vstack([line[:1], line[0] + np.cumsum(steps, axis=0)])
    dense = sample_polyline(points, arc_length_parameter(points), np.linspace(0, 1, 40))
    t0 = 5.0 + 0.5 * len(doc["strokes"])
    rows = [[float(x), float(y), t0 + 0.01 * i] for i, (x, y) in enumerate(dense)]
    out = copy.deepcopy(doc)
    out["strokes"].append(
        {
            "id": f"key{len(doc['strokes'])}",
            "kind": "key",
            "body_line": body_line,
            "view": view,
            "points": rows,
            **fields,
        }  # fmt: skip
    )
    return out


def converted(doc: dict, skeleton):
    return convert_sketch(decode_sketch_json(json.dumps(doc)), skeleton)


def key_errors(result, skeleton, key: OverdrawnKey):
    """How far the matched line at the key's time is from the key stroke (its segments'
    directions and lengths, and the root's pixel)."""
    planned = result.lines[0]
    frame = int(np.flatnonzero(result.clip.times == key.time)[0])
    line = planned.line
    tops = [g[0] for g in line.groups]
    pixels = planned.view.project(joint_positions(skeleton, result.clip)[frame][tops])
    stroke = key.stroke.points
    targets = sample_polyline(stroke, arc_length_parameter(stroke), line.s)
    return matched_segment_errors(line, pixels, targets)


def exact(err) -> bool:
    return err.angle_deg < 1e-7 and err.length_rel < 1e-9 and err.root_px < 1e-7


# over-sketched keys ------------------------------------------------------------------------


def test_an_over_sketched_key_is_matched_exactly_at_the_time_found_on_the_curve(lamp):
    result = converted(json.loads((STROKES / "lamp_hops_tuck.json").read_text()), lamp)
    (key,) = result.lines[0].overdrawn
    assert key.found and key.stroke.id == "tuck"
    assert key.time == pytest.approx(1.7848, abs=1e-4)  # drawn over the line at 1.8 s
    assert key.interval == pytest.approx((1.20505, 2.4029))  # the last hop: contact to end
    assert exact(key_errors(result, lamp, key))
    # ...and the body is bent at all: the key is not the curve's own line there
    plain = converted(lamp_hops(), lamp)
    frame = int(np.flatnonzero(plain.clip.times >= key.time)[0])
    assert not np.allclose(
        joint_positions(lamp, plain.clip)[frame],
        joint_positions(lamp, result.clip)[int(np.flatnonzero(result.clip.times == key.time)[0])],
        atol=1e-2,
    )


def same_motion_outside(a, b, lo: float, hi: float) -> int:
    """Assert two clips agree (bit for bit up to a quaternion's sign) at every time both
    hold outside ``[lo, hi]``; returns how many times were compared."""
    common, ia, ib = np.intersect1d(a.clip.times, b.clip.times, return_indices=True)
    outside = (common < lo) | (common > hi)
    qa, qb = a.clip.rotations[ia[outside]], b.clip.rotations[ib[outside]]
    sign = np.where(np.sum(qa * qb, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    assert np.max(np.abs(qa - sign * qb), initial=0.0) <= 1e-12
    ta, tb = a.clip.translations[ia[outside]], b.clip.translations[ib[outside]]
    assert np.max(np.abs(ta - tb), initial=0.0) <= 1e-12
    return int(outside.sum())


def test_outside_its_influence_interval_the_motion_is_the_curves(lamp):
    doc = with_key(lamp_hops(), lamp, 1.0)  # mid-flight of the short middle hop
    result, plain = converted(doc, lamp), converted(lamp_hops(), lamp)
    (key,) = result.lines[0].overdrawn
    lo, hi = key.interval
    assert (lo, hi) == pytest.approx((0.78503, 1.20505), abs=1e-5)  # its hop's contacts
    assert abs(key.time - 1.0) < 0.05
    assert exact(key_errors(result, lamp, key))
    assert same_motion_outside(result, plain, lo, hi) > 40  # before and after the hop
    inside = (plain.clip.times > lo + 0.05) & (plain.clip.times < hi - 0.05)
    assert inside.any()
    t_inside = plain.clip.times[inside]
    ia = np.searchsorted(result.clip.times, t_inside)
    assert np.max(np.abs(result.clip.translations[ia] - plain.clip.translations[inside])) > 1e-3


@pytest.mark.parametrize(
    ("name", "rig", "body_line", "view", "behaviour"),
    [
        ("dragon_path.json", "dragon.glb", {"from": "HeadTip", "to": "Tail7"}, "side", "path"),
        ("worm_roll.json", "worm.glb", {"from": "Worm0", "to": "Worm9"}, "wide", "roll"),
    ],
)
def test_a_key_over_a_path_or_a_roll_is_exact_and_the_curve_holds_outside(
    name, rig, body_line, view, behaviour
):
    skeleton = read_character_gltf(CHARACTERS / rig).skeleton
    doc = json.loads((STROKES / name).read_text())
    plain = converted(doc, skeleton)
    assert plain.lines[0].curve.hops[0].behaviour == behaviour
    middle = 0.5 * (plain.clip.times[0] + plain.clip.times[-1])
    # A roll loops back over its own track: its time is given, a path's is found.
    given = {"key_time": round(middle, 3)} if behaviour == "roll" else {}
    keyed = with_key(doc, skeleton, middle, body_line=body_line, view=view, influence=0.3, **given)
    result = converted(keyed, skeleton)
    (key,) = result.lines[0].overdrawn
    assert key.found == (behaviour != "roll")
    if not key.found:
        assert key.time == round(middle, 3)
    assert exact(key_errors(result, skeleton, key))
    lo, hi = key.interval
    assert (lo, hi) == pytest.approx((key.time - 0.3, key.time + 0.3))
    assert same_motion_outside(result, plain, lo, hi) > 20


def test_an_explicit_key_time_overrides_the_curve(lamp):
    found = converted(with_key(lamp_hops(), lamp, 0.95), lamp).lines[0].overdrawn[0]
    doc = with_key(lamp_hops(), lamp, 0.95, key_time=0.92)
    result = converted(doc, lamp)
    (key,) = result.lines[0].overdrawn
    assert key.time == 0.92 and not key.found and found.found
    assert abs(found.time - 0.92) > 0.01  # the curve alone would have put it elsewhere
    assert key.interval == pytest.approx((0.78503, 1.20505), abs=1e-5)
    assert exact(key_errors(result, lamp, key))
    plans, _ = classify_strokes(decode_sketch_json(json.dumps(doc)), lamp)
    assert plans[1].overdrawn is not None and plans[1].overdrawn.time == 0.92


def test_two_keys_over_sketched_on_one_curve_each_hold_at_their_time(lamp):
    doc = with_key(with_key(lamp_hops(), lamp, 1.5, curl=1.2), lamp, 2.05, curl=-1.5)
    result, plain = converted(doc, lamp), converted(lamp_hops(), lamp)
    first, second = result.lines[0].overdrawn
    assert first.time < second.time
    # each blends from its neighbour: the contact before, the other key, the curve's end
    assert first.interval == pytest.approx((1.20505, second.time), abs=1e-5)
    assert second.interval == pytest.approx((first.time, 2.4029), abs=1e-5)
    assert exact(key_errors(result, lamp, first)) and exact(key_errors(result, lamp, second))
    assert same_motion_outside(result, plain, 1.20505, 2.4029) > 30
    # between the two the curve's own line has no weight: the weights sum to 1
    between = np.linspace(first.time, second.time, 9)
    assert np.allclose(key_weights((first, second), between).sum(axis=0), 1.0, atol=1e-15)


def test_influence_sets_the_interval_either_side_and_keys_overlapping_share_it():
    curve = SpaceTimeCurve(np.array([[0.0, 0.0], [100.0, 0.0]]), np.array([0.0, 1.0]), 0.0, 2.0)
    key = Stroke("k", "key", np.array([[50.0, 5.0], [50.0, 40.0]]), np.array([0.0, 0.1]),
                 influence=0.25)  # fmt: skip
    (planned,) = plan_overdrawn_keys(curve, (), [key])
    assert planned.time == pytest.approx(1.0) and planned.interval == pytest.approx((0.75, 1.25))
    w = key_weights([planned], np.array([0.7, 0.75, 0.875, 1.0, 1.125, 1.25, 1.3]))[0]
    assert w == pytest.approx([0.0, 0.0, 0.5, 1.0, 0.5, 0.0, 0.0])
    # two keys whose explicit intervals overlap: their weights are normalised to sum to 1
    other = Stroke("j", "key", key.points + [10.0, 0.0], key.times, influence=0.5)
    keys = plan_overdrawn_keys(curve, (), [key, other])
    total = key_weights(keys, np.linspace(0.5, 1.5, 41)).sum(axis=0)
    assert total.max() == pytest.approx(1.0)


def test_the_closest_curve_point_lies_between_samples_and_ties_go_to_the_earliest():
    # a curve out and back along the same line: every point is passed twice
    points = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 0.0]])
    curve = SpaceTimeCurve(points, np.array([0.0, 0.5, 1.0]), 0.0, 1.0)
    assert closest_curve_u(curve, np.array([[30.0, 20.0], [30.0, 60.0]])) == pytest.approx(0.15)
    # a key nearer the curve's end than anything earlier
    bent = SpaceTimeCurve(np.array([[0.0, 0], [100, 0], [100, 100]]), np.array([0, 0.5, 1.0]),
                          0.0, 1.0)  # fmt: skip
    assert closest_curve_u(bent, np.array([[120.0, 75.0]])) == pytest.approx(0.875)


def test_a_key_without_key_time_and_no_curve_to_draw_over_still_needs_one(lamp):
    doc = with_key(lamp_hops(), lamp, 1.0)
    doc["strokes"] = doc["strokes"][1:]
    with pytest.raises(InputError, match="a key stroke needs 'key_time'"):
        converted(doc, lamp)


def test_classify_shows_the_time_found_and_the_interval(tmp_path):
    path = STROKES / "lamp_hops_tuck.json"
    runner = CliRunner()
    text = runner.invoke(main, ["classify", str(path), "-c", str(LAMP)])
    assert text.exit_code == 0, text.output
    assert (
        "    drawn over its line's curve: at 1.785 s (found on the space-time curve), "
        "blending over 1.205–2.403 s"
    ) in text.stdout.splitlines()
    out = runner.invoke(main, ["classify", str(path), "-c", str(LAMP), "--json"])
    tuck = json.loads(out.stdout)["strokes"][1]
    assert tuck["key_time"] == pytest.approx(1.7848, abs=1e-4) and tuck["key_time_found"]
    assert tuck["influence"] == [1.2051, 2.4029]
    # without a character there is no curve to find the time on: listed, not refused
    bare = runner.invoke(main, ["classify", str(path)])
    assert bare.exit_code == 0, bare.output
    assert (
        "  stroke 'tuck' (strokes[1]): key (a key without key_time: its time is found on the "
        "space-time curve it is drawn over (give --character to see it))"
    ) in bare.stdout.splitlines()


def test_convert_says_what_refines_each_line(tmp_path):
    runner = CliRunner()
    for strokes, character, said in (
        ("lamp_hops_tuck.json", LAMP, "space-time bounce (3 hops), 1 key drawn over it"),
        ("dragon_loop.json", DRAGON, "in view 'front': 2 keys, looping every 0.6 s"),
    ):
        out = tmp_path / f"{strokes}.glb"
        result = runner.invoke(
            main, ["convert", str(STROKES / strokes), "-c", str(character), "-o", str(out)]
        )
        assert result.exit_code == 0, result.output
        assert said in result.output


def test_influence_and_loop_are_read_from_json_and_svg_alike():
    key = {"id": "k", "kind": "key", "body_line": "A:B", "points": [[0, 0, 0], [1, 1, 0.1]]}
    doc = {"format": "sketchanim.strokes", "version": 1, "strokes": []}
    cases = [
        ({"influence": 0.3}, (0.3, False, None)),
        ({"loop": True}, (None, True, None)),
        ({"loop": False}, (None, False, None)),
        ({"loop": {"period": 0.6}}, (None, True, 0.6)),
        ({}, (None, False, None)),
    ]
    for fields, (influence, loop, period) in cases:
        sketch = decode_sketch_json(json.dumps({**doc, "strokes": [{**key, **fields}]}))
        stroke = sketch.strokes[0]
        assert (stroke.influence, stroke.loop, stroke.loop_period) == (influence, loop, period)
    svg = (
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">'
        '<path d="M 0 0 L 10 10" data-kind="key" data-influence="0.3"/>'
        '<path d="M 0 0 L 10 10" data-kind="key" data-loop="true"/>'
        '<path d="M 0 0 L 10 10" data-kind="key" data-loop="0.6"/></svg>'
    )
    a, b, c = decode_sketch_svg(svg).strokes
    assert (a.influence, a.loop, b.loop, b.loop_period, c.loop, c.loop_period) == (
        0.3, False, True, None, True, 0.6,
    )  # fmt: skip
    bad = [
        ({"loop": "yes"}, '(strokes[0].loop): loop is true, false or {"period": seconds}'),
        ({"loop": {"period": 0}}, "(strokes[0].loop.period): must be positive"),
        ({"loop": {"every": 1}}, "unknown field 'every' (loop takes 'period')"),
        ({"influence": -1}, "(strokes[0].influence): must be positive"),
    ]
    for fields, message in bad:
        with pytest.raises(InputError) as info:
            decode_sketch_json(json.dumps({**doc, "strokes": [{**key, **fields}]}))
        assert message in str(info.value)
    with pytest.raises(InputError, match="data-loop is true, false or a period"):
        decode_sketch_svg(svg.replace('data-loop="true"', 'data-loop="often"'))


# looping secondary lines -------------------------------------------------------------------


def dragon_lines(dragon, doc: dict | None = None):
    sketch = (
        read_sketch_json(STROKES / "dragon_loop.json")
        if doc is None
        else decode_sketch_json(json.dumps(doc))
    )
    views, default = resolve_views(sketch, dragon)
    lines, _ = plan_lines(sketch, sketch.strokes, dragon, views, default)
    assert face_travel(dragon, lines) is dragon  # no turn: the poses below are convert's
    return lines


def matched_at(dragon, lines, times):
    dynamic = build_dynamic_lines(lines, times, line_samples=64)
    targets = [
        LineTargets(p.line, p.view, d.at(p.line.s)) for p, d in zip(lines, dynamic, strict=True)
    ]
    return match_skeleton(dragon, targets), dynamic


def test_a_looping_wing_repeats_its_keys_exactly_with_the_period_given(dragon):
    lines = dragon_lines(dragon)
    wing = lines[1]
    assert [k.key_time for k in wing.keys] == [0.0, 0.25]
    times = np.array([0.0, 0.25, 0.6, 0.85, 1.2, 1.45, 2.4, 2.65, 3.0])
    pose, _ = matched_at(dragon, lines, times)
    from sketchanim.engine.skeleton import world_matrices

    world = world_matrices(
        dragon, pose.rotations, pose.translations, np.ones(pose.translations.shape)
    )[..., :3, 3]
    tops = [g[0] for g in wing.line.groups]
    rotated = {j for j, line in pose.claimed.items() if line == 1}
    for frame, t in enumerate(times):
        key = wing.keys[0] if round(t / 0.6 % 1, 6) in (0.0, 1.0) else wing.keys[1]
        pts = key.points
        targets = sample_polyline(pts, arc_length_parameter(pts), wing.line.s)
        pixels = wing.view.project(world[frame][tops])
        err = matched_segment_errors(wing.line, pixels, targets, primary=False, rotated=rotated)
        assert err.angle_deg < 1e-6 and err.length_rel < 1e-9, (t, err)
    # the dynamic line itself repeats with the period, everywhere
    t = np.linspace(0.0, 2.4, 97)
    a = build_dynamic_lines(lines[1:], t, line_samples=64)[0].points
    b = build_dynamic_lines(lines[1:], t + 0.6, line_samples=64)[0].points
    assert np.max(np.abs(a - b)) < 1e-9


def rotation_rates(dragon, lines, line_index: int, times, h: float):
    """The finite-difference rates (rad/s) of the local rotations of the joints line
    ``line_index`` rotates, before and after the middle of ``times`` (3 times ``h`` apart)."""
    from scipy.spatial.transform import Rotation

    pose, _ = matched_at(dragon, lines, times)
    joints = [j for j, line in pose.claimed.items() if line == line_index]
    r = [Rotation.from_quat(pose.rotations[i, joints]) for i in range(3)]
    return (r[1] * r[0].inv()).as_rotvec() / h, (r[2] * r[1].inv()).as_rotvec() / h


def test_a_looping_wing_is_c1_across_the_seam(dragon):
    # a third key, halfway up the recovery, so the wing moves through the seam (with two
    # keys it rests at each, and a rate of zero either side proves nothing)
    doc = json.loads((STROKES / "dragon_loop.json").read_text())
    up, down = doc["strokes"][1]["points"], doc["strokes"][2]["points"]
    n = min(len(up), len(down))
    middle = [[0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]) - 15.0, 9.0 + 0.01 * i]
              for i, (a, b) in enumerate(zip(up[:n], down[:n], strict=True))]  # fmt: skip
    doc["strokes"].append({**doc["strokes"][2], "id": "wing2", "key_time": 0.45,
                           "points": middle})  # fmt: skip
    lines = dragon_lines(dragon, doc)
    h = 1e-5
    for seam in (0.6, 1.2, 1.8):  # where the last key runs back into the first
        left, right = rotation_rates(dragon, lines, 1, seam + h * np.arange(-1, 2), h)
        assert np.abs(left).max() > 0.2  # the wings are turning through the seam...
        assert np.max(np.abs(left - right)) < 1e-3 * np.abs(left).max()  # ...smoothly
    # the same rates a hundredth of a second either side of a key differ: the check sees
    # a change of rate as small as the wings' own acceleration gives
    left, right = rotation_rates(dragon, lines, 1, 0.6 + 0.01 * np.arange(-1, 2), 0.01)
    assert np.max(np.abs(left - right)) > 1e-2 * np.abs(left).max()


def test_loop_true_takes_the_keys_span_and_one_spacing_as_its_period():
    keys = np.stack([np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
                     np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]])])  # fmt: skip
    t = np.linspace(-1.0, 3.0, 81)
    a = interpolate_looped_key_lines(np.array([0.2, 0.4]), keys, t, 0.4)
    b = interpolate_looped_key_lines(np.array([0.2, 0.4]), keys, t + 0.4, 0.4)
    assert np.max(np.abs(a - b)) < 1e-12
    at_keys = interpolate_looped_key_lines(
        np.array([0.2, 0.4]), keys, np.array([0.2, 0.4, 0.6, 0.8, -0.2]), 0.4
    )
    assert np.allclose(at_keys, keys[[0, 1, 0, 1, 0]], atol=1e-12)
    doc = json.loads((STROKES / "dragon_loop.json").read_text())
    doc["strokes"][1]["loop"] = True
    sketch = decode_sketch_json(json.dumps(doc))
    plans, _ = classify_strokes(sketch, read_character_gltf(DRAGON).skeleton)
    assert [p.loop_period for p in plans] == [None, 0.5, 0.5]


@pytest.mark.parametrize(
    "loop, message",
    [
        ({"period": 0.2}, "loop period 0.2 s is not longer than the keys' span, 0.25 s"),
        ({"period": 0.25}, "loop period 0.25 s is not longer than the keys' span"),
    ],
)
def test_a_loop_period_must_be_longer_than_the_keys_span(dragon, loop, message):
    doc = json.loads((STROKES / "dragon_loop.json").read_text())
    doc["strokes"][1]["loop"] = loop
    with pytest.raises(InputError, match=message):
        convert_sketch(decode_sketch_json(json.dumps(doc)), dragon)


def test_a_loop_needs_two_keys_and_keys_over_a_curve_do_not_loop(dragon, lamp):
    doc = json.loads((STROKES / "dragon_loop.json").read_text())
    del doc["strokes"][2]
    with pytest.raises(InputError, match="a loop needs at least two keys on its body line"):
        convert_sketch(decode_sketch_json(json.dumps(doc)), dragon)
    tuck = json.loads((STROKES / "lamp_hops_tuck.json").read_text())
    tuck["strokes"][1]["loop"] = True
    with pytest.raises(InputError, match="'loop' repeats the keys of a line no space-time"):
        convert_sketch(decode_sketch_json(json.dumps(tuck)), lamp)


def test_a_key_drawn_before_its_curve_in_the_file_is_drawn_over_it_all_the_same(lamp):
    doc = json.loads((STROKES / "lamp_hops_tuck.json").read_text())
    first = converted(doc, lamp)
    doc["strokes"].reverse()
    drawn_first = converted(doc, lamp)
    assert drawn_first.lines[0].overdrawn[0].time == first.lines[0].overdrawn[0].time
    assert np.array_equal(drawn_first.clip.rotations, first.clip.rotations)
    assert not any("turned end for end" in w for w in drawn_first.warnings)
