"""glTF/GLB characters in, animated glTF/GLB out: reading every rig, writing by the rules of
DESIGN.md, validating with the Khronos glTF-Validator, and reading the motion back."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
from conftest import FIXTURE_CHARACTERS, FIXTURES, SHARED_GLTF, shared_or_skip
from gltf_eval import GltfFile
from support import bend_polyline, key_stroke, rest_line_pixels, sketch_of

from sketchanim.engine.errors import InputError
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.engine.skeleton import maximal_chains, world_matrices
from sketchanim.engine.view import framing_view
from sketchanim.formats.gltf import decode_character_gltf, encode_clip_gltf, read_character_gltf

RIGS = FIXTURE_CHARACTERS + SHARED_GLTF
IDS = [p.name for p in RIGS]


def independent_node_worlds(path):
    """Rest world matrices of every node, computed from the raw JSON."""
    g = GltfFile(path)
    nodes = g.json["nodes"]
    parent = {c: i for i, nd in enumerate(nodes) for c in nd.get("children", [])}
    cache = {}

    def world(i):
        if i not in cache:
            local = g.node_local(nodes[i])
            cache[i] = local if i not in parent else world(parent[i]) @ local
        return cache[i]

    return g, {i: world(i) for i in range(len(nodes))}


@pytest.mark.parametrize("rig", RIGS, ids=IDS)
def test_reads_every_rig_with_its_true_rest_pose(rig):
    character = read_character_gltf(rig)
    skeleton = character.skeleton
    g, worlds = independent_node_worlds(rig)
    joints = sorted({j for skin in g.json["skins"] for j in skin["joints"]})
    assert skeleton.n_joints == len(joints)
    assert np.all(skeleton.parents < np.arange(skeleton.n_joints))
    nodes = character.source.joint_nodes
    assert sorted(nodes.tolist()) == joints
    expected = np.array([worlds[n][:3, 3] for n in nodes])
    assert np.allclose(
        skeleton.rest_positions(), expected, atol=1e-6 * max(1.0, np.abs(expected).max())
    )
    for j, n in enumerate(nodes):
        name = g.json["nodes"][n].get("name")
        assert skeleton.names[j] == (name if name else f"node_{n}")


def test_a_gltf_without_a_skin_is_an_input_error(tmp_path):
    path = tmp_path / "static.gltf"
    path.write_text(
        json.dumps(
            {
                "asset": {"version": "2.0"},
                "nodes": [{"name": "box"}],
                "scenes": [{"nodes": [0]}],
                "scene": 0,
            }
        )
    )
    with pytest.raises(InputError, match="has no skin") as info:
        read_character_gltf(path)
    assert info.value.file == str(path)


@pytest.mark.parametrize(
    "data, message",
    [
        (b"glTF\x02\x00\x00\x00\xff\xff\x00\x00" + b"\x00" * 12, "truncated"),
        (b"{not json", "not a valid glTF"),
        (b"glTF", "truncated header"),
    ],
)
def test_broken_files_are_input_errors(data, message):
    with pytest.raises(InputError, match=message):
        decode_character_gltf(data)


def clip_for(character, fps=15.0, stretch="translate", preserve_volume=False):
    """A two-key conversion along the rig's longest chain, drawn in the front view (or, for
    a rig every chain of which the front view sees end-on, the left one)."""
    skeleton = character.skeleton
    chains = sorted(maximal_chains(skeleton), key=len, reverse=True)
    for view_name in ("front", "left"):
        view = framing_view(view_name, skeleton.rest_positions(), 1000, 1000)
        found = None
        for chain in chains:
            line, px = rest_line_pixels(skeleton, chain, view)
            if line.projected_length > 5:
                found = chain
                break
        if found is not None:
            break
    chain = found
    a, b = skeleton.names[chain[0]], skeleton.names[chain[-1]]
    strokes = [
        key_stroke(
            "k0", bend_polyline(px, curl=0.8, stretch=1.25), 0.0, start=a, end=b, view=view_name
        ),
        key_stroke(
            "k1",
            bend_polyline(px, wave=-0.7, stretch=0.7, shift=(30, 10)),
            1.0,
            start=a,
            end=b,
            view=view_name,
        ),
    ]
    options = ConvertOptions(fps=fps, stretch=stretch, preserve_volume=preserve_volume)
    return convert_sketch(sketch_of(*strokes), skeleton, options)


@pytest.fixture(scope="module")
def input_errors(gltf_validator):
    """Error codes each input rig carries itself (RobotExpressive's unnormalised weights)."""
    reports = gltf_validator.reports(*RIGS)
    return {
        str(p): {k[6:] for k in reports[str(p)]["codes"] if k.startswith("error:")} for p in RIGS
    }


@pytest.mark.parametrize("stretch", ["translate", "scale", "off"])
@pytest.mark.parametrize("rig", RIGS, ids=IDS)
def test_written_files_validate_and_carry_the_solved_motion(
    rig, stretch, tmp_path, gltf_validator, input_errors
):
    character = read_character_gltf(rig)
    result = clip_for(character, stretch=stretch, preserve_volume=stretch == "scale")
    clip = result.clip
    expected = world_matrices(character.skeleton, clip.rotations, clip.translations, clip.scales)
    height = float(np.ptp(character.skeleton.rest_positions(), axis=0).max())
    paths = []
    for suffix in (".glb", ".gltf"):
        path = tmp_path / f"out{suffix}"
        path.write_bytes(encode_clip_gltf(character, clip, binary=suffix == ".glb")[0])
        paths.append(path)
    reports = gltf_validator.reports(*paths)
    for path in paths:
        errors = {k[6:] for k in reports[str(path)]["codes"] if k.startswith("error:")}
        assert errors <= input_errors[str(rig)], reports[str(path)]["messages"][:3]

        g = GltfFile(path)
        anim = g.json["animations"][0]
        joint_nodes = set(character.source.joint_nodes.tolist())
        targets = [(c["target"]["node"], c["target"]["path"]) for c in anim["channels"]]
        assert len(targets) == len(set(targets))  # one channel per (node, path)
        assert {n for n, _ in targets} <= joint_nodes
        assert all(s["interpolation"] == "LINEAR" for s in anim["samplers"])
        time_acc = g.json["accessors"][anim["samplers"][0]["input"]]
        assert time_acc["min"][0] == 0.0 and time_acc["max"][0] == pytest.approx(clip.times[-1])
        for node, _ in targets:
            assert "matrix" not in g.json["nodes"][node]
        for c in anim["channels"]:
            if c["target"]["path"] == "rotation":
                q = g.accessor(anim["samplers"][c["sampler"]]["output"]).astype(float)
                assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
                assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0)  # hemisphere-continuous

        times, worlds = g.world_at_keys(0)
        assert np.allclose(times, clip.times, atol=1e-6)
        nodes = character.source.joint_nodes
        got = worlds[:, nodes][..., :3, 3]
        assert np.abs(got - expected[..., :3, 3]).max() < 2e-5 * max(height, 1.0)


def test_keep_animations_puts_the_new_one_first(tmp_path, gltf_validator):
    character = read_character_gltf(shared_or_skip() / "characters" / "Fox.glb")
    original = len(character.source.document.json["animations"])
    clip = clip_for(character).clip
    kept = GltfFile_from(
        encode_clip_gltf(character, clip, binary=True, keep_animations=True)[0], tmp_path
    )
    dropped = GltfFile_from(encode_clip_gltf(character, clip, binary=True)[0], tmp_path)
    assert len(dropped.json["animations"]) == 1
    assert len(kept.json["animations"]) == 1 + original
    new_kept, new_dropped = kept.json["animations"][0], dropped.json["animations"][0]
    assert new_kept["channels"] == new_dropped["channels"]
    for a, b in zip(new_kept["samplers"], new_dropped["samplers"], strict=True):
        for key in ("input", "output"):
            assert np.array_equal(kept.accessor(a[key]), dropped.accessor(b[key]))
    for g in (kept, dropped):
        assert gltf_validator.error_codes(g.path) == {}


def GltfFile_from(data: bytes, tmp_path):
    path = tmp_path / f"tmp{len(data)}.glb"
    path.write_bytes(data)
    return GltfFile(path)


@pytest.mark.parametrize("rig", RIGS, ids=IDS)
def test_output_is_deterministic_and_reads_back_as_the_same_character(
    rig, tmp_path, gltf_validator, input_errors
):
    character = read_character_gltf(rig)
    clip = clip_for(character).clip
    first = encode_clip_gltf(character, clip, binary=True)[0]
    second = encode_clip_gltf(
        read_character_gltf(rig), clip_for(read_character_gltf(rig)).clip, binary=True
    )[0]
    assert first == second
    back = decode_character_gltf(first)
    assert back.skeleton.names == character.skeleton.names
    assert np.array_equal(back.skeleton.parents, character.skeleton.parents)
    assert np.allclose(
        back.skeleton.rest_positions(), character.skeleton.rest_positions(), atol=1e-6
    )
    # The mesh, skin and inverse bind matrices are re-emitted unchanged.
    original = character.source.document.json
    document = back.source.document.json
    assert [s["joints"] for s in document["skins"]] == [s["joints"] for s in original["skins"]]
    written = GltfFile_from(first, tmp_path)
    assert set(gltf_validator.error_codes(written.path)) <= input_errors[str(rig)]
    g = GltfFile(rig)
    for new, old in zip(document["skins"], original["skins"], strict=True):
        if "inverseBindMatrices" in old:
            ibm_new = written.accessor(new["inverseBindMatrices"])
            assert np.array_equal(ibm_new, g.accessor(old["inverseBindMatrices"]))
    assert len(document["meshes"]) == len(original["meshes"])
    for new_mesh, old_mesh in zip(document["meshes"], original["meshes"], strict=True):
        for new, old in zip(new_mesh["primitives"], old_mesh["primitives"], strict=True):
            assert new.keys() == old.keys() and new["attributes"].keys() == old["attributes"].keys()
            pairs = [(new["attributes"][k], old["attributes"][k]) for k in old["attributes"]]
            if "indices" in old:
                pairs.append((new["indices"], old["indices"]))
            for a, b in pairs:
                assert np.array_equal(written.accessor(a), g.accessor(b))


def test_scale_stretch_keeps_joint_positions_and_reports_shear():
    character = read_character_gltf(FIXTURES / "characters" / "humanoid.glb")
    translate = clip_for(character).clip
    result = clip_for(character, stretch="scale", preserve_volume=True)
    skeleton = character.skeleton
    a = world_matrices(skeleton, translate.rotations, translate.translations, translate.scales)
    b = world_matrices(
        skeleton, result.clip.rotations, result.clip.translations, result.clip.scales
    )
    assert np.abs(a[..., :3, 3] - b[..., :3, 3]).max() < 1e-9
    assert np.any(np.abs(result.clip.scales - 1.0) > 0.05)  # some joint really scales
    assert result.report.max_shear_deg > 0.0  # a bent line shears compensated children
    assert result.report.max_shear_joint in skeleton.names


def test_scale_stretch_of_a_straight_line_scales_along_each_bone_exactly():
    """A straight worm stretched 1.8x: every stretched joint's world frame is 1.8 along its
    bone and 1/sqrt(1.8) across, with no shear."""
    character = read_character_gltf(FIXTURES / "characters" / "worm.glb")
    skeleton = character.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    line, px = rest_line_pixels(skeleton, list(range(10)), view)
    stroke = key_stroke("k", bend_polyline(px, stretch=1.8), 0.0, start="Worm0", end="Worm9")
    result = convert_sketch(
        sketch_of(stroke),
        skeleton,
        ConvertOptions(stretch="scale", preserve_volume=True, stretch_limits=None),
    )
    clip = result.clip
    world = world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[0]
    for j in range(9):  # Worm0..Worm8 each stretch the bone to their child
        axes = np.linalg.norm(world[j, :3, :3], axis=0)
        assert np.allclose(axes, [1 / np.sqrt(1.8), 1.8, 1 / np.sqrt(1.8)], rtol=1e-9)
    assert np.allclose(np.linalg.norm(world[9, :3, :3], axis=0), 1.0)  # the tip undoes it
    assert result.report.max_shear_deg < 1e-6
    heights = world[:, 1, 3]
    assert np.allclose(np.diff(heights), 0.1 * 1.8, rtol=1e-9)


def test_unwritten_animation_channels_stay_at_rest():
    character = read_character_gltf(FIXTURES / "characters" / "humanoid.glb")
    clip = clip_for(character).clip
    document = pygltflib.GLTF2.load_from_bytes(encode_clip_gltf(character, clip, binary=True)[0])
    animated = {c.target.node for c in document.animations[0].channels}
    skeleton = character.skeleton
    for j, node in enumerate(character.source.joint_nodes):
        if node not in animated:
            assert np.allclose(
                clip.rotations[:, j], skeleton.rotations[j], atol=1e-7
            ) or np.allclose(clip.rotations[:, j], -skeleton.rotations[j], atol=1e-7)


def test_joints_sharing_a_name_are_told_apart():
    path = FIXTURES / "characters" / "worm.glb"
    document = pygltflib.GLTF2.load(str(path))
    for index in document.skins[0].joints[3:5]:
        document.nodes[index].name = "Segment"
    data = b"".join(document.save_to_bytes())
    skeleton = decode_character_gltf(data).skeleton
    a, b = document.skins[0].joints[3:5]
    assert skeleton.names[3:5] == (f"Segment_node{a}", f"Segment_node{b}")
    assert len(set(skeleton.names)) == skeleton.n_joints


def test_unnamed_joints_are_named_by_node_index():
    skeleton = read_character_gltf(shared_or_skip() / "characters" / "RiggedSimple.glb").skeleton
    assert skeleton.names == ("node_2", "node_3")


def test_a_gltf_with_an_external_buffer_writes_a_self_contained_file(tmp_path, gltf_validator):
    document = pygltflib.GLTF2.load(str(FIXTURES / "characters" / "worm.glb"))
    source = tmp_path / "rig" / "worm.gltf"
    source.parent.mkdir()
    document.save_json(str(source))  # writes worm.bin beside it
    assert (source.parent / "worm.bin").is_file()
    character = read_character_gltf(source)
    clip = clip_for(character).clip
    for binary, name in ((True, "out.glb"), (False, "out.gltf")):
        out = tmp_path / name
        out.write_bytes(encode_clip_gltf(character, clip, binary=binary)[0])
        assert gltf_validator.error_codes(out) == {}
        g = GltfFile(out)
        assert all(b.get("uri", "data:").startswith("data:") for b in g.json["buffers"])


def referenced(document):
    """The accessor and buffer view indices something in the document refers to."""
    accessors, views = set(), set()
    for mesh in document.get("meshes", []):
        for primitive in mesh["primitives"]:
            accessors.update(primitive["attributes"].values())
            if "indices" in primitive:
                accessors.add(primitive["indices"])
            for target in primitive.get("targets", []):
                accessors.update(target.values())
    for skin in document.get("skins", []):
        if "inverseBindMatrices" in skin:
            accessors.add(skin["inverseBindMatrices"])
    for animation in document.get("animations", []):
        for sampler in animation["samplers"]:
            accessors.update((sampler["input"], sampler["output"]))
    for index in accessors:
        accessor = document["accessors"][index]
        if "bufferView" in accessor:
            views.add(accessor["bufferView"])
        for part in ("indices", "values"):
            if "sparse" in accessor:
                views.add(accessor["sparse"][part]["bufferView"])
    views.update(i["bufferView"] for i in document.get("images", []) if "bufferView" in i)
    return accessors, views


@pytest.mark.parametrize("rig", RIGS, ids=IDS)
def test_dropped_animations_leave_no_dead_data(rig, tmp_path):
    """Every accessor and buffer view written is used, and the buffer holds nothing else; the
    kept data are the input's bytes (checked by the read-back test above)."""
    character = read_character_gltf(rig)
    data, _ = encode_clip_gltf(character, clip_for(character).clip, binary=True)
    written = GltfFile_from(data, tmp_path)
    document = written.json
    accessors, views = referenced(document)
    assert accessors == set(range(len(document["accessors"])))
    assert views == set(range(len(document["bufferViews"])))
    (buffer,) = document["buffers"]
    used = sum(v["byteLength"] for v in document["bufferViews"])
    assert used <= buffer["byteLength"] < used + 4 * len(document["bufferViews"])
    source = GltfFile(rig).json
    if source.get("animations"):
        # The input's animation data are gone: the output is smaller by at least their bytes.
        old_accessors, _ = referenced({**source, "animations": []})
        dead = set(range(len(source["accessors"]))) - old_accessors
        dead_views = {source["accessors"][i]["bufferView"] for i in dead}
        dead_bytes = sum(source["bufferViews"][v]["byteLength"] for v in dead_views)
        (time_view,) = {
            document["accessors"][s["input"]]["bufferView"]
            for s in document["animations"][0]["samplers"]
        }
        new_bytes = document["bufferViews"][time_view]["byteLength"]
        assert len(data) <= rig.stat().st_size - dead_bytes + new_bytes + 4096


def test_the_generator_names_sketchanim_and_its_version():
    from importlib.metadata import version

    character = read_character_gltf(FIXTURES / "characters" / "lamp.glb")
    data, _ = encode_clip_gltf(character, clip_for(character).clip, binary=False)
    assert json.loads(data)["asset"] == {
        "version": "2.0",
        "generator": f"sketchanim {version('sketchanim')}",
    }


def test_a_single_pose_is_held_for_one_frame(tmp_path, gltf_validator):
    """One key gives two samples 1/fps apart (three.js's mixer divides by the duration)."""
    from click.testing import CliRunner

    from sketchanim.cli.main import cli

    out = tmp_path / "pose.glb"
    result = CliRunner().invoke(
        cli,
        [
            "convert",
            str(FIXTURES / "strokes" / "humanoid_pose.json"),
            "-c",
            str(FIXTURES / "characters" / "humanoid.glb"),
            "-o",
            str(out),
            "--fps",
            "24",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "2 frames, 0.042 s at 24 fps" in result.output
    g = GltfFile(out)
    (animation,) = g.json["animations"]
    times = g.accessor(animation["samplers"][0]["input"])
    assert times.ravel().tolist() == [0.0, np.float32(1 / 24)]
    for sampler in animation["samplers"]:
        values = g.accessor(sampler["output"])
        assert np.array_equal(values[0], values[1])
    assert gltf_validator.error_codes(out) == {}


def test_a_skeleton_only_character_is_written_with_a_skin(tmp_path, gltf_validator):
    """A BVH character's glTF has every joint in a skin whose inverse bind matrices are the
    inverse rest world matrices, so clients (three.js, Blender) build bones."""
    from sketchanim.formats.bvh import decode_character_bvh

    text = (
        "HIERARCHY\nROOT hips\n{\n OFFSET 0 1 0\n CHANNELS 6 Xposition Yposition Zposition "
        "Zrotation Xrotation Yrotation\n JOINT spine\n {\n  OFFSET 0 0.5 0\n  CHANNELS 3 "
        "Zrotation Xrotation Yrotation\n  JOINT head\n  {\n   OFFSET 0 0.4 0.1\n   CHANNELS 3 "
        "Zrotation Xrotation Yrotation\n   End Site\n   {\n    OFFSET 0 0 0\n   }\n  }\n }\n}\n"
        "MOTION\nFrames: 1\nFrame Time: 0.04\n0 1 0 0 0 0 0 0 0 0 0 0\n"
    )
    character = decode_character_bvh(text.encode())
    data, warnings = encode_clip_gltf(character, clip_for(character).clip, binary=True)
    assert warnings == []
    out = tmp_path / "bvh.glb"
    out.write_bytes(data)
    assert gltf_validator.error_codes(out) == {}
    g = GltfFile(out)
    (skin,) = g.json["skins"]
    assert skin["joints"] == [0, 1, 2] and skin["skeleton"] == 0
    ibm = g.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    rest = character.skeleton.rest_world_matrices()
    assert np.allclose(ibm @ rest, np.eye(4), atol=1e-6)
    assert [n["name"] for n in g.json["nodes"]] == ["hips", "spine", "head"]
