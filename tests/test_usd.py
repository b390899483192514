"""USD characters in and animated USD out: every rule of DESIGN.md's Writers section, usd-core's
validators on every written file, and the motion read back by UsdSkel's own evaluation."""

from __future__ import annotations

import numpy as np
import pytest

pxr = pytest.importorskip("pxr", reason="usd-core is not installed")
from conftest import FIXTURE_CHARACTERS, FIXTURES, SHARED  # noqa: E402
from pxr import Gf, Usd, UsdGeom, UsdSkel, UsdValidation, Vt  # noqa: E402
from test_gltf import RIGS, clip_for  # noqa: E402

from sketchanim.engine.errors import InputError, OutputError  # noqa: E402
from sketchanim.engine.skeleton import world_matrices  # noqa: E402
from sketchanim.formats.gltf import read_character_gltf  # noqa: E402
from sketchanim.formats.usd import (  # noqa: E402
    animation_clip_usd,
    axis_correction,
    check_animation_arrays,
    read_character_usd,
    write_clip_usd,
)

SHARED_USD = sorted(SHARED.glob("characters/*.usd*")) if SHARED.is_dir() else []
USD_IDS = [p.name for p in SHARED_USD]


def validation_errors(path) -> set[str]:
    """Names of the errors usd-core's validators (the rules usdchecker runs) report."""
    stage = Usd.Stage.Open(str(path))
    context = UsdValidation.ValidationContext(
        UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    )
    return {str(e.GetName()) for e in context.Validate(stage)}


def usd_joint_positions(path, skeleton_path, times, fps):
    """Joint world positions (T, J, 3) at clip times, by UsdSkel's own evaluation, mapped
    into the engine's frame (+Y up, metres)."""
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(skeleton_path))
    query = UsdSkel.Cache().GetSkelQuery(skel)
    fix = axis_correction(str(UsdGeom.GetStageUpAxis(stage)), UsdGeom.GetStageMetersPerUnit(stage))
    cache = UsdGeom.XformCache()
    out = []
    for t in times:
        cache.SetTime(Usd.TimeCode(float(t) * fps))
        world = np.swapaxes(np.array(query.ComputeJointWorldTransforms(cache)), 1, 2)
        out.append((fix @ world)[:, :3, 3])
    return np.stack(out)


@pytest.mark.parametrize("rig", SHARED_USD, ids=USD_IDS)
def test_reads_every_usd_rig_in_the_engine_frame(rig):
    character = read_character_usd(rig)
    skeleton = character.skeleton
    stage = Usd.Stage.Open(str(rig))
    prim = stage.GetPrimAtPath(character.source.skeleton_path)
    query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(prim))
    fix = axis_correction(str(UsdGeom.GetStageUpAxis(stage)), UsdGeom.GetStageMetersPerUnit(stage))
    rest = np.swapaxes(
        np.array(query.ComputeJointWorldTransforms(UsdGeom.XformCache(), True)), 1, 2
    )
    expected = (fix @ rest)[:, :3, 3]
    assert np.allclose(
        skeleton.rest_positions(), expected, atol=1e-7 * max(1, np.abs(expected).max())
    )
    tokens = [str(t) for t in UsdSkel.Skeleton(prim).GetJointsAttr().Get()]
    assert [t.rsplit("/", 1)[-1] for t in tokens] == list(skeleton.names)


def test_up_axis_and_units_are_normalised():
    rig = SHARED / "characters" / "openusd_twoBends.usda"
    if not rig.is_file():
        pytest.skip(f"{rig} is absent")
    character = read_character_usd(rig)  # Z up, centimetres
    stage = Usd.Stage.Open(str(rig))
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    fix = axis_correction("Z", 0.01)
    assert np.allclose(fix[:3, :3] @ [0, 0, 1], [0, 0.01, 0])  # stage up is engine up
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(character.source.skeleton_path))
    q = UsdSkel.Cache().GetSkelQuery(skel)
    world = np.swapaxes(np.array(q.ComputeJointWorldTransforms(UsdGeom.XformCache(), True)), 1, 2)
    assert np.allclose(character.skeleton.rest_positions(), (fix @ world)[:, :3, 3], atol=1e-9)


def written_rigs():
    rigs = list(RIGS) + list(SHARED_USD)
    return rigs, [p.name for p in rigs]


def read_any(rig):
    return read_character_usd(rig) if rig.suffix.startswith(".usd") else read_character_gltf(rig)


ALL_RIGS, ALL_IDS = written_rigs()


@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
@pytest.mark.parametrize("rig", ALL_RIGS, ids=ALL_IDS)
def test_written_usd_validates_and_carries_the_solved_motion(rig, suffix, tmp_path):
    character = read_any(rig)
    clip = clip_for(character, stretch="translate").clip
    out = tmp_path / f"out{suffix}"
    write_clip_usd(out, character, clip)
    allowed = validation_errors(rig) if rig.suffix.startswith(".usd") else set()
    assert validation_errors(out) <= allowed

    stage = Usd.Stage.Open(str(out))
    check_animation_arrays(stage)
    assert UsdGeom.GetStageUpAxis(stage) in ("Y", "Z")
    assert stage.HasAuthoredMetadata("metersPerUnit") and stage.HasAuthoredMetadata("upAxis")
    assert stage.GetTimeCodesPerSecond() == clip.fps == stage.GetFramesPerSecond()
    assert stage.GetStartTimeCode() == 0.0
    assert stage.GetEndTimeCode() == pytest.approx(clip.times[-1] * clip.fps)
    skeleton_path = character.source.skeleton_path if character.source_format == "usd" else None
    if skeleton_path is None:
        skeleton_path = next(str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    skel_prim = stage.GetPrimAtPath(skeleton_path)
    assert skel_prim.HasAPI(UsdSkel.BindingAPI)
    (anim_path,) = UsdSkel.BindingAPI(skel_prim).GetAnimationSourceRel().GetTargets()
    anim = UsdSkel.Animation(stage.GetPrimAtPath(anim_path))
    samples = anim.GetRotationsAttr().GetTimeSamples()
    assert len(samples) == clip.n_frames
    assert (
        anim.GetTranslationsAttr().GetTimeSamples()
        == samples
        == anim.GetScalesAttr().GetTimeSamples()
    )

    got = usd_joint_positions(out, skeleton_path, clip.times, clip.fps)
    expected = world_matrices(character.skeleton, clip.rotations, clip.translations, clip.scales)[
        ..., :3, 3
    ]
    height = float(np.ptp(character.skeleton.rest_positions(), axis=0).max())
    assert np.abs(got - expected).max() < 1e-5 * height


@pytest.mark.parametrize("rig", FIXTURE_CHARACTERS, ids=[p.name for p in FIXTURE_CHARACTERS])
def test_a_gltf_characters_mesh_is_written_skinned(rig, tmp_path):
    character = read_character_gltf(rig)
    clip = clip_for(character).clip
    out = tmp_path / "out.usda"
    write_clip_usd(out, character, clip)
    stage = Usd.Stage.Open(str(out))
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert meshes
    document = character.source.document.json
    vertices = sum(
        document["accessors"][p["attributes"]["POSITION"]]["count"]
        for m in document["meshes"]
        for p in m["primitives"]
    )
    assert sum(len(UsdGeom.Mesh(m).GetPointsAttr().Get()) for m in meshes) == vertices
    for prim in meshes:
        mesh = UsdGeom.Mesh(prim)
        binding = UsdSkel.BindingAPI(prim)
        assert prim.HasAPI(UsdSkel.BindingAPI)
        assert binding.GetSkeletonRel().GetTargets()
        indices, weights = binding.GetJointIndicesPrimvar(), binding.GetJointWeightsPrimvar()
        assert indices.GetElementSize() == 4 and weights.GetElementSize() == 4
        w = np.array(weights.Get()).reshape(-1, 4)
        assert len(w) == len(mesh.GetPointsAttr().Get()) and np.allclose(
            w.sum(axis=1), 1, atol=1e-5
        )
        assert np.array(indices.Get()).max() < character.skeleton.n_joints
        assert mesh.GetNormalsAttr().HasAuthoredValue()
        assert binding.GetGeomBindTransformAttr().HasAuthoredValue()
        assert len(mesh.GetFaceVertexIndicesAttr().Get()) == 3 * len(
            mesh.GetFaceVertexCountsAttr().Get()
        )


@pytest.mark.parametrize("rig", ALL_RIGS, ids=ALL_IDS)
def test_round_trip_gives_the_same_skeleton_and_clip(rig, tmp_path):
    character = read_any(rig)
    clip = clip_for(character, stretch="scale").clip
    out = tmp_path / "out.usdc"
    write_clip_usd(out, character, clip)
    back = read_character_usd(out)
    assert back.skeleton.n_joints == character.skeleton.n_joints
    assert np.array_equal(back.skeleton.parents, character.skeleton.parents)
    assert np.allclose(
        back.skeleton.rest_positions(), character.skeleton.rest_positions(), atol=1e-9
    )
    clip_back = animation_clip_usd(back)
    assert clip_back.n_frames == clip.n_frames and np.allclose(clip_back.times, clip.times)
    a = world_matrices(character.skeleton, clip.rotations, clip.translations, clip.scales)
    b = world_matrices(back.skeleton, clip_back.rotations, clip_back.translations, clip_back.scales)
    height = float(np.ptp(character.skeleton.rest_positions(), axis=0).max())
    assert np.abs(a[..., :3, 3] - b[..., :3, 3]).max() < 1e-5 * height  # float32 in the file
    # Scales survive as half floats.
    assert np.allclose(clip_back.scales, clip.scales, atol=2e-3)


def test_the_array_check_catches_what_usdchecker_misses():
    stage = Usd.Stage.CreateInMemory()
    anim = UsdSkel.Animation.Define(stage, "/A")
    anim.CreateJointsAttr(["a", "a/b"])
    anim.CreateTranslationsAttr().Set(Vt.Vec3fArray([(0, 0, 0)]), Usd.TimeCode(0))  # 1 for 2
    anim.CreateRotationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1), Gf.Quatf(1)]), Usd.TimeCode(0))
    anim.CreateScalesAttr().Set(Vt.Vec3hArray([(1, 1, 1), (1, 1, 1)]), Usd.TimeCode(0))
    with pytest.raises(OutputError, match="translations at time 0.0 holds 1 values for 2 joints"):
        check_animation_arrays(stage)
    anim.GetTranslationsAttr().Set(Vt.Vec3fArray([(0, 0, 0), (0, 0, 0)]), Usd.TimeCode(0))
    anim.GetScalesAttr().Set(Vt.Vec3hArray([(1, 1, 1), (1, 1, 1)]), Usd.TimeCode(1))
    with pytest.raises(OutputError, match="different time samples"):
        check_animation_arrays(stage)


def test_keep_animations_keeps_the_sources_own(tmp_path):
    rig = SHARED / "characters" / "CesiumMan.usdz"
    if not rig.is_file():
        pytest.skip(f"{rig} is absent")
    character = read_character_usd(rig)
    clip = clip_for(character).clip
    for keep in (False, True):
        out = tmp_path / f"keep{keep}.usda"
        write_clip_usd(out, character, clip, keep_animations=keep)
        stage = Usd.Stage.Open(str(out))
        anims = [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]
        assert len(anims) == (2 if keep else 1)


@pytest.mark.parametrize(
    "text, message",
    [
        ('#usda 1.0\ndef Xform "World" {}\n', "has no UsdSkel Skeleton"),
        ('#usda 1.0\ndef Xform "World" {\n  def Skel', "is not a valid USD file"),
    ],
)
def test_bad_usd_files_are_input_errors(tmp_path, text, message):
    path = tmp_path / "bad.usda"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        read_character_usd(path)
    assert info.value.file == str(path)


def test_cli_converts_onto_usd_and_to_usd(tmp_path):
    from click.testing import CliRunner

    from sketchanim.cli.main import cli

    runner = CliRunner()
    out = tmp_path / "hk.usda"
    result = runner.invoke(
        cli,
        [
            "convert",
            str(FIXTURES / "strokes" / "humanoid_keys.json"),
            "-c",
            str(FIXTURES / "characters" / "humanoid.glb"),
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert validation_errors(out) == set()
    bad = tmp_path / "none.usda"
    bad.write_text('#usda 1.0\ndef Xform "World" {}\n')
    result = runner.invoke(cli, ["inspect", str(bad)])
    assert result.exit_code == 3 and "has no UsdSkel Skeleton" in result.output
    packaged = tmp_path / "x.usdz"
    result = runner.invoke(
        cli,
        [
            "convert",
            str(FIXTURES / "strokes" / "humanoid_keys.json"),
            "-c",
            str(FIXTURES / "characters" / "humanoid.glb"),
            "-o",
            str(packaged),
        ],
    )
    assert result.exit_code == 0, result.output
    assert validation_errors(packaged) == set()
    result = runner.invoke(
        cli,
        [
            "convert",
            str(FIXTURES / "strokes" / "humanoid_keys.json"),
            "-c",
            str(FIXTURES / "characters" / "humanoid.glb"),
            "-o",
            str(tmp_path / "x.usda"),
            "--format",
            "usdz",
        ],
    )
    assert result.exit_code == 4
    assert "a USD file written as usdz needs the suffix .usdz" in result.output
    assert not (tmp_path / "x.usda").exists()
