"""Quick, Draw! raw drawings (Google's published ``.ndjson``), read into a :class:`Sketch`.

Conventions (``STROKE_FORMATS.md`` has the details):

- A file is one JSON drawing per line (ndjson) or a JSON array of drawings. A drawing is
  ``{"word": …, "key_id": …, "drawing": [[xs, ys, ts], …]}``: one ``[xs, ys, ts]`` per
  pen stroke, screen pixels (+y down) and milliseconds since the drawing's first point.
  One drawing is read (``drawing=N``, 0-based); the "simplified" data, which has no time
  row, cannot be.
- Each pen stroke becomes one stroke ``d<N>.s<k>``, in order: ``kind="auto"``, no body
  line (the engine picks the nearest chain), times in seconds, and ``key_time`` its first
  time, so a stroke read as a key line sits on the timeline at the moment it was drawn.
- The raw coordinates are wherever the player's screen put them, so the canvas is the
  drawing's bounding box padded by :data:`PAD_FRACTION` of its size on each side, and the
  points are shifted so that padded box starts at (0, 0) (:func:`padded_canvas`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.sketch import AUTO, FloatArray, Sketch, Stroke

from .files import read_input
from .quickdraw_drawings import decode_text, pick_drawing
from .stroke_fields import SampleCount, check_samples, check_stroke_count

#: The margin around the drawing's bounding box, as a fraction of the box's size.
PAD_FRACTION = 0.1


def read_sketch_quickdraw(
    path: str | Path, *, drawing: int = 0, limits: Limits = DEFAULT_LIMITS
) -> Sketch:
    """Read drawing ``drawing`` of a Quick, Draw! file (InputError naming the file and the
    drawing and stroke in it), within ``limits``."""
    path = Path(path)
    return read_input(
        path,
        lambda data: decode_sketch_quickdraw(data, drawing=drawing, limits=limits),
        limits=limits,
    )


def decode_sketch_quickdraw(
    data: bytes | str, *, drawing: int = 0, limits: Limits = DEFAULT_LIMITS
) -> Sketch:
    """A :class:`Sketch` from one drawing of a Quick, Draw! raw file.

    Parameters
    ----------
    data : bytes or str
        ndjson (one drawing per line) or a JSON array of drawings, UTF-8.
    drawing : int
        Which drawing to read, 0-based (line ``drawing + 1`` of an ndjson file, blank
        lines not counted).
    limits : Limits
        The strokes of the drawing and their samples are counted against them first.

    Returns
    -------
    Sketch
        One stroke per pen stroke of the drawing, on a canvas fitted to it.
    """
    text = decode_text(data)
    raw, count = pick_drawing(text, drawing)
    if not isinstance(raw, dict) or not isinstance(raw.get("drawing"), list):
        raise InputError(
            "a drawing is an object whose 'drawing' is a list of [xs, ys, ts] strokes",
            where=f"drawing {drawing}",
        )
    if not raw["drawing"]:
        raise InputError("the drawing has no strokes", where=f"drawing {drawing}")
    check_stroke_count(limits, len(raw["drawing"]), where=f"drawing {drawing}")
    counted = SampleCount(limits)
    samples = [_samples(row, drawing, k, counted) for k, row in enumerate(raw["drawing"])]
    canvas, shift = padded_canvas([points for points, _ in samples])
    strokes = tuple(
        Stroke(
            id=_stroke_id(drawing, k),
            kind=AUTO,
            points=points + shift,
            times=times,
            key_time=float(times[0]),
            where=_where(drawing, k),
            sample_where=functools.partial(_where_point, drawing, k),
        )
        for k, (points, times) in enumerate(samples)
    )
    notes = []
    if count > 1:
        notes.append(
            f"the file holds {count} drawings; read drawing {drawing} ({raw.get('word')!r})"
        )
    return Sketch(
        canvas=canvas,
        fps=None,
        views={},
        body_lines={},
        strokes=strokes,
        notes=tuple(notes),
    )


def padded_canvas(points: Sequence[FloatArray]) -> tuple[tuple[float, float], FloatArray]:
    """The canvas around points in arbitrary device units, and the shift onto it.

    The canvas is the points' bounding box grown by :data:`PAD_FRACTION` of its width on
    the left and right and of its height at the top and bottom; adding ``shift`` to a point
    puts it on that canvas, whose top-left is (0, 0). An axis along which the points do not
    spread takes the pad of the other (a single dot gets a 1 × 1 canvas).

    Parameters
    ----------
    points : sequence of (N, 2) float
        Every stroke's points (the box spans them all).

    Returns
    -------
    canvas : (width, height)
    shift : (2,) float

    Examples
    --------
    A box from (10, 20) to (110, 70) gives a 120 × 60 canvas and a shift of (0, -15).
    """
    stacked = np.concatenate(points)
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    extent = high - low
    pad = PAD_FRACTION * np.where(extent > 0, extent, extent.max())
    pad[pad == 0] = 0.5
    size = extent + 2 * pad
    return (float(size[0]), float(size[1])), pad - low


def _stroke_id(drawing: int, k: int) -> str:
    return f"d{drawing}.s{k}"


def _where(drawing: int, k: int, sub: str = "") -> str:
    """Where stroke ``k`` of a drawing (or a point of it, ``sub=", point 3"``) is."""
    return f"stroke {_stroke_id(drawing, k)!r} (drawing {drawing}, stroke {k}{sub})"


def _where_point(drawing: int, k: int, i: int) -> str:
    return _where(drawing, k, f", point {i}")


def _samples(row: Any, drawing: int, k: int, count: SampleCount) -> tuple[FloatArray, FloatArray]:
    """A raw stroke's points ``(N, 2)`` (pixels) and times ``(N,)`` (seconds)."""
    where = _where(drawing, k)
    if not isinstance(row, list) or not all(isinstance(r, list) for r in row):
        raise InputError("a stroke is [xs, ys, ts] (three lists of numbers)", where=where)
    if len(row) == 2:
        raise InputError(
            "the stroke has no time row: this is simplified Quick, Draw! data ([xs, ys]); "
            "sketchanim needs the raw data, [xs, ys, ts] with t in milliseconds",
            where=where,
        )
    if len(row) != 3:
        raise InputError(
            f"a stroke is [xs, ys, ts] (three lists of numbers), not {len(row)} lists",
            where=where,
        )
    xs, ys, ts = row
    if not len(xs) == len(ys) == len(ts):
        raise InputError(
            f"the rows have {len(xs)} x, {len(ys)} y and {len(ts)} t values", where=where
        )
    if not xs:
        raise InputError("the stroke has no samples", where=where)
    count.add(len(xs), where)
    for name, values in zip("xyt", row, strict=True):
        for i, v in enumerate(values):
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"{name}[{i}] is not a finite number (got {v!r})", where=where)
    times = np.asarray(ts, dtype=np.float64) / 1000.0
    points = np.column_stack([xs, ys]).astype(np.float64)
    check_samples(points, times, functools.partial(_where_point, drawing, k))
    return points, times
