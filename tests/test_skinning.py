"""The skinned mesh of a conversion is where the motion puts it, in every format: for every
rig, the mesh points usd-core itself skins (``UsdSkel.SkinningQuery.ComputeSkinnedPoints``)
in the written USD equal the linear-blend-skinned points of the glTF written for the same
conversion, computed from the raw file by tests/gltf_eval.py — at rest and at every frame.

(Item 3 of issue 7: RobotExpressive's rigid parts landed ±400 units away in USD while every
validator passed, because none compared the skinned mesh.)
"""

from __future__ import annotations

import copy
import json
import struct
import zlib

import numpy as np
import pytest

pytest.importorskip("pxr", reason="usd-core is not installed")
from click.testing import CliRunner  # noqa: E402
from conftest import FIXTURE_CHARACTERS, SHARED, SHARED_GLTF, SHARED_PRESENT  # noqa: E402
from gltf_eval import GltfFile, trs  # noqa: E402
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, Vt  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from support import bend_polyline, rest_line_pixels  # noqa: E402

from sketchanim.cli.main import cli  # noqa: E402
from sketchanim.engine.skeleton import maximal_chains  # noqa: E402
from sketchanim.engine.view import framing_view  # noqa: E402
from sketchanim.formats.gltf import pack_gltf  # noqa: E402
from sketchanim.formats.registry import read_character  # noqa: E402
from sketchanim.formats.usd import axis_correction  # noqa: E402

SHARED_USD = sorted(SHARED.glob("characters/*.usd*")) if SHARED_PRESENT else []
MESH_RIGS = FIXTURE_CHARACTERS + SHARED_GLTF + SHARED_USD
FPS = 10.0


def key_line_file(character, path):
    """A stroke file of three key lines (0, 0.5 and 1 s) along the rig's longest chain that
    the front (else the left) view sees: bent, stretched and shifted copies of its rest
    projection, sampled as a pen would (times along each stroke)."""
    skeleton = character.skeleton
    chains = sorted(maximal_chains(skeleton), key=len, reverse=True)
    for view_name in ("front", "left"):
        view = framing_view(view_name, skeleton.rest_positions(), 1000, 1000)
        for chain in chains:
            line, px = rest_line_pixels(skeleton, chain, view)
            if line.projected_length > 5:
                break
        else:
            continue
        break
    bends = [
        dict(curl=0.9, stretch=1.2),
        dict(wave=-0.8, stretch=0.8, shift=(40, 15)),
        dict(tilt=0.5, curl=-0.6, shift=(-30, 0)),
    ]
    strokes = []
    for k, bend in enumerate(bends):
        points = bend_polyline(px, samples=24, **bend)
        times = np.linspace(0.0, 0.4, len(points)) + 2.0 * k
        strokes.append(
            {
                "id": f"k{k}",
                "kind": "key",
                "view": view_name,
                "key_time": 0.5 * k,
                "body_line": {
                    "from": skeleton.names[chain[0]],
                    "to": skeleton.names[chain[-1]],
                },
                "points": [
                    [float(x), float(y), float(t)] for (x, y), t in zip(points, times, strict=True)
                ],
            }
        )
    document = {"format": "sketchanim.strokes", "version": 1, "fps": FPS, "strokes": strokes}
    path.write_text(json.dumps(document))
    return path


def convert(strokes, rig, out):
    result = CliRunner().invoke(cli, ["convert", str(strokes), "-c", str(rig), "-o", str(out)])
    assert result.exit_code == 0, result.output
    return result.output


def gltf_skinned_points(path):
    """The glTF's mesh points at rest ``(V, 3)`` and at the animation's keys ``(T, V, 3)``
    by the test's own linear blend skinning, and the key times."""
    g = GltfFile(path)
    times, worlds = g.world_at_keys(0)
    return g.skinned_points(g.rest_worlds()[None])[0], g.skinned_points(worlds), times


def _gf_rows(matrices):
    return np.array(matrices, dtype=np.float64).reshape(-1, 4, 4)


def usd_skinned_points(path, codes):
    """Every ``Mesh``'s points as usd-core poses them, at rest ``(V, 3)`` and at the time
    codes ``(T, V, 3)``, in the engine frame (+Y up, metres), in traversal order.

    UsdSkel skins in skeleton space, ignoring the mesh prim's own transform: a point lands at
    ``Σ w · p · G · bind⁻¹ · skelXform`` (row vectors; ``ComputeSkinnedPoints`` with the
    skeleton query's skinning transforms), a rigidly bound prim's points move by
    ``ComputeSkinnedTransform``; the Skeleton prim's local-to-world transform takes the
    result to the world and the stage's up axis and units to the engine frame. The rest
    pose's skinning transforms are ``bind⁻¹ · restSkelXform`` (what
    ``ComputeSkinningTransforms`` gives for the rest pose; it takes no rest flag). A mesh
    bound to no skeleton stays at its own world transform.
    """
    stage = Usd.Stage.Open(str(path))
    fix = axis_correction(str(UsdGeom.GetStageUpAxis(stage)), UsdGeom.GetStageMetersPerUnit(stage))
    cache = UsdSkel.Cache()
    skinned = {}
    for root_prim in stage.Traverse():
        if root_prim.IsA(UsdSkel.Root):
            root = UsdSkel.Root(root_prim)
            cache.Populate(root, Usd.PrimDefaultPredicate)
            for binding in cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate):
                for query in binding.GetSkinningTargets():
                    skinned[query.GetPrim().GetPath()] = (binding.GetSkeleton(), query)
    rest_out, posed_out = [], []
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        frames = []
        for code in [None, *codes]:
            time = Usd.TimeCode.Default() if code is None else Usd.TimeCode(code)
            points = np.array(UsdGeom.Mesh(prim).GetPointsAttr().Get(time), dtype=np.float64)
            if prim.GetPath() in skinned:
                skel, query = skinned[prim.GetPath()]
                skel_query = cache.GetSkelQuery(skel)
                if code is None:
                    bind = _gf_rows(skel_query.GetJointWorldBindTransforms())
                    rest = _gf_rows(skel_query.ComputeJointSkelTransforms(time, True))
                    xforms = Vt.Matrix4dArray.FromNumpy(np.linalg.inv(bind) @ rest)
                else:
                    xforms = skel_query.ComputeSkinningTransforms(time)
                if query.IsRigidlyDeformed():
                    m = _gf_rows([query.ComputeSkinnedTransform(xforms, time)])[0]
                    points = points @ m[:3, :3] + m[3, :3]
                else:
                    moved = Vt.Vec3fArray.FromNumpy(points.astype(np.float32))
                    assert query.ComputeSkinnedPoints(xforms, moved, time)
                    points = np.array(moved, dtype=np.float64)
                world_prim = skel.GetPrim()
            else:
                world_prim = prim
            world = _gf_rows([UsdGeom.Xformable(world_prim).ComputeLocalToWorldTransform(time)])
            stage_space = points @ world[0, :3, :3] + world[0, 3, :3]
            frames.append(stage_space @ fix[:3, :3].T + fix[:3, 3])
        rest_out.append(frames[0])
        posed_out.append(np.stack(frames[1:]))
    return np.concatenate(rest_out), np.concatenate(posed_out, axis=1)


def set_distance(a, b):
    """The symmetric nearest-point distance between two point sets (the Hausdorff
    distance): 0 when every point of each has its twin in the other."""
    return max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max())


def assert_usd_skins_like_gltf(rig, tmp_path, *, same_vertices):
    """USD text and crate outputs of one conversion of ``rig``, posed by usd-core, against
    the glTF output skinned from the raw file by tests/gltf_eval.py, at rest and at every
    frame: the same points within 1e-4 of the height. ``same_vertices``: the glTF holds the
    USD's points one for one (else, for a USD rig, faceVarying data split vertices, so the
    two are compared as point sets only)."""
    character = read_character(rig)
    strokes = key_line_file(character, tmp_path / "keys.json")
    glb = tmp_path / "out.glb"
    convert(strokes, rig, glb)
    rest, posed, times = gltf_skinned_points(glb)
    assert len(times) >= 10
    height = float(np.ptp(rest, axis=0).max())
    assert np.abs(posed - rest).max() > 0.05 * height  # real motion
    for suffix in (".usda", ".usdc"):
        out = tmp_path / f"out{suffix}"
        convert(strokes, rig, out)
        usd_rest, usd_posed = usd_skinned_points(out, [float(t) * FPS for t in times])
        if same_vertices:
            assert len(usd_rest) == len(rest)
        assert set_distance(usd_rest, rest) < 1e-4 * height, "rest"
        worst = max(set_distance(usd_posed[k], posed[k]) for k in range(len(times)))
        assert worst < 1e-4 * height, f"{worst / height:.3g} of the height"


@pytest.mark.parametrize("rig", MESH_RIGS, ids=[p.name for p in MESH_RIGS])
def test_usd_skins_the_mesh_where_gltf_does(rig, tmp_path):
    """For a glTF rig the USD holds the glTF's meshes as sketchanim wrote them (item 3);
    for a USD rig the glTF holds the meshes sketchanim read (item 6)."""
    assert_usd_skins_like_gltf(rig, tmp_path, same_vertices=not rig.suffix.startswith(".usd"))


def test_every_kind_of_usd_mesh_binding_is_read_exactly(tmp_path):
    rig = write_feature_stage(tmp_path / "feature.usda")
    assert_usd_skins_like_gltf(rig, tmp_path, same_vertices=False)


def test_the_comparison_sees_a_misplaced_mesh(tmp_path):
    """The check fails where item 3 failed: a geomBindTransform off by a translation."""
    rig = FIXTURE_CHARACTERS[0]
    character = read_character(rig)
    strokes = key_line_file(character, tmp_path / "keys.json")
    glb, usda = tmp_path / "out.glb", tmp_path / "out.usda"
    convert(strokes, rig, glb)
    convert(strokes, rig, usda)
    rest, posed, times = gltf_skinned_points(glb)
    stage = Usd.Stage.Open(str(usda))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    attr = UsdSkel.BindingAPI(mesh).GetGeomBindTransformAttr()
    attr.Set(attr.Get() * Gf.Matrix4d().SetTranslate(Gf.Vec3d(0.0, 0.5, 0.0)))
    stage.GetRootLayer().Save()
    usd_rest, _ = usd_skinned_points(usda, [float(t) * FPS for t in times])
    height = float(np.ptp(rest, axis=0).max())
    assert set_distance(usd_rest, rest) > 0.1 * height


def with_second_bind_pose(rig, path):
    """``rig`` with a copy of its skinned mesh bound in another pose: each joint turned by
    its own angle (``P_j``), the copy's points skinned to that pose and its skin's inverse
    bind matrices ``P_j⁻¹``. No single set of bindTransforms serves both meshes: the
    geomBindTransforms ``B_j · P_j⁻¹`` its joints would need disagree."""
    g = GltfFile(rig)
    document = copy.deepcopy(g.json)
    blob = bytearray(g.bin)
    node = next(n for n in document["nodes"] if "skin" in n and "mesh" in n)
    skin = document["skins"][node["skin"]]
    joints = skin["joints"]
    turns = Rotation.from_rotvec(np.random.default_rng(7).normal(0, 0.4, (len(joints), 3)))
    pose = g.rest_worlds()[joints] @ trs(
        np.zeros((len(joints), 3)), turns.as_quat(), np.ones((len(joints), 3))
    )
    ibm = g.accessor(skin["inverseBindMatrices"]).astype(float).reshape(-1, 4, 4)
    skinning = pose @ ibm.transpose(0, 2, 1)

    def add(values, kind, **extra):
        blob.extend(b"\0" * (-len(blob) % 4))
        data = np.ascontiguousarray(values, dtype="<f4")
        document["bufferViews"].append(
            {"buffer": 0, "byteOffset": len(blob), "byteLength": data.nbytes}
        )
        blob.extend(data.tobytes())
        document["accessors"].append(
            {
                "bufferView": len(document["bufferViews"]) - 1,
                "componentType": 5126,
                "count": len(values),
                "type": kind,
                **extra,
            }
        )
        return len(document["accessors"]) - 1

    inverse = np.linalg.inv(pose).transpose(0, 2, 1).reshape(-1, 16)  # column-major
    document["skins"].append({"joints": joints, "inverseBindMatrices": add(inverse, "MAT4")})
    primitives = []
    for primitive in document["meshes"][node["mesh"]]["primitives"]:
        attributes = dict(primitive["attributes"])
        p = g.accessor(attributes["POSITION"]).astype(float)
        j = g.accessor(attributes["JOINTS_0"]).astype(int)
        w = g.accessor(attributes["WEIGHTS_0"]).astype(float)
        m = np.einsum("vk,vkij->vij", w / w.sum(1, keepdims=True), skinning[j])
        q = np.einsum("vij,vj->vi", m[:, :3, :3], p) + m[:, :3, 3]
        attributes["POSITION"] = add(q, "VEC3", min=q.min(0).tolist(), max=q.max(0).tolist())
        attributes.pop("NORMAL", None)
        primitives.append({**primitive, "attributes": attributes})
    document["meshes"].append({"name": "posed", "primitives": primitives})
    document["nodes"].append(
        {"name": "posed", "mesh": len(document["meshes"]) - 1, "skin": len(document["skins"]) - 1}
    )
    document["scenes"][document.get("scene", 0)]["nodes"].append(len(document["nodes"]) - 1)
    document["buffers"] = [{"byteLength": len(blob)}]
    path.write_bytes(pack_gltf(document, bytes(blob), binary=True))
    return path


def test_meshes_of_two_bind_poses_get_a_skeleton_each(tmp_path):
    rig = with_second_bind_pose(FIXTURE_CHARACTERS[0], tmp_path / "two_binds.glb")
    character = read_character(rig)
    strokes = key_line_file(character, tmp_path / "keys.json")
    glb, usda = tmp_path / "out.glb", tmp_path / "out.usda"
    convert(strokes, rig, glb)
    output = convert(strokes, rig, usda)
    assert "warning" not in output  # exact, so nothing to warn about
    stage = Usd.Stage.Open(str(usda))
    skeletons = [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    assert len(skeletons) == 2
    targets = {
        str(UsdSkel.BindingAPI(p).GetAnimationSourceRel().GetTargets()[0]) for p in skeletons
    }
    assert len(targets) == 1  # one SkelAnimation drives both
    rest, posed, times = gltf_skinned_points(glb)
    usd_rest, usd_posed = usd_skinned_points(usda, [float(t) * FPS for t in times])
    height = float(np.ptp(rest, axis=0).max())
    assert len(usd_rest) == len(rest)
    assert set_distance(usd_rest, rest) < 1e-4 * height
    assert max(set_distance(usd_posed[k], posed[k]) for k in range(len(times))) < 1e-4 * height


def tiny_png():
    """A 2 x 2 RGB PNG (red, green / green, red)."""
    rows = b"".join(
        b"\x00" + bytes(row) for row in ([255, 0, 0, 0, 255, 0], [0, 255, 0, 255, 0, 0])
    )

    def chunk(kind, data):
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    header = struct.pack(">IIBBBBB", 2, 2, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(rows))
        + chunk(b"IEND", b"")
    )


def _gf(matrices):
    """Column-vector 4x4 matrices -> Vt.Matrix4dArray (row vectors)."""
    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.swapaxes(matrices, -1, -2)))


def _chain_worlds(parents, local):
    world = np.array(local, dtype=float)
    for j, p in enumerate(parents):
        if p >= 0:
            world[j] = world[p] @ local[j]
    return world


def write_feature_stage(path, *, animation=True):
    """A small UsdSkel character using what real files use and the mesh reader must read
    (Z up, centimetres): a SkelRoot with a time-sampled transform and a Skeleton with one of
    its own, a bind pose that is not the rest pose, and, with ``animation``, a SkelAnimation
    whose translations, rotations and scales have different time samples (legal UsdSkel,
    as OpenUSD's testUsdImagingGLSkeleton/skeleton.usda). Meshes: ``Body`` (quads, a
    pentagon cap, a hole, left-handed, three influences per point through its own
    ``skel:joints`` order, a geomBindTransform, faceVarying normals, an indexed faceVarying
    ``st``, a textured UsdPreviewSurface and a ``materialBind`` subset with another
    material), ``Hat`` (bound rigidly: constant influences), ``Prop`` (bound to nothing)."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(3)
    root = UsdSkel.Root.Define(stage, "/Char")
    stage.SetDefaultPrim(root.GetPrim())
    op = root.AddTransformOp()
    op.Set(Gf.Matrix4d().SetTranslate(Gf.Vec3d(5, -3, 0)))
    op.Set(Gf.Matrix4d().SetTranslate(Gf.Vec3d(5, -3, 0)), 1)
    op.Set(Gf.Matrix4d().SetTranslate(Gf.Vec3d(40, 10, 0)), 2)

    joints = ["Hips", "Hips/Spine", "Hips/Spine/Head", "Hips/LLeg", "Hips/LLeg/LFoot"]
    parents = [-1, 0, 1, 0, 3]
    offsets = [(0, 0, 100), (0, 0, 30), (0, 0, 30), (10, 0, -40), (0, 0, -50)]
    turns = Rotation.from_euler(
        "xyz", [[0, 0, 15], [0, 0, 0], [5, 0, 0], [10, 0, 0], [-10, 0, 0]], degrees=True
    )
    rest = trs(np.array(offsets, float), turns.as_quat(), np.ones((5, 3)))
    bent = rest.copy()
    bent[1] = rest[1] @ trs(
        [0, 0, 0], Rotation.from_euler("y", 20, degrees=True).as_quat(), [1, 1, 1]
    )
    bind = _chain_worlds(parents, bent)
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    UsdGeom.Xformable(skel).AddTranslateOp().Set(Gf.Vec3d(0, 2, 1))
    skel.CreateJointsAttr(joints)
    skel.CreateRestTransformsAttr(_gf(rest))
    skel.CreateBindTransformsAttr(_gf(bind))
    binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
    if animation:
        anim = UsdSkel.Animation.Define(stage, "/Char/Anim")
        anim.CreateJointsAttr(joints)
        for code, dx in ((1, 0), (2, 8), (3, 0)):
            anim.CreateTranslationsAttr().Set(
                Vt.Vec3fArray(
                    [Gf.Vec3f(o[0] + dx * (j == 0), o[1], o[2]) for j, o in enumerate(offsets)]
                ),
                code,
            )
        for code, angle in ((1, 0), (3, 30)):
            q = (turns * Rotation.from_euler("x", [[angle]] * 5, degrees=True)).as_quat()
            anim.CreateRotationsAttr().Set(Vt.QuatfArray.FromNumpy(q.astype(np.float32)), code)
        anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * 5))
        binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])
        UsdSkel.BindingAPI.Apply(root.GetPrim()).CreateAnimationSourceRel().SetTargets(
            [anim.GetPath()]
        )

    # Body: four-point rings up the spine (mesh space; G moves it into place).
    heights = np.arange(60.0, 161.0, 20.0)
    ring = np.array([(8, 0), (0, 8), (-8, 0), (0, -8)], float)
    points = [(x, y, z) for z in heights for x, y in ring] + [(0, 0, 170)]
    counts, corners = [], []
    for band in range(len(heights) - 1):
        for k in range(4):
            a, b = band * 4 + k, band * 4 + (k + 1) % 4
            counts.append(4)
            corners += [a, a + 4, b + 4, b]  # clockwise seen from outside: left-handed
    top = (len(heights) - 1) * 4
    counts.append(5)
    corners += [top + 3, top + 2, top + 1, top, len(points) - 1]
    body = UsdGeom.Mesh.Define(stage, "/Char/Body")
    body.CreatePointsAttr(points)
    body.CreateFaceVertexCountsAttr(counts)
    body.CreateFaceVertexIndicesAttr(corners)
    body.CreateHoleIndicesAttr([6])
    body.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
    body.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    p = np.array(points)
    face_normals = []
    for f, n in enumerate(counts):
        start = sum(counts[:f])
        c = p[corners[start : start + n]]
        normal = -np.cross(c[1] - c[0], c[2] - c[0])
        face_normals += [normal / np.linalg.norm(normal)] * n
    body.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.array(face_normals, np.float32)))
    body.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)
    st = UsdGeom.PrimvarsAPI(body).CreatePrimvar(
        "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying
    )
    st.Set(Vt.Vec2fArray([(0, 0), (1, 0), (1, 1), (0, 1), (0.5, 0.5)]))
    st.SetIndices(Vt.IntArray([k % 5 for k in range(len(corners))]))
    mesh_joints = ["Hips/LLeg", "Hips", "Hips/Spine", "Hips/Spine/Head"]
    body_binding = UsdSkel.BindingAPI.Apply(body.GetPrim())
    body_binding.CreateJointsAttr(mesh_joints)
    u = (p[:, 2] - 60.0) / 110.0
    weights = np.stack([np.clip(1 - 3 * u, 0, 1), 1 - u, u], axis=1)
    weights /= weights.sum(axis=1, keepdims=True)
    indices = np.tile([0, 1, 2], (len(p), 1))
    indices[u > 0.6, 0] = 3
    body_binding.CreateJointIndicesPrimvar(False, 3).Set(Vt.IntArray(indices.reshape(-1).tolist()))
    body_binding.CreateJointWeightsPrimvar(False, 3).Set(
        Vt.FloatArray(weights.reshape(-1).tolist())
    )
    geom = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(0, 0, 1), 90)) * Gf.Matrix4d().SetTranslate(
        Gf.Vec3d(0, 0, -5)
    )
    body_binding.CreateGeomBindTransformAttr(geom)
    body_binding.CreateSkeletonRel().SetTargets([skel.GetPath()])

    (path.parent / "tex").mkdir(exist_ok=True)
    (path.parent / "tex" / "skin.png").write_bytes(tiny_png())
    skin = UsdShade.Material.Define(stage, "/Char/Looks/Skin")
    surface = UsdShade.Shader.Define(stage, "/Char/Looks/Skin/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.7)
    surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.2)
    reader = UsdShade.Shader.Define(stage, "/Char/Looks/Skin/Reader")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    texture = UsdShade.Shader.Define(stage, "/Char/Looks/Skin/Texture")
    texture.CreateIdAttr("UsdUVTexture")
    texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set("./tex/skin.png")
    texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
        reader.ConnectableAPI(), "result"
    )
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
        texture.ConnectableAPI(), "rgb"
    )
    skin.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    UsdShade.MaterialBindingAPI.Apply(body.GetPrim()).Bind(skin)
    cap = UsdShade.Material.Define(stage, "/Char/Looks/Cap")
    cap_surface = UsdShade.Shader.Define(stage, "/Char/Looks/Cap/Surface")
    cap_surface.CreateIdAttr("UsdPreviewSurface")
    cap_surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set((0.9, 0.1, 0.1))
    cap.CreateSurfaceOutput().ConnectToSource(cap_surface.ConnectableAPI(), "surface")
    subset = UsdShade.MaterialBindingAPI(body).CreateMaterialBindSubset(
        "cap", Vt.IntArray([len(counts) - 1])
    )
    UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(cap)

    hat = UsdGeom.Mesh.Define(stage, "/Char/Hat")
    box = np.array([(x, y, z) for z in (0, 6) for x, y in ring / 2])
    hat.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(box.astype(np.float32)))
    hat.CreateFaceVertexCountsAttr([4] * 6)
    hat.CreateFaceVertexIndicesAttr(
        [0, 3, 2, 1, 4, 5, 6, 7, 0, 1, 5, 4, 1, 2, 6, 5, 2, 3, 7, 6, 3, 0, 4, 7]
    )
    hat.CreateDisplayColorAttr([(0.2, 0.3, 0.9)])
    hat_binding = UsdSkel.BindingAPI.Apply(hat.GetPrim())
    hat_binding.CreateJointsAttr(["Hips/Spine/Head"])
    hat_binding.CreateJointIndicesPrimvar(True, 1).Set([0])
    hat_binding.CreateJointWeightsPrimvar(True, 1).Set([1.0])
    hat_binding.CreateGeomBindTransformAttr(Gf.Matrix4d().SetTranslate(Gf.Vec3d(*bind[2][:3, 3])))
    hat_binding.CreateSkeletonRel().SetTargets([skel.GetPath()])

    prop = UsdGeom.Mesh.Define(stage, "/Char/Prop")
    prop.AddTranslateOp().Set(Gf.Vec3d(30, 0, 0))
    prop.CreatePointsAttr([(0, 0, 0), (10, 0, 0), (0, 0, 10)])
    prop.CreateFaceVertexCountsAttr([3])
    prop.CreateFaceVertexIndicesAttr([0, 1, 2])
    stage.GetRootLayer().Save()
    return path
