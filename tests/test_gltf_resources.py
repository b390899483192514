"""A glTF's buffer and image URIs are untrusted: only data: URIs and regular files inside the
asset's own folder are read, bounded in size; anything else is exit 3 naming the URI, and no
byte of a file outside the folder ever reaches an output."""

from __future__ import annotations

import json
import os

import pytest
from click.testing import CliRunner
from conftest import FIXTURES
from gltf_eval import glb_chunks

from sketchanim.cli.main import cli
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import Limits
from sketchanim.formats.gltf import read_character_gltf

WORM = FIXTURES / "characters" / "worm.glb"
STROKES = FIXTURES / "strokes" / "worm_stretch.json"
CANARY = b"CANARY-7f3a-do-not-copy"


def glb_parts(path):
    """The JSON document and BIN chunk of a GLB file."""
    return glb_chunks(path.read_bytes())


@pytest.fixture
def rig(tmp_path):
    """worm.glb as a .gltf with its buffer in ``worm.bin`` beside it, in ``tmp/rig/``, and a
    canary file outside that folder (``tmp/secret.bin``) of the buffer's size."""
    document, blob = glb_parts(WORM)
    folder = tmp_path / "rig"
    folder.mkdir()
    (folder / "worm.bin").write_bytes(blob)
    document["buffers"] = [{"uri": "worm.bin", "byteLength": len(blob)}]
    (tmp_path / "secret.bin").write_bytes(CANARY * (len(blob) // len(CANARY) + 1))
    return folder, document, blob


def save(folder, document, name="worm.gltf"):
    path = folder / name
    path.write_text(json.dumps(document))
    return path


def convert(character, out):
    return CliRunner().invoke(
        cli, ["convert", str(STROKES), "-c", str(character), "-o", str(out)], catch_exceptions=False
    )


def test_a_buffer_beside_the_asset_is_read_and_embedded(rig, tmp_path):
    folder, document, _ = rig
    for uri in ("worm.bin", "./worm.bin", "sub/../worm.bin", "w%6Frm.bin"):
        document["buffers"][0]["uri"] = uri
        out = tmp_path / "out.glb"
        result = convert(save(folder, document), out)
        assert result.exit_code == 0, result.output
        written, _ = glb_parts(out)
        assert [b.get("uri") for b in written["buffers"]] == [None]
    (folder / "data").mkdir()
    os.replace(folder / "worm.bin", folder / "data" / "worm.bin")
    document["buffers"][0]["uri"] = "data/worm.bin"
    assert convert(save(folder, document), tmp_path / "out.glb").exit_code == 0
    # A symlink that stays inside the folder is fine.
    os.symlink("data/worm.bin", folder / "link.bin")
    document["buffers"][0]["uri"] = "link.bin"
    assert convert(save(folder, document), tmp_path / "out.glb").exit_code == 0


@pytest.mark.parametrize(
    "make_uri, message",
    [
        (lambda tmp: str(tmp / "secret.bin"), "is an absolute path"),
        (lambda tmp: "../secret.bin", "points outside the asset's folder"),
        (lambda tmp: "%2e%2e/secret.bin", "points outside the asset's folder"),
        (lambda tmp: "sub/../../secret.bin", "points outside the asset's folder"),
        (lambda tmp: "/proc/self/cmdline", "is an absolute path"),
        (lambda tmp: "/dev/zero", "is an absolute path"),
        (lambda tmp: (tmp / "secret.bin").as_uri(), "uses the 'file:' scheme"),
        (lambda tmp: "http://127.0.0.1:9/worm.bin", "uses the 'http:' scheme"),
        (lambda tmp: "missing.bin", "no such file"),
    ],
    ids=[
        "absolute",
        "dotdot",
        "encoded-dotdot",
        "inner-dotdot",
        "proc",
        "dev-zero",
        "file",
        "http",
        "missing",
    ],
)
def test_uris_that_leave_the_folder_are_refused(rig, tmp_path, make_uri, message):
    folder, document, _ = rig
    uri = make_uri(tmp_path)
    document["buffers"][0]["uri"] = uri
    character = save(folder, document)
    out = tmp_path / "out.glb"
    result = convert(character, out)
    assert result.exit_code == 3, result.output
    assert result.output.strip().startswith(f"sketchanim: error: {character}: buffers[0]: URI ")
    assert repr(uri) in result.output and message in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("kind", ["symlink-out", "symlink-device", "fifo", "folder"])
def test_files_inside_the_folder_that_are_not_its_own_regular_files_are_refused(
    rig, tmp_path, kind
):
    folder, document, _ = rig
    planted = folder / "planted.bin"
    if kind == "symlink-out":
        os.symlink(tmp_path / "secret.bin", planted)
        message = "points outside the asset's folder"
    elif kind == "symlink-device":
        os.symlink("/dev/zero", planted)
        message = "points outside the asset's folder"
    elif kind == "fifo":
        os.mkfifo(planted)
        message = "is not a regular file"
    else:
        planted.mkdir()
        message = "is not a regular file"
    document["buffers"][0]["uri"] = "planted.bin"
    out = tmp_path / "out.glb"
    result = convert(save(folder, document), out)
    assert result.exit_code == 3, result.output
    assert "buffers[0]: URI 'planted.bin'" in result.output and message in result.output
    assert not out.exists()


def test_image_uris_follow_the_same_rules_and_no_canary_byte_reaches_an_output(rig, tmp_path):
    folder, document, _ = rig
    document["images"] = [{"uri": "../secret.bin", "mimeType": "image/png"}]
    document["textures"] = [{"source": 0}]
    out = tmp_path / "out.glb"
    result = convert(save(folder, document), out)
    assert result.exit_code == 3
    assert "images[0]: URI '../secret.bin' points outside the asset's folder" in result.output
    assert not out.exists()
    # An image inside the folder is embedded as a buffer view, its bytes unchanged.
    png = b"\x89PNG\r\n\x1a\n" + b"\x00" * 64
    (folder / "skin.png").write_bytes(png)
    document["images"] = [{"uri": "skin.png"}]
    result = convert(save(folder, document), out)
    assert result.exit_code == 0, result.output
    written, blob = glb_parts(out)
    (image,) = written["images"]
    assert "uri" not in image and image["mimeType"] == "image/png"
    view = written["bufferViews"][image["bufferView"]]
    assert blob[view["byteOffset"] : view["byteOffset"] + view["byteLength"]] == png
    assert CANARY not in out.read_bytes()


def test_resources_are_bounded_in_size(rig):
    folder, document, blob = rig
    limits = Limits(max_file_bytes=len(blob) - 1)
    refusal = f"asks for {len(blob)} bytes; the limit is {len(blob) - 1}, set by --max-file-size"
    for declared, what in ((len(blob), "its byteLength"), (16, "its file 'worm.bin'")):
        document["buffers"][0]["byteLength"] = declared  # 16: a small declared length, a large file
        path = save(folder, document)
        with pytest.raises(InputError) as err:
            read_character_gltf(path, limits=limits)
        assert str(err.value) == f"{path}: buffers[0]: {what} {refusal}"


def test_a_buffer_shorter_than_it_declares_is_an_input_error(rig, tmp_path):
    folder, document, blob = rig
    document["buffers"][0]["byteLength"] = len(blob) + 100
    result = convert(save(folder, document), tmp_path / "out.glb")
    assert result.exit_code == 3
    assert f"buffers[0]: holds {len(blob)} bytes, fewer than its byteLength {len(blob) + 100}" in (
        result.output
    )


def test_a_gltf_read_from_memory_cannot_name_files(rig):
    from sketchanim.engine.errors import InputError
    from sketchanim.formats.gltf import decode_character_gltf

    _, document, _ = rig
    with pytest.raises(InputError, match="names a file, but the asset was read from memory"):
        decode_character_gltf(json.dumps(document).encode())


def test_the_character_knows_the_files_it_was_read_from(rig):
    from sketchanim.formats.gltf import read_character_gltf

    folder, document, _ = rig
    character = read_character_gltf(save(folder, document))
    assert character.source.document.files == [str((folder / "worm.bin").resolve())]


def test_an_output_naming_the_characters_external_buffer_is_refused(rig, tmp_path):
    folder, document, blob = rig
    character = save(folder, document)
    result = CliRunner().invoke(
        cli,
        [
            "convert",
            str(STROKES),
            "-c",
            str(character),
            "-o",
            str(folder / "worm.bin"),
            "--format",
            "glb",
        ],
    )
    assert result.exit_code == 2
    assert "which the character was read from; sketchanim never overwrites its inputs" in (
        result.output
    )
    assert (folder / "worm.bin").read_bytes() == blob
