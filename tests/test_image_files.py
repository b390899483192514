"""formats/image_files.py, the writers of rendered frames: each output kind written from
synthetic frames (a red square moving over a gradient) and read back with imageio (GIF,
PNG) or imageio-ffmpeg (MP4); byte-identical rewrites; the errors with their messages; a
folder's stale frames and atomicity; nothing left behind when the frame source fails.
Every file lives under tmp_path."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import zlib

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from sketchanim.engine.errors import OutputError
from sketchanim.formats.image_files import (
    SHEET_GAP_GREY,
    frame_file_name,
    gif_delays_cs,
    render_output_kind,
    sheet_gap_px,
    write_render,
)

W, H = 64, 48
BACKGROUND = (30, 30, 40)


def square_frame(i: int, width: int = W, height: int = H) -> np.ndarray:
    """Frame ``i``: a flat background with a 12-px red square 4 px further right each
    frame and a blue bar whose height counts the frames (so frames differ everywhere a
    layout mistake would show)."""
    frame = np.empty((height, width, 3), np.uint8)
    frame[:] = BACKGROUND
    frame[10:22, 4 + 4 * i : 16 + 4 * i] = (220, 40, 40)
    frame[height - 4 - 2 * i : height - 2, width - 6 : width - 2] = (40, 60, 220)
    return frame


def gradient_frame(i: int, width: int = W, height: int = H) -> np.ndarray:
    """Like square_frame over a smooth gradient, which a codec or a palette must
    approximate."""
    y, x = np.mgrid[0:height, 0:width]
    frame = np.stack([x * 255 // width, y * 255 // height, np.full_like(x, 90)], -1)
    frame = frame.astype(np.uint8)
    frame[10:22, 4 + 4 * i : 16 + 4 * i] = (220, 40, 40)
    return frame


def frames(n: int, make=square_frame, **size):
    for i in range(n):
        yield make(i, **size)


def failing_frames(n_good: int, make=square_frame):
    yield from frames(n_good, make)
    raise RuntimeError("the renderer broke")


def listing(folder) -> list[str]:
    return sorted(os.listdir(folder))


def png_chunk_types(data: bytes) -> list[bytes]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    types, at = [], 8
    while at < len(data):
        length = int.from_bytes(data[at : at + 4], "big")
        chunk = data[at + 4 : at + 8]
        assert zlib.crc32(data[at + 4 : at + 8 + length]) == int.from_bytes(
            data[at + 8 + length : at + 12 + length], "big"
        )
        types.append(chunk)
        at += 12 + length
    return types


def gif_timing(path) -> tuple[list[int], int | None]:
    """The per-frame durations (ms) and the loop count Pillow reads from a GIF."""
    with Image.open(path) as image:
        durations = []
        for index in range(image.n_frames):
            image.seek(index)
            durations.append(image.info["duration"])
        return durations, image.info.get("loop")


def read_mp4(path):
    """An MP4's first video stream as ffmpeg reports it (codec, pixel format, size, fps)
    and its frames decoded to RGB. Reads through the ffmpeg binary of imageio-ffmpeg
    directly: imageio-ffmpeg's ``read_frames`` leaves its pipes for the garbage collector,
    a ResourceWarning that the suite turns into an error."""
    result = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path),
         "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        capture_output=True, check=True,
    )  # fmt: skip
    stream = re.search(
        r"Video: (\w+).*?, (yuv\w+).*?, (\d+)x(\d+).*?, ([\d.]+) fps", result.stderr.decode()
    )
    assert stream is not None, result.stderr.decode()
    codec, pix_fmt, width, height, fps = stream.groups()
    width, height = int(width), int(height)
    pixels = np.frombuffer(result.stdout, np.uint8).reshape(-1, height, width, 3)
    meta = {"codec": codec, "pix_fmt": pix_fmt, "size": (width, height), "fps": float(fps)}
    return meta, pixels


# --- which output a path names ---------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "sheet", "kind"),
    [
        ("out.png", None, "png"),
        ("OUT.PNG", None, "png"),
        ("out.png", (3, 2), "sheet"),
        ("out.gif", None, "gif"),
        ("out.mp4", None, "mp4"),
        ("frames/", None, "folder"),
        ("frames.png/", None, "folder"),
    ],
)
def test_the_suffix_or_a_trailing_slash_names_the_output_kind(tmp_path, name, sheet, kind):
    assert render_output_kind(f"{tmp_path}/{name}", sheet=sheet) == kind


def test_an_existing_folder_is_a_folder_without_a_slash(tmp_path):
    (tmp_path / "frames.gif").mkdir()
    assert render_output_kind(tmp_path / "frames.gif", sheet=None) == "folder"
    assert render_output_kind(str(tmp_path / "frames.gif"), sheet=None) == "folder"


def test_an_unknown_suffix_is_an_output_error_naming_the_file(tmp_path):
    path = tmp_path / "out.xyz"
    with pytest.raises(OutputError) as caught:
        render_output_kind(path, sheet=None)
    assert str(caught.value) == (
        f"{path}: cannot tell the render output from '.xyz'; "
        "use .png, .gif, .mp4 or a folder ending in /"
    )
    assert caught.value.exit_status == 4


def test_a_name_without_suffix_or_slash_says_so(tmp_path):
    path = tmp_path / "frames"
    with pytest.raises(OutputError) as caught:
        render_output_kind(str(path), sheet=None)
    assert str(caught.value) == (
        f"{path}: cannot tell the render output from a name without a suffix; "
        "use .png, .gif, .mp4 or a folder ending in /"
    )


@pytest.mark.parametrize("name", ["out.gif", "out.mp4", "frames/"])
def test_a_sheet_is_a_png_only(tmp_path, name):
    path = f"{tmp_path}/{name}"
    with pytest.raises(OutputError) as caught:
        render_output_kind(path, sheet=(2, 2))
    assert str(caught.value) == f"{path}: a contact sheet (--sheet) is written as .png only"


def test_a_sheet_needs_a_cell(tmp_path):
    with pytest.raises(OutputError, match="at least 1x1 cells; got 0x3$"):
        render_output_kind(tmp_path / "s.png", sheet=(0, 3))


# --- PNG -------------------------------------------------------------------------------


def test_a_png_holds_the_frame_exactly_with_no_metadata_and_the_same_bytes_twice(tmp_path):
    first, second = tmp_path / "a.png", tmp_path / "b.png"
    for path in (first, second):
        assert write_render(path, frames(1, gradient_frame), kind="png", fps=30, count=1) == []
    np.testing.assert_array_equal(iio.imread(first), gradient_frame(0))
    data = first.read_bytes()
    assert data == second.read_bytes()
    types = png_chunk_types(data)
    assert not {b"tEXt", b"tIME", b"iTXt", b"zTXt"} & set(types)
    assert (
        types[0] == b"IHDR" and types[-1] == b"IEND" and set(types) == {b"IHDR", b"IDAT", b"IEND"}
    )
    assert listing(tmp_path) == ["a.png", "b.png"]


def test_a_png_of_more_than_one_frame_is_an_output_error(tmp_path):
    path = tmp_path / "a.png"
    with pytest.raises(OutputError) as caught:
        write_render(path, frames(3), kind="png", fps=30, count=3)
    assert str(caught.value) == (
        f"{path}: a PNG holds one frame; got 3 (use --sheet COLSxROWS, .gif, .mp4 or a folder)"
    )
    assert listing(tmp_path) == []


# --- contact sheet ---------------------------------------------------------------------


def test_a_sheet_puts_frame_r_cols_plus_c_at_row_r_column_c(tmp_path):
    path = tmp_path / "sheet.png"
    cols, rows, n = 3, 2, 5
    write_render(path, frames(n), kind="sheet", fps=30, count=n, sheet=(cols, rows))
    picture = iio.imread(path)
    gap = sheet_gap_px(W, H)
    assert gap == 2
    assert picture.shape == (rows * H + (rows + 1) * gap, cols * W + (cols + 1) * gap, 3)
    covered = np.zeros(picture.shape[:2], bool)
    for r in range(rows):
        for c in range(cols):
            top, left = gap + r * (H + gap), gap + c * (W + gap)
            cell = picture[top : top + H, left : left + W]
            covered[top : top + H, left : left + W] = True
            k = r * cols + c
            if k < n:
                np.testing.assert_array_equal(cell, square_frame(k))
            else:  # the unused cell: the frames' background
                assert (cell == BACKGROUND).all()
    assert (picture[~covered] == SHEET_GAP_GREY).all()  # the gaps and border


def test_a_sheet_is_the_same_bytes_twice_and_takes_a_given_background(tmp_path):
    paths = [tmp_path / "a.png", tmp_path / "b.png"]
    for path in paths:
        write_render(path, frames(2), kind="sheet", fps=30, count=2, sheet=(3, 1))
    assert paths[0].read_bytes() == paths[1].read_bytes()
    write_render(
        tmp_path / "c.png", frames(2), kind="sheet", fps=30, count=2, sheet=(3, 1),
        background=(255, 255, 255),
    )  # fmt: skip
    picture = iio.imread(tmp_path / "c.png")
    left = 2 + 2 * (W + 2)
    assert (picture[2 : 2 + H, left : left + W] == 255).all()


def test_a_sheet_holds_at_most_cols_times_rows_frames(tmp_path):
    path = tmp_path / "sheet.png"
    with pytest.raises(OutputError) as caught:
        write_render(path, frames(7), kind="sheet", fps=30, count=7, sheet=(3, 2))
    assert str(caught.value) == f"{path}: a 3x2 contact sheet holds 6 frames; got 7"
    assert listing(tmp_path) == []


def test_sheet_labels_are_drawn_in_the_bottom_left_corner_of_their_cell_only(tmp_path):
    plain, labelled = tmp_path / "plain.png", tmp_path / "labelled.png"
    write_render(plain, frames(2), kind="sheet", fps=30, count=2, sheet=(2, 1))
    write_render(
        labelled, frames(2), kind="sheet", fps=30, count=2, sheet=(2, 1), labels=["", "0.03 s"]
    )
    changed = np.argwhere((iio.imread(plain) != iio.imread(labelled)).any(axis=2))
    assert len(changed) > 20
    left_of_cell_1 = 2 + W + 2
    assert changed[:, 1].min() >= left_of_cell_1  # the empty label drew nothing
    assert changed[:, 0].min() >= 2 + H // 2 and changed[:, 0].max() < 2 + H  # lower half
    assert changed[:, 1].max() < left_of_cell_1 + W * 3 // 4  # left part


@pytest.mark.parametrize(("size", "gap"), [((16, 12), 2), ((640, 480), 2), ((1920, 1080), 4)])
def test_the_sheet_gap_scales_with_the_frame(size, gap):
    assert sheet_gap_px(*size) == gap


# --- GIF -------------------------------------------------------------------------------


def test_a_gif_loops_forever_with_the_frames_and_their_timing(tmp_path):
    path = tmp_path / "a.gif"
    n = 7
    assert write_render(path, frames(n, gradient_frame), kind="gif", fps=30, count=n) == []
    assert iio.improps(path).shape == (n, H, W, 3)
    pixels = iio.imread(path, index=None)
    for k in range(n):
        error = np.abs(pixels[k].astype(int) - gradient_frame(k)).mean()
        assert error < 3, (k, error)
        # The square's flat colour survives the palette exactly.
        assert (pixels[k][12:20, 6 + 4 * k : 14 + 4 * k] == (220, 40, 40)).all()
    durations, loop = gif_timing(path)
    assert durations == [30, 40, 30, 30, 40, 30, 30]
    assert abs(sum(durations) - 1000 * n / 30) <= 10
    assert loop == 0


def test_a_gif_is_the_same_bytes_twice(tmp_path):
    paths = [tmp_path / "a.gif", tmp_path / "b.gif"]
    for path in paths:
        write_render(path, frames(5, gradient_frame), kind="gif", fps=24, count=5)
    assert paths[0].read_bytes() == paths[1].read_bytes()


@pytest.mark.parametrize("fps", [1, 7, 24, 24000 / 1001, 29.97, 30, 50, 60])
def test_gif_delays_end_each_frame_within_5_ms_of_its_ideal_time(fps):
    n = 301
    delays = gif_delays_cs(n, fps)
    assert len(delays) == n and min(delays) >= 0
    ends_ms = 10 * np.cumsum(delays)
    ideal_ms = 1000 * np.arange(1, n + 1) / fps
    assert np.abs(ends_ms - ideal_ms).max() <= 5 + 1e-9
    assert abs(ends_ms[-1] - 1000 * n / fps) <= 10


def test_a_gif_faster_than_50_fps_warns_that_viewers_slow_it_down(tmp_path):
    warnings = write_render(tmp_path / "a.gif", frames(3), kind="gif", fps=60, count=3)
    assert warnings == [
        "GIF at 60 fps has frames shorter than 20 ms, which most viewers slow down to "
        "100 ms; use --fps 50 or less, or an .mp4"
    ]
    assert gif_timing(tmp_path / "a.gif")[0] == [20, 10, 20]


# --- MP4 -------------------------------------------------------------------------------


def test_an_mp4_holds_the_frames_at_their_size_and_fps(tmp_path):
    path = tmp_path / "a.mp4"
    n = 12
    assert write_render(path, frames(n, gradient_frame), kind="mp4", fps=30, count=n) == []
    meta, pixels = read_mp4(path)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["size"] == (W, H) and meta["fps"] == 30
    assert len(pixels) == n
    for k in range(n):
        assert np.abs(pixels[k].astype(int) - gradient_frame(k)).mean() < 4


def test_an_mp4_at_a_fractional_fps_keeps_it(tmp_path):
    path = tmp_path / "a.mp4"
    write_render(path, frames(24), kind="mp4", fps=24000 / 1001, count=24)
    meta, pixels = read_mp4(path)
    assert len(pixels) == 24
    assert meta["fps"] == 23.98  # ffmpeg's rounding of 24000/1001
    _, seconds = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert seconds == pytest.approx(24 * 1001 / 24000, abs=0.01)


def test_an_mp4_is_the_same_bytes_twice_without_version_strings(tmp_path):
    # Found on this machine (ffmpeg 9.0.2 from imageio-ffmpeg 0.8.2): with a fixed thread
    # count and the bit-exact flags, two encodes are byte-identical and carry neither
    # x264's options SEI nor Lavf's version.
    paths = [tmp_path / "a.mp4", tmp_path / "b.mp4"]
    for path in paths:
        write_render(path, frames(8, gradient_frame), kind="mp4", fps=25, count=8)
    data = paths[0].read_bytes()
    assert data == paths[1].read_bytes()
    assert b"Lavf" not in data and b"x264 - core" not in data


@pytest.mark.parametrize(("width", "height"), [(65, 48), (64, 47)])
def test_an_mp4_of_an_odd_size_is_an_output_error(tmp_path, width, height):
    path = tmp_path / "a.mp4"
    with pytest.raises(OutputError) as caught:
        write_render(path, frames(3, width=width, height=height), kind="mp4", fps=30, count=3)
    assert str(caught.value) == (
        f"{path}: MP4 (H.264 yuv420p) needs an even width and height; got {width}x{height}"
    )
    assert caught.value.exit_status == 4
    assert listing(tmp_path) == []


# --- folder ----------------------------------------------------------------------------


def test_a_folder_gets_numbered_pngs_and_is_created_when_missing(tmp_path):
    folder = tmp_path / "frames"
    assert write_render(f"{folder}/", frames(3), kind="folder", fps=30, count=3) == []
    assert listing(folder) == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    for k in range(3):
        np.testing.assert_array_equal(iio.imread(folder / frame_file_name(k, 3)), square_frame(k))
    assert listing(tmp_path) == ["frames"]  # no temporary folder beside it
    umask = os.umask(0)
    os.umask(umask)
    assert folder.stat().st_mode & 0o777 == 0o777 & ~umask


def test_a_folder_rewrite_is_the_same_bytes_and_removes_only_stale_frames(tmp_path):
    folder = tmp_path / "frames"
    write_render(folder, frames(5), kind="folder", fps=30, count=5)
    before = {name: (folder / name).read_bytes() for name in listing(folder)}
    (folder / "notes.txt").write_text("mine")
    (folder / "frame_12345.png").write_bytes(b"an older, longer render")
    (folder / "frame_1.png").write_bytes(b"not a name this module writes")
    (folder / "frame_0099.png").mkdir()  # a folder, not a frame: left alone
    write_render(folder, frames(3), kind="folder", fps=30, count=3)
    assert listing(folder) == [
        "frame_0000.png", "frame_0001.png", "frame_0002.png", "frame_0099.png",
        "frame_1.png", "notes.txt",
    ]  # fmt: skip
    for name in ("frame_0000.png", "frame_0001.png", "frame_0002.png"):
        assert (folder / name).read_bytes() == before[name]
    assert (folder / "notes.txt").read_text() == "mine"


def test_a_folder_is_left_as_it_was_when_the_frames_fail(tmp_path):
    folder = tmp_path / "frames"
    write_render(folder, frames(2), kind="folder", fps=30, count=2)
    before = {name: (folder / name).read_bytes() for name in listing(folder)}
    with pytest.raises(RuntimeError, match="the renderer broke"):
        write_render(folder, failing_frames(2, gradient_frame), kind="folder", fps=30, count=4)
    assert {name: (folder / name).read_bytes() for name in listing(folder)} == before
    assert listing(tmp_path) == ["frames"]
    with pytest.raises(RuntimeError):
        write_render(tmp_path / "new/", failing_frames(1), kind="folder", fps=30, count=4)
    assert listing(tmp_path) == ["frames"]


def test_a_folder_whose_parent_is_missing_is_not_created(tmp_path):
    path = tmp_path / "missing" / "frames"
    with pytest.raises(OutputError) as caught:
        write_render(f"{path}/", frames(1), kind="folder", fps=30, count=1)
    assert str(caught.value) == (
        f"{path}/: cannot write output: folder {str(path.parent)!r} does not exist"
    )
    assert listing(tmp_path) == []


def test_a_folder_output_that_is_a_file_is_an_output_error(tmp_path):
    (tmp_path / "frames").write_text("a file")
    with pytest.raises(OutputError, match="frames/: cannot write output: it is a file, not a"):
        write_render(f"{tmp_path}/frames/", frames(1), kind="folder", fps=30, count=1)


@pytest.mark.parametrize(
    ("index", "count", "name"),
    [
        (0, 1, "frame_0000.png"),
        (42, 100, "frame_0042.png"),
        (9999, 10000, "frame_9999.png"),
        (7, 10001, "frame_00007.png"),
        (10000, 10001, "frame_10000.png"),
    ],
)
def test_frame_names_have_4_digits_or_as_many_as_the_last_index(index, count, name):
    assert frame_file_name(index, count) == name


# --- failures, whatever the kind -------------------------------------------------------

SINGLE_FILES = [("a.png", "png", None, 1), ("s.png", "sheet", (2, 2), 4), ("a.gif", "gif", None, 4),
                ("a.mp4", "mp4", None, 4)]  # fmt: skip


@pytest.mark.parametrize(("name", "kind", "sheet", "count"), SINGLE_FILES)
def test_a_frame_source_failing_part_way_leaves_the_old_file_and_nothing_else(
    tmp_path, name, kind, sheet, count
):
    path = tmp_path / name
    path.write_bytes(b"the previous render")
    with pytest.raises(RuntimeError, match="the renderer broke"):
        write_render(path, failing_frames(count - 1), kind=kind, fps=30, count=count, sheet=sheet)
    assert listing(tmp_path) == [name]
    assert path.read_bytes() == b"the previous render"
    with pytest.raises(RuntimeError):
        write_render(
            tmp_path / f"new{path.suffix}", failing_frames(count - 1), kind=kind, fps=30,
            count=count, sheet=sheet,
        )  # fmt: skip
    assert listing(tmp_path) == [name]


@pytest.mark.parametrize(("name", "kind", "sheet", "count"), SINGLE_FILES)
def test_an_unwritable_destination_is_an_output_error_naming_the_file(
    tmp_path, name, kind, sheet, count
):
    path = tmp_path / "missing" / name
    with pytest.raises(OutputError) as caught:
        write_render(path, frames(count), kind=kind, fps=30, count=count, sheet=sheet)
    assert str(caught.value) == (
        f"{path}: cannot write output: folder {str(path.parent)!r} does not exist"
    )
    assert caught.value.exit_status == 4
    assert listing(tmp_path) == []


@pytest.mark.parametrize("kind", ["gif", "mp4", "folder"])
@pytest.mark.parametrize(("given", "count"), [(2, 3), (4, 3)])
def test_a_frame_count_other_than_count_is_a_caller_error_leaving_nothing(
    tmp_path, kind, given, count
):
    path = f"{tmp_path}/out.{kind}" if kind != "folder" else f"{tmp_path}/frames/"
    with pytest.raises(ValueError, match="count=3"):
        write_render(path, frames(given), kind=kind, fps=30, count=count)
    assert listing(tmp_path) == []


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (np.zeros((H, W, 3), np.float32), "frame 1 is not a uint8 numpy array"),
        (np.zeros((H, W, 4), np.uint8), r"frame 1 has shape \(48, 64, 4\); expected \(H, W, 3\)"),
        (np.zeros((H, W + 2, 3), np.uint8), r"frame 1 has shape \(48, 66, 3\); the first had"),
    ],
)
def test_a_frame_that_is_not_h_w_3_uint8_of_one_size_is_a_caller_error(tmp_path, frame, message):
    with pytest.raises(ValueError, match=message):
        write_render(tmp_path / "a.gif", [square_frame(0), frame], kind="gif", fps=30, count=2)
    assert listing(tmp_path) == []


def test_importing_the_writers_loads_no_imaging_library_and_never_vtk():
    code = (
        "import sys, sketchanim.formats.image_files; "
        "print(sorted(m for m in ('PIL', 'imageio', 'imageio_ffmpeg', 'vtk') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
