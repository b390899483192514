"""three.js, the client most users open sketchanim's glTF in, shows what the engine computed:
its own GLTFLoader builds a Bone for every joint, its AnimationMixer puts each bone where the
engine's forward kinematics does, its SkinnedMesh code puts each vertex where the engine's
linear blend skinning does, and a single pose plays without turning the mixer's time into NaN.

three.js runs in node (``tests/validators/three_eval.mjs``, one process per file; its header
says what it stubs). Tolerances: 1e-4 of the rig's height (the file holds float32)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import (
    FIXTURE_CHARACTERS,
    FIXTURES,
    SHARED,
    SHARED_GLTF,
    SHARED_PRESENT,
    shared_or_skip,
)
from test_gltf import clip_for

from sketchanim.engine.mesh import skin_points
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.engine.skeleton import world_matrices
from sketchanim.formats.registry import read_character, read_sketch, write_clip

TOLERANCE = 1e-4
#: A real stroke file for each fixture character (the README's and the fixtures' examples).
FIXTURE_STROKES = {
    "humanoid.glb": "humanoid_keys.json",
    "dragon.glb": "dragon_flight.json",
    "lamp.glb": "lamp_hops.json",
    "worm.glb": "worm_roll.json",
}
SHARED_USD = sorted(SHARED.glob("characters/*.usd*")) if SHARED_PRESENT else []
RIGS = FIXTURE_CHARACTERS + SHARED_GLTF + SHARED_USD
BVH = SHARED / "characters" / "cmu_walk_cgspeed.bvh"


def height_of(character) -> float:
    return float(np.ptp(character.skeleton.rest_positions(), axis=0).max())


def stroke_file(rig):
    """The fixture stroke file drawn for a fixture character; None for any other rig."""
    name = FIXTURE_STROKES.get(rig.name) if rig.parent == FIXTURES / "characters" else None
    return FIXTURES / "strokes" / name if name else None


def convert_to_glb(character, strokes, out, fps=None):
    """The engine's clip of ``strokes`` (a stroke file; None: test_gltf's two drawn keys) on
    ``character``, written to ``out`` by the writer ``convert`` uses."""
    if strokes is None:
        clip = clip_for(character).clip
    else:
        clip = convert_sketch(
            read_sketch(strokes), character.skeleton, ConvertOptions(fps=fps)
        ).clip
    write_clip(out, character, clip, output="glb", animation_name="three")
    return clip


def key_frames(clip) -> list[int]:
    """The first and last frames and two between them."""
    n = clip.n_frames
    return sorted({0, n // 3, (2 * n) // 3, n - 1})


def engine_worlds(character, clip, frames):
    return world_matrices(character.skeleton, clip.rotations, clip.translations, clip.scales)[
        frames
    ]


def three_bones(seen, character):
    """three.js's Bone of each engine joint ``(J,)``, found by the node's name in the file
    (an unnamed one is ``node_<index>`` to the engine): every joint is a Bone, and nothing
    else is."""
    by_name = {b["gltf_name"] or f"node_{b['node']}": b for b in seen["bones"]}
    assert len(by_name) == len(seen["bones"]), "three.js sees two bones of one name"
    assert sorted(by_name) == sorted(character.skeleton.names)
    return [by_name[name] for name in character.skeleton.names]


def bone_error(seen, character, worlds) -> float:
    """The largest distance between a three.js bone and the engine's joint, at the file's
    rest pose and at each sampled time."""
    bones = three_bones(seen, character)
    rest = np.array([b["rest"] for b in bones]).reshape(-1, 4, 4).transpose(0, 2, 1)
    got = np.array([b["world"] for b in bones]).reshape(len(bones), -1, 4, 4)
    got = got.transpose(1, 0, 3, 2)  # (T, J) row-major; three stores columns
    return max(
        float(np.abs(rest[:, :3, 3] - character.skeleton.rest_positions()).max()),
        float(np.abs(got[..., :3, 3] - worlds[..., :3, 3]).max()),
    )


def mesh_errors(seen, character, worlds) -> dict[str, float]:
    """Per engine mesh, the largest distance between a vertex three.js shows and the engine's
    linear blend skinning of it (rest pose and each time). Each mesh three.js shows is paired
    with the engine mesh of as many vertices that lies where it does at the rest pose; one
    without an engine mesh fails, and so does an engine mesh three.js lacks (the glTF of a
    USD character carries its meshes too)."""
    height = height_of(character)
    rest_world = character.skeleton.rest_world_matrices()[None]
    shown = [
        (m, np.array(m["rest"]).reshape(-1, 3), np.array(m["world"]).reshape(len(worlds), -1, 3))
        for m in seen["meshes"]
    ]
    unpaired = list(range(len(shown)))
    errors = {}
    for mesh in character.meshes().meshes:
        at_rest = skin_points(mesh, rest_world)[0]
        candidates = [
            (float(np.abs(shown[i][1] - at_rest).max()), i)
            for i in unpaired
            if shown[i][0]["count"] == mesh.n_points
        ]
        best = min(candidates, default=(math.inf, None))
        assert best[0] < TOLERANCE * height, (
            f"three.js shows no mesh where the engine's {mesh.name!r} is at rest "
            f"(closest of its size: {best[0] / height:.2e} of the height off)"
        )
        unpaired.remove(best[1])
        got = shown[best[1]][2]
        errors[mesh.name] = max(best[0], float(np.abs(got - skin_points(mesh, worlds)).max()))
    extra = [shown[i][0]["name"] for i in unpaired]
    assert not extra, f"three.js shows meshes the engine has not: {extra}"
    return errors


def assert_plays(seen, clip):
    """One clip, as long as the engine's, whose action time stays finite and in range."""
    assert seen["clips"] == 1
    assert seen["duration"] == pytest.approx(clip.times[-1], abs=1e-6) and seen["duration"] > 0
    times = seen["action_times"]
    assert all(t is not None and math.isfinite(t) and 0 <= t <= seen["duration"] for t in times)


@pytest.mark.parametrize("rig", RIGS, ids=[p.name for p in RIGS])
def test_three_js_shows_the_engines_bones_and_skinned_meshes(rig, tmp_path, three_client):
    character = read_character(rig)
    out = tmp_path / "out.glb"
    clip = convert_to_glb(character, stroke_file(rig), out)
    frames = key_frames(clip)
    seen = three_client.evaluate(out, clip.times[frames])
    assert_plays(seen, clip)
    worlds = engine_worlds(character, clip, frames)
    height = height_of(character)
    if character.source_format == "gltf":
        bones = three_bones(seen, character)
        assert [b["node"] for b in bones] == character.source.joint_nodes.tolist()

    assert bone_error(seen, character, worlds) < TOLERANCE * height
    errors = mesh_errors(seen, character, worlds)
    assert all(e < TOLERANCE * height for e in errors.values()), {
        name: e / height for name, e in errors.items()
    }
    bone_nodes = {b["node"] for b in seen["bones"]}
    for m in seen["meshes"]:
        assert not m["skinned"] or 0 < len(m["bones"]) and set(m["bones"]) <= bone_nodes


def test_a_bvh_characters_gltf_has_a_bone_for_every_joint_in_three_js(tmp_path, three_client):
    """Issue 7 item 6: three.js builds a Skeleton of Bones (not plain objects) from a BVH
    character's glTF, named as the joints, and they follow the engine's clip."""
    shared_or_skip()
    character = read_character(BVH)
    out = tmp_path / "walk.glb"
    clip = convert_to_glb(character, FIXTURES / "strokes" / "humanoid_keys.json", out)
    frames = key_frames(clip)
    seen = three_client.evaluate(out, clip.times[frames])
    assert_plays(seen, clip)
    names = list(character.skeleton.names)
    assert [b["name"] for b in three_bones(seen, character)] == names  # no name was sanitised
    (skin,) = seen["skins"]
    assert skin["names"] == names
    assert seen["meshes"] == []
    worlds = engine_worlds(character, clip, frames)
    assert bone_error(seen, character, worlds) < TOLERANCE * height_of(character)


def test_a_single_pose_plays_in_three_js(tmp_path, three_client):
    """Issue 7 item 8: one pose is held for one frame, so three.js's mixer has a non-zero
    duration to wrap its time in (a zero duration made ``action.time`` NaN)."""
    from click.testing import CliRunner

    from sketchanim.cli.main import cli

    strokes = FIXTURES / "strokes" / "humanoid_pose.json"
    rig = FIXTURES / "characters" / "humanoid.glb"
    out = tmp_path / "pose.glb"
    result = CliRunner().invoke(
        cli, ["convert", str(strokes), "-c", str(rig), "-o", str(out), "--fps", "24"]
    )
    assert result.exit_code == 0, result.output
    character = read_character(rig)
    clip = convert_sketch(read_sketch(strokes), character.skeleton, ConvertOptions(fps=24)).clip
    assert clip.n_frames == 2
    seen = three_client.evaluate(out, [0.0, 1 / 24])
    assert seen["duration"] == float(np.float32(1 / 24))
    assert_plays(seen, clip)
    assert max(seen["action_times"]) > seen["action_times"][-1]  # the time wrapped at least once
    worlds = engine_worlds(character, clip, [0, 1])
    assert bone_error(seen, character, worlds) < TOLERANCE * height_of(character)
