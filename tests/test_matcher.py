"""The exact matcher of §5.4.1: shape, length, root contact, perspective, several lines."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import FIXTURE_CHARACTERS, FIXTURES, SHARED_GLTF
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import (
    bend_polyline,
    joint_positions,
    key_stroke,
    matched_segment_errors,
    rest_line_pixels,
    sketch_of,
)

from sketchanim.engine.errors import InputError
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import convert_sketch, is_reversed, oriented_points
from sketchanim.engine.skeleton import maximal_chains, tree_path
from sketchanim.engine.strokes import arc_length_parameter, sample_polyline
from sketchanim.engine.transforms import axis_rotation_matrices
from sketchanim.engine.view import View, framing_view
from sketchanim.formats.gltf import read_character_gltf


@pytest.fixture(scope="module")
def humanoid():
    return read_character_gltf(FIXTURES / "characters" / "humanoid.glb")


def head_to_left_foot(character):
    """The humanoid's Head-to-LeftFoot body line in the front view: skeleton, view, the
    planned line and its rest pixels."""
    skeleton = character.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    path, _ = tree_path(
        skeleton, skeleton.index("mixamorig:Head"), skeleton.index("mixamorig:LeftFoot")
    )
    line, px = rest_line_pixels(skeleton, path, view)
    return skeleton, view, line, px


def stroke_targets(stroke, line):
    """The stroke at the line's group parameters (independent of the dynamic line code)."""
    pts = oriented_points(stroke, line)
    return sample_polyline(pts, arc_length_parameter(pts), line.s)


def group_pixels(line, view, positions):
    return view.project(positions[[g[0] for g in line.groups]])


def pose_by_turns(skeleton, line, view, angles, shift):
    """World joint positions after turning each matched segment's joint about f (root side
    first, each turn carrying the subtree) and shifting the whole skeleton in the plane."""
    world = skeleton.rest_world_matrices().copy()
    f = view.forward
    descendants = {j: [j] for j in range(skeleton.n_joints)}
    for j in range(skeleton.n_joints - 1, -1, -1):
        p = skeleton.parents[j]
        if p >= 0:
            descendants[p] = descendants[p] + descendants[j]
    for seg, theta in zip([s for s in line.segments if not s.offset], angles, strict=False):
        pivot = world[seg.joint, :3, 3].copy()
        turn = axis_rotation_matrices(f, np.array(theta))
        for d in descendants[seg.joint]:
            world[d, :3, :3] = turn @ world[d, :3, :3]
            world[d, :3, 3] = pivot + turn @ (world[d, :3, 3] - pivot)
    world[:, :3, 3] += shift[0] * view.right + shift[1] * view.camera_up
    return world[:, :3, 3]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matcher_recovers_a_known_pose(humanoid, seed):
    """Pose the character, project its body line, feed it back as a key: get the pose back."""
    skeleton, view, line, _ = head_to_left_foot(humanoid)
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-0.8, 0.8, size=len(line.segments))
    posed = pose_by_turns(skeleton, line, view, angles, shift=rng.uniform(-0.2, 0.2, 2))
    stroke_px = group_pixels(line, view, posed)
    stroke = key_stroke("k", stroke_px, 0.0, start="Head", end="LeftFoot")
    result = convert_sketch(sketch_of(stroke), skeleton)
    got = joint_positions(skeleton, result.clip)[0]
    assert np.abs(got - posed).max() < 1e-9


def chains_of(skeleton, limit=12):
    chains = sorted(maximal_chains(skeleton), key=lambda c: (-len(c), c))
    return chains[:limit]


RIGS = FIXTURE_CHARACTERS + SHARED_GLTF

#: What the orthographic matcher reaches on every rig: the fixtures and Fox, RiggedSimple and
#: SimpleSkin to about 1e-12 degrees and 1e-13 of a segment's length. CesiumMan, RiggedFigure
#: and RobotExpressive store float32 scales, so their rest world frames are up to 1.6e-5 off
#: a uniform scale, and a joint turned about f in such a frame is turned a hair off the
#: canvas: they reach 1.0e-5 degrees and 1.5e-7 (the matcher is exact for uniform scales
#: only, see match_skeleton). The bounds keep a margin over that, no more.
ANGLE_DEG = 1e-4
LENGTH_REL = 1e-6
ROOT_PX = 1e-6


def assert_exact(err, where):
    """A line matched as the exact matcher promises (within what float32 rigs allow)."""
    assert err.angle_deg < ANGLE_DEG, (where, err)
    assert err.length_rel < LENGTH_REL, (where, err)
    assert err.root_px < ROOT_PX, (where, err)


@pytest.mark.parametrize("rig", RIGS, ids=[p.name for p in RIGS])
def test_every_rig_follows_its_strokes_exactly(rig):
    """On each chain of each rig: matched segments take the stroke chord's direction and
    length, and the root sits on the line, at both keys and in between."""
    character = read_character_gltf(rig)
    skeleton = character.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    checked = 0
    for chain in chains_of(skeleton):
        line, rest_px = rest_line_pixels(skeleton, chain, view)
        if line.projected_length < 5.0:
            continue  # seen end-on: nothing to match
        a, b = skeleton.names[chain[0]], skeleton.names[chain[-1]]
        k0 = key_stroke(
            "k0", bend_polyline(rest_px, curl=0.7, tilt=0.2, stretch=1.3), 0.0, start=a, end=b
        )
        k1 = key_stroke(
            "k1",
            bend_polyline(rest_px, wave=0.6, tilt=-0.3, stretch=0.8)[::-1],
            1.0,
            start=a,
            end=b,
        )
        result = convert_sketch(sketch_of(k0, k1), skeleton, ConvertOptions(fps=10))
        positions = joint_positions(skeleton, result.clip)
        assert np.all(np.isfinite(positions))
        planned = result.lines[0]
        # Where the orientation rule turns a key end for end (k1 is drawn from the other
        # end), it says so; nothing else is warned about.
        flipped = [f"stroke {k.id!r}: key drawn" for k in (k0, k1) if is_reversed(k, planned.line)]
        assert [w[: len("stroke 'k0': key drawn")] for w in result.warnings] == flipped
        for frame, stroke in ((0, k0), (result.clip.n_frames - 1, k1)):
            err = matched_segment_errors(
                planned.line,
                group_pixels(planned.line, view, positions[frame]),
                stroke_targets(stroke, planned.line),
            )
            assert_exact(err, (rig.name, a, b, frame))
        # In between, the body follows the dynamic line itself.
        from sketchanim.engine.pipeline import build_dynamic_lines

        dyn = build_dynamic_lines(result.lines, result.clip.times, line_samples=129)[0]
        targets = dyn.at(planned.line.s)
        for frame in range(result.clip.n_frames):
            err = matched_segment_errors(
                planned.line, group_pixels(planned.line, view, positions[frame]), targets[frame]
            )
            assert_exact(err, (rig.name, a, b, frame))
        checked += 1
    assert checked > 0


def perspective_view(skeleton, eye_offset=(0.8, 0.5, 2.5), fov=38.0):
    rest = skeleton.rest_positions()
    centre = (rest.min(axis=0) + rest.max(axis=0)) / 2
    size = float(np.ptp(rest, axis=0).max())
    eye = centre + np.array(eye_offset) * size
    return View("cam", eye, centre, (0, 1, 0), "perspective", None, math.radians(fov), 1000, 1000)


@pytest.mark.parametrize("name", ["worm", "lamp", "dragon"])
def test_perspective_children_project_exactly_onto_the_stroke(name):
    character = read_character_gltf(FIXTURES / "characters" / f"{name}.glb")
    skeleton = character.skeleton
    view = perspective_view(skeleton)
    chain = {
        "worm": ("Worm0", "Worm9"),
        "lamp": ("Base", "HeadTip"),
        "dragon": ("HeadTip", "Tail7"),
    }[name]
    path, _ = tree_path(skeleton, skeleton.index(chain[0]), skeleton.index(chain[1]))
    line, rest_px = rest_line_pixels(skeleton, path, view)
    stroke = key_stroke(
        "k",
        bend_polyline(rest_px, curl=1.0, stretch=1.4),
        0.0,
        start=chain[0],
        end=chain[1],
        view="cam",
    )
    result = convert_sketch(sketch_of(stroke, views={"cam": view}), skeleton)
    assert result.pose.inexact_frames == 0
    positions = joint_positions(skeleton, result.clip)[0]
    err = matched_segment_errors(
        line, group_pixels(line, view, positions), stroke_targets(stroke, line)
    )
    assert err.angle_deg < 1e-6 and err.length_rel < 1e-8 and err.root_px < 1e-6
    # Where no offset intervenes (the root is at an end of the worm's line), every joint
    # projects exactly onto its stroke point.
    if name == "worm":
        assert (
            np.abs(group_pixels(line, view, positions) - stroke_targets(stroke, line)).max() < 1e-6
        )


def test_stretch_off_keeps_every_bone_length_and_matches_directions(humanoid):
    skeleton, view, line, rest_px = head_to_left_foot(humanoid)
    stroke = key_stroke(
        "k", bend_polyline(rest_px, curl=0.9, stretch=1.6), 0.0, start="Head", end="LeftFoot"
    )
    result = convert_sketch(sketch_of(stroke), skeleton, ConvertOptions(stretch="off"))
    positions = joint_positions(skeleton, result.clip)[0]
    rest = skeleton.rest_positions()
    parents = skeleton.parents
    bones = np.flatnonzero(parents >= 0)
    assert np.allclose(
        np.linalg.norm(positions[bones] - positions[parents[bones]], axis=1),
        np.linalg.norm(rest[bones] - rest[parents[bones]], axis=1),
        atol=1e-12,
    )
    err = matched_segment_errors(
        line, group_pixels(line, view, positions), stroke_targets(stroke, line)
    )
    assert err.angle_deg < 1e-6 and err.root_px < 1e-6
    assert err.length_rel > 0.1  # the stroke was drawn 1.6 times longer


PERSPECTIVE_LINES = {
    "worm": ("Worm0", "Worm9"),
    "lamp": ("Base", "HeadTip"),
    "dragon": ("HeadTip", "Tail7"),
}


def perspective_stretch_off(name, *, eye_offset=(0.8, 0.5, 2.5), fov=38.0, **bend):
    """A fixture's line drawn bent and stretched in a perspective view, matched with
    ``--stretch off``: the skeleton, view, line, stroke targets and the result."""
    skeleton = read_character_gltf(FIXTURES / "characters" / f"{name}.glb").skeleton
    view = perspective_view(skeleton, eye_offset, fov)
    first, last = PERSPECTIVE_LINES[name]
    path, _ = tree_path(skeleton, skeleton.index(first), skeleton.index(last))
    line, rest_px = rest_line_pixels(skeleton, path, view)
    stroke = key_stroke("k", bend_polyline(rest_px, **bend), 0.0, start=first, end=last, view="cam")
    result = convert_sketch(
        sketch_of(stroke, views={"cam": view}), skeleton, ConvertOptions(stretch="off")
    )
    return skeleton, view, line, stroke_targets(stroke, line), result


def assert_rigid_turns_about_f(skeleton, view, positions):
    """Every bone keeps its rest length and its depth along f: the pose is the rest pose
    turned about the view direction only (and shifted in the action plane)."""
    rest = skeleton.rest_positions()
    bones = np.flatnonzero(skeleton.parents >= 0)
    got = positions[bones] - positions[skeleton.parents[bones]]
    want = rest[bones] - rest[skeleton.parents[bones]]
    lengths = np.linalg.norm(want, axis=1)
    assert np.abs(np.linalg.norm(got, axis=1) / lengths - 1.0).max() < 1e-13
    assert np.abs((got - want) @ view.forward).max() < 1e-13 * lengths.max()


def off_ray_pixels(line, view, positions, targets):
    """Per matched segment, how far (pixels) the child's projection lies from the half-line
    that leaves the parent's projection along the stroke's chord (negative along it: behind
    the parent)."""
    px = view.project(positions)
    off = []
    for seg in line.segments:
        if seg.offset or seg.degenerate:
            continue
        chord = targets[seg.child_group] - targets[seg.parent_group]
        unit = chord / np.linalg.norm(chord)
        got = px[seg.child] - px[seg.joint]
        along = got @ unit
        off.append(abs(got[0] * unit[1] - got[1] * unit[0]) if along > 0 else np.inf)
    return np.array(off)


@pytest.mark.parametrize("name", sorted(PERSPECTIVE_LINES))
def test_perspective_stretch_off_turns_rigid_bones_onto_the_strokes_directions(name):
    """``--stretch off`` in perspective: bones keep their rest lengths (and turn about f
    only), and each child projects onto the ray from its parent's projection along the
    stroke's chord (the plane through the eye, the parent and the goal pixel)."""
    skeleton, view, line, targets, result = perspective_stretch_off(name, curl=1.0, stretch=1.4)
    assert result.pose.inexact_frames == 0 and result.warnings == ()
    assert result.pose.stretched == ()
    positions = joint_positions(skeleton, result.clip)[0]
    assert_rigid_turns_about_f(skeleton, view, positions)
    # Measured: 1.4e-13 px off the ray, 1.3e-13 degrees.
    assert off_ray_pixels(line, view, positions, targets).max() < 1e-9
    err = matched_segment_errors(line, group_pixels(line, view, positions), targets)
    assert err.angle_deg < 1e-9 and err.root_px < 1e-9
    assert err.length_rel > 0.2  # drawn 1.4 times longer: the rigid bones do not reach


def test_perspective_stretch_off_where_no_turn_reaches_the_direction():
    """Seen from close below, one bone can turn to no direction that projects along its
    chord: that bone-frame is counted (and warned about) and falls back to the orthographic
    direction; the bones stay rigid and every other segment is exact."""
    skeleton, view, line, targets, result = perspective_stretch_off(
        "worm", eye_offset=(0.26, -0.64, 0.34), fov=53.5, curl=3.1, stretch=0.9, tilt=0.74
    )
    # One bone in each frame; the single pose is held for one frame, so two frames.
    assert result.clip.n_frames == 2 and result.pose.inexact_frames == 2
    assert any("could not be matched exactly in perspective" in w for w in result.warnings)
    positions = joint_positions(skeleton, result.clip)[0]
    assert_rigid_turns_about_f(skeleton, view, positions)
    off = off_ray_pixels(line, view, positions, targets)
    assert np.count_nonzero(off > 1e-9) == 1 and off.max() > 1.0


def test_translate_stretch_scales_bones_by_the_chord_ratio(humanoid):
    """eq 5.10: l(t) = l(0) · a(t) / a(0) for each matched bone (orthographic)."""
    skeleton, view, line, rest_px = head_to_left_foot(humanoid)
    stroke = key_stroke(
        "k", bend_polyline(rest_px, wave=0.5, stretch=1.5), 0.0, start="Head", end="LeftFoot"
    )
    result = convert_sketch(sketch_of(stroke), skeleton)
    positions = joint_positions(skeleton, result.clip)[0]
    rest = skeleton.rest_positions()
    targets = stroke_targets(stroke, line)
    for seg in line.segments:
        if seg.offset or seg.degenerate:
            continue
        a0 = np.linalg.norm(view.project(rest[seg.child]) - view.project(rest[seg.joint]))
        at = np.linalg.norm(targets[seg.child_group] - targets[seg.parent_group])
        l0 = np.linalg.norm(rest[seg.child] - rest[seg.joint])
        lt = np.linalg.norm(positions[seg.child] - positions[seg.joint])
        assert lt == pytest.approx(l0 * at / a0, rel=1e-9)


def test_several_lines_primary_then_secondary(humanoid):
    skeleton = humanoid.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    idx = skeleton.index

    def line_of(a, b):
        path, _ = tree_path(skeleton, idx(f"mixamorig:{a}"), idx(f"mixamorig:{b}"))
        return rest_line_pixels(skeleton, path, view)

    arms, arms_px = line_of("LeftHand", "RightHand")
    body, body_px = line_of("Head", "LeftFoot")
    # The arm line comes first in the file but its root (Spine2) is deeper: body is primary.
    arm_stroke = key_stroke(
        "arms",
        bend_polyline(arms_px, wave=0.6, shift=(40, -30)),
        0.0,
        start="LeftHand",
        end="RightHand",
    )
    body_stroke = key_stroke(
        "body", bend_polyline(body_px, curl=0.8, shift=(-60, 20)), 0.0, start="Head", end="LeftFoot"
    )
    result = convert_sketch(sketch_of(arm_stroke, body_stroke), skeleton)
    assert [p.line.label for p in result.lines] == [
        "mixamorig:Head:mixamorig:LeftFoot",
        "mixamorig:LeftHand:mixamorig:RightHand",
    ]
    positions = joint_positions(skeleton, result.clip)[0]
    primary = matched_segment_errors(
        result.lines[0].line,
        group_pixels(result.lines[0].line, view, positions),
        stroke_targets(body_stroke, result.lines[0].line),
    )
    assert primary.angle_deg < 1e-6 and primary.length_rel < 1e-9 and primary.root_px < 1e-6
    arm_line = result.lines[1].line
    rotated = {j for j, li in result.pose.claimed.items() if li == 1}
    secondary = matched_segment_errors(
        arm_line,
        group_pixels(arm_line, view, positions),
        stroke_targets(arm_stroke, arm_line),
        primary=False,
        rotated=rotated,
    )
    assert secondary.angle_deg < 1e-6 and secondary.length_rel < 1e-9
    # The secondary line's root stays where the primary line put it (Spine2 is on the body).
    assert skeleton.names[arm_line.root] == "mixamorig:Spine2"
    assert idx("mixamorig:Spine2") not in rotated


def test_a_line_with_nothing_left_to_match_is_a_warning(humanoid):
    skeleton = humanoid.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    body, body_px = rest_line_pixels(
        skeleton,
        tree_path(skeleton, skeleton.index("mixamorig:Head"), skeleton.index("mixamorig:LeftFoot"))[
            0
        ],
        view,
    )
    spine, spine_px = rest_line_pixels(
        skeleton,
        tree_path(skeleton, skeleton.index("mixamorig:Hips"), skeleton.index("mixamorig:Head"))[0],
        view,
    )
    result = convert_sketch(
        sketch_of(
            key_stroke("body", bend_polyline(body_px, curl=0.5), 0.0, start="Head", end="LeftFoot"),
            key_stroke("spine", bend_polyline(spine_px, curl=-0.5), 0.0, start="Hips", end="Head"),
        ),
        skeleton,
    )
    assert any("nothing left to match" in w for w in result.warnings)


def test_keys_hold_before_the_first_and_after_the_last(humanoid):
    skeleton, view, line, px = head_to_left_foot(humanoid)
    a = key_stroke("a", bend_polyline(px, curl=0.5), 0.5, start="Head", end="LeftFoot")
    b = key_stroke("b", bend_polyline(px, curl=-0.5), 1.0, start="Head", end="LeftFoot")
    result = convert_sketch(sketch_of(a, b), skeleton, ConvertOptions(fps=10))
    clip = result.clip
    assert np.allclose(clip.times, np.arange(11) / 10)
    positions = joint_positions(skeleton, clip)
    for frame in range(6):  # 0.0 .. 0.5 s hold the first key
        assert np.allclose(positions[frame], positions[5], atol=1e-12)


def test_a_key_time_off_the_grid_is_sampled_exactly(humanoid):
    skeleton, view, line, px = head_to_left_foot(humanoid)
    a = key_stroke("a", bend_polyline(px, curl=0.5), 0.0, start="Head", end="LeftFoot")
    b = key_stroke("b", bend_polyline(px, curl=-0.7), 0.55, start="Head", end="LeftFoot")
    c = key_stroke("c", bend_polyline(px, curl=0.2), 1.0, start="Head", end="LeftFoot")
    result = convert_sketch(sketch_of(a, b, c), skeleton, ConvertOptions(fps=10))
    times = result.clip.times
    assert np.any(np.isclose(times, 0.55)) and len(times) == 12
    frame = int(np.flatnonzero(np.isclose(times, 0.55))[0])
    positions = joint_positions(skeleton, result.clip)[frame]
    err = matched_segment_errors(line, group_pixels(line, view, positions), stroke_targets(b, line))
    assert err.angle_deg < 1e-6 and err.root_px < 1e-6


def test_a_stroke_drawn_from_the_other_end_gives_the_same_pose(humanoid):
    skeleton, view, _, px = head_to_left_foot(humanoid)
    drawn = bend_polyline(px, curl=0.9)
    forward = convert_sketch(
        sketch_of(key_stroke("k", drawn, 0.0, start="Head", end="LeftFoot")), skeleton
    )
    backward = convert_sketch(
        sketch_of(key_stroke("k", drawn[::-1], 0.0, start="Head", end="LeftFoot")), skeleton
    )
    assert np.allclose(
        joint_positions(skeleton, forward.clip), joint_positions(skeleton, backward.clip), atol=1e-9
    )
    as_drawn = convert_sketch(
        sketch_of(
            key_stroke("k", drawn[::-1], 0.0, start="Head", end="LeftFoot", orient="as-drawn")
        ),
        skeleton,
    )
    assert not np.allclose(
        joint_positions(skeleton, as_drawn.clip), joint_positions(skeleton, forward.clip)
    )


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(st.tuples(st.floats(-200, 1200), st.floats(-200, 1200)), min_size=2, max_size=25),
    st.lists(st.floats(0, 5), min_size=1, max_size=4, unique=True),
    st.integers(0, 9),
    st.sampled_from(["translate", "scale", "off"]),
)
def test_random_strokes_never_crash_and_never_give_nan(
    humanoid, points, key_times, chain_index, stretch
):
    skeleton = humanoid.skeleton
    chains = chains_of(skeleton, limit=10)
    chain = chains[chain_index % len(chains)]
    a, b = skeleton.names[chain[0]], skeleton.names[chain[-1]]
    pts = np.array(points)
    strokes = [
        key_stroke(f"k{i}", np.roll(pts, i, axis=0), t, start=a, end=b)
        for i, t in enumerate(key_times)
    ]
    try:
        result = convert_sketch(
            sketch_of(*strokes), skeleton, ConvertOptions(stretch=stretch, fps=12)
        )
    except InputError as err:
        assert "no length" in str(err) or "also the key time" in str(err)
        return
    clip = result.clip
    for arr in (clip.rotations, clip.translations, clip.scales, clip.times):
        assert np.all(np.isfinite(arr))
    assert np.allclose(np.linalg.norm(clip.rotations, axis=-1), 1.0)


@pytest.mark.parametrize(
    "ends", [("LeftHandIndex1", "RightToe_End"), ("HeadTop_End", "RightHandIndex1")]
)
def test_auto_body_line_picks_the_nearest_maximal_chain(humanoid, ends):
    skeleton = humanoid.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    a, b = (skeleton.index(f"mixamorig:{n}") for n in ends)
    path, _ = tree_path(skeleton, a, b)
    _, px = rest_line_pixels(skeleton, path, view)
    drawn = bend_polyline(px, curl=0.3)[::-1]  # drawn from the other end, a little bent
    stroke = key_stroke("k", drawn, 0.0, start="x", end="y")
    from sketchanim.engine.sketch import BodyLineRef

    stroke = dataclasses.replace(stroke, body_line=BodyLineRef(spec="auto"))
    result = convert_sketch(sketch_of(stroke), skeleton)
    assert set(result.lines[0].line.joints) == set(path)
