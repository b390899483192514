"""``sketchanim diff``: one conversion in every format compares equal; a perturbed joint, a
renamed joint and a different duration are reported; bad inputs get their exit statuses."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES, shared_or_skip
from support import skeleton_from_positions
from test_read_animation import CONVERSIONS, SUFFIXES, conversions  # noqa: F401 (a fixture)

from sketchanim.cli.main import cli
from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.comparison import character_height, compare_animations
from sketchanim.engine.joint_names import canonical_joint_name, match_joints
from sketchanim.engine.skeleton import world_matrices
from sketchanim.formats.registry import read_character, write_clip


def run(*args):
    return CliRunner().invoke(cli, ["diff", *(str(a) for a in args)], catch_exceptions=False)


def write_all(tmp_path, character, clip, stem="out"):
    """The clip written in every output format; the paths by suffix."""
    paths = {}
    for suffix in SUFFIXES:
        paths[suffix] = tmp_path / f"{stem}.{suffix}"
        write_clip(paths[suffix], character, clip, output=suffix)
    return paths


def edited(clip, **arrays):
    """``clip`` with some of its arrays replaced."""
    fields = {
        "fps": clip.fps,
        "times": clip.times,
        "rotations": clip.rotations,
        "translations": clip.translations,
        "scales": clip.scales,
        "joint_names": clip.joint_names,
    }
    return Clip(**{**fields, **arrays})


@pytest.mark.parametrize("name", sorted(CONVERSIONS))
def test_every_format_of_one_conversion_compares_equal(conversions, name, tmp_path):  # noqa: F811
    character, clip = conversions[name]
    paths = write_all(tmp_path, character, clip)
    for a, b in [("glb", s) for s in SUFFIXES] + [("bvh", "usda"), ("usdc", "gltf")]:
        result = run(paths[a], paths[b])
        assert result.exit_code == 0, (a, b, result.output)
        assert result.stdout.startswith("equal within 1e-4 of the height (max ")


@pytest.mark.parametrize(
    "rig", ["CesiumMan.glb", "RobotExpressive.glb", "cmu_walk_cgspeed.bvh", "openusd_twoBends.usda"]
)
def test_shared_rigs_compare_equal_across_formats(rig, tmp_path):
    from test_gltf import clip_for

    character = read_character(shared_or_skip() / "characters" / rig)
    clip = clip_for(character, fps=24.0).clip
    paths = write_all(tmp_path, character, clip)
    for suffix in SUFFIXES[1:]:
        result = run(paths["glb"], paths[suffix])
        assert result.exit_code == 0, (suffix, result.output)


def leaf_perturbed(character, clip, *, amount, first_frame):
    """``clip`` with a leaf joint moved ``amount`` metres along world +X from
    ``first_frame`` on; the joint's name."""
    skeleton = character.skeleton
    leaf = max(j for j in range(skeleton.n_joints) if not skeleton.children(j))
    parent = int(skeleton.parents[leaf])
    world = world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)
    local = np.linalg.solve(
        world[:, parent, :3, :3], np.tile([[amount], [0.0], [0.0]], (clip.n_frames, 1, 1))
    )
    translations = np.array(clip.translations)
    translations[first_frame:, leaf] += local[first_frame:, :, 0]
    return edited(clip, translations=translations), skeleton.names[leaf]


def test_a_joint_moved_by_1e_3_of_the_height_is_different_and_named(conversions, tmp_path):  # noqa: F811
    character, clip = conversions["humanoid"]
    height = character_height(character.skeleton)
    first = 12
    moved, joint = leaf_perturbed(character, clip, amount=1e-3 * height, first_frame=first)
    a, b = tmp_path / "a.glb", tmp_path / "b.usda"
    write_clip(a, character, clip, output="glb")
    write_clip(b, character, moved, output="usda")
    result = run(a, b)
    assert result.exit_code == 1, result.output
    summary = result.stdout.splitlines()[0]
    assert summary.startswith(f"different: max 1.0e-03 of the height at {joint}, t=")
    assert summary.endswith(f"; first over 1e-4 at t={clip.times[first]:.3f} s")
    usd_name = joint.replace(":", "_")
    assert result.stdout.splitlines()[2].startswith(f"  {joint} (B: {usd_name}): max 1.0e-03 at t=")
    assert run(a, b, "--tol", "2e-3").exit_code == 0


def test_a_renamed_joint_is_only_in_a_and_only_in_b(conversions, tmp_path):  # noqa: F811
    character, clip = conversions["lamp"]
    a, b = tmp_path / "a.gltf", tmp_path / "b.gltf"
    write_clip(a, character, clip, output="gltf")
    document = json.loads(a.read_text())
    for node in document["nodes"]:
        if node.get("name") == "HeadTip":
            node["name"] = "Nose"
    b.write_text(json.dumps(document))
    result = run(a, b)
    assert result.exit_code == 1
    assert result.stdout.splitlines()[0].startswith("different: max 0.0e+00 of the height at ")
    assert "only in A (1): HeadTip" in result.stdout.splitlines()
    assert "only in B (1): Nose" in result.stdout.splitlines()


def test_json_holds_the_whole_report(conversions, tmp_path):  # noqa: F811
    character, clip = conversions["worm"]
    paths = write_all(tmp_path, character, clip)
    result = run(paths["glb"], paths["bvh"], "--json")
    assert result.exit_code == 0
    report = json.loads(result.stdout)
    assert list(report) == [
        "a", "b", "equal", "tolerance", "height_m", "max", "max_joint", "max_time",
        "first_over_time", "worst_joints", "joints", "times", "only_a", "only_b",
        "added_roots_a", "added_roots_b", "duration_a", "duration_b", "duration_mismatch",
        "fps_a", "fps_b", "fps_mismatch", "frames_a", "frames_b", "compared_span",
    ]  # fmt: skip
    assert report["equal"] is True and report["first_over_time"] is None
    assert report["tolerance"] == 1e-4
    assert report["height_m"] == round(character_height(character.skeleton), 6)
    assert [j["name"] for j in report["joints"]] == list(character.skeleton.names)
    assert report["max"] == max(j["max"] for j in report["joints"]) < 1e-4
    assert report["max_joint"] == report["worst_joints"][0]
    # BVH holds the 30 fps grid and not the conversion's sub-frame end time.
    assert report["frames_a"] == clip.n_frames and report["frames_b"] == clip.n_frames - 1
    assert report["duration_mismatch"] is True and report["fps_mismatch"] is False
    assert len(report["times"]) == clip.n_frames - 1
    assert report["compared_span"] == [0.0, round((clip.n_frames - 2) / 30, 6)]
    assert report["only_a"] == report["only_b"] == []
    assert run(paths["glb"], paths["bvh"], "--json").stdout == result.stdout  # deterministic


def test_different_durations_are_reported(conversions, tmp_path):  # noqa: F811
    character, clip = conversions["lamp"]
    n = 40
    short = edited(
        clip,
        times=clip.times[:n],
        rotations=clip.rotations[:n],
        translations=clip.translations[:n],
        scales=clip.scales[:n],
    )
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    write_clip(a, character, clip, output="glb")
    write_clip(b, character, short, output="glb")
    result = run(a, b)
    assert result.exit_code == 1  # the lamp keeps moving after B has stopped
    assert (
        f"duration: A {clip.duration:.3f} s ({clip.n_frames} frames), B {short.duration:.3f} s "
        f"({n} frames); compared 0.000 to {clip.duration:.3f} s"
    ) in result.stdout.splitlines()
    report = json.loads(run(a, b, "--json").stdout)
    assert report["first_over_time"] > short.duration and report["duration_mismatch"]


def test_a_held_tail_is_equal_but_its_duration_reported(conversions, tmp_path):  # noqa: F811
    character, clip = conversions["lamp"]
    held = edited(
        clip,
        times=np.append(clip.times, clip.times[-1] + 1.0),
        rotations=np.concatenate([clip.rotations, clip.rotations[-1:]]),
        translations=np.concatenate([clip.translations, clip.translations[-1:]]),
        scales=np.concatenate([clip.scales, clip.scales[-1:]]),
    )
    a, b = tmp_path / "a.glb", tmp_path / "b.usda"
    write_clip(a, character, clip, output="glb")
    write_clip(b, character, held, output="usda")
    result = run(a, b)
    assert result.exit_code == 0, result.output
    assert any(line.startswith("duration: A ") for line in result.stdout.splitlines())


def test_the_bvh_writers_root_over_a_forest_is_not_a_difference(tmp_path):
    positions = np.array([[0, 1, 0], [0, 2, 0], [1, 1, 0], [1, 2, 0]], dtype=float)
    skeleton = skeleton_from_positions(["A", "A1", "B", "B1"], [-1, 0, -1, 2], positions)
    character = Character(skeleton=skeleton, name="forest", source_format="bvh")
    n = 10
    angles = np.linspace(0, 1, n)
    from scipy.spatial.transform import Rotation

    rotations = np.tile(np.asarray(skeleton.rotations), (n, 1, 1))
    rotations[:, 0] = (
        Rotation.from_rotvec(angles[:, None] * [0, 0, 1])
        * Rotation.from_quat(skeleton.rotations[0])
    ).as_quat()
    clip = Clip(
        fps=30.0,
        times=np.arange(n) / 30.0,
        rotations=rotations,
        translations=np.tile(np.asarray(skeleton.translations), (n, 1, 1)),
        scales=np.tile(np.asarray(skeleton.scales), (n, 1, 1)),
        joint_names=skeleton.names,
    )
    a, b = tmp_path / "a.glb", tmp_path / "b.bvh"
    write_clip(a, character, clip, output="glb")
    write_clip(b, character, clip, output="bvh")
    result = run(a, b)
    assert result.exit_code == 0, result.output
    assert "B adds the root Root over the other's roots (not compared)" in result.stdout


def test_a_missing_file_a_bare_character_and_a_stroke_file_exit_3(conversions, tmp_path):  # noqa: F811
    character, clip = conversions["lamp"]
    good = tmp_path / "good.glb"
    write_clip(good, character, clip, output="glb")
    missing = tmp_path / "missing.glb"
    bare = FIXTURES / "characters" / "lamp.glb"
    strokes = FIXTURES / "strokes" / "lamp_hops.json"
    cases = {
        missing: f"sketchanim: error: {missing}: no such file",
        bare: f"sketchanim: error: {bare}: has no animation to diff (it is a character "
        "without motion)",
        strokes: f"sketchanim: error: {strokes}: unknown character format '.json'; "
        "sketchanim reads .bvh, .glb, .gltf, .usd, .usda, .usdc, .usdz",
    }
    for path, message in cases.items():
        for args in ((good, path), (path, good)):
            result = run(*args)
            assert result.exit_code == 3, result.output
            assert result.stderr.strip() == message
            assert result.stdout == ""


def test_usage_errors_exit_2(conversions, tmp_path):  # noqa: F811
    character, clip = conversions["lamp"]
    good = tmp_path / "good.glb"
    write_clip(good, character, clip, output="glb")
    assert run(good).exit_code == 2
    assert run(good, good, "--tol", "-1").exit_code == 2
    result = run(good, good, "--tol", "nan")
    assert result.exit_code == 2 and "--tol" in result.stderr
    assert run(good, good, "--tol", "0").exit_code == 0  # a file equals itself exactly


# the comparison itself ----------------------------------------------------------------------


def test_names_match_through_the_writers_sanitising_where_unambiguous():
    assert canonical_joint_name("mixamorig:Hips") == "mixamorig_Hips"
    assert canonical_joint_name("Hips/Spine/Foot_L") == canonical_joint_name("Foot.L")
    assert canonical_joint_name("_1Bone") == "1Bone"
    match = match_joints(
        ("Hips", "mixamorig:Spine", "Foot.L", "Mid_node3", "Mid_node5", "x:y", "x_y"),
        ("Hips", "mixamorig_Spine", "Foot_L", "A/Mid", "B/Mid", "x_y", "x_y_2"),
    )
    pairs = list(zip(match.a.tolist(), match.b.tolist(), strict=True))
    # x_y matches x_y exactly; x:y is then alone with x_y_2, whose form differs.
    assert pairs == [(0, 0), (1, 1), (2, 2), (6, 5)]
    assert match.only_a == ("Mid_node3", "Mid_node5", "x:y")
    assert match.only_b == ("A/Mid", "B/Mid", "x_y_2")


def test_an_ambiguous_canonical_form_is_not_matched():
    match = match_joints(("a:b", "a-b"), ("a_b",))
    assert len(match.a) == 0 and match.only_a == ("a:b", "a-b") and match.only_b == ("a_b",)


def test_height_is_the_largest_side_of_as_rest_box_and_1_m_for_a_point():
    positions = np.array([[0, 0, 0], [0.5, 2.0, 0.0], [0.0, 1.0, 1.5]])
    skeleton = skeleton_from_positions(["r", "a", "b"], [-1, 0, 0], positions)
    assert character_height(skeleton) == pytest.approx(2.0)
    point = skeleton_from_positions(["r"], [-1], np.zeros((1, 3)))
    assert character_height(point) == 1.0
    # A rest pose compared with itself: nothing differs, one time.
    comparison = compare_animations(skeleton, None, skeleton, None)
    assert comparison.equal and comparison.max == 0.0 and comparison.times.tolist() == [0.0]
