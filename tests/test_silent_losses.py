"""What a conversion cannot carry is said, never lost silently (issue 7 item 11): a body
stretched beyond 3x its rest length, more than four influences per vertex in glTF, morph
targets and material features the neutral mesh form drops."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES, SHARED, shared_or_skip
from gltf_eval import GltfFile
from support import bend_polyline, key_stroke, rest_line_pixels, sketch_of

from sketchanim.engine.character import Character
from sketchanim.engine.mesh import Material, MeshSet, SkinnedMesh
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import build_dynamic_lines, convert_sketch
from sketchanim.engine.skeleton import maximal_chains, resolve_joint, tree_path
from sketchanim.engine.tolerances import STRETCH_WARNING
from sketchanim.engine.view import framing_view
from sketchanim.formats.gltf import encode_clip_gltf, read_character_gltf
from sketchanim.formats.gltf_mesh import strongest_influences

WORM = FIXTURES / "characters" / "worm.glb"


def worm_line(stretch, limits=None):
    """The worm's whole body drawn straight along its rest projection, ``stretch`` times as
    long (from the same start); ``limits`` the squash-and-stretch limits (None: none)."""
    character = read_character_gltf(WORM)
    skeleton = character.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    a, b = skeleton.names[0], skeleton.names[-1]
    path, _ = tree_path(skeleton, resolve_joint(skeleton, a), resolve_joint(skeleton, b))
    _, px = rest_line_pixels(skeleton, path, view)
    points = px[0] + (px - px[0]) * stretch
    stroke = key_stroke("k", points, 0.0, start=a, end=b)
    return character, convert_sketch(
        sketch_of(stroke), skeleton, ConvertOptions(stretch_limits=limits)
    )


@pytest.mark.parametrize("stretch", [2.5, 3.5])
def test_a_body_stretched_beyond_three_times_its_length_is_a_warning(stretch):
    """Without limits the body follows the stroke, warned of beyond three times."""
    _, result = worm_line(stretch)
    warned = [w for w in result.warnings if "times its rest length" in w]
    if stretch < STRETCH_WARNING:
        assert warned == []
    else:
        (warning,) = warned
        assert warning.startswith(f"body line {result.lines[0].line.label} stretches to 3.5 times")


@pytest.mark.parametrize("stretch", [0.3, 1.2, 2.5])
def test_the_default_limits_hold_a_body_within_half_and_twice_its_length(stretch):
    """The default squash-and-stretch limits, [0.5, 2.0]: a stroke inside the knees is
    followed exactly, one beyond them is held inside the limits with a warning naming the
    line and the ratio asked for."""
    _, result = worm_line(stretch, limits=(0.5, 2.0))
    clip_line = result.lines[0].line
    (dynamic,) = build_dynamic_lines(result.lines, result.clip.times, line_samples=129)
    asked = np.linalg.norm(np.diff(dynamic.points[0], axis=0), axis=1).sum()
    assert asked / clip_line.projected_length == pytest.approx(stretch, rel=1e-9)
    _, limited = worm_line(stretch, limits=(0.5, 2.0))
    warned = [w for w in limited.warnings if "--stretch-limits" in w]
    if stretch == 1.2:
        assert warned == []
    else:
        assert warned == [
            f"body line {clip_line.label}: the strokes ask for {stretch:.2f} to {stretch:.2f} "
            "times its length; held within 0.5 to 2 (--stretch-limits)"
        ]
    (held,) = build_dynamic_lines(
        limited.lines, limited.clip.times, line_samples=129, stretch_limits=(0.5, 2.0)
    )
    ratio = np.linalg.norm(np.diff(held.points[0], axis=0), axis=1).sum()
    ratio /= clip_line.projected_length
    assert 0.5 < ratio < 2.0
    if stretch == 1.2:
        assert ratio == pytest.approx(1.2, rel=1e-12)


def test_the_warning_reaches_the_cli(tmp_path):
    import json

    from click.testing import CliRunner

    from sketchanim.cli.main import cli

    character, result = worm_line(1.0)
    line = result.lines[0].line
    skeleton = character.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    _, px = rest_line_pixels(skeleton, list(line.joints), view)
    points = px[0] + (px - px[0]) * 4.0
    doc = {
        "format": "sketchanim.strokes",
        "version": 1,
        "strokes": [
            {
                "kind": "key",
                "key_time": 0,
                "body_line": {"from": skeleton.names[0], "to": skeleton.names[-1]},
                "points": [[float(x), float(y), 0.01 * i] for i, (x, y) in enumerate(points)],
            }
        ],
    }
    strokes = tmp_path / "long.json"
    strokes.write_text(json.dumps(doc))
    run = CliRunner().invoke(
        cli, ["convert", str(strokes), "-c", str(WORM), "-o", str(tmp_path / "o.glb")]
    )
    assert run.exit_code == 0
    assert "sketchanim: warning: body line" in run.output
    assert "ask for 4.00 to 4.00 times its length; held within 0.5 to 2" in run.output


def test_at_most_four_influences_are_written_to_gltf_with_a_warning(tmp_path, gltf_validator):
    character = read_character_gltf(WORM)
    skeleton = character.skeleton
    n = 30
    rng = np.random.default_rng(3)
    joints = np.stack([rng.permutation(skeleton.n_joints)[:6] for _ in range(n)])
    weights = rng.random((n, 6)) + 0.01
    weights[: n // 2, 4:] = 0.0  # half the vertices have only four influences
    weights /= weights.sum(axis=1, keepdims=True)
    mesh = SkinnedMesh(
        name="blob",
        points=rng.random((n, 3)),
        faces=np.arange(n).reshape(-1, 3),
        joints=joints,
        weights=weights,
        inverse_binds=np.linalg.inv(skeleton.rest_world_matrices()),
        material=0,
    )
    usd_like = Character(
        skeleton=skeleton,
        name="blob",
        source_format="usd",
        mesh_loader=lambda: MeshSet((mesh,), (Material("m", (0.5, 0.2, 0.1, 1.0)),)),
    )
    _, result = worm_line(1.2)
    data, warnings = encode_clip_gltf(usd_like, result.clip, binary=True)
    assert warnings == [
        f"{n - n // 2} vertices have more than 4 joint influences; glTF keeps the 4 strongest "
        "of each, renormalised"
    ]
    out = tmp_path / "blob.glb"
    out.write_bytes(data)
    assert gltf_validator.error_codes(out) == {}
    g = GltfFile(out)
    primitive = g.json["meshes"][0]["primitives"][0]
    got_j = g.accessor(primitive["attributes"]["JOINTS_0"])
    got_w = g.accessor(primitive["attributes"]["WEIGHTS_0"])
    for v in range(n):
        strongest = np.argsort(-weights[v], kind="stable")[:4]
        expected = weights[v][strongest] / weights[v][strongest].sum()
        assert list(got_j[v]) == list(joints[v][strongest])
        assert np.allclose(got_w[v], expected, atol=1e-6)


def test_a_joint_listed_twice_is_merged_and_unused_slots_point_at_joint_zero():
    joints = np.array([[3, 3, 1, 0, 2]])
    weights = np.array([[0.25, 0.25, 0.3, 0.0, 0.2]])
    j, w, over = strongest_influences(joints, weights, 5)
    assert over == 0
    assert j.tolist() == [[3, 1, 2, 0]] and np.allclose(w, [[0.5, 0.3, 0.2, 0.0]])


def test_what_the_neutral_mesh_form_drops_is_listed():
    shared_or_skip()
    robot = read_character_gltf(SHARED / "characters" / "RobotExpressive.glb")
    dropped = robot.meshes().dropped
    assert any("morph targets" in d for d in dropped)
    fox = read_character_gltf(SHARED / "characters" / "Fox.glb").meshes()
    assert fox.dropped == () and fox.textures and fox.materials[0].base_color_texture == 0


@pytest.mark.parametrize("stretch", ["translate", "scale", "off"])
@pytest.mark.parametrize("rig", ["worm", "CesiumMan"])
def test_body_line_lengths_are_those_of_the_joint_positions(rig, stretch):
    """The fast length of a body line (isotropic scales: no full forward kinematics) equals
    the sum of the distances between its joints' world positions, for an armature scaled as
    CesiumMan's is and for --stretch scale (per-axis scales: the full kinematics)."""
    from sketchanim.engine.options import ConvertOptions
    from sketchanim.engine.pipeline import body_line_lengths
    from sketchanim.engine.skeleton import world_matrices

    if rig == "worm":
        character = read_character_gltf(WORM)
    else:
        character = read_character_gltf(shared_or_skip() / "characters" / "CesiumMan.glb")
    skeleton = character.skeleton
    chain = max(maximal_chains(skeleton), key=len)
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    _, px = rest_line_pixels(skeleton, chain, view)
    a, b = skeleton.names[chain[0]], skeleton.names[chain[-1]]
    strokes = [
        key_stroke("k0", bend_polyline(px, curl=0.6, stretch=1.3), 0.0, start=a, end=b),
        key_stroke("k1", bend_polyline(px, wave=0.5, stretch=0.8), 1.0, start=a, end=b),
    ]
    clip = convert_sketch(sketch_of(*strokes), skeleton, ConvertOptions(stretch=stretch)).clip
    ends = world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[..., :3, 3]
    expected = np.linalg.norm(np.diff(ends[:, chain], axis=1), axis=-1).sum(axis=1)
    got = body_line_lengths(skeleton, clip, chain)
    assert np.allclose(got, expected, rtol=1e-12, atol=0)
    if stretch == "off":  # rest lengths
        rest = skeleton.rest_positions()[chain]
        assert np.allclose(got, np.linalg.norm(np.diff(rest, axis=0), axis=-1).sum())
    else:
        assert np.ptp(got) > 0.01 * got.mean()  # the line does squash and stretch
