"""Rendered frames out: one PNG, a contact sheet, a GIF, an MP4 or a folder of numbered PNGs.

The renderer hands over frames as numpy arrays, ``(H, W, 3) uint8`` RGB, one at a time
(usually from a generator); nothing here knows how they were drawn. Which output a path
names is :func:`render_output_kind`; :func:`write_render` writes it:

========================  ========  ==================================================
path                      kind      what is written
========================  ========  ==================================================
``out.png``               png       exactly one frame
``out.png`` + ``sheet``   sheet     a COLSxROWS contact sheet of the frames
``out.gif``               gif       an animated GIF that loops forever
``out.mp4``               mp4       H.264 (libx264, yuv420p) in MP4
``frames/`` or a folder   folder    ``frame_0000.png``, ``frame_0001.png``, …
========================  ========  ==================================================

Streaming: frames are encoded as they arrive and dropped, so a long render holds one
frame (plus what ffmpeg buffers); only the contact sheet holds its composed picture.

Whole or not at all: a single file goes through :mod:`.files` (a temporary sibling renamed
into place; devices, FIFOs and symlinks handled there), so a frame source that raises
part-way leaves the old output (or none) and no temporary file. A folder's frames are
written into a temporary folder and moved in at the end (see :func:`write_render`).

Same pixels, same bytes: PNGs carry no text, time or software chunks and a fixed
compression level; GIF palettes are computed per frame without dithering by a
deterministic quantiser; the MP4 is encoded with a fixed crf, preset and thread count and
ffmpeg's bit-exact flags, without metadata or x264's version SEI.

Pillow, imageio-ffmpeg (and numpy) are imported inside the functions that need them, so
importing this module costs nothing and the ``render`` extra is needed only to write.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from sketchanim.engine.errors import OutputError

from .files import atomic_target, write_atomically

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray
    from PIL import Image

    Frame = NDArray[np.uint8]  # (H, W, 3) RGB

RENDER_KINDS = ("png", "sheet", "gif", "mp4", "folder")
RENDER_SUFFIXES = {".png": "png", ".gif": "gif", ".mp4": "mp4"}

PNG_COMPRESS_LEVEL = 6  # zlib's default; fixed so the bytes never depend on Pillow's
SHEET_GAP_GREY = (128, 128, 128)  # the gaps and border of a contact sheet
SHEET_GAP_PX = 2  # at a frame's shorter side of 480 px; scaled with it, never below 2
GIF_FASTEST_FPS = 50  # GIF viewers slow delays under 2 cs (20 ms) down to 100 ms
MP4_CRF = 18  # visually lossless for flat-shaded renders
MP4_PRESET = "medium"
# x264's output depends on its thread count (not on run-to-run scheduling), so the count
# is fixed rather than left to the machine's cores.
MP4_THREADS = 2
MP4_OUTPUT_PARAMS = [
    "-crf", str(MP4_CRF),
    "-preset", MP4_PRESET,
    "-threads", str(MP4_THREADS),
    "-map_metadata", "-1",
    "-fflags", "+bitexact",
    "-flags:v", "+bitexact",
    "-movflags", "+faststart",
    # Drop SEI units: x264 writes its version and options there, a software name that
    # would change the bytes whenever the encoder is upgraded; players do not need them.
    "-bsf:v", "filter_units=remove_types=6",
]  # fmt: skip

FRAME_PREFIX = "frame_"
FRAME_DIGITS = 4  # at least; more when the last index needs them
FRAME_FILE = re.compile(r"frame_[0-9]{4,}\.png")  # this module's frames, of any render


def render_output_kind(path: str | os.PathLike[str], *, sheet: tuple[int, int] | None) -> str:
    """The kind of render output ``path`` names: ``"png"``, ``"sheet"``, ``"gif"``,
    ``"mp4"`` or ``"folder"``.

    A path ending in ``/`` (a ``str``: a :class:`~pathlib.Path` drops the slash) or naming an
    existing folder is a folder; otherwise the suffix decides, case-insensitively. ``.png``
    with ``sheet`` (COLS, ROWS) is a contact sheet.

    Raises
    ------
    OutputError
        Naming the path, for any other suffix, for ``sheet`` with anything but ``.png``, and
        for a sheet with fewer than one column or row.
    """
    where = str(path)
    separators = tuple(s for s in (os.sep, os.altsep) if s)
    if where.endswith(separators) or os.path.isdir(path):
        kind = "folder"
    else:
        suffix = Path(path).suffix
        if suffix.lower() not in RENDER_SUFFIXES:
            named = f"{suffix!r}" if suffix else "a name without a suffix"
            raise OutputError(
                f"cannot tell the render output from {named}; "
                "use .png, .gif, .mp4 or a folder ending in /",
                file=where,
            )
        kind = RENDER_SUFFIXES[suffix.lower()]
    if sheet is None:
        return kind
    if kind != "png":
        raise OutputError("a contact sheet (--sheet) is written as .png only", file=where)
    cols, rows = sheet
    if cols < 1 or rows < 1:
        raise OutputError(
            f"a contact sheet needs at least 1x1 cells; got {cols}x{rows}", file=where
        )
    return "sheet"


def check_render_size(path: str | os.PathLike[str], kind: str, width: int, height: int) -> None:
    """Refuse a frame size the output cannot hold, before anything is rendered: H.264 in
    yuv420p halves the colour resolution, so an MP4 needs an even width and height (it is
    never silently rescaled).

    Raises
    ------
    OutputError
        Naming the path: ``MP4 (H.264 yuv420p) needs an even width and height; got 641x480``.
    """
    if kind == "mp4" and (width % 2 or height % 2):
        raise OutputError(
            f"MP4 (H.264 yuv420p) needs an even width and height; got {width}x{height}",
            file=str(path),
        )


def write_render(
    path: str | os.PathLike[str],
    frames: Iterable[Frame],
    *,
    kind: str,
    fps: float,
    count: int,
    sheet: tuple[int, int] | None = None,
    labels: Sequence[str] | None = None,
    background: tuple[int, int, int] | None = None,
) -> list[str]:
    """Write rendered frames to ``path`` as ``kind`` (from :func:`render_output_kind`);
    return the warnings to print (one line each).

    Parameters
    ----------
    path
        The output file or folder.
    frames
        ``count`` frames, each ``(H, W, 3) uint8`` RGB of one size; consumed once, in order.
    kind
        ``"png"`` (``count`` must be 1), ``"sheet"``, ``"gif"``, ``"mp4"`` or ``"folder"``.
    fps
        Frames per second of a GIF or an MP4 (fractional is fine); unused otherwise.
    count
        How many frames ``frames`` yields: it sizes the folder's numbering and is checked.
    sheet
        (COLS, ROWS) of a contact sheet: cells left to right, then top to bottom, so frame
        ``r * COLS + c`` is in row ``r``, column ``c``. Needs ``count <= COLS * ROWS``.
    labels
        One caption per frame, drawn in the bottom-left corner of its sheet cell. Other
        kinds ignore them: the renderer draws its own time label into the frames.
    background
        The colour of a sheet's unused cells; by default the colour most common on the
        first frame's edges (the renderer's background wherever the character is not).

    A folder (``frames/``) is created when missing, but not its parents (like ``mkdir``
    without ``-p``; a file's folder must exist too). Frames are named ``frame_0000.png`` …
    with at least 4 digits, more when the last index needs them (10000 frames end at
    ``frame_9999.png``, 10001 at ``frame_10000.png``). They are written into a temporary
    folder (inside an existing folder, beside a new one) and moved in at the end, so a
    failure while rendering leaves the folder as it was. Then ``frame_N….png`` files this
    render did not write (stale frames of a longer earlier render) are removed; other files
    are left alone.

    Raises
    ------
    OutputError
        Naming the path (exit status 4): more than one frame for a PNG, more frames than
        sheet cells, an odd MP4 size, an unwritable destination, ffmpeg failing.
    ValueError
        A broken contract of the caller: an unknown kind, a frame that is not
        ``(H, W, 3) uint8`` or changes size, ``count`` not the number of frames, a
        non-positive fps, labels not one per frame.
    """
    where = str(path)
    if kind not in RENDER_KINDS:
        raise ValueError(f"unknown render output kind {kind!r}; expected one of {RENDER_KINDS}")
    if count < 1:
        raise ValueError(f"a render needs at least one frame; got count={count}")
    if kind in ("gif", "mp4") and not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number; got {fps}")
    if labels is not None and len(labels) != count:
        raise ValueError(f"{len(labels)} labels for {count} frames")
    if kind == "png" and count != 1:
        raise OutputError(
            f"a PNG holds one frame; got {count} (use --sheet COLSxROWS, .gif, .mp4 or a folder)",
            file=where,
        )
    checked = _checked_frames(frames, count, path, kind)
    if kind == "png":
        write_atomically(path, encode_png(next(checked)))
        _exhaust(checked)
    elif kind == "sheet":
        if sheet is None:
            raise ValueError("kind 'sheet' needs sheet=(COLS, ROWS)")
        cols, rows = sheet
        if count > cols * rows:
            raise OutputError(
                f"a {cols}x{rows} contact sheet holds {cols * rows} frames; got {count}",
                file=where,
            )
        picture = compose_sheet(checked, sheet, labels=labels, background=background)
        write_atomically(path, encode_png(picture))
    elif kind == "gif":
        with atomic_target(path) as tmp, tmp.open("wb") as handle:
            _write_gif(handle, checked, gif_delays_cs(count, fps))
        return _gif_warnings(fps)
    elif kind == "mp4":
        with atomic_target(path) as tmp:
            _write_mp4(tmp, checked, fps, where)
    else:
        _write_folder(path, checked, count)
    return []


def encode_png(pixels: Frame) -> bytes:
    """The PNG bytes of ``(H, W, 3) uint8`` RGB pixels: only IHDR, IDAT and IEND chunks (no
    text, time or software name) at a fixed compression level, so the same pixels always
    give the same bytes."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(pixels).save(
        buffer, format="PNG", compress_level=PNG_COMPRESS_LEVEL, optimize=False
    )
    return buffer.getvalue()


def frame_file_name(index: int, count: int) -> str:
    """The file name of frame ``index`` of ``count`` in a folder render: ``frame_0007.png``;
    every name of one render has the same width (4 digits, or the last index's)."""
    digits = max(FRAME_DIGITS, len(str(count - 1)))
    return f"{FRAME_PREFIX}{index:0{digits}d}.png"


def gif_delays_cs(count: int, fps: float) -> list[int]:
    """Per-frame GIF delays in centiseconds (GIF's unit) for ``count`` frames at ``fps``.

    Each frame ends at its ideal time rounded to the nearest centisecond, so the rounding
    is spread over the frames rather than accumulated: every frame ends within 5 ms of
    ``(i + 1) / fps`` and the total is within 5 ms of ``count / fps``. At 30 fps the delays
    run 3, 4, 3, 3, 4, 3, … (30, 40, 30 ms). Above 100 fps some delays are 0.
    """
    ends = [math.floor((i + 1) * 100 / fps + 0.5) for i in range(count)]
    return [end - start for start, end in zip([0, *ends[:-1]], ends, strict=True)]


def sheet_gap_px(width: int, height: int) -> int:
    """The gap between contact-sheet cells (and the border around them) for frames of
    ``width`` x ``height`` pixels: 2 px at a shorter side of 480 px, in proportion above,
    never less than 2 (4 px at 1920x1080)."""
    return max(SHEET_GAP_PX, round(SHEET_GAP_PX * min(width, height) / 480))


def compose_sheet(
    frames: Iterable[Frame],
    sheet: tuple[int, int],
    *,
    labels: Sequence[str] | None = None,
    background: tuple[int, int, int] | None = None,
) -> Frame:
    """Compose frames into a contact sheet of (COLS, ROWS) cells of the frame size.

    Frame ``k`` fills row ``k // COLS``, column ``k % COLS``; cells start at
    ``gap + c * (W + gap)``, ``gap + r * (H + gap)`` with ``gap`` = :func:`sheet_gap_px`,
    so the sheet is ``COLS * W + (COLS + 1) * gap`` wide. Gaps and border are neutral grey;
    cells without a frame are ``background`` (see :func:`write_render`).

    Returns
    -------
    (ROWS * H + (ROWS + 1) * gap, COLS * W + (COLS + 1) * gap, 3) uint8
    """
    import numpy as np

    cols, rows = sheet
    picture: NDArray[np.uint8] | None = None
    gap = height = width = 0
    for k, frame in enumerate(frames):
        if k >= cols * rows:
            raise ValueError(f"a {cols}x{rows} contact sheet holds {cols * rows} frames")
        if picture is None:
            height, width = frame.shape[:2]
            gap = sheet_gap_px(width, height)
            picture = np.empty(
                (rows * height + (rows + 1) * gap, cols * width + (cols + 1) * gap, 3), np.uint8
            )
            picture[:] = SHEET_GAP_GREY
            fill = _edge_colour(frame) if background is None else background
            for cell in range(cols * rows):
                _cell(picture, cell, cols, width, height, gap)[:] = fill
        label = labels[k] if labels is not None else ""
        cell = _cell(picture, k, cols, width, height, gap)
        cell[:] = _captioned(frame, label) if label else frame
    if picture is None:
        raise ValueError("a contact sheet needs at least one frame")
    return picture


def _cell(
    picture: Frame, index: int, cols: int, width: int, height: int, gap: int
) -> NDArray[np.uint8]:
    top = gap + (index // cols) * (height + gap)
    left = gap + (index % cols) * (width + gap)
    return picture[top : top + height, left : left + width]


def _edge_colour(frame: Frame) -> tuple[int, int, int]:
    """The colour most common on the frame's outer rows and columns (ties: the smallest)."""
    import numpy as np

    edges = np.concatenate([frame[0], frame[-1], frame[:, 0], frame[:, -1]])
    colours, counts = np.unique(edges, axis=0, return_counts=True)
    r, g, b = (int(v) for v in colours[int(np.argmax(counts))])
    return r, g, b


def _captioned(frame: Frame, label: str) -> Frame:
    """The frame with ``label`` in white on a black box in its bottom-left corner."""
    import numpy as np
    from PIL import Image, ImageDraw, ImageFont

    height = frame.shape[0]
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    font = ImageFont.load_default(size=max(10, height // 20))
    pad = max(2, height // 120)
    left, top, right, bottom = draw.textbbox((0, 0), label, font=font)
    y = height - (bottom - top) - 3 * pad
    draw.rectangle((0, y, right - left + 2 * pad, height), fill=(0, 0, 0))
    draw.text((pad - left, y + pad - top), label, font=font, fill=(255, 255, 255))
    return np.asarray(image)


def _checked_frames(
    frames: Iterable[Frame], count: int, path: str | os.PathLike[str], kind: str
) -> Iterator[Frame]:
    """The frames, each checked to be ``(H, W, 3) uint8`` of the first one's size, and
    ``count`` of them in all (ValueError otherwise); the first size is checked against the
    output (:func:`check_render_size`)."""
    import numpy as np

    shape: tuple[int, ...] | None = None
    n = 0
    for frame in frames:
        if n == count:
            raise ValueError(f"more frames than count={count}")
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
            raise ValueError(f"frame {n} is not a uint8 numpy array")
        if frame.ndim != 3 or frame.shape[2] != 3 or 0 in frame.shape:
            raise ValueError(f"frame {n} has shape {frame.shape}; expected (H, W, 3)")
        if shape is None:
            shape = frame.shape
            check_render_size(path, kind, shape[1], shape[0])
        elif frame.shape != shape:
            raise ValueError(f"frame {n} has shape {frame.shape}; the first had {shape}")
        n += 1
        yield frame
    if n != count:
        raise ValueError(f"{n} frames for count={count}")


def _exhaust(frames: Iterator[Frame]) -> None:
    for _ in frames:  # runs the count check
        pass


def _write_gif(handle: BinaryIO, frames: Iterator[Frame], delays_cs: list[int]) -> None:
    """Stream an animated GIF: Pillow's header (with the loop-forever extension) from the
    first frame, then each frame with its own palette and delay as it arrives, then the
    trailer. Pillow's ``save(save_all=True)`` would hold every frame until the end."""
    from PIL import GifImagePlugin

    for k, frame in enumerate(frames):
        image = _gif_palette_image(frame)
        if k == 0:
            header, _ = GifImagePlugin.getheader(image, info={"loop": 0})
            handle.writelines(header)
        # Pillow takes milliseconds and writes whole centiseconds.
        data = GifImagePlugin.getdata(
            image, duration=10 * delays_cs[k], include_color_table=True, disposal=1
        )
        handle.writelines(data)
    handle.write(b";")  # the GIF trailer


def _gif_palette_image(frame: Frame) -> Image.Image:
    """The frame as a palette image of at most 256 colours chosen for it: the fast octree
    quantiser (deterministic, 40x faster than median cut here at a like error) without
    dithering, whose noise would differ from frame to frame and bloat the file."""
    from PIL import Image

    return Image.fromarray(frame).quantize(
        256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
    )


def _gif_warnings(fps: float) -> list[str]:
    if fps <= GIF_FASTEST_FPS:
        return []
    return [
        f"GIF at {fps:g} fps has frames shorter than 20 ms, which most viewers slow down to "
        f"100 ms; use --fps {GIF_FASTEST_FPS} or less, or an .mp4"
    ]


def _write_mp4(tmp: Path, frames: Iterator[Frame], fps: float, where: str) -> None:
    """Encode the frames to ``tmp`` with ffmpeg (from imageio-ffmpeg), H.264 yuv420p; the
    size is never changed (``macro_block_size=1``: the even size was checked)."""
    import imageio_ffmpeg
    import numpy as np

    writer = None
    try:
        for frame in frames:
            with _ffmpeg_errors(where):
                if writer is None:
                    writer = imageio_ffmpeg.write_frames(
                        str(tmp),
                        (frame.shape[1], frame.shape[0]),
                        fps=fps,
                        codec="libx264",
                        pix_fmt_in="rgb24",
                        pix_fmt_out="yuv420p",
                        quality=None,
                        macro_block_size=1,
                        ffmpeg_log_level="error",
                        output_params=list(MP4_OUTPUT_PARAMS),
                    )
                    writer.send(None)  # starts ffmpeg
                writer.send(np.ascontiguousarray(frame))
    finally:
        if writer is not None:
            with _ffmpeg_errors(where):
                writer.close()  # waits for ffmpeg to finish the file (removed on failure)


@contextlib.contextmanager
def _ffmpeg_errors(where: str) -> Iterator[None]:
    """ffmpeg's failures (imageio-ffmpeg raises OSError with the whole command in it) as
    one line; an error of the frame source passes through unchanged."""
    try:
        yield
    except OSError as err:
        lines = str(err).strip().splitlines()
        reason = lines[0] if lines else type(err).__name__
        raise OutputError(f"cannot write output: ffmpeg failed: {reason}", file=where) from None


def _write_folder(path: str | os.PathLike[str], frames: Iterator[Frame], count: int) -> None:
    where = str(path)
    folder = Path(os.path.realpath(path))  # a symlinked folder: the folder it names
    existing = folder.is_dir()
    if not existing:
        if folder.exists():
            raise OutputError("cannot write output: it is a file, not a folder", file=where)
        if not folder.parent.is_dir():
            what = "is not a folder" if folder.parent.exists() else "does not exist"
            raise OutputError(
                f"cannot write output: folder {str(folder.parent)!r} {what}", file=where
            )
    # Inside an existing folder (its parent may be unwritable, a mounted volume's root)
    # or beside a new one, always on the same file system, so the final moves are renames.
    with _folder_errors(where):
        tmp = Path(
            tempfile.mkdtemp(
                prefix=f".{folder.name}.",
                suffix=".part",
                dir=folder if existing else folder.parent,
            )
        )
    try:
        # A new folder is made inside the private one, so it gets the modes mkdir gives.
        staging = tmp if existing else tmp / folder.name
        written = set()
        with _folder_errors(where):
            if not existing:
                staging.mkdir()
        for k, frame in enumerate(frames):
            name = frame_file_name(k, count)
            pixels = encode_png(frame)
            with _folder_errors(where):
                (staging / name).write_bytes(pixels)
            written.add(name)
        with _folder_errors(where):
            if existing:
                _move_frames_into(staging, folder, written)
            else:
                os.rename(staging, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def _folder_errors(where: str) -> Iterator[None]:
    try:
        yield
    except OSError as err:
        raise OutputError(f"cannot write output: {err.strerror}", file=where) from None


def _move_frames_into(tmp: Path, folder: Path, written: set[str]) -> None:
    """Rename the new frames over the old ones first, then remove the frames this render
    did not write, so an interruption here leaves extra frames, never missing ones."""
    for name in sorted(written):
        os.replace(tmp / name, folder / name)
    with os.scandir(folder) as entries:
        stale = [
            entry.name
            for entry in entries
            if FRAME_FILE.fullmatch(entry.name)
            and entry.name not in written
            and not entry.is_dir(follow_symlinks=False)
        ]
    for name in stale:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(folder / name)
