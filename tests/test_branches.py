"""A line through a branching joint rotates only its own branches (issue 9, item 7).

An arms line (hand to hand through the chest) leaves the chest, neck and head as the lines
above (or the rest pose) put them; each arm is matched exactly from its shoulder, the
shoulder carried by the chest as an offset. At the hips, which carry the whole body, the
offset rule of DESIGN.md still holds.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES, SHARED_GLTF
from support import (
    bend_polyline,
    joint_positions,
    key_stroke,
    matched_segment_errors,
    rest_line_pixels,
    sketch_of,
)

from sketchanim.engine.body_line import BodyLine
from sketchanim.engine.pipeline import convert_sketch, oriented_points
from sketchanim.engine.skeleton import Skeleton, maximal_chains, tree_path
from sketchanim.engine.strokes import arc_length_parameter, sample_polyline
from sketchanim.engine.view import View, framing_view
from sketchanim.formats.gltf import read_character_gltf


@pytest.fixture(scope="module")
def humanoid() -> Skeleton:
    return read_character_gltf(FIXTURES / "characters" / "humanoid.glb").skeleton


def front(skeleton: Skeleton) -> View:
    return framing_view("front", skeleton.rest_positions(), 1000, 1000)


def planned(skeleton: Skeleton, a: str, b: str) -> tuple[BodyLine, np.ndarray]:
    path, _ = tree_path(skeleton, skeleton.index(a), skeleton.index(b))
    return rest_line_pixels(skeleton, path, front(skeleton))


def off_line_joints(skeleton: Skeleton, line: BodyLine) -> list[int]:
    """The subtrees of the line's root that leave the line there (the neck and head of an
    arms line through the chest)."""
    on_line = set(line.joints)
    below = [c for c in skeleton.children(line.root) if c not in on_line]
    out = []
    while below:
        j = below.pop()
        out.append(j)
        below.extend(skeleton.children(j))
    return sorted(out)


def directions(positions: np.ndarray, joints: list[int], origin: int) -> np.ndarray:
    """Unit vectors from ``origin`` to each joint, ``(..., len(joints), 3)``."""
    d = positions[..., joints, :] - positions[..., [origin], :]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def group_pixels(line: BodyLine, view: View, positions: np.ndarray) -> np.ndarray:
    return view.project(positions[[g[0] for g in line.groups]])


def stroke_targets(stroke, line: BodyLine) -> np.ndarray:
    pts = oriented_points(stroke, line)
    return sample_polyline(pts, arc_length_parameter(pts), line.s)


def branches(line: BodyLine) -> list[list[int]]:
    """The line's groups on each side of its root, from the root outwards."""
    r = line.root_group
    return [list(range(r - 1, -1, -1)), list(range(r + 1, len(line.groups)))]


def assert_branches_exact(
    line: BodyLine, pixels: np.ndarray, targets: np.ndarray, *, px: float = 1e-6
) -> None:
    """Each branch lies on the stroke moved by one shift (its offset): the shift of its first
    group, which is the root's offset segment's difference from the stroke's chord."""
    for side in branches(line):
        shift = pixels[side[0]] - targets[side[0]]
        assert np.abs(pixels[side] - targets[side] - shift).max() < px, side


@pytest.mark.parametrize(
    "bend",
    [{"curl": 1.5}, {"wave": 0.9, "tilt": 0.4}, {"curl": -2.0, "stretch": 1.4, "shift": (30, 80)}],
)
def test_an_arms_line_alone_keeps_the_chest_neck_and_head_at_rest(humanoid, bend):
    skeleton = humanoid
    view = front(skeleton)
    line, px = planned(skeleton, "mixamorig:LeftHand", "mixamorig:RightHand")
    assert skeleton.names[line.root] == "mixamorig:Spine2"
    stroke = key_stroke("arms", bend_polyline(px, **bend), 0.0, start="LeftHand", end="RightHand")
    result = convert_sketch(sketch_of(stroke), skeleton)
    assert result.warnings == ()
    positions = joint_positions(skeleton, result.clip)[0]
    rest = skeleton.rest_positions()
    chest = skeleton.index("mixamorig:Spine2")
    assert chest not in result.pose.claimed
    # The chest, neck and head (and the spine below) point as at rest: the whole body only
    # moves so the chest touches the stroke (the primary line's root contact).
    upper = off_line_joints(skeleton, line)
    names = {skeleton.names[j] for j in upper}
    assert {"mixamorig:Neck", "mixamorig:Head"} <= names
    spine = [skeleton.index(n) for n in ("mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine1")]
    for joints in (upper, spine):
        turned = directions(positions, joints, chest) - directions(rest, joints, chest)
        assert np.abs(turned).max() < 1e-9
    neck, head = skeleton.index("mixamorig:Neck"), skeleton.index("mixamorig:Head")
    np.testing.assert_allclose(
        positions[head] - positions[neck], rest[head] - rest[neck], atol=1e-12
    )
    targets = stroke_targets(stroke, line)
    pixels = group_pixels(line, view, positions)
    assert np.abs(pixels[line.root_group] - targets[line.root_group]).max() < 1e-6
    err = matched_segment_errors(line, pixels, targets)
    assert err.angle_deg < 1e-6 and err.length_rel < 1e-9
    assert_branches_exact(line, pixels, targets)


def test_an_arms_line_under_a_legs_line_keeps_the_pose_the_legs_gave_the_chest(humanoid):
    """A legs line through the hips turns the hips (they carry the whole body: the offset
    rule); the arms line that follows leaves the chest, neck and head as that turn put
    them."""
    skeleton = humanoid
    view = front(skeleton)
    legs, legs_px = planned(skeleton, "mixamorig:LeftFoot", "mixamorig:RightFoot")
    arms, arms_px = planned(skeleton, "mixamorig:LeftHand", "mixamorig:RightHand")
    legs_stroke = key_stroke(
        "legs", bend_polyline(legs_px, curl=1.2, tilt=0.5), 0.0, start="LeftFoot", end="RightFoot"
    )
    arms_stroke = key_stroke(
        "arms", bend_polyline(arms_px, wave=0.8), 0.0, start="LeftHand", end="RightHand"
    )
    alone = joint_positions(skeleton, convert_sketch(sketch_of(legs_stroke), skeleton).clip)[0]
    result = convert_sketch(sketch_of(arms_stroke, legs_stroke), skeleton)
    assert [p.line.label for p in result.lines] == [legs.label, arms.label]
    positions = joint_positions(skeleton, result.clip)[0]
    hips = skeleton.index("mixamorig:Hips")
    assert result.pose.claimed[hips] == 0  # the hips turned for the legs line
    upper = off_line_joints(skeleton, arms) + [skeleton.index("mixamorig:Spine2")]
    np.testing.assert_allclose(positions[upper], alone[upper], atol=1e-12)
    # The hips' turn really moved the chest's subtree: the check above can fail.
    assert (
        np.abs(
            directions(alone, upper, hips) - directions(skeleton.rest_positions(), upper, hips)
        ).max()
        > 0.05
    )
    pixels = group_pixels(arms, view, positions)
    targets = stroke_targets(arms_stroke, arms)
    err = matched_segment_errors(arms, pixels, targets, primary=False)
    assert err.angle_deg < 1e-6 and err.length_rel < 1e-9
    # A secondary line's stroke moves so its root falls on the root's projection; its
    # branches then sit on it up to their offsets.
    moved = targets - targets[arms.root_group] + pixels[arms.root_group]
    assert_branches_exact(arms, pixels, moved)


def test_the_hips_keep_the_offset_rule(humanoid):
    """Head to foot through the hips: the hips turn to align the spine segment and the
    pelvis-to-thigh segment is the offset, as before."""
    line, _ = planned(humanoid, "mixamorig:Head", "mixamorig:LeftFoot")
    root_segments = [s for s in line.segments if s.parent_group == line.root_group]
    assert [(humanoid.names[s.child], s.offset) for s in root_segments] == [
        ("mixamorig:Spine", False),
        ("mixamorig:LeftUpLeg", True),
    ]


def test_a_shoulder_to_shoulder_line_still_turns_the_chest(humanoid):
    """With nothing to match beyond the root's two segments, the root's turn is the only way
    to follow the stroke: the offset rule applies."""
    line, _ = planned(humanoid, "mixamorig:LeftShoulder", "mixamorig:RightShoulder")
    assert [s.offset for s in line.segments] == [False, True]


def branching_chain(skeleton: Skeleton) -> tuple[BodyLine, np.ndarray] | None:
    """The longest leaf-to-leaf chain of a rig whose root the line leaves unturned."""
    view = front(skeleton)
    best = None
    for chain in maximal_chains(skeleton):
        line, px = rest_line_pixels(skeleton, chain, view)
        if sum(s.offset for s in line.segments) != 2 or line.projected_length < 50:
            continue
        if best is None or len(chain) > len(best[0].joints):
            best = (line, px)
    return best


@pytest.mark.parametrize("rig", SHARED_GLTF, ids=[p.name for p in SHARED_GLTF])
def test_shared_rigs_turn_only_the_branches_of_a_line_through_the_chest(rig):
    skeleton = read_character_gltf(rig).skeleton
    found = branching_chain(skeleton)
    if found is None:
        assert rig.name in {"RiggedSimple.glb", "SimpleSkin.gltf"}  # chains, no branches
        return
    line, px = found
    view = front(skeleton)
    a, b = skeleton.names[line.joints[0]], skeleton.names[line.joints[-1]]
    stroke = key_stroke("k", bend_polyline(px, curl=1.4, tilt=0.3), 0.0, start=a, end=b)
    result = convert_sketch(sketch_of(stroke), skeleton)
    positions = joint_positions(skeleton, result.clip)[0]
    upper = off_line_joints(skeleton, line)
    rest = skeleton.rest_positions()
    turned = directions(positions, upper, line.root) - directions(rest, upper, line.root)
    assert np.abs(turned).max() < 1e-6, rig.name
    pixels = group_pixels(line, view, positions)
    targets = stroke_targets(stroke, line)
    err = matched_segment_errors(line, pixels, targets)
    assert err.angle_deg < 1e-4 and err.length_rel < 1e-6 and err.root_px < 1e-6
    # Float32 rigs (RiggedFigure, RobotExpressive) turn a hair off the canvas (see
    # test_matcher.ANGLE_DEG): up to 3e-5 px at the end of a 13-joint branch.
    assert_branches_exact(line, pixels, targets, px=1e-4)
