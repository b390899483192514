"""Hostile glTF/GLB input (issue 10): every malformed character or animation is one line
on stderr naming the file and the element, exit status 3, no traceback, no output left
behind and no warning printed; a 1000-joint chain reads, converts and reads back; no NaN,
infinity or float32 overflow reaches a glTF output.

Each case breaks one thing of a bundled fixture (or of a file sketchanim wrote from it)
under ``tmp_path`` and runs the real command line. Warnings are errors in this module, so
a numpy warning on the way is a failure too.
"""

from __future__ import annotations

import base64
import copy
import json
import os
import struct
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES, ROOT
from gltf_eval import glb_chunks
from test_read_animation import Doc, quat_y

from sketchanim.cli.main import cli
from sketchanim.engine.clip import Clip
from sketchanim.engine.comparison import joint_world_positions
from sketchanim.engine.errors import InputError, OutputError
from sketchanim.engine.limits import Limits
from sketchanim.formats.gltf import (
    check_float32,
    encode_clip_gltf,
    pack_gltf,
    read_character_gltf,
)
from sketchanim.formats.gltf_animation import animation_clip_gltf
from sketchanim.formats.gltf_document import MAX_JSON_DEPTH

pytestmark = pytest.mark.filterwarnings("error")

HUMANOID = FIXTURES / "characters" / "humanoid.glb"
STROKES = FIXTURES / "strokes" / "humanoid_keys.json"
BAD = ROOT / "tests" / "data" / "bad"
DATA_URI = "data:application/octet-stream;base64,"


# building and running ----------------------------------------------------------------------


def pack_glb(document: dict, blob: bytes) -> bytes:
    """A GLB of ``document`` and ``blob``, lengths and padding as the spec says."""
    text = json.dumps(document).encode()
    return glb_of(text + b" " * (-len(text) % 4), blob)


def glb_of(json_chunk: bytes, blob: bytes) -> bytes:
    blob = blob + b"\x00" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(json_chunk), b"JSON") + json_chunk
    body += struct.pack("<I4s", len(blob), b"BIN\x00") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def as_gltf(document: dict, blob: bytes) -> bytes:
    """The ``.gltf`` form: the buffer as a base64 data URI."""
    document = copy.deepcopy(document)
    document["buffers"][0]["uri"] = DATA_URI + base64.b64encode(blob).decode()
    return json.dumps(document).encode()


def humanoid() -> tuple[dict, bytearray]:
    document, blob = glb_chunks(HUMANOID.read_bytes())
    return document, bytearray(blob)


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def assert_refused(result, tmp_path, line: str) -> None:
    """Exit status 3, exactly ``sketchanim: error: <line>`` and nothing else, no traceback,
    and no output or temporary file in ``tmp_path``."""
    assert result.exit_code == 3, result.output
    assert result.output.splitlines() == [f"sketchanim: error: {line}"]
    assert "Traceback" not in result.output
    left = [p.name for p in tmp_path.iterdir() if p.stem == "out" or ".part" in p.name]
    assert left == []


def convert(tmp_path, rig, out: str = "out.glb"):
    return run("convert", STROKES, "-c", rig, "-o", tmp_path / out)


def float_at(blob: bytearray, document: dict, accessor: int, element: int, value: float) -> None:
    """Overwrite the first component of ``element`` of a float ``accessor`` in ``blob``."""
    a = document["accessors"][accessor]
    view = document["bufferViews"][a["bufferView"]]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a["type"]]
    offset = view.get("byteOffset", 0) + a.get("byteOffset", 0) + 4 * width * element
    struct.pack_into("<f", blob, offset, value)


# the character reader ----------------------------------------------------------------------


def _set(path, value):
    """A mutation setting ``document[path…] = value``."""

    def mutate(document, blob):
        holder = document
        for key in path[:-1]:
            holder = holder[key]
        holder[path[-1]] = value

    return mutate


def _matrix_joint(matrix):
    def mutate(document, blob):
        node = document["nodes"][3]
        for key in ("translation", "rotation", "scale"):
            node.pop(key, None)
        node["matrix"] = matrix

    return mutate


def _cycle(document, blob):
    document["nodes"][5]["children"] = [0]


def _two_parents(document, blob):
    document["nodes"][4]["children"].append(7)


def _self_child(document, blob):
    document["nodes"][3]["children"].append(3)


def _duplicate_joint(document, blob):
    document["skins"][0]["joints"][4] = 3


def _folded_zero_scale(document, blob):
    """An armature node with a zero scale above the root joint."""
    document["nodes"].append({"name": "Armature", "children": [0], "scale": [0.0, 0.0, 0.0]})
    document["scenes"][0]["nodes"] = [len(document["nodes"]) - 1, 27]


def _nan_at(accessor, element):
    def mutate(document, blob):
        float_at(blob, document, accessor, element, float("nan"))

    return mutate


def _singular_ibm(document, blob):
    for k in range(3):  # the linear part of matrix 2, columns 0 to 2: zero
        for row in range(3):
            struct.pack_into("<f", blob, 83112 + 64 * 2 + 16 * k + 4 * row, 0.0)


def _compounding_scales(document, blob):
    for n in (1, 2, 3):  # each within the local bounds; together 1e21
        document["nodes"][n]["scale"] = [1e7, 1e7, 1e7]


AFFINE_ZERO = [0.0] * 12 + [0.0, 0.3, 0.0, 1.0]

CHARACTER_CASES = {
    "unknown componentType": (
        _set(("accessors", 0, "componentType"), 9999),
        "accessors[0]: componentType is 9999, not one of glTF's (5120, 5121, 5122, 5123, "
        "5125, 5126)",
    ),
    "unknown type": (
        _set(("accessors", 3, "type"), "VEC5"),
        "accessors[3]: type is 'VEC5', not one of glTF's (SCALAR, VEC2, VEC3, VEC4, MAT2, "
        "MAT3, MAT4)",
    ),
    "count past its buffer view": (
        _set(("accessors", 0, "count"), 1495),
        "accessors[0]: count 1495 × stride 12 from byteOffset 0 reaches byte 17940 of "
        "bufferViews[0], which holds 17928",
    ),
    "byteOffset past its buffer view": (
        _set(("accessors", 5, "byteOffset"), 4),
        "accessors[5]: count 27 × stride 64 from byteOffset 4 reaches byte 1732 of "
        "bufferViews[5], which holds 1728",
    ),
    "negative count": (
        _set(("accessors", 4, "count"), -3),
        "accessors[4]: count is -3; a count cannot be negative",
    ),
    "count of the wrong type": (
        _set(("accessors", 4, "count"), "8688"),
        "accessors[4]: count is '8688', not an integer",
    ),
    "buffer view index out of range": (
        _set(("accessors", 1, "bufferView"), 6),
        "accessors[1]: bufferView is 6, which names nothing (there are 6)",
    ),
    "buffer view past its buffer": (
        _set(("bufferViews", 5, "byteLength"), 1732),
        "bufferViews[5]: byteOffset 83112 + byteLength 1732 reaches past the end of "
        "buffers[0] (84840 bytes)",
    ),
    "byteStride out of range": (
        _set(("bufferViews", 0, "byteStride"), 256),
        "bufferViews[0]: byteStride is 256; glTF allows 4 to 252",
    ),
    "a view-less accessor larger than the file size limit": (
        _set(("accessors", 1), {"componentType": 5126, "count": 10**12, "type": "VEC3"}),
        "accessors[1]: its zero-filled data (it has no bufferView) asks for 12000000000000 "
        "bytes; the limit is 2147483648, set by --max-file-size",
    ),
    "sparse values naming no buffer view": (
        _set(
            ("accessors", 0, "sparse"),
            {
                "count": 1,
                "indices": {"bufferView": 4, "componentType": 5123},
                "values": {"bufferView": 9},
            },
        ),
        "accessors[0].sparse.values: bufferView is 9, which names nothing (there are 6)",
    ),
    "an array of the wrong type": (
        _set(("accessors",), {"0": {}}),
        "accessors: is an object, not an array of objects",
    ),
    "primitives of the wrong type": (
        _set(("meshes", 0, "primitives"), 4),
        "meshes[0].primitives: is the number 4, not an array of objects",
    ),
    "an attribute naming no accessor": (
        _set(("meshes", 0, "primitives", 0, "attributes", "NORMAL"), 6),
        "meshes[0].primitives[0].attributes: NORMAL is 6, which names nothing (there are 6)",
    ),
    "a mesh index out of range": (
        _set(("nodes", 27, "mesh"), 1),
        "nodes[27]: mesh is 1, which names nothing (there are 1)",
    ),
    "a material index out of range": (
        _set(("meshes", 0, "primitives", 0, "material"), 3),
        "meshes[0].primitives[0]: material is 3, which names nothing (there are 1)",
    ),
    "a child index of the wrong type": (
        _set(("nodes", 0, "children", 1), "17"),
        "nodes[0]: children[1] is '17', which names nothing (there are 28)",
    ),
    "a name that is not a string": (
        _set(("nodes", 9, "name"), 9),
        "nodes[9]: name is the number 9, not a string",
    ),
    "a joint index out of range": (
        _set(("skins", 0, "joints", 4), 28),
        "skins[0]: joints[4] is 28, which names nothing (there are 28)",
    ),
    "joints that are no array": (
        _set(("skins", 0, "joints"), "0-26"),
        "skins[0]: joints must be a non-empty array of node indices",
    ),
    "a joint listed twice": (
        _duplicate_joint,
        "skins[0]: joints[4] is nodes[3], already joints[3]; a skin lists each joint once",
    ),
    "a joint cycle": (
        _cycle,
        "nodes[0]: is its own ancestor (nodes 0 → 1 → 2 → 3 → 4 → 5 → 0, each the parent of "
        "the next); glTF nodes form trees",
    ),
    "a node its own child": (_self_child, "nodes[3]: children[3] is the node itself"),
    "a node with two parents": (
        _two_parents,
        "nodes[4]: children[1] is nodes[7], which is a child and of nodes[3]; glTF nodes form "
        "trees",
    ),
    "a zero matrix on a joint": (
        _matrix_joint([0.0] * 16),
        "nodes[3]: matrix is not an affine transform (its last row is not 0 0 0 1)",
    ),
    "an affine matrix of zero linear part on a joint": (
        _matrix_joint(AFFINE_ZERO),
        "nodes[3]: matrix is singular; a joint must have an invertible rest transform",
    ),
    "a zero scale on a joint": (
        _set(("nodes", 3, "scale"), [1.0, 0.0, 1.0]),
        "nodes[3]: scale [1.0, 0.0, 1.0] is singular; a joint must have an invertible rest "
        "transform",
    ),
    "a zero scale above the joints": (
        _folded_zero_scale,
        "nodes[28]: scale [0.0, 0.0, 0.0] is singular; a node above the joint nodes[0] (folded "
        "into it) must have an invertible rest transform",
    ),
    "scales that compound beyond the range": (
        _compounding_scales,
        "nodes[2]: joint 'mixamorig:Spine1': its rest world transform scales it by 1e+14 to "
        "1e+14; sketchanim reads scales from 1e-12 to 1e+12 and distances up to 1e+09",
    ),
    "a joint's translation beyond the distances the USD reader reads": (
        _set(("nodes", 6, "translation"), [0.0, 4294967296.0, 0.0]),
        "nodes[6]: joint 'mixamorig:HeadTop_End': its rest transform moves it 4.29e+09 from "
        "its parent; sketchanim reads scales from 1e-12 to 1e+12 and distances up to 1e+09",
    ),
    "a translation beyond the magnitude sketchanim reads": (
        _set(("nodes", 6, "translation"), [0.0, 2e30, 0.0]),
        "nodes[6]: translation holds 2e+30, beyond the ±1e+30 sketchanim reads",
    ),
    "a zero rotation quaternion": (
        _set(("nodes", 2, "rotation"), [0.0, 0.0, 0.0, 0.0]),
        "nodes[2]: rotation is a zero quaternion",
    ),
    "a rotation of strings": (
        _set(("nodes", 2, "rotation"), ["0", "0", "0", "1"]),
        "nodes[2]: rotation must be an array of 4 numbers",
    ),
    "NaN in the positions": (
        _nan_at(0, 17),
        "accessors[0]: holds a non-finite number (NaN or infinity) in element 17 (it is "
        "meshes[0].primitives[0].attributes.POSITION)",
    ),
    "NaN in the normals": (
        _nan_at(1, 40),
        "accessors[1]: holds a non-finite number (NaN or infinity) in element 40 (it is "
        "meshes[0].primitives[0].attributes.NORMAL)",
    ),
    "NaN in the weights": (
        _nan_at(3, 2),
        "accessors[3]: holds a non-finite number (NaN or infinity) in element 2 (it is "
        "meshes[0].primitives[0].attributes.WEIGHTS_0)",
    ),
    "NaN in the inverse bind matrices": (
        _nan_at(5, 7),
        "accessors[5]: holds a non-finite number (NaN or infinity) in element 7 (it is "
        "skins[0].inverseBindMatrices)",
    ),
    "a singular inverse bind matrix": (
        _singular_ibm,
        "skins[0]: inverseBindMatrices[2] is singular (a zero scale or a flattened axis)",
    ),
    "too few inverse bind matrices": (
        _set(("accessors", 5, "count"), 26),
        "skins[0]: inverseBindMatrices (accessors[5]) holds 26 matrices for 27 joints",
    ),
    "extensionsUsed of the wrong type": (
        _set(("extensionsUsed",), "KHR_materials_unlit"),
        "extensionsUsed: must be an array of strings",
    ),
    "extensions that are no object": (
        _set(("nodes", 4, "extensions"), ["EXT_x"]),
        "nodes[4]: extensions must be an object",
    ),
}


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
@pytest.mark.parametrize("case", sorted(CHARACTER_CASES))
def test_a_malformed_character_is_one_located_line(case, suffix, tmp_path):
    mutate, message = CHARACTER_CASES[case]
    document, blob = humanoid()
    mutate(document, blob)
    rig = tmp_path / f"rig{suffix}"
    rig.write_bytes(pack_glb(document, blob) if suffix == ".glb" else as_gltf(document, blob))
    assert_refused(convert(tmp_path, rig), tmp_path, f"{rig}: {message}")


def test_a_malformed_character_is_refused_by_every_command(tmp_path):
    document, blob = humanoid()
    _cycle(document, blob)
    rig = tmp_path / "rig.glb"
    rig.write_bytes(pack_glb(document, blob))
    line = f"{rig}: {CHARACTER_CASES['a joint cycle'][1]}"
    assert_refused(convert(tmp_path, rig, "out.usda"), tmp_path, line)
    assert_refused(run("render", rig, "-o", tmp_path / "out.png"), tmp_path, line)
    assert_refused(run("diff", rig, HUMANOID), tmp_path, line)
    assert_refused(run("inspect", rig), tmp_path, line)


# the container and the JSON ----------------------------------------------------------------


def _glb_bytes(change):
    """The humanoid's GLB bytes, changed by ``change(bytearray)``."""
    data = bytearray(HUMANOID.read_bytes())
    change(data)
    return bytes(data)


def _total(value):
    return lambda data: struct.pack_into("<I", data, 8, value)


SIZE = HUMANOID.stat().st_size
JSON_LENGTH = struct.unpack_from("<I", HUMANOID.read_bytes(), 12)[0]

CONTAINER_CASES = {
    "a declared total length too small": (
        _glb_bytes(_total(40)),
        f"GLB header: declares 40 bytes, but the file holds {SIZE}",
    ),
    "a declared total length too small for a chunk": (
        _glb_bytes(_total(16)),
        f"GLB header: declares 16 bytes, too few for a JSON chunk (the file holds {SIZE})",
    ),
    "a declared total length too big": (
        _glb_bytes(_total(SIZE + 8)),
        f"GLB header: declares {SIZE + 8} bytes, but the file holds {SIZE}: a truncated GLB file",
    ),
    "a chunk past the end": (
        _glb_bytes(lambda data: struct.pack_into("<I", data, 20 + JSON_LENGTH, SIZE)),
        f"GLB chunk 1: ('BIN' chunk) declares {SIZE} bytes, but only {SIZE - JSON_LENGTH - 28} "
        "remain in the file: a truncated GLB file",
    ),
    "a first chunk that is not JSON": (
        _glb_bytes(lambda data: data.__setitem__(slice(16, 20), b"JSOX")),
        "GLB chunk 0: is 'JSOX' chunk; a GLB file starts with its JSON chunk",
    ),
    "a truncated header": (
        b"glTF\x02\x00",
        "is not a valid GLB file: truncated header (6 of 12 bytes)",
    ),
    "a NaN literal": (
        glb_of(b'{"asset": {"version": "2.0"}, "extras": NaN}', b""),
        "is not a valid glTF file: its JSON holds NaN, which JSON does not have",
    ),
    "a number beyond a double": (
        glb_of(b'{"asset": {"version": "2.0"}, "extras": 1e400}', b""),
        "is not a valid glTF file: its JSON number 1e400 is beyond a double",
    ),
    "a mantissa that takes an exponent beyond a double": (
        glb_of(b'{"asset": {"version": "2.0"}, "extras": [1, 123456789012e299]}', b""),
        "is not a valid glTF file: its JSON number 123456789012e299 is beyond a double",
    ),
    "a fraction whose integer part is not next to its point": (  # found by a fuzz
        glb_of(b'{"asset": {"version": "2.0"}, "extras": [4AA\xf6.5e383]}', b""),
        "is not a valid glTF file: its JSON number .5e383 is beyond a double",
    ),
    "an unterminated string of escaped quotes": (  # quadratic for a regex over strings
        glb_of(b'{"asset": {"version": "2.0"}, "extras": "' + b'\\"' * 200_000, b""),
        "is not a valid glTF file: Unterminated string starting at: line 1 column 41 (char 40)",
    ),
    "an integer of 400 digits": (
        glb_of(b'{"asset": {"version": "2.0"}, "extras": 1' + b"0" * 399 + b"}", b""),
        "is not a valid glTF file: its JSON holds a number of 400 digits, beyond a double",
    ),
    "JSON that is not an object": (
        glb_of(b"[1, 2]  ", b""),
        "is not a valid glTF file: its JSON is an array, not an object",
    ),
}


@pytest.mark.parametrize("case", sorted(CONTAINER_CASES))
def test_a_malformed_container_is_one_located_line(case, tmp_path):
    data, message = CONTAINER_CASES[case]
    rig = tmp_path / "rig.glb"
    rig.write_bytes(data)
    assert_refused(convert(tmp_path, rig), tmp_path, f"{rig}: {message}")


def test_numbers_near_the_limits_of_a_double_are_read(tmp_path):
    document, blob = humanoid()
    document["extras"] = "NUMBERS"
    numbers = b'[1.7976931348623157e308, 0.00001e310, 1e-400, "1e400", 1234567e299, 7E+99]'
    rig = tmp_path / "rig.gltf"
    rig.write_bytes(as_gltf(document, blob).replace(b'"NUMBERS"', numbers))
    assert read_character_gltf(rig).skeleton.n_joints == 27


@pytest.mark.parametrize(
    "change, reason",
    [
        (lambda data: data[:8] + "!" + data[9:], "'!' at character 8 of its data is not base64"),
        (lambda data: data + "A", "its data is {n} characters, not a multiple of 4"),
        (lambda data: data[:8] + "=" + data[9:], "'=' at character 8 of its data is not base64"),
        (lambda data: data[:-4] + "A===", "its padding is misplaced"),
    ],
    ids=["character", "length", "padding inside", "padding too long"],
)
def test_a_malformed_base64_data_uri_is_refused(change, reason, tmp_path):
    document, blob = humanoid()
    text = json.loads(as_gltf(document, blob))
    data = change(text["buffers"][0]["uri"][len(DATA_URI) :])
    text["buffers"][0]["uri"] = DATA_URI + data
    rig = tmp_path / "rig.gltf"
    rig.write_text(json.dumps(text))
    message = f"has a malformed base64 data URI: {reason.format(n=len(data))}"
    assert_refused(convert(tmp_path, rig), tmp_path, f"{rig}: buffers[0]: {message}")


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_json_nested_a_hundred_thousand_deep_is_refused_before_parsing(suffix, tmp_path):
    document, blob = humanoid()
    document["extras"] = "DEEP"
    text = as_gltf(document, blob) if suffix == ".gltf" else json.dumps(document).encode()
    start = text.index(b'"DEEP"')
    text = text.replace(b'"DEEP"', b"[" * 100_000 + b"]" * 100_000)
    rig = tmp_path / f"rig{suffix}"
    rig.write_bytes(text if suffix == ".gltf" else glb_of(text + b" " * (-len(text) % 4), blob))
    byte = start + MAX_JSON_DEPTH - 1  # the document's own object is the first level
    assert_refused(
        convert(tmp_path, rig),
        tmp_path,
        f"{rig}: is not a valid glTF file: its JSON nests deeper than {MAX_JSON_DEPTH} levels "
        f"(at byte {byte})",
    )


# names, degenerate meshes, a long chain ----------------------------------------------------


def test_duplicate_joint_names_are_made_unique(tmp_path):
    document, blob = humanoid()
    names = [n["name"] for n in document["nodes"]]
    document["nodes"][2]["name"] = names[1]
    document["nodes"][3]["name"] = f"{names[1]}_node1"  # the name the first one would take
    rig = tmp_path / "rig.glb"
    rig.write_bytes(pack_glb(document, blob))
    skeleton = read_character_gltf(rig).skeleton
    assert skeleton.names[1:4] == (
        f"{names[1]}_node1_2",
        f"{names[1]}_node2",
        f"{names[1]}_node1",
    )
    assert len(set(skeleton.names)) == 27
    result = convert(tmp_path, rig)
    assert result.exit_code == 0, result.output


def test_a_mesh_flattened_by_its_node_is_carried_without_its_normals(tmp_path):
    """A static mesh under a zero-scale node (a hidden part) converts to USD and renders: its
    points collapse, its normals are dropped with a warning, no numpy warning is raised."""
    document, blob = humanoid()
    mesh = document["nodes"][27]
    document["nodes"][27] = {"name": "hidden", "mesh": 0, "scale": [0.0, 0.0, 0.0]}
    document["nodes"].append(mesh)  # the skinned mesh stays, under the same skin
    document["scenes"][0]["nodes"].append(28)
    rig = tmp_path / "rig.glb"
    rig.write_bytes(pack_glb(document, blob))
    meshes = read_character_gltf(rig).meshes()
    hidden = next(m for m in meshes.meshes if m.name == "humanoid")
    assert hidden.normals is None and hidden.joints is None
    assert np.array_equal(hidden.points, np.zeros_like(hidden.points))
    assert "mesh 'humanoid' primitive 0: its normals (its node's transform flattens it)" in (
        meshes.dropped
    )
    result = convert(tmp_path, rig, "out.usda")
    assert result.exit_code == 0, result.output


def chain_document(n_joints: int) -> dict:
    nodes = [
        {"name": f"J{i}", "translation": [0.0, 0.0 if i == 0 else 0.002, 0.0]}
        for i in range(n_joints)
    ]
    for i in range(n_joints - 1):
        nodes[i]["children"] = [i + 1]
    return {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": nodes,
        "skins": [{"joints": list(range(n_joints))}],
    }


def test_a_thousand_joint_chain_converts_and_reads_back(tmp_path, gltf_validator):
    rig = tmp_path / "chain.gltf"
    rig.write_text(json.dumps(chain_document(1000)))
    keys = [
        {
            "id": f"k{k}",
            "kind": "key",
            "body_line": {"from": "J0", "to": "J999"},
            "key_time": float(k),
            "points": [[500, 900, 0.0], [500 + 200 * k, 500, 0.1], [500, 100, 0.2]],
        }
        for k in range(2)
    ]
    strokes = tmp_path / "s.json"
    strokes.write_text(json.dumps({"format": "sketchanim.strokes", "version": 1, "strokes": keys}))
    out = tmp_path / "chain.glb"
    result = run("convert", strokes, "-c", rig, "-o", out)
    assert result.exit_code == 0, result.output
    assert gltf_validator.error_codes(out) == {}
    skeleton = read_character_gltf(out).skeleton
    assert skeleton.n_joints == 1000
    assert skeleton.parents.tolist() == list(range(-1, 999))
    result = run("diff", out, out)
    assert result.exit_code == 0, result.output
    assert result.output.startswith("equal within 1e-4 of the height")


# limits -----------------------------------------------------------------------------------


def test_limits_are_checked_before_anything_is_allocated(tmp_path):
    rig = tmp_path / "rig.glb"
    document, blob = humanoid()
    rig.write_bytes(pack_glb(document, blob))
    with pytest.raises(InputError) as err:
        read_character_gltf(rig, limits=Limits(max_joints=27))
    assert str(err.value) == (
        f"{rig}: nodes: the node array (every node can be a joint) asks for 28 joints; the "
        "limit is 27, set by --max-joints"
    )
    # the file itself is refused by its size before it is read (the buffer's byteLength is
    # checked against the same limit for a buffer in a file of its own)
    with pytest.raises(InputError) as err:
        read_character_gltf(rig, limits=Limits(max_file_bytes=len(blob) - 1))
    assert str(err.value) == (
        f"{rig}: the file asks for {rig.stat().st_size} bytes; the limit is "
        f"{len(blob) - 1}, set by --max-file-size"
    )
    assert read_character_gltf(rig, limits=Limits(max_joints=28)).skeleton.n_joints == 27


# the animation reader (diff, render) -------------------------------------------------------


@pytest.fixture(scope="module")
def animated(tmp_path_factory):
    """The humanoid with sketchanim's animation of humanoid_keys.json: (document, blob)."""
    out = tmp_path_factory.mktemp("animated") / "animated.glb"
    result = run("convert", STROKES, "-c", HUMANOID, "-o", out)
    assert result.exit_code == 0, result.output
    return glb_chunks(out.read_bytes())


def _sampler(document, k=0):
    return document["animations"][0]["samplers"][k]


def _nan_in_output(document, blob):
    float_at(blob, document, _sampler(document)["output"], 5, float("nan"))


def _nan_in_input(document, blob):
    float_at(blob, document, _sampler(document)["input"], 3, float("inf"))


def _decreasing_times(document, blob):
    float_at(blob, document, _sampler(document)["input"], 3, -1.0)


def _short_output(document, blob):
    document["accessors"][_sampler(document)["output"]]["count"] = 60


def _compounding_animated_scales(document, blob):
    """Scale channels on the hips and spine, each within float32, compounding to 1e36."""
    accessor = document["accessors"][_sampler(document)["input"]]
    times = accessor["count"]
    values = np.full((times, 3), 1e12, dtype="<f4").tobytes()
    offset = len(blob) + (-len(blob) % 4)
    blob.extend(b"\x00" * (offset - len(blob)) + values)
    document["buffers"][0]["byteLength"] = len(blob)
    document["bufferViews"].append({"buffer": 0, "byteOffset": offset, "byteLength": len(values)})
    document["accessors"].append(
        {
            "bufferView": len(document["bufferViews"]) - 1,
            "componentType": 5126,
            "count": times,
            "type": "VEC3",
        }
    )
    animation = document["animations"][0]
    for node in (0, 1, 2, 3):
        animation["samplers"].append(
            {"input": _sampler(document)["input"], "output": len(document["accessors"]) - 1}
        )
        animation["channels"].append(
            {"sampler": len(animation["samplers"]) - 1, "target": {"node": node, "path": "scale"}}
        )


ANIMATION_CASES = {
    "NaN in an output": (
        _nan_in_output,
        "animations[0].samplers[0]: output holds a non-finite value",
    ),
    "infinity in an input": (
        _nan_in_input,
        "animations[0].samplers[0]: input holds a non-finite time",
    ),
    "times that do not increase": (
        _decreasing_times,
        "animations[0].samplers[0]: input times do not increase strictly",
    ),
    "an output shorter than its input": (
        _short_output,
        "animations[0].samplers[0]: output holds 60 values for 61 input times",
    ),
    "a sampler index out of range": (
        lambda document, blob: document["animations"][0]["channels"][0].__setitem__("sampler", 999),
        "animations[0].channels[0]: its sampler is 999, which names nothing (there are {n})",
    ),
    "a target path that is no string": (
        lambda document, blob: document["animations"][0]["channels"][0]["target"].__setitem__(
            "path", ["rotation"]
        ),
        "animations[0].channels[0]: its target's path must be a string",
    ),
    "an output naming no accessor": (
        lambda document, blob: _sampler(document).__setitem__("output", -1),
        "animations[0].samplers[0]: its output is -1, which names nothing (there are {a})",
    ),
}


def _animated_file(animated, mutate, tmp_path):
    document, blob = copy.deepcopy(animated[0]), bytearray(animated[1])
    mutate(document, blob)
    path = tmp_path / "moving.glb"
    path.write_bytes(pack_glb(document, blob))
    n = len(document["animations"][0]["samplers"])
    return path, {"n": n, "a": len(document["accessors"])}


@pytest.mark.parametrize("case", sorted(ANIMATION_CASES))
def test_a_malformed_animation_is_refused_by_diff_and_render(case, animated, tmp_path):
    mutate, message = ANIMATION_CASES[case]
    path, counts = _animated_file(animated, mutate, tmp_path)
    line = f"{path}: {message.format(**counts)}"
    assert_refused(run("diff", path, HUMANOID), tmp_path, line)
    assert_refused(run("render", path, "-o", tmp_path / "out.png"), tmp_path, line)


def test_animated_scales_that_compound_beyond_the_range_are_refused(animated, tmp_path):
    path, _ = _animated_file(animated, _compounding_animated_scales, tmp_path)
    line = (
        f"{path}: animations[0]: carries joint 'mixamorig:Spine1' beyond ±1e+30 at t = 0 s "
        "(its scales and translations compound along the chain)"
    )
    assert_refused(run("diff", path, HUMANOID), tmp_path, line)


def test_an_animation_over_the_frame_limit_is_refused_before_its_clip(animated, tmp_path):
    path = tmp_path / "moving.glb"
    path.write_bytes(pack_glb(*animated))
    character = read_character_gltf(path)
    with pytest.raises(InputError) as err:
        animation_clip_gltf(character, limits=Limits(max_frames=60))
    assert str(err.value) == (
        "animations[0]: asks for 61 frames; the limit is 60, set by --max-frames"
    )
    assert animation_clip_gltf(character, limits=Limits(max_frames=61)).n_frames == 61


def test_a_cubic_spline_through_zero_is_no_warning(tmp_path):
    """Opposite rotation keys with zero tangents: the spline passes through the zero
    quaternion half way; that sample holds the key before it, and nothing warns."""
    q = quat_y(30)
    zero = np.zeros(4)
    doc = Doc().channel(1, "rotation", [0.0, 1.0], [zero, q, zero, zero, -q, zero], "CUBICSPLINE")
    path = doc.write(tmp_path / "a.gltf")
    character = read_character_gltf(path)
    clip = animation_clip_gltf(character)
    assert np.allclose(np.linalg.norm(clip.rotations, axis=2), 1.0)
    result = run("diff", path, path)
    assert result.exit_code == 0, result.output


def test_an_animated_zero_scale_above_the_joints_reads(tmp_path):
    """A hidden armature (its scale animated to zero on y, then on every axis) flattens the
    joints folded under it; the clip reproduces the flattened positions exactly."""
    scales = [[1.0, 1.0, 1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 0.0]]
    doc = Doc().channel(0, "scale", [0.0, 1.0, 2.0], scales)
    path = doc.write(tmp_path / "a.gltf")
    character = read_character_gltf(path)
    clip = animation_clip_gltf(character)
    positions = joint_world_positions(character.skeleton, clip, clip.times)
    assert np.allclose(positions[:, :, 1], [[1.0, 2.0], [0.0, 0.0], [0.0, 0.0]])
    assert np.allclose(positions[:, :, [0, 2]], 0.0)
    assert np.allclose(np.linalg.norm(clip.rotations, axis=2), 1.0)
    result = run("diff", path, path)
    assert result.exit_code == 0, result.output


# the writer's edge ------------------------------------------------------------------------


def test_no_non_finite_or_float32_overflowing_value_reaches_a_gltf_output(tmp_path):
    with pytest.raises(RuntimeError, match="holds a non-finite value; nothing was written"):
        check_float32(np.array([0.0, np.nan]), "the times")
    with pytest.raises(OutputError) as err:
        check_float32(np.array([1.0, -1e39]), "the translation of nodes[5]")
    assert str(err.value) == (
        "cannot write glTF: the translation of nodes[5] reaches 1e+39, beyond the float32 "
        "numbers glTF stores; nothing was written"
    )
    with pytest.raises(RuntimeError, match="non-finite number; nothing was written"):
        pack_gltf({"asset": {"version": "2.0"}, "extras": float("inf")}, b"", binary=True)
    character = read_character_gltf(HUMANOID)
    skeleton = character.skeleton
    far = np.tile(skeleton.translations, (2, 1, 1))
    far[1, 5, 1] = 1e39  # finite in float64, beyond float32
    clip = Clip(
        fps=1.0,
        times=np.array([0.0, 1.0]),
        rotations=np.tile(skeleton.rotations, (2, 1, 1)),
        translations=far,
        scales=np.tile(skeleton.scales, (2, 1, 1)),
        joint_names=skeleton.names,
    )
    with pytest.raises(OutputError, match=r"the translation of nodes\[5\] \('mixamorig:Head'\)"):
        encode_clip_gltf(character, clip, binary=True)


# regressions kept as files, and the real process --------------------------------------------

#: Each file under tests/data/bad/ named gltf_*: the command that reads it, the element and
#: message of its refusal. The first two were found by mutation fuzzing.
BAD_FILES = {
    "gltf_mesh_without_primitives.gltf": (
        "convert",
        "meshes[0]: primitives must be a non-empty array",
    ),
    "gltf_channel_path_array.gltf": (
        "diff",
        "animations[0].channels[0]: its target's path must be a string",
    ),
    "gltf_joint_cycle.gltf": (
        "convert",
        "nodes[1]: is its own ancestor (nodes 1 → 2 → 1, each the parent of the next); glTF "
        "nodes form trees",
    ),
    "gltf_total_length_small.glb": (
        "convert",
        "GLB header: declares 24 bytes, but the file holds 104",
    ),
}


def test_every_kept_bad_gltf_file_has_its_refusal():
    assert sorted(p.name for p in BAD.glob("gltf_*")) == sorted(BAD_FILES)


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_kept_bad_gltf_files_are_refused_by_the_console_script(name, tmp_path):
    """Run as a process, warnings fatal: exit 3, one line on stderr, nothing written."""
    command, message = BAD_FILES[name]
    path = BAD / name
    args = (
        ["convert", str(STROKES), "-c", str(path), "-o", str(tmp_path / "out.glb")]
        if command == "convert"
        else ["diff", str(path), str(path)]
    )
    env = {**os.environ, "PYTHONWARNINGS": "error"}
    env.pop("SKETCHANIM_DEBUG", None)
    proc = subprocess.run(
        [sys.executable, "-m", "sketchanim.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 3, proc.stderr
    (line,) = proc.stderr.splitlines()
    assert line == f"sketchanim: error: {path}: {message}"
    assert proc.stdout == "" and list(tmp_path.iterdir()) == []
