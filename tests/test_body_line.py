import itertools

import numpy as np
import pytest
from conftest import FIXTURE_CHARACTERS, SHARED_GLTF, shared_or_skip
from hypothesis import given, settings
from hypothesis import strategies as st
from support import skeleton_from_positions

from sketchanim.engine.body_line import plan_body_line, resolve_path
from sketchanim.engine.errors import InputError
from sketchanim.engine.skeleton import maximal_chains, tree_path
from sketchanim.engine.sketch import BodyLineRef
from sketchanim.engine.view import framing_view
from sketchanim.formats.gltf import read_character_gltf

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
    assert resolve_path(skeleton, BodyLineRef(spec="leg"), named) == [0, 7, 8]
    with pytest.raises(InputError, match="not parent and child"):
        resolve_path(skeleton, BodyLineRef(joints=("Hips", "RLeg")), {})
    with pytest.raises(InputError, match="unknown body line 'arm'"):
        resolve_path(skeleton, BodyLineRef(spec="arm"), named)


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


# One body-line syntax: FROM:TO split where both sides name joints -----------------------

MIXAMO = ["mixamorig:Hips", "mixamorig:Spine", "mixamorig:Head", "mixamorig:LeftUpLeg"]
MIXAMO += ["mixamorig:LeftLeg", "mixamorig:LeftFoot"]
MIXAMO_PARENTS = [-1, 0, 1, 0, 3, 4]


@pytest.fixture
def mixamo():
    pos = np.array([[0, 1, 0], [0, 1.3, 0], [0, 1.7, 0], [0.1, 0.95, 0], [0.1, 0.5, 0]])
    pos = np.vstack([pos, [0.1, 0.05, 0]]).astype(float)
    return skeleton_from_positions(MIXAMO, MIXAMO_PARENTS, pos)


def path_names(skeleton, spec, named=None):
    return [skeleton.names[j] for j in resolve_path(skeleton, BodyLineRef(spec=spec), named or {})]


HEAD_TO_FOOT = [
    "mixamorig:Head",
    "mixamorig:Spine",
    "mixamorig:Hips",
    "mixamorig:LeftUpLeg",
    "mixamorig:LeftLeg",
    "mixamorig:LeftFoot",
]


@pytest.mark.parametrize(
    "spec",
    [
        "mixamorig:Head:mixamorig:LeftFoot",  # the label convert prints
        "Head:LeftFoot",
        "mixamorig:Head:LeftFoot",
        "Head:mixamorig:LeftFoot",
        " mixamorig:Head : mixamorig:LeftFoot ",
        "mixamorig:Head,mixamorig:Spine,mixamorig:Hips,LeftUpLeg,LeftLeg,mixamorig:LeftFoot",
    ],
)
def test_every_spelling_of_a_namespaced_line_reads_as_one_path(mixamo, spec):
    assert path_names(mixamo, spec) == HEAD_TO_FOOT


def test_a_name_from_the_file_wins_over_joints():
    sk = skeleton_from_positions(["a", "b", "c"], [-1, 0, 1], np.eye(3))
    named = {"a:c": BodyLineRef(joints=("a", "b"))}
    assert path_names(sk, "a:c", named) == ["a", "b"]
    assert path_names(sk, "a:c") == ["a", "b", "c"]


@pytest.mark.parametrize(
    "spec, message",
    [
        (
            "mixamorig:Haed:mixamorig:LeftFoot",
            "unknown joint 'mixamorig:Haed'; closest: mixamorig:Head, mixamorig:Hips, "
            "mixamorig:Spine",
        ),
        (
            "Head:LeftFut",
            "unknown joint 'LeftFut'; closest: mixamorig:LeftFoot, mixamorig:LeftLeg, "
            "mixamorig:LeftUpLeg",
        ),
        ("Head:", "body line 'Head:': FROM:TO needs a joint name on each side of a ':'"),
        ("Head,", "body line 'Head,': a joint list needs at least two joint names"),
        (
            "Head",
            "body line 'Head' is one joint (mixamorig:Head); a body line runs between two: FROM:TO",
        ),
        (
            "spine",
            "unknown body line 'spine' (body_lines: none defined); a body line is a name, auto, "
            "FROM:TO or a joint list A,B,C",
        ),
        ("Head:mixamorig:Head", "body line from 'mixamorig:Head' to itself has no bones"),
    ],
)
def test_a_body_line_that_names_no_path_says_what_is_wrong(mixamo, spec, message):
    with pytest.raises(InputError) as info:
        resolve_path(mixamo, BodyLineRef(spec=spec), {})
    assert str(info.value) == message


def test_a_pair_that_splits_two_ways_lists_the_readings():
    # 'a:b:c' is a to b:c and a:b to c, all exact names: no split can be preferred.
    sk = skeleton_from_positions(["a", "a:b", "b:c", "c"], [-1, 0, 1, 2], np.eye(4)[:, :3])
    with pytest.raises(InputError) as info:
        resolve_path(sk, BodyLineRef(spec="a:b:c"), {})
    assert str(info.value) == (
        "body line 'a:b:c' names more than one pair of joints: 'a' to 'b:c' or 'a:b' to 'c'; "
        "give the line as a joint list (A,B,C) or as separate from and to joints"
    )
    assert path_names(sk, "a,a:b,b:c") == ["a", "a:b", "b:c"]


def test_exact_names_win_over_a_split_that_needs_a_namespace_dropped():
    # 'x:a:b' splits as x | a:b (a:b read as its bare b: the joint ns:b) or as x:a | b,
    # both exact names: the exact one is the label.
    names = ["x", "x:a", "b", "ns:q"]
    sk = skeleton_from_positions(names, [-1, 0, 1, 0], np.eye(4)[:, :3])
    assert path_names(sk, "x:a:b") == ["x:a", "b"]


RIGS = [*FIXTURE_CHARACTERS, *(SHARED_GLTF or [None])]


@pytest.mark.parametrize("rig", RIGS, ids=[p.name if p else "shared" for p in RIGS])
def test_every_printed_label_reads_back_as_its_path(rig):
    if rig is None:
        shared_or_skip()
    skeleton = read_character_gltf(rig).skeleton
    rest = skeleton.rest_positions()
    view = framing_view("front", rest, 1000, 1000)
    chains = maximal_chains(skeleton)
    assert chains
    for chain in chains:
        label = plan_body_line(skeleton, chain, view, rest).label
        assert resolve_path(skeleton, BodyLineRef(spec=label), {}) == chain, label
    # Any path's label: every ordered pair of joints.
    for a, b in itertools.permutations(range(skeleton.n_joints), 2):
        path, _ = tree_path(skeleton, a, b)
        label = f"{skeleton.names[a]}:{skeleton.names[b]}"
        assert resolve_path(skeleton, BodyLineRef(spec=label), {}) == path, label


NAME_PARTS = st.lists(st.sampled_from(["a", "b", "ns"]), min_size=1, max_size=3).map(":".join)


@settings(max_examples=150, deadline=None)
@given(st.lists(NAME_PARTS, min_size=2, max_size=7, unique=True), st.data())
def test_a_label_reads_back_unless_it_is_two_labels_at_once(names, data):
    parents = [-1] + [data.draw(st.integers(0, j - 1)) for j in range(1, len(names))]
    sk = skeleton_from_positions(names, parents, np.arange(3.0 * len(names)).reshape(-1, 3))
    a, b = data.draw(st.permutations(range(len(names))).map(lambda p: p[:2]))
    label = f"{names[a]}:{names[b]}"
    exact = {
        (label[:i], label[i + 1 :])
        for i, char in enumerate(label)
        if char == ":" and label[:i] in names and label[i + 1 :] in names
    }
    if len(exact) == 1:
        assert resolve_path(sk, BodyLineRef(spec=label), {}) == tree_path(sk, a, b)[0]
    else:
        with pytest.raises(InputError, match="names more than one pair of joints"):
            resolve_path(sk, BodyLineRef(spec=label), {})
