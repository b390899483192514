"""``sketchanim render``, ``convert --preview`` and ``inspect --render``: the pictures show
the character where its joints project, the drawing where its canvas pixels are, the same
bytes every time, and every output file format."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES
from PIL import Image

from sketchanim.cli.main import cli
from sketchanim.engine.overlay import KEY_COLOR, PEN_COLOR
from sketchanim.engine.scene import Motion, image_camera, motion_view, posed_worlds
from sketchanim.engine.view import framing_view
from sketchanim.formats.registry import read_animation, read_sketch

HUMANOID = FIXTURES / "characters" / "humanoid.glb"
LAMP = FIXTURES / "characters" / "lamp.glb"
KEYS = FIXTURES / "strokes" / "humanoid_keys.json"
HOPS = FIXTURES / "strokes" / "lamp_hops.json"
BACKGROUND = np.array([245, 245, 242])  # formats.renderer.BACKGROUND in 8-bit sRGB


def run(*args: str | Path, status: int = 0) -> str:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == status, result.output
    return result.output


@pytest.fixture(scope="module")
def converted(tmp_path_factory) -> dict[str, Path]:
    """One conversion of the humanoid's keys and of the lamp's hops, in several formats."""
    folder = tmp_path_factory.mktemp("converted")
    out = {}
    for suffix in ("glb", "usda", "bvh"):
        out[suffix] = folder / f"keys.{suffix}"
        run("convert", KEYS, "-c", HUMANOID, "-o", out[suffix], "-q")
    out["hops"] = folder / "hops.glb"
    run("convert", HOPS, "-c", LAMP, "-o", out["hops"], "-q")
    return out


def pixels(path: Path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB")).astype(np.int64)


def drawn(image: np.ndarray, *, label_rows: int = 40) -> np.ndarray:
    """Pixels that are not background, the time label's band left out."""
    mask = np.abs(image - BACKGROUND).max(axis=-1) > 12
    mask[:label_rows] = False
    return mask


def near(image: np.ndarray, pixel: np.ndarray, color, radius: int = 2, tol: int = 40) -> bool:
    """Whether a pixel within ``radius`` of ``pixel`` has the 8-bit sRGB ``color``."""
    x, y = (int(round(v)) for v in pixel)
    patch = image[max(y - radius, 0) : y + radius + 1, max(x - radius, 0) : x + radius + 1]
    target = np.array(color) * 255
    return bool(np.any(np.abs(patch - target).max(axis=-1) <= tol))


def joints_at(path: Path, time: float) -> tuple[Motion, np.ndarray]:
    character, clip = read_animation(path)
    motion = Motion(character.skeleton, clip, character.skeleton, character.meshes())
    return motion, posed_worlds(character.skeleton, clip, np.array([time]))[0, :, :3, 3]


# where things land ----------------------------------------------------------------------------


def test_the_character_is_drawn_where_its_joints_project(converted, tmp_path):
    out = tmp_path / "front.png"
    run("render", converted["glb"], "-o", out, "--frames", "1.2", "--view", "front", "-q")
    image = pixels(out)
    assert image.shape == (480, 640, 3)
    motion, joints = joints_at(converted["glb"], 1.2)
    clip_times = motion.clip.times
    camera = image_camera(motion_view(motion, "front", clip_times, 640, 480), 640, 480)
    projected = camera.project(joints)
    low, high = projected.min(axis=0), projected.max(axis=0)
    margin = 0.08 * (high - low).max()  # the mesh is thicker than its bones
    mask = drawn(image)
    ys, xs = np.nonzero(mask)
    inside = (xs >= low[0] - margin) & (xs <= high[0] + margin)
    inside &= (ys >= low[1] - margin) & (ys <= high[1] + margin)
    assert mask.sum() > 5000
    assert inside.mean() > 0.995
    # the body's middle joints are covered by the mesh
    names = motion.skeleton.names
    for name in ("mixamorig:Hips", "mixamorig:Spine1", "mixamorig:Neck"):
        x, y = projected[names.index(name)].round().astype(int)
        assert mask[y, x], name


def test_a_travelling_motion_stays_in_frame(converted, tmp_path):
    out = tmp_path / "sheet.png"
    run("render", converted["hops"], "-o", out, "--sheet", "3x2", "--size", "200x150", "-q")
    sheet = pixels(out)
    gap = (sheet.shape[1] - 3 * 200) // 4
    for row in range(2):
        for col in range(3):
            y0, x0 = gap + row * (150 + gap), gap + col * (200 + gap)
            cell = drawn(sheet[y0 : y0 + 150, x0 : x0 + 200], label_rows=22)
            assert cell.sum() > 50, (row, col)
            # nothing touches the cell's edges: the framing holds the whole motion
            assert not cell[:, :2].any() and not cell[:, -2:].any()
            assert not cell[-2:].any()


def test_the_overlay_draws_the_strokes_on_their_canvas_pixels(converted, tmp_path):
    out = tmp_path / "keys.png"
    run("render", converted["glb"], "-o", out, "--strokes", KEYS, "--frames", "0.6", "-q")
    image = pixels(out)
    sketch = read_sketch(KEYS)
    # the 1000x1000 canvas fits the 640x480 image at 0.48, centred
    scale, offset = 0.48, np.array([80.0, 0.0])
    keyed = [s for s in sketch.strokes if s.key_time == 0.6]
    assert len(keyed) == 3
    hits = [near(image, offset + p * scale, KEY_COLOR) for s in keyed for p in s.points]
    assert np.mean(hits) > 0.85
    # strokes of other key times are faint: no full key colour on them
    other = [s for s in sketch.strokes if s.key_time == 2.0]
    strong = [
        near(image, offset + p * scale, KEY_COLOR, radius=0, tol=25)
        for s in other
        for p in s.points[5:-5]
    ]
    assert np.mean(strong) < 0.25  # (where they cross a bold stroke they look bold)


def test_the_overlay_camera_is_the_views_camera(converted, tmp_path):
    """With --strokes the mesh is drawn through the stroke view exactly: the joints the
    strokes drove sit on the key strokes at the key time."""
    out = tmp_path / "exact.png"
    run(
        "render",
        converted["glb"],
        "-o",
        out,
        "--strokes",
        KEYS,
        "--frames",
        "1.2",
        "--size",
        "1000x1000",
        "-q",
    )
    motion, joints = joints_at(converted["glb"], 1.2)
    view = framing_view("front", motion.skeleton.rest_positions(), 1000, 1000)
    camera = image_camera(view, 1000, 1000)
    assert camera.scale == 1.0
    foot = joints[motion.skeleton.names.index("mixamorig:LeftFoot")]
    pixel = camera.project(foot)
    image = pixels(out)
    assert drawn(image)[int(pixel[1]), int(pixel[0])]


def test_a_space_time_curve_shows_the_pen_at_the_frame_time(converted, tmp_path):
    out = tmp_path / "pen.png"
    run("render", converted["hops"], "-o", out, "--strokes", HOPS, "--frames", "1.0", "-q")
    image = pixels(out)
    stroke = read_sketch(HOPS).strokes[0]
    pen = np.array(
        [np.interp(1.0 + stroke.times[0], stroke.times, stroke.points[:, k]) for k in range(2)]
    )
    assert near(image, np.array([80.0, 0.0]) + pen * 0.48, PEN_COLOR, radius=3)


# formats and determinism ----------------------------------------------------------------------


def test_two_renders_are_byte_identical(converted, tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for out in (a, b):
        run("render", converted["hops"], "-o", out, "--sheet", "2x2", "--strokes", HOPS, "-q")
    assert a.read_bytes() == b.read_bytes()


def test_frames_keys_renders_the_key_times(converted, tmp_path):
    folder = tmp_path / "keys"
    text = run(
        "render",
        converted["glb"],
        "-o",
        f"{folder}/",
        "--frames",
        "keys",
        "--strokes",
        KEYS,
        "--size",
        "160x120",
    )
    assert "4 frames" in text and "0.000–2.000 s" in text
    names = sorted(p.name for p in folder.iterdir())
    assert names == [f"frame_{k:04d}.png" for k in range(4)]
    for k, time in enumerate((0.0, 0.6, 1.2, 2.0)):
        single = tmp_path / f"at{k}.png"
        run(
            "render",
            converted["glb"],
            "-o",
            single,
            "--frames",
            str(time),
            "--strokes",
            KEYS,
            "--size",
            "160x120",
            "-q",
        )
        # the label says "k+1/4" on one and "1/1" on the other: compare below it
        assert np.array_equal(pixels(single)[30:], pixels(folder / names[k])[30:])


def test_gif_and_mp4_have_the_frames_and_size_asked_for(converted, tmp_path):
    import imageio.v3 as iio

    character, clip = read_animation(converted["hops"])
    gif = tmp_path / "hops.gif"
    run("render", converted["hops"], "-o", gif, "--size", "160x120", "-q")
    frames = iio.imread(gif, index=None)
    grid = int(np.floor(clip.duration * clip.fps + 1e-9)) + 1
    assert frames.shape[:3] == (grid, 120, 160)
    mp4 = tmp_path / "hops.mp4"
    run("render", converted["hops"], "-o", mp4, "--size", "160x120", "--fps", "12", "-q")
    probe = subprocess.run(
        [_ffmpeg(), "-i", str(mp4), "-map", "0:v", "-f", "null", "-"],
        capture_output=True,
        text=True,
        check=True,
    ).stderr
    assert "160x120" in probe
    counted = re.findall(r"frame=\s*(\d+)", probe)
    assert int(counted[-1]) == int(np.floor(clip.duration * 12)) + 1


def _ffmpeg() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def test_a_bvh_is_drawn_as_sticks(converted, tmp_path):
    out = tmp_path / "sticks.png"
    run("render", converted["bvh"], "-o", out, "--frames", "0.6", "-q")
    image = pixels(out)
    blue = (image[..., 2] > image[..., 0] + 60) & drawn(image)
    assert blue.sum() > 500
    skin = (image[..., 0] > image[..., 2] + 30) & drawn(image)
    assert skin.sum() == 0


def test_every_format_of_one_conversion_renders_the_same_picture(converted, tmp_path):
    """GLB (its own skin), USDA (UsdSkel's binding) and BVH with --character (the mesh of
    the character it was made for, joints matched by their sanitised names) give the same
    skinned mesh: the pictures agree but for a few edge pixels."""
    images = {}
    for name in ("glb", "usda", "bvh"):
        out = tmp_path / f"{name}.png"
        extra = ["-c", HUMANOID] if name == "bvh" else []
        run(
            "render",
            converted[name],
            "-o",
            out,
            "--frames",
            "1.2",
            "--view",
            "three-quarter",
            *extra,
            "-q",
        )
        images[name] = pixels(out)
    skin = drawn(images["glb"])
    assert skin.sum() > 5000
    for name in ("usda", "bvh"):
        differ = np.abs(images[name] - images["glb"]).max(axis=-1) > 24
        assert differ.sum() < 0.01 * skin.sum(), name


def test_a_character_without_animation_renders_its_rest_pose(tmp_path):
    out = tmp_path / "rest.png"
    text = run("render", HUMANOID, "-o", out, "--skeleton")
    assert "1 frame" in text and "t = 0.000 s" in text
    assert drawn(pixels(out)).sum() > 5000


# convert --preview and inspect --render -------------------------------------------------------


def test_convert_preview_renders_the_conversion_with_its_strokes(tmp_path):
    out, preview = tmp_path / "hops.glb", tmp_path / "hops.png"
    text = run("convert", HOPS, "-c", LAMP, "-o", out, "--preview", preview)
    assert out.exists() and f"rendered {preview}: 12 frames" in text
    with Image.open(preview) as image:
        assert image.size[0] > 4 * 320 and image.size[1] > 3 * 240
    same = tmp_path / "same.png"
    run("render", out, "-o", same, "--sheet", "4x3", "--size", "320x240", "--strokes", HOPS, "-q")
    # the same picture but for the float32 rounding of the written file
    a, b = pixels(same), pixels(preview)
    assert a.shape == b.shape
    assert (np.abs(a - b).max(axis=-1) > 24).mean() < 1e-3


def test_inspect_render_draws_a_tracing_sheet_on_the_canvas(tmp_path):
    out = tmp_path / "trace.png"
    text = run("inspect", HUMANOID, "--render", out, "--json")
    description = json.loads(text[text.index("{") :])
    image = pixels(out)
    assert image.shape == (1000, 1000, 3)
    pixel_of = {j["name"]: j["pixel"] for j in description["joints"]}
    ends = {c[k] for c in description["chains"] for k in ("from", "to")}
    for name in ends:
        assert near(image, np.array(pixel_of[name]), KEY_COLOR, radius=2), name


# errors ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "status", "message"),
    [
        (["missing.glb", "-o", "{tmp}/x.png"], 3, "missing.glb"),
        (["{glb}", "-o", "{tmp}/x.png", "--frames", "keys"], 2, "--frames keys needs --strokes"),
        (["{glb}", "-o", "{tmp}/x.png", "--frames", "3"], 2, "a .png holds one frame"),
        (["{glb}", "-o", "{tmp}/x.png", "--sheet", "2x1", "--frames", "3"], 2, "holds 2"),
        (["{glb}", "-o", "{tmp}/x.webp"], 4, "cannot tell the render output"),
        (["{glb}", "-o", "{tmp}/no/such/x.png"], 4, "x.png"),
        (["{glb}", "-o", "{tmp}/x.mp4", "--size", "321x240"], 4, "even width and height"),
        (["{glb}", "-o", "{tmp}/x.png", "--view", "below"], 2, "unknown view 'below'"),
        (["{glb}", "-o", "{tmp}/x.png", "--size", "10x10"], 2, "16 to 8192"),
        (["{glb}", "-o", "{tmp}/x.png", "--frames", "0,nan"], 2, "finite"),
        (["{glb}", "-o", "{tmp}/x.png", "-c", LAMP], 3, "no joint of"),
    ],
)
def test_bad_render_requests(converted, tmp_path, args, status, message):
    filled = [str(a).format(tmp=tmp_path, glb=converted["glb"]) for a in args]
    result = CliRunner().invoke(cli, ["render", *filled])
    assert result.exit_code == status, result.output
    assert message in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize(
    "command",
    [
        ["render", "{glb}", "-o", "{tmp}/x.png"],
        ["convert", str(HOPS), "-c", str(LAMP), "-o", "{tmp}/x.glb", "--preview", "{tmp}/x.png"],
        ["inspect", str(HUMANOID), "--render", "{tmp}/x.png"],
    ],
    ids=["render", "convert --preview", "inspect --render"],
)
def test_without_the_render_extra_the_commands_exit_2_naming_it(converted, tmp_path, command):
    """VTK missing (as it is after a plain ``pip install sketchanim``): one line naming the
    extra, before any work — no conversion is written either."""
    argv = [a.format(glb=converted["glb"], tmp=tmp_path) for a in command]
    code = (
        "import sys, importlib.util\n"
        "real = importlib.util.find_spec\n"
        "importlib.util.find_spec = lambda name, *a: None if name == 'vtkmodules' "
        "else real(name, *a)\n"
        "from sketchanim.cli.main import main\n"
        f"sys.argv = ['sketchanim', *{argv!r}]\n"
        "main()\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [
        "sketchanim: error: rendering needs the optional packages of the 'render' extra: "
        "pip install 'sketchanim[render]'"
    ]
    assert list(tmp_path.iterdir()) == []
