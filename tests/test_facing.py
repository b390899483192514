"""A path drawn against the character's facing turns it round, head first (issue 9, item 8);
a key turned end for end by the orientation rule says so."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import FIXTURES
from scipy.spatial.transform import Rotation
from support import joint_positions, winding

from sketchanim.engine.clip import pose_to_clip
from sketchanim.engine.matcher import LineTargets, match_skeleton
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import (
    build_dynamic_lines,
    classify_strokes,
    convert_sketch,
    output_times,
    plan_lines,
    resolve_views,
)
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import read_sketch_json

STROKES = FIXTURES / "strokes"


@pytest.fixture(scope="module")
def dragon():
    return read_character_gltf(FIXTURES / "characters" / "dragon.glb").skeleton


def drawn_backwards(stroke):
    """The same path drawn from its other end, at the same pen timing."""
    return dataclasses.replace(
        stroke, points=stroke.points[::-1].copy(), times=stroke.times[-1] - stroke.times[::-1]
    )


def flights(sketch):
    (path,) = sketch.strokes
    back = drawn_backwards(path)
    return {
        "with the facing": path,
        "against the facing": back,
        "against, as drawn": dataclasses.replace(back, orient="as-drawn"),
    }


def travel_measures(skeleton, result):
    """Per frame: how far the head is ahead of the root along the root's travel, and the
    projected chord tail-to-head along the travel (pixels times pixels per frame)."""
    view = result.lines[0].view
    joints = [skeleton.index("HeadTip"), result.lines[0].line.root, skeleton.index("Tail7")]
    positions = joint_positions(skeleton, result.clip)[:, joints]
    px = view.project(positions.reshape(-1, 3)).reshape(-1, 3, 2)
    travel = np.gradient(px[:, 1], axis=0)
    head_ahead = np.sum((px[:, 0] - px[:, 1]) * travel, axis=1)
    chord_along = np.sum((px[:, 0] - px[:, 2]) * travel, axis=1)
    return head_ahead, chord_along


def root_turn(skeleton, result):
    """The root's rotation in each frame relative to its rest rotation (world)."""
    rest = Rotation.from_quat(skeleton.rotations[0])
    return Rotation.from_quat(result.clip.rotations[:, 0]) * rest.inv()


def test_the_dragon_flies_head_first_both_ways(dragon):
    sketch = read_sketch_json(STROKES / "dragon_path.json")
    for how, stroke in flights(sketch).items():
        result = convert_sketch(dataclasses.replace(sketch, strokes=(stroke,)), dragon)
        # (the pen's speed asks for a little more stretch than the default limits allow)
        assert [w for w in result.warnings if "--stretch-limits" not in w] == []
        head_ahead, chord_along = travel_measures(dragon, result)
        turn = root_turn(dragon, result)
        up = turn.apply([0.0, 1.0, 0.0])
        side = turn.apply([1.0, 0.0, 0.0])  # the dragon's left, seen from the side view
        if how == "against, as drawn":
            # As drawn, the line keeps today's rule: the tail leads, nothing turns round.
            assert not result.turned
            assert np.all(head_ahead < 0) and np.all(chord_along < 0)
            np.testing.assert_allclose(side, [[1.0, 0.0, 0.0]] * len(side), atol=1e-9)
            continue
        assert result.turned == (how == "against the facing")
        # The head leads along the travel in every frame, the body line's projected chord
        # (tail to head) never points against it.
        assert np.all(head_ahead > 0), how
        assert np.all(chord_along > 0), how
        # A yaw about up (its left side turned to the other side), then only turns in the
        # drawing plane: the character's up stays up, never an in-plane flip.
        facing_x = -1.0 if result.turned else 1.0
        np.testing.assert_allclose(side, [[facing_x, 0.0, 0.0]] * len(side), atol=1e-9)
        assert np.all(up[:, 1] > 0.3), how


def test_a_path_drawn_with_the_facing_converts_as_before(dragon):
    """With the facing nothing turns: the clip is what the pipeline's steps give without
    the facing rule (plan, dynamic lines, match on the rest pose, clip)."""
    sketch = read_sketch_json(STROKES / "dragon_path.json")
    result = convert_sketch(sketch, dragon)
    assert not result.turned and result.lines[0].lead_to is None
    views, default = resolve_views(sketch, dragon)
    lines, _ = plan_lines(sketch, sketch.strokes, dragon, views, default)
    times = output_times(lines, 30.0)
    options = ConvertOptions()
    (dyn,) = build_dynamic_lines(
        lines, times, line_samples=options.line_samples, stretch_limits=options.stretch_limits
    )
    targets = [LineTargets(line=lines[0].line, view=lines[0].view, points=dyn.at(lines[0].line.s))]
    clip, _ = pose_to_clip(dragon, match_skeleton(dragon, targets), times, 30.0)
    np.testing.assert_array_equal(result.clip.rotations, clip.rotations)
    np.testing.assert_array_equal(result.clip.translations, clip.translations)


def test_classify_reads_the_path_the_same_either_way(dragon):
    sketch = read_sketch_json(STROKES / "dragon_path.json")
    summaries = []
    for how in ("with the facing", "against the facing"):
        stroke = flights(sketch)[how]
        plans, warnings = classify_strokes(dataclasses.replace(sketch, strokes=(stroke,)), dragon)
        assert warnings == []
        ((plan),) = plans
        summaries.append((plan.classification.summary, plan.line.label))
    assert summaries == [("path", "HeadTip:Tail7")] * 2


def test_the_wings_still_follow_their_keys_on_a_turned_dragon(dragon):
    """The other lines are planned on the turned character: the wing line still shapes
    its joints, the hips stay claimed by the primary (the offset rule)."""
    sketch = read_sketch_json(STROKES / "dragon_flight.json")
    path, *flaps = sketch.strokes
    result = convert_sketch(
        dataclasses.replace(sketch, strokes=(drawn_backwards(path), *flaps)), dragon
    )
    assert result.turned
    assert result.pose.claimed[dragon.index("Hips")] == 0
    assert 1 in result.pose.claimed.values() and result.pose.idle_lines == ()
    assert [p.line.label for p in result.lines] == ["HeadTip:Tail7", "Spine3:LeftWingTip"]
    assert np.all(np.isfinite(result.clip.rotations))
    head_ahead, _ = travel_measures(dragon, result)
    assert np.all(head_ahead > 0)


def test_in_a_top_view_the_head_leads_without_a_yaw(dragon):
    """Seen from above a yaw is a turn in the drawing plane, which the matcher makes as the
    body follows the path: the leading end alone makes the head lead."""
    views, _ = resolve_views(read_sketch_json(STROKES / "dragon_path.json"), dragon)
    top = views["top"]
    # From above the dragon's head (+Z) is down the canvas: a path drawn upwards runs
    # against its facing.
    curve = winding(200)[:, ::-1].copy()  # x and y swapped: down the canvas
    curve = curve[::-1].copy()  # drawn upwards
    times = np.linspace(0.0, 2.0, len(curve))
    sketch = read_sketch_json(STROKES / "dragon_path.json")
    stroke = dataclasses.replace(sketch.strokes[0], points=curve, times=times, view="top")
    result = convert_sketch(dataclasses.replace(sketch, strokes=(stroke,), views={}), dragon)
    assert not result.turned and result.lines[0].lead_to is False
    assert result.lines[0].view.name == top.name
    head_ahead, _ = travel_measures(dragon, result)
    assert np.all(head_ahead > 0)


def test_a_key_turned_end_for_end_is_said_by_name():
    lamp = read_character_gltf(FIXTURES / "characters" / "lamp.glb").skeleton
    sketch = read_sketch_json(STROKES / "lamp_side_reversed.json")
    result = convert_sketch(sketch, lamp)
    assert result.warnings == tuple(
        f"stroke {k!r} (strokes[{i}]): key drawn from the HeadTip end towards Base, against "
        "body line Base:HeadTip; it is turned end for end so Base is at its first point "
        '("orient": "as-drawn" keeps it as drawn)'
        for i, k in enumerate(("hop0", "hop1", "hop2", "hop3"))
    )
    kept = dataclasses.replace(
        sketch, strokes=tuple(dataclasses.replace(s, orient="as-drawn") for s in sketch.strokes)
    )
    assert convert_sketch(kept, lamp).warnings == ()


def test_the_wing_keys_turn_with_the_dragon(dragon):
    """Keys of other lines drawn over the unturned character turn with it (mirrored in the
    orthographic front view about one pixel column, the pivot's): the wing keys are
    planned mirrored and none is turned end for end (8 were, before)."""
    sketch = read_sketch_json(STROKES / "dragon_flight.json")
    path, *flaps = sketch.strokes
    turned = convert_sketch(
        dataclasses.replace(sketch, strokes=(drawn_backwards(path), *flaps)), dragon
    )
    assert turned.turned
    assert not [w for w in turned.warnings if "turned end for end" in w]
    wing = turned.lines[1]
    assert wing.line.label == "Spine3:LeftWingTip"
    # the planned keys are the drawn strokes mirrored about a vertical line of the canvas
    drawn = {s.where: np.asarray(s.points) for s in flaps}
    for key in wing.keys:
        original = drawn[key.where]
        mirrored = np.asarray(key.points)
        np.testing.assert_allclose(mirrored[:, 1], original[:, 1], atol=1e-9)
        column = mirrored[:, 0] + original[:, 0]
        np.testing.assert_allclose(column, column[0], atol=1e-9)
