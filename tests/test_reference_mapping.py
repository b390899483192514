"""Reference strokes: the joints mapped to their closest points on a reference (eq 3.4)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import FIXTURES
from support import bend_polyline, joint_positions, key_stroke, rest_line_pixels, sketch_of

from sketchanim.engine.body_line import plan_body_line
from sketchanim.engine.errors import InputError
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import classify_strokes, convert_sketch, plan_lines
from sketchanim.engine.reference_mapping import closest_parameters
from sketchanim.engine.sketch import BodyLineRef, Stroke
from sketchanim.engine.view import framing_view
from sketchanim.formats.gltf import read_character_gltf


@pytest.fixture(scope="module")
def worm():
    skeleton = read_character_gltf(FIXTURES / "characters" / "worm.glb").skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    line, px = rest_line_pixels(skeleton, list(range(10)), view)
    return skeleton, view, line, px


def reference_stroke(points, stroke_id="ref", **extra):
    return Stroke(
        id=stroke_id,
        kind="reference",
        points=points,
        times=np.linspace(0.0, 0.4, len(points)),
        body_line=BodyLineRef(from_joint="Worm0", to_joint="Worm9"),
        **extra,
    )


def uneven_through(joints, detours):
    """A polyline through ``joints (G, 2)`` that runs on beyond the first joint (a long
    tail) and takes a sideways detour of ``detours[i]`` px between joints i and i + 1, so
    the joints sit at parameters other than their arc-length ones. Returns the polyline
    and each joint's parameter along it (its arc length there over the whole)."""
    tangent = joints[1] - joints[0]
    points = [joints[0] - 1.5 * tangent]
    at = []
    for i, joint in enumerate(joints):
        points.append(joint)
        at.append(len(points) - 1)
        if i + 1 < len(joints) and detours[i]:
            step = joints[i + 1] - joint
            side = np.array([-step[1], step[0]]) / np.linalg.norm(step)
            points.append(joint + 0.5 * step + detours[i] * side)
    points = np.array(points)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return points, arc[at] / arc[-1]


def carried(reference, rest_px, posed_px):
    """The reference carried onto a posed line: each piece between two joints moved by the
    rigid motion taking that rest bone onto the posed one (the tail beyond the first joint
    by the first bone's), so every joint keeps its parameter along the stroke."""
    out = []
    bone = 0
    for p in reference:
        hit = np.flatnonzero(np.all(np.isclose(rest_px, p), axis=1))
        a, b = rest_px[bone], rest_px[bone + 1]
        c, d = posed_px[bone], posed_px[bone + 1]
        ang = np.arctan2(*(d - c)[::-1]) - np.arctan2(*(b - a)[::-1])
        rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        out.append(c + rot @ (p - a))
        if hit.size and 0 < hit[0] < len(rest_px) - 1:
            bone = int(hit[0])
    return np.array(out)


def test_closest_parameters_are_eq_3_4():
    polyline = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    params = np.array([0.0, 0.5, 1.0])
    got = closest_parameters(polyline, params, np.array([[3.0, 5.0], [12.0, 7.5], [-4.0, 1.0]]))
    assert got == pytest.approx([0.15, 0.875, 0.0], abs=1e-15)


def test_the_joints_map_to_their_closest_points(worm):
    skeleton, view, line, px = worm
    reference, expected = uneven_through(px, [0, 0, 40.0, 0, 0, 0, 90.0, 0, 0])
    key = key_stroke("k", bend_polyline(px, curl=0.8), 0.0, start="Worm0", end="Worm9")
    sketch = sketch_of(reference_stroke(reference), key)
    views = {"front": view}
    lines, _ = plan_lines(sketch, sketch.strokes, skeleton, views, "front")
    assert lines[0].line.s == pytest.approx(expected, abs=1e-12)
    assert not np.allclose(lines[0].line.s, line.s, atol=0.01)  # not the arc-length mapping
    # drawn from the other end, the orientation rule turns it like a key line
    flipped = sketch_of(reference_stroke(reference[::-1]), key)
    lines, _ = plan_lines(flipped, flipped.strokes, skeleton, views, "front")
    assert lines[0].line.s == pytest.approx(expected, abs=1e-12)


def test_a_pose_drawn_with_the_reference_rhythm_is_recovered(worm):
    """Pose the worm (each bone turned, rest lengths), draw the key through its joints with
    the reference's uneven rhythm: with the reference the joints land on the pose exactly;
    with the arc-length mapping they do not."""
    skeleton, view, line, px = worm
    reference, _ = uneven_through(px, [0, 30.0, 0, 0, 60.0, 0, 0, 25.0, 0])
    turns = np.cumsum(np.linspace(0.1, 0.35, 9))
    bones = np.diff(px, axis=0)
    lengths = np.linalg.norm(bones, axis=1)
    start = np.arctan2(bones[0, 1], bones[0, 0])
    steps = lengths[:, None] * np.stack([np.cos(start + turns), np.sin(start + turns)], 1)
    posed = np.concatenate([[px[0] + [40.0, -30.0]], px[0] + [40.0, -30.0] + np.cumsum(steps, 0)])
    key = key_stroke("k", carried(reference, px, posed), 0.0, start="Worm0", end="Worm9")

    with_reference = convert_sketch(sketch_of(reference_stroke(reference), key), skeleton)
    got = view.project(joint_positions(skeleton, with_reference.clip)[0])
    assert got == pytest.approx(posed, abs=1e-6)

    plain = convert_sketch(sketch_of(key), skeleton)
    off = view.project(joint_positions(skeleton, plain.clip)[0])
    assert np.abs(off - posed).max() > 20.0


def test_without_a_reference_the_mapping_is_the_arc_length_one(worm):
    skeleton, view, line, px = worm
    key = key_stroke("k", bend_polyline(px, curl=0.8), 0.0, start="Worm0", end="Worm9")
    sketch = sketch_of(key)
    lines, _ = plan_lines(sketch, sketch.strokes, skeleton, {"front": view}, "front")
    rest = skeleton.rest_positions()
    assert np.array_equal(lines[0].line.s, plan_body_line(skeleton, list(range(10)), view, rest).s)


def test_a_reference_that_doubles_back_is_refused(worm):
    skeleton, _, _, px = worm
    # up to Worm2, then off to the side and back at Worm9's height: Worm3 is nearest
    # to where the stroke left Worm2, so both map to one place
    back = np.array([px[0], px[2], px[2] + [300.0, 0.0], px[9] + [300.0, 0.0], px[9]])
    key = key_stroke("k", bend_polyline(px, curl=0.8), 0.0, start="Worm0", end="Worm9")
    with pytest.raises(InputError) as err:
        convert_sketch(sketch_of(reference_stroke(back), key), skeleton)
    assert str(err.value).startswith(
        "stroke 'ref': reference for body line Worm0:Worm9: joints Worm2 and Worm3 map to s "
    )
    assert str(err.value).endswith(
        "on it, not increasing from its 'from' end; draw the reference along the body line, "
        "over its rest pose"
    )


def test_one_reference_a_line(worm):
    skeleton, _, _, px = worm
    key = key_stroke("k", bend_polyline(px, curl=0.8), 0.0, start="Worm0", end="Worm9")
    first, second = reference_stroke(px), reference_stroke(px, "ref2")
    with pytest.raises(InputError) as err:
        convert_sketch(sketch_of(first, key, second), skeleton)
    assert str(err.value) == (
        "stroke 'ref2': body line Worm0:Worm9 already has the reference stroke 'ref'"
    )


def test_classify_lists_a_reference_on_its_line(worm):
    skeleton, _, _, px = worm
    key = key_stroke("k", bend_polyline(px, curl=0.8), 0.0, start="Worm0", end="Worm9")
    plans, _ = classify_strokes(sketch_of(reference_stroke(px), key), skeleton)
    assert plans[0].classification is None and plans[0].line is not None
    assert plans[0].line.label == "Worm0:Worm9"
    plans, _ = classify_strokes(sketch_of(reference_stroke(px), key))
    assert plans[0].classification is None and plans[0].line is None


def test_classify_shows_the_mapping_a_reference_gives(tmp_path, worm):
    from sketchanim.cli.classify import describe_strokes

    skeleton, _, _, px = worm
    reference, expected = uneven_through(px, [0, 0, 40.0, 0, 0, 0, 90.0, 0, 0])
    doc = {
        "format": "sketchanim.strokes",
        "version": 1,
        "strokes": [
            {"id": "k", "kind": "key", "key_time": 0, "body_line": "Worm0:Worm9",
             "points": [[x, y, 0.1 * i] for i, (x, y) in enumerate(px.tolist())]},
            {"id": "ref", "kind": "reference", "body_line": "Worm0:Worm9",
             "points": [[x, y, 1 + 0.1 * i] for i, (x, y) in enumerate(reference.tolist())]},
        ],
    }  # fmt: skip
    path = tmp_path / "ref.json"
    path.write_text(json.dumps(doc))
    entry = describe_strokes(path, character=FIXTURES / "characters" / "worm.glb")["strokes"][1]
    assert entry["kind"] == "reference" and entry["body_line"] == "Worm0:Worm9"
    assert entry["mapping"] == pytest.approx(expected, abs=1e-4)


def test_a_reference_maps_the_joints_of_a_space_time_path_too(worm):
    """A path's moving line is read at the reference's parameters as a key's is: in every
    frame the matched joints lie on the line at the parameters the reference gives."""
    from sketchanim.engine.pipeline import build_dynamic_lines, resolve_views

    skeleton, view, line, px = worm
    reference, expected = uneven_through(px, [0, 30.0, 0, 0, 60.0, 0, 0, 25.0, 0])
    x = np.linspace(100.0, 900.0, 400)
    track = np.stack([x, 500.0 + 60.0 * np.sin(x / 90.0)], axis=1)
    path = Stroke(
        id="glide",
        kind="space-time",
        points=track,
        times=np.linspace(0.0, 2.0, len(track)),
        body_line=BodyLineRef(from_joint="Worm9", to_joint="Worm0"),  # the other way round
    )
    for reference_first in (True, False):
        strokes = (reference_stroke(reference), path)
        sketch = sketch_of(*(strokes if reference_first else strokes[::-1]), views={"front": view})
        views, default = resolve_views(sketch, skeleton)
        lines, _ = plan_lines(sketch, sketch.strokes, skeleton, views, default)
        planned = lines[0].line
        # The line runs as its first stroke names it; the reference's parameters with it.
        assert planned.joints[0] == (0 if reference_first else 9)
        along = expected if reference_first else 1.0 - expected[::-1]
        assert planned.s == pytest.approx(along, abs=1e-12)
        result = convert_sketch(sketch, skeleton, ConvertOptions(stretch_limits=None))
        clip = result.clip
        frames = [5, len(clip.times) // 2, len(clip.times) - 5]
        moving = build_dynamic_lines(lines, clip.times[frames], line_samples=64)[0]
        targets = moving.at(lines[0].line.s)
        tops = [g[0] for g in planned.groups]
        got = view.project(joint_positions(skeleton, clip)[frames][:, tops])
        assert got == pytest.approx(targets, abs=1e-6)
