import numpy as np
import pytest
from support import skeleton_from_positions

from sketchanim.engine.body_line import plan_body_line, resolve_path
from sketchanim.engine.errors import InputError
from sketchanim.engine.sketch import BodyLineRef
from sketchanim.engine.view import framing_view

# A small humanoid: hips with offset legs, a spine, and a coincident hip joint (as CMU's
# LHipJoint sits on Hips).
NAMES = ["Hips", "Spine", "Head", "LHipJoint", "LUpLeg", "LLeg", "LFoot", "RUpLeg", "RLeg", "RFoot"]
PARENTS = [-1, 0, 1, 0, 3, 4, 5, 0, 7, 8]
POS = np.array(
    [
        [0.0, 1.0, 0.0],
        [0.0, 1.3, 0.0],
        [0.0, 1.7, 0.0],
        [0.0, 1.0, 0.0],
        [0.1, 0.95, 0.0],
        [0.1, 0.5, 0.0],
        [0.1, 0.05, 0.0],
        [-0.1, 0.95, 0.0],
        [-0.1, 0.5, 0.0],
        [-0.1, 0.05, 0.0],
    ]
)


@pytest.fixture
def skeleton():
    return skeleton_from_positions(NAMES, PARENTS, POS)


@pytest.fixture
def view(skeleton):
    return framing_view("front", skeleton.rest_positions(), 1000, 1000)


def test_path_runs_from_from_to_to_through_the_root(skeleton):
    path = resolve_path(skeleton, BodyLineRef(from_joint="Head", to_joint="LFoot"), {})
    assert [skeleton.names[j] for j in path] == [
        "Head",
        "Spine",
        "Hips",
        "LHipJoint",
        "LUpLeg",
        "LLeg",
        "LFoot",
    ]


def test_explicit_and_named_lines(skeleton):
    named = {"leg": BodyLineRef(joints=("Hips", "RUpLeg", "RLeg"))}
    assert resolve_path(skeleton, BodyLineRef(name="leg"), named) == [0, 7, 8]
    with pytest.raises(InputError, match="not parent and child"):
        resolve_path(skeleton, BodyLineRef(joints=("Hips", "RLeg")), {})
    with pytest.raises(InputError, match="unknown body line 'arm'"):
        resolve_path(skeleton, BodyLineRef(name="arm"), named)


def test_coincident_joints_merge_and_the_mapping_is_projected_length(skeleton, view):
    path = resolve_path(skeleton, BodyLineRef(from_joint="Head", to_joint="LFoot"), {})
    line = plan_body_line(skeleton, path, view, skeleton.rest_positions())
    names = [[skeleton.names[j] for j in g] for g in line.groups]
    assert names == [["Head"], ["Spine"], ["Hips", "LHipJoint"], ["LUpLeg"], ["LLeg"], ["LFoot"]]
    assert line.root == skeleton.index("Hips")
    px = view.project(POS[[2, 1, 0, 4, 5, 6]])
    seg = np.linalg.norm(np.diff(px, axis=0), axis=1)
    assert np.allclose(line.s, np.concatenate([[0], np.cumsum(seg)]) / seg.sum())


def test_root_aligns_the_segment_more_parallel_to_the_chord(skeleton, view):
    path = resolve_path(skeleton, BodyLineRef(from_joint="Head", to_joint="LFoot"), {})
    line = plan_body_line(skeleton, path, view, skeleton.rest_positions())
    root_segments = [s for s in line.segments if s.parent_group == line.root_group]
    matched = [s for s in root_segments if not s.offset]
    offsets = [s for s in root_segments if s.offset]
    # Hips->Spine is vertical like the head-to-foot chord; Hips->LUpLeg is mostly sideways.
    assert [skeleton.names[s.child] for s in matched] == ["Spine"]
    assert [skeleton.names[s.child] for s in offsets] == ["LUpLeg"]
    # The offset segment hangs off the coincident LHipJoint but rotates with Hips.
    assert all(s.joint == skeleton.index("Hips") for s in root_segments)


def test_a_bone_pointing_at_the_camera_is_degenerate():
    pos = np.array([[0, 0, 0], [0, 0.5, 0], [0, 0.5, 0.4], [0, 1.0, 0.4]], dtype=float)
    sk = skeleton_from_positions(["a", "b", "c", "d"], [-1, 0, 1, 2], pos)
    view = framing_view("front", sk.rest_positions(), 1000, 1000)
    line = plan_body_line(sk, [0, 1, 2, 3], view, sk.rest_positions())
    flags = {sk.names[s.joint]: s.degenerate for s in line.segments}
    assert flags == {"a": False, "b": True, "c": False}


def test_a_line_from_the_root_has_one_root_segment(skeleton, view):
    line = plan_body_line(skeleton, [0, 7, 8, 9], view, skeleton.rest_positions())
    assert line.root_group == 0
    assert [s.offset for s in line.segments] == [False, False, False]
