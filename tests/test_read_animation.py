"""read_animation: the clip any file ``convert`` writes holds, read back on the file's own
skeleton — the same world joint positions as the converted clip in every format — and the
glTF samplers (LINEAR, STEP, CUBICSPLINE) with their known answers and bad data."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
from conftest import FIXTURES
from scipy.spatial.transform import Rotation

from sketchanim.engine.clip import sample_clip
from sketchanim.engine.errors import InputError
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.engine.skeleton import world_matrices
from sketchanim.formats.registry import read_animation, read_character, read_sketch, write_clip

CONVERSIONS = {
    "humanoid": "humanoid_keys",
    "lamp": "lamp_hops",
    "worm": "worm_roll",
    "dragon": "dragon_flight",
}
SUFFIXES = ("glb", "gltf", "usda", "usdc", "bvh")


def positions(skeleton, clip, times=None):
    """World joint positions ``(T, J, 3)`` of ``clip`` (at ``times`` when given)."""
    if times is not None:
        clip = sample_clip(clip, times)
    return world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[..., :3, 3]


def sanitised(name):
    """The name the USD and BVH writers give a joint (both turn ``:`` into ``_``)."""
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


@pytest.fixture(scope="module")
def conversions():
    """Each fixture character with its converted clip."""
    out = {}
    for name, strokes in CONVERSIONS.items():
        character = read_character(FIXTURES / "characters" / f"{name}.glb")
        sketch = read_sketch(FIXTURES / "strokes" / f"{strokes}.json")
        out[name] = character, convert_sketch(sketch, character.skeleton, ConvertOptions()).clip
    return out


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("name", sorted(CONVERSIONS))
def test_every_output_reads_back_with_the_converted_motion(conversions, name, suffix, tmp_path):
    character, clip = conversions[name]
    path = tmp_path / f"out.{suffix}"
    write_clip(path, character, clip, output=suffix)
    back, read = read_animation(path)
    assert read is not None and read.joint_names == back.skeleton.names
    names = list(back.skeleton.names)
    columns = [names.index(n if n in names else sanitised(n)) for n in character.skeleton.names]
    times = clip.times
    if suffix == "bvh":  # BVH holds the fps grid only
        times = times[np.abs(times * clip.fps - np.round(times * clip.fps)) < 1e-6]
        assert read.fps == pytest.approx(clip.fps, rel=1e-8)
    else:
        assert read.fps == clip.fps
    np.testing.assert_allclose(read.times, times, atol=1e-6)
    want = positions(character.skeleton, clip, times)
    got = positions(back.skeleton, read)[:, columns]
    size = float(np.ptp(character.skeleton.rest_positions(), axis=0).max())
    assert np.abs(got - want).max() < 1e-6 * size


@pytest.mark.parametrize("name", sorted(CONVERSIONS))
def test_a_bare_character_holds_no_animation(name):
    character, clip = read_animation(FIXTURES / "characters" / f"{name}.glb")
    assert clip is None and character.skeleton.n_joints > 0


def test_a_bvh_of_no_frames_and_a_usd_without_a_bound_animation_hold_none(conversions, tmp_path):
    character, clip = conversions["lamp"]
    bvh = tmp_path / "out.bvh"
    write_clip(bvh, character, clip, output="bvh")
    text = bvh.read_text()
    head = text[: text.index("Frames:")]
    bvh.write_text(head + "Frames: 0\nFrame Time: 0.0333333333\n")
    assert read_animation(bvh)[1] is None

    usda = tmp_path / "out.usda"
    write_clip(usda, character, clip, output="usda")
    text = usda.read_text()
    assert "rel skel:animationSource" in text
    usda.write_text(re.sub(r"\n\s*rel skel:animationSource = <[^>]*>", "", text))
    back, none = read_animation(usda)
    assert none is None and back.skeleton.n_joints == character.skeleton.n_joints


def test_usd_and_bvh_hold_one_animation(conversions, tmp_path):
    character, clip = conversions["lamp"]
    path = tmp_path / "out.bvh"
    write_clip(path, character, clip, output="bvh")
    with pytest.raises(InputError) as err:
        read_animation(path, animation=1)
    assert str(err.value) == f"{path}: has one animation (index 0), not 1"


# hand-built glTF documents ----------------------------------------------------------------


class Doc:
    """A two-joint skinned glTF (an ``Armature`` node above ``Root`` > ``Tip``) to which
    tests add samplers and channels; written as a ``.gltf`` with a data URI."""

    def __init__(self):
        self.blob = bytearray()
        self.json = {
            "asset": {"version": "2.0"},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [
                {"name": "Armature", "children": [1]},
                {"name": "Root", "translation": [0.0, 1.0, 0.0], "children": [2]},
                {"name": "Tip", "translation": [0.0, 1.0, 0.0]},
            ],
            "skins": [{"joints": [1, 2]}],
            "accessors": [],
            "bufferViews": [],
            "animations": [{"channels": [], "samplers": []}],
        }

    def accessor(self, values, kind):
        values = np.asarray(values, dtype="<f4")
        self.json["bufferViews"].append(
            {"buffer": 0, "byteOffset": len(self.blob), "byteLength": values.nbytes}
        )
        self.blob.extend(values.tobytes())
        self.json["accessors"].append(
            {
                "bufferView": len(self.json["bufferViews"]) - 1,
                "componentType": 5126,
                "count": len(values),
                "type": kind,
            }
        )
        return len(self.json["accessors"]) - 1

    def channel(self, node, path, times, values, interpolation="LINEAR"):
        animation = self.json["animations"][0]
        kind = {3: "VEC3", 4: "VEC4"}[np.shape(values)[1]]
        animation["samplers"].append(
            {
                "input": self.accessor(np.reshape(times, (-1, 1)), "SCALAR"),
                "output": self.accessor(values, kind),
                "interpolation": interpolation,
            }
        )
        animation["channels"].append(
            {"sampler": len(animation["samplers"]) - 1, "target": {"node": node, "path": path}}
        )
        return self

    def write(self, path):
        document = dict(self.json)
        payload = base64.b64encode(bytes(self.blob)).decode()
        document["buffers"] = [
            {
                "byteLength": len(self.blob),
                "uri": "data:application/octet-stream;base64," + payload,
            }
        ]
        path.write_text(json.dumps(document))
        return path


def quat_y(degrees):
    return Rotation.from_euler("y", degrees, degrees=True).as_quat()


def test_linear_rotations_slerp_and_translations_interpolate(tmp_path):
    doc = Doc()
    doc.channel(2, "rotation", [0.0, 1.0], [quat_y(0), quat_y(90)])
    doc.channel(1, "translation", [0.0, 2.0], [[0.0, 1.0, 0.0], [2.0, 1.0, 0.0]])
    character, clip = read_animation(doc.write(tmp_path / "a.gltf"))
    np.testing.assert_allclose(clip.times, [0.0, 1.0, 2.0])
    assert clip.fps == 1.0
    sample = sample_clip(clip, np.array([0.5, 1.0, 2.0]))
    tip = character.skeleton.index("Tip")
    angles = Rotation.from_quat(clip.rotations[:, tip]).magnitude()
    np.testing.assert_allclose(np.degrees(angles), [0.0, 90.0, 90.0], atol=1e-5)  # held
    np.testing.assert_allclose(clip.translations[:, 0, 0], [0.0, 1.0, 2.0], atol=1e-7)
    # Slerp, not component lerp: half-way between the keys is 45 degrees.
    mid = Rotation.from_quat(sample.rotations[0, tip]).magnitude()
    assert np.degrees(mid) == pytest.approx(45.0, abs=1e-5)


def test_step_holds_each_key_until_the_next(tmp_path):
    doc = Doc().channel(
        1, "translation", [0.0, 0.5, 1.0], [[0, 1, 0], [0, 3, 0], [0, 7, 0]], "STEP"
    )
    doc.channel(2, "scale", [0.0, 0.25, 1.0], [[1, 1, 1], [2, 2, 2], [3, 3, 3]], "STEP")
    _, clip = read_animation(doc.write(tmp_path / "a.gltf"))
    np.testing.assert_allclose(clip.times, [0.0, 0.25, 0.5, 1.0])
    np.testing.assert_allclose(clip.translations[:, 0, 1], [1, 1, 3, 7])
    np.testing.assert_allclose(clip.scales[:, 1, 0], [1, 2, 2, 3])
    assert clip.fps == 4.0  # median step 0.25 s


def test_cubicspline_is_the_specs_hermite(tmp_path):
    # Keys at 0 and 2 s: values 0 and 1 (x), out-tangent of the first 1, in-tangent of the
    # last 0; then p(s) = (2s³−3s²+1)·0 + 2(s³−2s²+s)·1 + (−2s³+3s²)·1 + 2(s³−s²)·0.
    triples = [[0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0], [5, 0, 0]]
    doc = Doc().channel(1, "translation", [0.0, 2.0], triples, "CUBICSPLINE")
    # A rotation channel whose keys set the times the translation is sampled at.
    quats = [quat_y(0)] * 3 + [quat_y(0)] * 3 + [quat_y(0)] * 3
    doc.channel(2, "rotation", [0.0, 0.5, 2.0], np.array(quats), "CUBICSPLINE")
    _, clip = read_animation(doc.write(tmp_path / "a.gltf"))
    np.testing.assert_allclose(clip.times, [0.0, 0.5, 2.0])
    s = 0.25
    want = 2 * (s**3 - 2 * s**2 + s) + (-2 * s**3 + 3 * s**2)
    np.testing.assert_allclose(clip.translations[:, 0, 0], [0.0, want, 1.0], atol=1e-7)


def test_cubicspline_rotations_are_normalised(tmp_path):
    # Hermite between two unit quaternions with zero tangents leaves the unit sphere.
    zero = [0.0, 0.0, 0.0, 0.0]
    keys = [zero, quat_y(0), zero, zero, quat_y(120), zero]
    doc = Doc().channel(2, "rotation", [0.0, 1.0], keys, "CUBICSPLINE")
    doc.channel(1, "translation", [0.0, 0.5, 1.0], [[0, 1, 0]] * 3)
    _, clip = read_animation(doc.write(tmp_path / "a.gltf"))
    np.testing.assert_allclose(np.linalg.norm(clip.rotations, axis=-1), 1.0, atol=1e-12)
    # Half-way the Hermite weights are equal: the normalised mean of the two keys, 60°.
    mid = Rotation.from_quat(clip.rotations[1, 1])
    assert np.degrees(mid.magnitude()) == pytest.approx(60.0, abs=1e-5)


def test_an_animated_armature_above_the_root_moves_the_joints(tmp_path):
    doc = Doc().channel(0, "translation", [0.0, 1.0], [[0, 0, 0], [3, 0, 0]])
    doc.channel(0, "scale", [0.0, 1.0], [[1, 1, 1], [2, 2, 2]])
    doc.channel(2, "translation", [0.0, 1.0], [[0, 1, 0], [0, 1, 0]])
    doc.json["nodes"][0]["rotation"] = list(quat_y(90))
    character, clip = read_animation(doc.write(tmp_path / "a.gltf"))
    world = positions(character.skeleton, clip)
    np.testing.assert_allclose(world[0], [[0, 1, 0], [0, 2, 0]], atol=1e-6)
    np.testing.assert_allclose(world[1], [[3, 2, 0], [3, 4, 0]], atol=1e-6)


def test_weights_and_foreign_nodes_are_ignored(tmp_path):
    doc = Doc()
    doc.json["nodes"].append({"name": "Prop", "translation": [0, 0, 0]})
    doc.json["scenes"][0]["nodes"].append(3)
    doc.channel(3, "translation", [0.0, 5.0], [[0, 0, 0], [1, 1, 1]])
    doc.channel(2, "rotation", [0.0, 1.0], [quat_y(0), quat_y(10)])
    animation = doc.json["animations"][0]
    animation["channels"].append({"sampler": 0, "target": {"node": 2, "path": "weights"}})
    _, clip = read_animation(doc.write(tmp_path / "a.gltf"))
    np.testing.assert_allclose(clip.times, [0.0, 1.0])  # the prop's 5 s are not the clip's


def test_the_animation_index_picks_an_animation(tmp_path):
    doc = Doc().channel(1, "translation", [0.0, 1.0], [[0, 1, 0], [1, 1, 0]])
    output = doc.accessor([[5, 1, 0], [6, 1, 0]], "VEC3")
    doc.json["animations"].append(
        {
            "channels": [{"sampler": 0, "target": {"node": 1, "path": "translation"}}],
            "samplers": [{"input": 0, "output": output}],
        }
    )
    path = doc.write(tmp_path / "a.gltf")
    assert read_animation(path)[1].translations[:, 0, 0].tolist() == [0.0, 1.0]
    assert read_animation(path, animation=1)[1].translations[:, 0, 0].tolist() == [5.0, 6.0]
    with pytest.raises(InputError) as err:
        read_animation(path, animation=2)
    assert str(err.value) == f"{path}: has no animation 2 (it has 2: 0 to 1)"


def read_error(doc, path):
    """The one-line message read_animation gives for ``doc`` written to ``path``."""
    doc.write(path)
    with pytest.raises(InputError) as err:
        read_animation(path)
    return str(err.value)


def _broken(doc, case):
    animation = doc.json["animations"][0]
    if case == "sampler":
        animation["channels"][0]["sampler"] = 7
    elif case == "node":
        animation["channels"][0]["target"]["node"] = 9
    elif case == "path":
        animation["channels"][0]["target"]["path"] = "position"
    elif case == "interpolation":
        animation["samplers"][0]["interpolation"] = "CUBIC"
    elif case == "count":
        doc.json["accessors"][animation["samplers"][0]["output"]]["count"] = 1
    elif case == "cubic count":
        animation["samplers"][0]["interpolation"] = "CUBICSPLINE"
    elif case == "accessor":
        animation["samplers"][0]["output"] = 40


BAD = {
    "sampler": "animations[0].channels[0]: its sampler is 7, which names nothing (there are 1)",
    "node": "animations[0].channels[0]: its target node is 9, which names nothing (there are 3)",
    "path": "animations[0].channels[0]: targets the path 'position', which glTF does not have",
    "interpolation": "animations[0].samplers[0]: has interpolation 'CUBIC'; glTF has LINEAR, "
    "STEP, CUBICSPLINE",
    "count": "animations[0].samplers[0]: output holds 1 values for 2 input times",
    "cubic count": "animations[0].samplers[0]: output holds 2 values for 2 input times "
    "(CUBICSPLINE needs 3 per time)",
    "accessor": "animations[0].samplers[0]: its output is 40, which names nothing (there are 2)",
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_animation_data_is_an_input_error_naming_the_element(case, tmp_path):
    doc = Doc().channel(1, "translation", [0.0, 1.0], [[0, 1, 0], [1, 1, 0]])
    _broken(doc, case)
    path = tmp_path / "a.gltf"
    assert read_error(doc, path) == f"{path}: {BAD[case]}"


@pytest.mark.parametrize(
    ("times", "values", "message"),
    [
        ([0.0, 0.0], [[0, 1, 0], [1, 1, 0]], "input times do not increase strictly"),
        ([1.0, 0.5], [[0, 1, 0], [1, 1, 0]], "input times do not increase strictly"),
        ([0.0, np.nan], [[0, 1, 0], [1, 1, 0]], "input holds a non-finite time"),
        ([0.0, 1.0], [[0, 1, 0], [np.inf, 1, 0]], "output holds a non-finite value"),
    ],
)
def test_bad_times_and_values_are_input_errors(times, values, message, tmp_path):
    doc = Doc().channel(1, "translation", times, values)
    path = tmp_path / "a.gltf"
    assert read_error(doc, path) == f"{path}: animations[0].samplers[0]: {message}"


def test_a_zero_rotation_and_a_repeated_target_are_input_errors(tmp_path):
    doc = Doc().channel(2, "rotation", [0.0, 1.0], [[0, 0, 0, 0], quat_y(0)])
    path = tmp_path / "a.gltf"
    assert read_error(doc, path) == (
        f"{path}: animations[0].samplers[0]: output holds a zero rotation quaternion"
    )
    doc = Doc().channel(2, "rotation", [0.0, 1.0], [quat_y(0), quat_y(5)])
    doc.channel(2, "rotation", [0.0, 1.0], [quat_y(0), quat_y(5)])
    assert read_error(doc, path) == (
        f"{path}: animations[0].channels[1]: animates node 2's rotation a second time"
    )


def test_a_usd_animation_source_that_is_no_animation_is_an_input_error(conversions, tmp_path):
    character, clip = conversions["lamp"]
    usda = tmp_path / "out.usda"
    write_clip(usda, character, clip, output="usda")
    text = usda.read_text()
    usda.write_text(re.sub(r"(rel skel:animationSource = <)[^>]*>", r"\1/lamp/Nope>", text))
    with pytest.raises(InputError) as err:
        read_animation(usda)
    assert str(err.value) == (
        f"{usda}: Skeleton /lamp/Skeleton's skel:animationSource /lamp/Nope is not a SkelAnimation"
    )
