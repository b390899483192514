"""``render`` on every rig: each fixture character and each real third-party rig of
``../shared/characters``, converted and written in every output format, renders to a
picture that holds the character; the GLB and glTF (their own skin), the USD files
(UsdSkel's binding) and the BVH with ``--character`` (the rig's mesh moved by the BVH's
joints) draw the same skinned mesh.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURE_CHARACTERS, SHARED, SHARED_GLTF, SHARED_PRESENT, shared_or_skip
from PIL import Image
from test_gltf import clip_for

from sketchanim.cli.main import cli
from sketchanim.formats.registry import read_character, write_clip

SHARED_USD = sorted(SHARED.glob("characters/*.usd*")) if SHARED_PRESENT else []
SHARED_BVH = sorted(SHARED.glob("characters/*.bvh")) if SHARED_PRESENT else []
RIGS = FIXTURE_CHARACTERS + SHARED_GLTF + SHARED_USD + SHARED_BVH
BACKGROUND = np.array([245, 245, 242])
SIZE = (240, 180)
#: Every format convert writes; the first is the reference picture.
FORMATS = ("glb", "gltf", "usda", "usdc", "usdz", "bvh")


def render(animation: Path, out: Path, *extra: str | Path) -> np.ndarray:
    result = CliRunner().invoke(
        cli,
        [
            "render",
            str(animation),
            "-o",
            str(out),
            "--frames",
            "0.5",
            "--size",
            "240x180",
            "--view",
            "three-quarter",
            "-q",
            *(str(e) for e in extra),
        ],
    )
    assert result.exit_code == 0, result.output
    with Image.open(out) as image:
        return np.asarray(image.convert("RGB")).astype(np.int64)


def drawn(image: np.ndarray) -> np.ndarray:
    mask = np.abs(image - BACKGROUND).max(axis=-1) > 12
    mask[:22] = False  # the time label
    return mask


def test_every_shared_rig_is_rendered():
    if not SHARED_PRESENT:
        shared_or_skip()
    assert len(RIGS) >= len(FIXTURE_CHARACTERS) + 14


@pytest.mark.parametrize("rig", RIGS, ids=lambda p: p.name)
def test_every_format_of_every_rig_renders_the_same_character(rig, tmp_path):
    if rig not in FIXTURE_CHARACTERS:
        shared_or_skip()
    character = read_character(rig)
    clip = clip_for(character).clip
    has_mesh = bool(character.meshes().meshes)
    images = {}
    for fmt in FORMATS:
        path = tmp_path / f"anim.{fmt}"
        write_clip(path, character, clip, output=fmt)
        extra = ("-c", rig) if fmt == "bvh" and has_mesh else ()
        images[fmt] = render(path, tmp_path / f"{fmt}.png", *extra)
    reference = images["glb"]
    mask = drawn(reference)
    assert reference.shape == (SIZE[1], SIZE[0], 3)
    assert mask.sum() > 300, "the character is drawn"
    # framed on the whole motion: nothing runs off the picture
    assert not mask[:, :1].any() and not mask[:, -1:].any() and not mask[-1:].any()
    for fmt in FORMATS[1:]:
        differ = np.abs(images[fmt] - reference).max(axis=-1) > 24
        assert differ.sum() <= max(0.02 * mask.sum(), 10), fmt


@pytest.mark.parametrize("suffix", ["gif", "mp4"])
@pytest.mark.parametrize("rig", ["CesiumMan.usdz", "cmu_walk_cgspeed.bvh"])
def test_shared_rigs_render_to_movies(rig, suffix, tmp_path):
    import imageio.v3 as iio
    import imageio_ffmpeg

    path = shared_or_skip() / "characters" / rig
    character = read_character(path)
    animation = tmp_path / f"anim{path.suffix}"
    write_clip(animation, character, clip_for(character).clip, output=path.suffix[1:])
    out = tmp_path / f"movie.{suffix}"
    result = CliRunner().invoke(
        cli, ["render", str(animation), "-o", str(out), "--size", "160x120", "--frames", "7",
              "--view", "side", "-q"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    if suffix == "gif":
        frames = iio.imread(out, index=None)
        assert frames.shape[:3] == (7, 120, 160)
        assert drawn(frames[3].astype(np.int64)[..., :3]).sum() > 100
    else:
        probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(out), "-map", "0:v",
                                "-f", "null", "-"], capture_output=True, text=True)  # fmt: skip
        assert "160x120" in probe.stderr
        assert re.findall(r"frame=\s*(\d+)", probe.stderr)[-1] == "7"
