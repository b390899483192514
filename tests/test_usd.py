"""USD characters in and animated USD out: every rule of DESIGN.md's Writers section, usd-core's
validators on every written file, and the motion read back by UsdSkel's own evaluation."""

from __future__ import annotations

import contextlib
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pxr = pytest.importorskip("pxr", reason="usd-core is not installed")
from conftest import FIXTURE_CHARACTERS, FIXTURES, SHARED, SHARED_PRESENT  # noqa: E402
from pxr import Ar, Gf, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, UsdValidation, Vt  # noqa: E402
from test_gltf import RIGS, clip_for  # noqa: E402
from test_skinning import tiny_png, write_feature_stage  # noqa: E402

from sketchanim.engine.errors import InputError, OutputError  # noqa: E402
from sketchanim.engine.mesh import Material, MeshSet, Texture  # noqa: E402
from sketchanim.engine.skeleton import world_matrices  # noqa: E402
from sketchanim.formats.gltf import read_character_gltf  # noqa: E402
from sketchanim.formats.registry import write_clip  # noqa: E402
from sketchanim.formats.usd import (  # noqa: E402
    ANIMATION_NAME,
    animation_clip_usd,
    axis_correction,
    check_animation_arrays,
    read_character_usd,
    write_clip_usd,
)
from sketchanim.formats.usd_material import image_mime  # noqa: E402

SHARED_USD = sorted(SHARED.glob("characters/*.usd*")) if SHARED_PRESENT else []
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

    keys = FIXTURES / "strokes" / "humanoid_keys.json"
    humanoid = FIXTURES / "characters" / "humanoid.glb"
    for out in (tmp_path / "hk.usda", tmp_path / "hk.usdz"):
        result = convert_cli(keys, "-c", humanoid, "-o", out)
        assert result.exit_code == 0, result.output
        assert validation_errors(out) == set()
    bad = tmp_path / "none.usda"
    bad.write_text('#usda 1.0\ndef Xform "World" {}\n')
    result = CliRunner().invoke(cli, ["inspect", str(bad)])
    assert result.exit_code == 3 and "has no UsdSkel Skeleton" in result.output
    result = convert_cli(keys, "-c", humanoid, "-o", tmp_path / "x.usda", "--format", "usdz")
    assert result.exit_code == 4
    assert "a USD file written as usdz needs the suffix .usdz" in result.output
    assert not (tmp_path / "x.usda").exists()


# materials, textures, .usdz (issue 7 item 7) ----------------------------------------------

TEXTURED = [SHARED / "characters" / n for n in ("Fox.glb", "CesiumMan.glb")]
TEXTURED = [p for p in TEXTURED if p.is_file()]


def bound_surface(prim):
    """The UsdPreviewSurface shader bound to a mesh prim."""
    material = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
    assert material, f"{prim.GetPath()} has no material"
    shader = material.ComputeSurfaceSource()[0]
    assert shader.GetShaderId() == "UsdPreviewSurface"
    return shader


def source_of(shader_input):
    """The shader and output feeding an input."""
    (info,), _ = shader_input.GetConnectedSources()
    return UsdShade.Shader(info.source.GetPrim()), str(info.sourceName)


def asset_values(stage):
    """Every authored asset path on a stage: (where, Sdf.AssetPath)."""
    out = []
    for prim in stage.TraverseAll():
        for attr in prim.GetAttributes():
            if attr.GetTypeName() not in (Sdf.ValueTypeNames.Asset, Sdf.ValueTypeNames.AssetArray):
                continue
            for time in [None, *attr.GetTimeSamples()]:
                value = attr.Get() if time is None else attr.Get(time)
                values = [value] if isinstance(value, Sdf.AssetPath) else list(value or [])
                out += [(f"{prim.GetPath()}.{attr.GetName()}", v) for v in values if v.path]
    return out


@pytest.mark.parametrize(
    "rig", FIXTURE_CHARACTERS + TEXTURED, ids=[p.name for p in FIXTURE_CHARACTERS + TEXTURED]
)
def test_gltf_materials_are_written_as_preview_surfaces(rig, tmp_path):
    character = read_character_gltf(rig)
    mesh_set = character.meshes()
    out = tmp_path / "out.usda"
    write_clip_usd(out, character, clip_for(character).clip)
    assert validation_errors(out) == set()
    stage = Usd.Stage.Open(str(out))
    prims = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(prims) == len(mesh_set.meshes)
    for prim, mesh in zip(prims, mesh_set.meshes, strict=True):
        material = mesh_set.materials[mesh.material]
        surface = bound_surface(prim)
        assert prim.HasAPI(UsdShade.MaterialBindingAPI)
        assert surface.GetInput("metallic").Get() == pytest.approx(material.metallic)
        assert surface.GetInput("roughness").Get() == pytest.approx(material.roughness)
        assert surface.GetInput("opacity").Get() == 1.0  # opaque: glTF ignores the alpha
        diffuse = surface.GetInput("diffuseColor")
        assert tuple(diffuse.Get()) == pytest.approx(material.base_color[:3])
        if material.base_color_texture is None:
            assert not diffuse.HasConnectedSource()
            continue
        texture, output = source_of(diffuse)
        assert texture.GetShaderId() == "UsdUVTexture" and output == "rgb"
        assert tuple(texture.GetInput("scale").Get()) == pytest.approx(material.base_color)
        assert texture.GetInput("sourceColorSpace").Get() == "sRGB"
        file = texture.GetInput("file").Get()
        image = mesh_set.textures[material.base_color_texture]
        assert file.path == f"./out_textures/{image.name}{image.suffix}"
        assert (tmp_path / file.path).read_bytes() == image.data
        assert file.resolvedPath == str(tmp_path / "out_textures" / f"{image.name}{image.suffix}")
        reader, result = source_of(texture.GetInput("st"))
        assert reader.GetShaderId() == "UsdPrimvarReader_float2" and result == "result"
        assert reader.GetInput("varname").Get() == "st"
        assert UsdGeom.PrimvarsAPI(prim).GetPrimvar("st").HasValue()


def textured_character(alpha_modes):
    """The lamp with one copy of its mesh per alpha mode, each with a material of its own
    and the same 2 x 2 texture: every material feature the neutral form holds."""
    lamp = read_character_gltf(FIXTURES / "characters" / "lamp.glb")
    (mesh,) = lamp.meshes().meshes
    uvs = np.random.default_rng(3).random((mesh.n_points, 2))
    materials, meshes = [], []
    for k, mode in enumerate(alpha_modes):
        materials.append(
            Material(
                f"m{k}",
                (0.2 + 0.1 * k, 0.5, 0.7, 0.6),
                0,
                metallic=0.25,
                roughness=0.75,
                double_sided=k % 2 == 1,
                alpha_mode=mode,
                alpha_cutoff=0.3,
            )
        )
        meshes.append(replace(mesh, name=f"part{k}", uvs=uvs, material=k))
    textures = (Texture("skin", tiny_png(), "image/png"),)
    mesh_set = MeshSet(tuple(meshes), tuple(materials), textures)
    return replace(lamp, mesh_loader=lambda: mesh_set), mesh_set


def test_materials_round_trip_through_usd(tmp_path):
    """Written as USD and read back by the USD mesh reader: every alpha mode, factor,
    sidedness and the texture's bytes survive."""
    character, mesh_set = textured_character(["OPAQUE", "MASK", "BLEND"])
    out = tmp_path / "out.usdc"
    write_clip_usd(out, character, clip_for(character).clip)
    assert validation_errors(out) == set()
    back = read_character_usd(out).meshes()
    assert back.dropped == ()
    assert [t.data for t in back.textures] == [mesh_set.textures[0].data]
    for got, want in zip(back.materials, mesh_set.materials, strict=True):
        assert got.alpha_mode == want.alpha_mode and got.double_sided == want.double_sided
        assert got.base_color_texture == 0
        rgba = want.base_color if want.alpha_mode != "OPAQUE" else (*want.base_color[:3], 1.0)
        assert got.base_color == pytest.approx(rgba)
        assert (got.metallic, got.roughness) == pytest.approx((want.metallic, want.roughness))
        if want.alpha_mode == "MASK":
            assert got.alpha_cutoff == pytest.approx(want.alpha_cutoff)
    for got, want in zip(back.meshes, mesh_set.meshes, strict=True):
        assert np.allclose(got.uvs, want.uvs, atol=1e-6)
        assert np.array_equal(got.faces, want.faces)


def test_a_usd_sources_assets_are_copied_beside_the_output(tmp_path):
    rig = SHARED / "characters" / "CesiumMan.usdz"
    if not rig.is_file():
        pytest.skip(f"{rig} is absent")
    character = read_character_usd(rig)
    package = Sdf.ZipFile.Open(str(rig))
    image = next(n for n in package.GetFileNames() if n.endswith(".jpg"))
    for suffix in (".usda", ".usdc"):
        out = tmp_path / f"out{suffix}"
        write_clip_usd(out, character, clip_for(character).clip)
        assert validation_errors(out) <= validation_errors(rig)
        layer = Sdf.Layer.FindOrOpen(str(out))
        text = layer.ExportToString()
        assert str(rig) not in text and "usdz[" not in text
        assets = asset_values(Usd.Stage.Open(str(out)))
        assert assets
        for where, asset in assets:
            assert asset.path.startswith("./out_textures/"), where
            assert Path(asset.resolvedPath).parent == tmp_path / "out_textures"
        ((_, texture),) = assets
        assert Path(texture.resolvedPath).read_bytes() == bytes(package.GetFile(image))


def test_usdz_output_is_one_self_contained_file(tmp_path):
    sources = [p for p in (*TEXTURED, SHARED / "characters" / "CesiumMan.usdz") if p.is_file()]
    sources.append(write_feature_stage(tmp_path / "feature" / "feature.usda"))
    for k, rig in enumerate(sources):
        character = read_any(rig)
        clip = clip_for(character).clip
        out = tmp_path / f"out{k}.usdz"
        write_clip_usd(out, character, clip)
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(f"out{k}")) == [
            out.name
        ]
        allowed = validation_errors(rig) if rig.suffix.startswith(".usd") else set()
        assert validation_errors(out) <= allowed
        names = Sdf.ZipFile.Open(str(out)).GetFileNames()
        # The root layer is named after the default prim, whatever the output is called.
        packed = Usd.Stage.Open(str(out))
        default = packed.GetRootLayer().defaultPrim
        assert names[0] == f"{default}.usdc"
        moved = tmp_path / "elsewhere" / f"moved{k}.usdz"  # alone in another folder
        moved.parent.mkdir(exist_ok=True)
        shutil.copy(out, moved)
        stage = Usd.Stage.Open(str(moved))
        assets = asset_values(stage)
        assert assets
        for where, asset in assets:
            assert asset.resolvedPath.startswith(f"{moved}["), where
            inner = asset.resolvedPath[len(str(moved)) + 1 : -1]
            assert inner in names and inner.startswith(f"out{k}_textures/")
            opened = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(asset.resolvedPath))
            assert image_mime(bytes(opened.GetBuffer())) is not None
        assert len(usd_joint_positions(moved, first_skeleton(stage), clip.times, clip.fps))
        again = tmp_path / "again" / out.name
        again.parent.mkdir(exist_ok=True)
        write_clip_usd(again, character, clip)
        assert again.read_bytes() == out.read_bytes()  # deterministic: no packaging time


def first_skeleton(stage):
    return next(str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))


def test_textures_go_when_the_main_file_cannot_be_written(tmp_path, monkeypatch):
    import sketchanim.formats.usd as usd_module

    real = usd_module.atomic_target

    @contextlib.contextmanager
    def failing(path, **options):
        with real(path, **options) as tmp:
            yield tmp
            if Path(path).suffix == ".usda":
                raise OutputError("cannot write output: No space left on device", file=str(path))

    monkeypatch.setattr(usd_module, "atomic_target", failing)
    character, _ = textured_character(["OPAQUE"])
    with pytest.raises(OutputError, match="No space left"):
        write_clip_usd(tmp_path / "out.usda", character, clip_for(character).clip)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("source", ["gltf", "usd"])
def test_textures_are_left_out_where_nothing_can_go_beside_the_output(source, tmp_path):
    """Standard output (the CLI's ``-o -`` hands the writer a stand-in path): a text or
    crate file cannot bring its texture files, so it leaves them out and says so."""
    if source == "gltf":
        character, _ = textured_character(["OPAQUE"])
    else:
        character = read_character_usd(write_feature_stage(tmp_path / "in" / "feature.usda"))
    out = tmp_path / "out.usda"
    written = write_clip(
        out, character, clip_for(character).clip, output="usda", assets_beside=False
    )
    assert written.assets == ()
    assert written.warnings == (
        "textures are not written: a USD text or crate file on standard output or a device "
        "cannot have its 1 texture files beside it; use .usdz for a self-contained file",
    )
    assert not (tmp_path / "out_textures").exists()
    stage = Usd.Stage.Open(str(out))
    assert asset_values(stage) == []
    textured = 0
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh) and UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]:
            diffuse = bound_surface(prim).GetInput("diffuseColor")
            assert diffuse and not diffuse.HasConnectedSource()
            textured += 1
    assert textured
    assert validation_errors(out) == set()


# a USD character's own animation (issue 7 item 4) -----------------------------------------


def convert_cli(*args):
    from click.testing import CliRunner

    from sketchanim.cli.main import cli

    return CliRunner().invoke(cli, ["convert", *map(str, args)])


def test_an_input_animation_sampled_unevenly_is_dropped_or_kept(tmp_path):
    """The source's SkelAnimation samples translations at 1, 2, 3, rotations at 1, 3 and
    scales not at all (legal UsdSkel): not sketchanim's to check. Dropped by default, with
    the time samples of the transforms above the skeleton (frozen where the reader folded
    them); kept, still unbound from the skeleton, with --keep-animations."""
    from test_skinning import key_line_file

    rig = write_feature_stage(tmp_path / "in" / "feature.usda")
    character = read_character_usd(rig)
    source = Usd.Stage.Open(str(rig))
    source_anim = UsdSkel.Animation(source.GetPrimAtPath("/Char/Anim"))
    assert (
        len(
            {
                tuple(a.GetTimeSamples())
                for a in (
                    source_anim.GetTranslationsAttr(),
                    source_anim.GetRotationsAttr(),
                    source_anim.GetScalesAttr(),
                )
            }
        )
        == 3
    )
    strokes = key_line_file(character, tmp_path / "keys.json")
    for keep in (False, True):
        out = tmp_path / f"keep{keep}.usda"
        result = convert_cli(
            strokes, "-c", rig, "-o", out, *(["--keep-animations"] if keep else [])
        )
        assert result.exit_code == 0, result.output
        assert validation_errors(out) <= validation_errors(rig)
        stage = Usd.Stage.Open(str(out))
        anims = sorted(str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
        ours = f"/Char/Skel/{ANIMATION_NAME}"
        assert anims == (["/Char/Anim", ours] if keep else [ours])
        skel = stage.GetPrimAtPath("/Char/Skel")
        assert [str(t) for t in UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets()] == [
            ours
        ]
        check_animation_arrays(stage, [ours])
        root = UsdGeom.Xformable(stage.GetPrimAtPath("/Char"))
        assert root.TransformMightBeTimeVarying() == keep
        if keep:
            with pytest.raises(OutputError, match="different time samples"):
                check_animation_arrays(stage)  # the input's own, which the writer leaves be
            continue
        clip = animation_clip_usd(character, out)
        got = usd_joint_positions(out, "/Char/Skel", clip.times, clip.fps)
        expected = world_matrices(
            character.skeleton, clip.rotations, clip.translations, clip.scales
        )
        height = float(np.ptp(character.skeleton.rest_positions(), axis=0).max())
        assert np.abs(got - expected[..., :3, 3]).max() < 1e-5 * height


# what the file says about itself and what it loses (items 8, 11) ---------------------------


def test_written_usd_names_sketchanim(tmp_path):
    from sketchanim.formats.gltf import generator

    assert generator().startswith("sketchanim ")
    rigs = [FIXTURE_CHARACTERS[0], write_feature_stage(tmp_path / "in" / "feature.usda")]
    for k, rig in enumerate(rigs):
        character = read_any(rig)
        for suffix in (".usda", ".usdc", ".usdz"):
            out = tmp_path / f"out{k}{suffix}"
            write_clip_usd(out, character, clip_for(character).clip)
            stage = Usd.Stage.Open(str(out))
            layer = stage.GetRootLayer()
            assert layer.customLayerData["creator"] == generator()
            assert layer.documentation == f"written by {generator()}"


def test_what_the_usd_writer_cannot_carry_is_a_warning(tmp_path):
    rig = SHARED / "characters" / "RobotExpressive.glb"
    if not rig.is_file():
        pytest.skip(f"{rig} is absent")
    character = read_character_gltf(rig)
    report = write_clip_usd(tmp_path / "robot.usda", character, clip_for(character).clip)
    assert report.warnings == [
        f"the USD writer leaves out mesh 'Head' primitive {k}: 3 morph targets" for k in range(3)
    ]


def test_what_the_usd_reader_passes_over_is_a_warning_of_the_gltf_writer(tmp_path):
    rig = SHARED / "characters" / "openusd_bakeSkinning_lbs.usda"
    if not rig.is_file():
        pytest.skip(f"{rig} is absent")
    character = read_character_usd(rig)
    written = write_clip(tmp_path / "out.glb", character, clip_for(character).clip, output="glb")
    assert written.warnings == tuple(
        f"the character's {kind} prim /Root/{name} (only Mesh prims are read) cannot be "
        "written to glTF from USD"
        for kind, name in (
            ("BasisCurves", "Curves"),
            ("Sphere", "Sphere"),
            ("Cube", "Cube"),
            ("Cylinder", "Cylinder"),
        )
    )


# glTF of a USD character (issue 7 item 6, the USD half) ------------------------------------


@pytest.fixture(scope="module")
def usd_rigs_with_meshes(tmp_path_factory):
    rigs = [p for p in SHARED_USD]
    rigs.append(write_feature_stage(tmp_path_factory.mktemp("feature") / "feature.usda"))
    return rigs


def test_gltf_of_a_usd_character_has_its_skin_and_meshes(
    usd_rigs_with_meshes, tmp_path, gltf_validator
):
    from gltf_eval import GltfFile

    for k, rig in enumerate(usd_rigs_with_meshes):
        character = read_character_usd(rig)
        mesh_set = character.meshes()
        assert mesh_set.meshes, rig.name
        out = tmp_path / f"out{k}.glb"
        write_clip(out, character, clip_for(character).clip, output="glb")
        assert gltf_validator.error_codes(out) == {}, rig.name
        g = GltfFile(out)
        assert g.json["skins"] and len(g.json["meshes"]) == len(mesh_set.meshes)
        for node in g.json["nodes"]:
            if "mesh" not in node:
                continue
            (primitive,) = g.json["meshes"][node["mesh"]]["primitives"]
            assert ("skin" in node) == ("JOINTS_0" in primitive["attributes"])
        images = [
            g.buffers[0][v["byteOffset"] : v["byteOffset"] + v["byteLength"]]
            for v in (g.json["bufferViews"][i["bufferView"]] for i in g.json.get("images", []))
        ]
        assert images == [t.data for t in mesh_set.textures]
    cesium = next((r for r in usd_rigs_with_meshes if r.name == "CesiumMan.usdz"), None)
    if cesium is not None:
        (texture,) = read_character_usd(cesium).meshes().textures
        package = Sdf.ZipFile.Open(str(cesium))
        assert texture.data == bytes(package.GetFile("0/CesiumMan_img0.jpg"))


# a broken mesh or a texture outside the character's folder -----------------------------------


def edit_feature_stage(folder, edit):
    rig = write_feature_stage(folder / "feature.usda")
    stage = Usd.Stage.Open(str(rig))
    edit(stage)
    stage.GetRootLayer().Save()
    return rig


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda s: (
                UsdSkel.BindingAPI(s.GetPrimAtPath("/Char/Body"))
                .GetJointIndicesPrimvar()
                .Set(Vt.IntArray([9] * 75))
            ),
            "Mesh /Char/Body: a jointIndex is past its 4 joints",
        ),
        (
            lambda s: (
                UsdGeom.Mesh(s.GetPrimAtPath("/Char/Body"))
                .GetFaceVertexCountsAttr()
                .Set(Vt.IntArray([4, 4]))
            ),
            "Mesh /Char/Body: faceVertexCounts add up to 8 for 85 faceVertexIndices",
        ),
        (
            lambda s: (
                UsdSkel.BindingAPI(s.GetPrimAtPath("/Char/Hat"))
                .GetJointWeightsPrimvar()
                .Set(Vt.FloatArray([1.0, 1.0]))
            ),
            "Mesh /Char/Hat: jointIndices/jointWeights hold 1/2 values for 1 prim of 1 influences",
        ),
    ],
)
def test_a_broken_usd_mesh_is_an_input_error(tmp_path, edit, message):
    from test_skinning import key_line_file

    rig = edit_feature_stage(tmp_path / "in", edit)
    strokes = key_line_file(read_character_usd(rig), tmp_path / "keys.json")
    result = convert_cli(strokes, "-c", rig, "-o", tmp_path / "out.glb")
    assert result.exit_code == 3, result.output
    assert f"sketchanim: error: {rig}: {message}" in result.output
    assert not (tmp_path / "out.glb").exists()


@pytest.mark.parametrize("output", ["out.glb", "out.usda"])
def test_a_texture_outside_the_characters_folder_is_never_read(tmp_path, output):
    """A canary beside the character's folder: neither the glTF writer (which embeds the
    texture) nor the USD writer (which copies it beside its output) may read it."""
    from test_skinning import key_line_file

    canary = tmp_path / "canary.png"
    canary.write_bytes(tiny_png() + b"secret")
    for k, path in enumerate(("../../canary.png", str(canary))):
        rig = edit_feature_stage(
            tmp_path / "in" / str(k),
            lambda s, path=path: (
                UsdShade.Shader(s.GetPrimAtPath("/Char/Looks/Skin/Texture"))
                .GetInput("file")
                .Set(Sdf.AssetPath(path))
            ),
        )
        strokes = key_line_file(read_character_usd(rig), tmp_path / "keys.json")
        result = convert_cli(strokes, "-c", rig, "-o", tmp_path / output)
        assert result.exit_code == 3, result.output
        # (USD's Flatten anchors a relative path: the USD writer names the file it resolves to.)
        named = path if output.endswith(".glb") else str(canary)
        assert result.output == (
            f"sketchanim: error: {rig}: /Char/Looks/Skin/Texture.inputs:file: asset "
            f"{named!r} lies outside the character's folder\n"
        )
        assert sorted(p.name for p in tmp_path.iterdir()) == ["canary.png", "in", "keys.json"]


def _set_input(path, name, kind, value):
    def edit(stage):
        UsdShade.Shader(stage.GetPrimAtPath(path)).CreateInput(name, kind).Set(value)

    return edit


def _vertex_colours(stage):
    hat = UsdGeom.Mesh(stage.GetPrimAtPath("/Char/Hat"))
    hat.GetDisplayColorPrimvar().SetInterpolation(UsdGeom.Tokens.vertex)
    hat.GetDisplayColorAttr().Set(Vt.Vec3fArray([(0.2, 0.3, 0.9)] * 8))


@pytest.mark.parametrize(
    "edit, dropped",
    [
        (
            _set_input(
                "/Char/Looks/Skin/Surface", "useSpecularWorkflow", Sdf.ValueTypeNames.Int, 1
            ),
            "material /Char/Looks/Skin: its specular workflow (read as metallic 0)",
        ),
        (
            _set_input(
                "/Char/Looks/Cap/Surface", "emissiveColor", Sdf.ValueTypeNames.Color3f, (1, 0, 0)
            ),
            "material /Char/Looks/Cap: its emissiveColor",
        ),
        (
            _set_input(
                "/Char/Looks/Skin/Texture", "file", Sdf.ValueTypeNames.Asset, "./tex/gone.png"
            ),
            "material /Char/Looks/Skin: its texture './tex/gone.png', which does not resolve",
        ),
        (_vertex_colours, "vertex colours (displayColor) of Mesh /Char/Hat"),
        (
            lambda s: (
                UsdSkel.BindingAPI(s.GetPrimAtPath("/Char/Body"))
                .CreateSkinningMethodAttr()
                .Set(UsdSkel.Tokens.dualQuaternion)
            ),
            "dualQuaternion skinning of Mesh /Char/Body (read as linear blend)",
        ),
    ],
)
def test_what_the_usd_mesh_reader_leaves_out_is_said(tmp_path, edit, dropped):
    rig = edit_feature_stage(tmp_path / "in", edit)
    character = read_character_usd(rig)
    assert character.meshes().dropped == (dropped,)
    written = write_clip(tmp_path / "out.glb", character, clip_for(character).clip, output="glb")
    assert written.warnings == (f"the character's {dropped} cannot be written to glTF from USD",)
