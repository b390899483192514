"""Stroke files as SVG (DESIGN.md "Stroke file", "SVG"), read into a :class:`Sketch`.

Conventions (``STROKE_FORMATS.md`` documents every attribute):

- ``<path>``, ``<polyline>``, ``<polygon>`` and ``<line>`` elements are strokes, in document
  order, with every ``<g>`` and element transform applied (svgelements parses the file and
  reifies the transforms). ``<rect>``, ``<circle>``, ``<ellipse>``, ``<text>`` and
  ``<image>`` are passed over with a note; what ``<defs>`` holds is not drawn.
- The canvas is the ``viewBox`` (else the ``<svg>`` width and height in px, else
  1000 × 1000): canvas pixels are the SVG's user units with the viewBox origin at (0, 0),
  +y down, whatever ``width``, ``height`` and ``preserveAspectRatio`` say.
- A stroke's *nodes* are its start point and the end of each of its segments (a polyline's
  vertices; a polygon's vertices and its return to the first). A polyline keeps its
  vertices and a path keeps its line segments' end points; each curve segment (arcs,
  quadratic and cubic Béziers) is sampled by arc length, about every
  :data:`SAMPLE_SPACING_PX`, at least twice.
- Times: ``data-times`` gives one time per node (seconds); samples inside a segment are
  timed by arc length between its two nodes. Without it the stroke is drawn at constant
  speed over ``data-duration`` seconds (default 1 s), starting when the stroke before it
  ends, so untimed strokes follow one another in document order.
- The other ``data-*`` attributes mirror the fields of the JSON stroke file and are checked
  with the same messages; they are read from the stroke element itself, never inherited
  from a ``<g>``. Other ``data-*`` attributes are ignored, with a note when one looks like a
  misspelt sketchanim attribute.
"""

from __future__ import annotations

import difflib
import io
import math
import re
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import svgelements as se

from sketchanim.engine.errors import InputError
from sketchanim.engine.sketch import FloatArray, Sketch, Stroke

from .files import read_input
from .stroke_fields import FIELDS, positive, stroke_fields

#: Elements read as strokes.
STROKE_TAGS = ("path", "polyline", "polygon", "line")
#: Drawable elements passed over with a note.
SKIPPED_TAGS = ("rect", "circle", "ellipse", "text", "image")
#: The sketchanim attributes of a stroke element.
ATTRIBUTES = (
    "data-id", "data-kind", "data-body-line", "data-key-time", "data-view", "data-times",
    "data-duration", "data-pressure", "data-behaviour", "data-start", "data-time-scale",
    "data-orient", "data-smooth",
)  # fmt: skip
#: The arc-length spacing (canvas pixels) curve segments are sampled at.
SAMPLE_SPACING_PX = 2.0
#: How long an untimed stroke takes to draw (seconds), unless ``data-duration`` says.
DEFAULT_DURATION_S = 1.0
#: The parameter grid a curve's arc length is measured on: this many steps per sample.
_ARC_STEPS_PER_SAMPLE = 16

NO_TIMING_NOTE = "no data-times: strokes drawn at constant speed, one after another"

_SEPARATORS = re.compile(r"[\s,]+")


def read_sketch_svg(path: str | Path) -> Sketch:
    """Read an SVG stroke file (InputError naming the file and the element in it)."""
    path = Path(path)
    return read_input(path, decode_sketch_svg)


def decode_sketch_svg(data: bytes | str) -> Sketch:
    """A :class:`Sketch` from the text of an SVG file.

    Parameters
    ----------
    data : bytes or str
        The SVG document (bytes are decoded as its XML declaration says).

    Returns
    -------
    Sketch
        ``canvas`` the viewBox size, one stroke per path, polyline, polygon or line, and
        ``notes`` on what was passed over.
    """
    source = io.StringIO(data) if isinstance(data, str) else io.BytesIO(data)
    try:
        document = se.SVG.parse(source, on_error="raise")
    except ET.ParseError as err:
        raise InputError(f"is not valid XML: {err}") from None
    except (ValueError, TypeError):
        # svgelements says no more than that; find the culprit for the message.
        message, where = _unreadable_path(data)
        raise InputError(message, where=where) from None
    if not isinstance(document, se.SVG):
        raise InputError(f"is not an SVG document (the root element is <{document.values['tag']}>)")
    canvas, to_canvas = _canvas(document)

    strokes: list[Stroke] = []
    notes: list[str] = []
    assumed: list[str] = []
    first_of_id: dict[str, str] = {}
    counts = dict.fromkeys(STROKE_TAGS + SKIPPED_TAGS, 0)
    copies: Counter[str] = Counter()
    clock = 0.0
    timed = False
    for element in document.elements():
        tag = element.values.get(se.SVG_ATTR_TAG)
        if tag not in counts:
            continue
        index = counts[tag]
        counts[tag] += 1
        attributes = element.values[se.SVG_STRUCT_ATTRIB]
        element_id = attributes.get(se.SVG_ATTR_ID)
        if not element_id:
            describe, default_id = f"<{tag}> {index}", f"{tag}{index}"
        elif copies[element_id]:  # a <use> draws the element again
            describe = f"<{tag} id='{element_id}'> (<use> copy {copies[element_id]})"
            default_id = f"{element_id}.{copies[element_id]}"
        else:
            describe, default_id = f"<{tag} id='{element_id}'>", element_id
        if element_id:
            copies[element_id] += 1
        if tag in SKIPPED_TAGS:
            notes.append(f"ignored {describe} (not a stroke)")
            continue
        segments = list((element * to_canvas).segments())
        if not segments:
            notes.append(f"ignored {describe} (no path data)")
            continue
        stroke, element_notes = _stroke(segments, attributes, tag, default_id, describe, clock)
        if stroke.id in first_of_id:
            raise InputError(
                f"id {stroke.id!r} is also the id of {first_of_id[stroke.id]}", where=stroke.where
            )
        first_of_id[stroke.id] = describe
        strokes.append(stroke)
        notes.extend(element_notes)
        clock = float(stroke.times[-1])
        timed = timed or "data-times" in attributes or "data-duration" in attributes
    if not strokes:
        raise InputError("has no <path>, <polyline>, <polygon> or <line> to read as a stroke")
    if not timed:
        assumed.append(NO_TIMING_NOTE)
    return Sketch(
        canvas=canvas,
        fps=None,
        views={},
        body_lines={},
        strokes=tuple(strokes),
        notes=tuple(notes),
        warnings=tuple(assumed),
    )


def _canvas(document: se.SVG) -> tuple[tuple[float, float], se.Matrix]:
    """The canvas size and the matrix from svgelements' viewport pixels to canvas pixels."""
    viewbox = document.viewbox
    if viewbox is not None:
        sizes = (viewbox.x, viewbox.y, viewbox.width, viewbox.height)
        if any(v is None for v in sizes) or not (viewbox.width > 0 and viewbox.height > 0):
            raise InputError(
                "the viewBox must be 'min-x min-y width height' with a positive width and "
                f"height (got {document.values.get(se.SVG_ATTR_VIEWBOX)!r})",
                where="<svg>",
            )
    if not (document.width > 0 and document.height > 0):
        raise InputError("the <svg> width and height must be positive", where="<svg>")
    if viewbox is None:
        return (float(document.width), float(document.height)), se.Matrix()
    # svgelements maps the viewBox onto the viewport; undo that, keeping user units.
    to_canvas = ~se.Matrix(document.viewbox_transform) * se.Matrix.translate(-viewbox.x, -viewbox.y)
    return (float(viewbox.width), float(viewbox.height)), to_canvas


def _stroke(
    segments: list[Any],
    attributes: dict[str, Any],
    tag: str,
    default_id: str,
    describe: str,
    clock: float,
) -> tuple[Stroke, list[str]]:
    """One stroke element, from its segments in canvas pixels, and the notes it gives rise to."""
    stroke_id = attributes.get("data-id", default_id)

    def where(sub: str = "") -> str:
        return f"stroke {stroke_id!r} ({describe}{sub})"

    if not stroke_id:
        raise InputError("'id' must be a non-empty string", where=where(" data-id"))
    notes = [
        f"ignored {name} on {describe} (not a sketchanim attribute; did you mean {close[0]}?)"
        for name in attributes
        if name.startswith("data-")
        and name not in ATTRIBUTES
        and (close := difflib.get_close_matches(name, ATTRIBUTES, n=1, cutoff=0.85))
    ]
    if not isinstance(segments[0], se.Move):
        raise InputError("path data must start with a moveto (M or m)", where=where(" d"))
    n_subpaths = sum(isinstance(s, se.Move) for s in segments)
    if n_subpaths > 1:
        notes.append(
            f"{describe} has {n_subpaths} subpaths: read as one stroke, the pen jumping "
            "between them"
        )
    points, node_at, arc = _sample(segments)
    n_nodes = len(segments)
    nodes = {
        "path": f"{n_nodes} nodes (the start point and the end of each segment)",
        "polygon": f"{n_nodes} nodes (its {n_nodes - 1} vertices and the return to the first)",
    }.get(tag, f"{n_nodes} vertices")

    def per_node(name: str, unit: str) -> FloatArray:
        values = _numbers(attributes[name], where, name)
        if values.shape[0] != n_nodes:
            raise InputError(
                f"{name} has {values.shape[0]} {unit} for {nodes}", where=where(f" {name}")
            )
        return values

    sample_where: Callable[[int], str] | None = None
    if "data-times" in attributes:
        if "data-duration" in attributes:
            raise InputError("give data-times or data-duration, not both", where=where())
        node_times = per_node("data-times", "times")
        times = np.interp(node_at, np.arange(n_nodes), node_times)
        # A sample inside a segment is timed by the node that ends it (and the one before).
        node_of = np.ceil(node_at).astype(int)

        def sample_where(i: int) -> str:
            return where(f" data-times[{node_of[i]}]")

    else:
        duration = DEFAULT_DURATION_S
        if "data-duration" in attributes:
            duration = positive(attributes["data-duration"], where(" data-duration"), text=True)
        progress = arc / arc[-1] if arc[-1] > 0 else np.linspace(0.0, 1.0, arc.shape[0])
        times = clock + duration * progress

    pressure = None
    if "data-pressure" in attributes:
        node_pressure = per_node("data-pressure", "values")
        outside = (node_pressure < 0) | (node_pressure > 1)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise InputError(
                f"pressure must be in [0, 1] (got {node_pressure[i]:.6g})",
                where=where(f" data-pressure[{i}]"),
            )
        pressure = np.interp(node_at, np.arange(n_nodes), node_pressure)

    present = set(attributes) & set(ATTRIBUTES)
    fields = stroke_fields(
        {key: attributes[name] for key in FIELDS if (name := _attribute(key)) in present},
        lambda key: where(f" {_attribute(key)}"),
        text=True,
    )
    return Stroke(
        id=stroke_id,
        points=points,
        times=times,
        pressure=pressure,
        where=where(),
        sample_where=sample_where,
        **fields,
    ), notes


def _attribute(field: str) -> str:
    """The ``data-*`` attribute of a stroke field (``key_time`` -> ``data-key-time``)."""
    return "data-" + field.replace("_", "-")


def _sample(segments: list[Any]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Sample a stroke's segments (the first a moveto), in canvas pixels.

    Returns
    -------
    points : (N, 2) float
    node_at : (N,) float
        Where each sample lies between the nodes: node ``j`` is at ``j``, a sample a
        quarter of the way (by arc length) along segment ``j`` (from node ``j - 1``) at
        ``j - 0.75``.
    arc : (N,) float
        The distance drawn up to each sample, a jump between subpaths counted as a line.
    """
    points = [np.array([tuple(segments[0].end)])]
    node_at = [np.zeros(1)]
    lengths = [np.zeros(1)]
    for j, segment in enumerate(segments[1:], start=1):
        start = np.array(tuple(segment.start))
        if isinstance(segment, (se.Linear, se.Move)):
            fractions = np.ones(1)
            xy = np.array([tuple(segment.end)])
            length = float(np.linalg.norm(xy[0] - start))
        else:
            fractions, xy, length = _curve_samples(segment)
        points.append(xy)
        node_at.append(j - 1 + fractions)
        lengths.append(np.diff(fractions, prepend=0.0) * length)
    return (
        np.concatenate(points),
        np.concatenate(node_at),
        np.cumsum(np.concatenate(lengths)),
    )


def _curve_samples(segment: Any) -> tuple[FloatArray, FloatArray, float]:
    """A curve segment sampled at equal arc-length steps of about SAMPLE_SPACING_PX.

    Returns the arc-length fractions ``k / n`` (``k = 1 … n``, ``n ≥ 2``) of the samples,
    the samples ``(n, 2)`` (on the curve: svgelements evaluates it at the parameter found by
    inverting a dense chord-length table) and the segment's length.
    """
    n = max(2, math.ceil(segment.length() / SAMPLE_SPACING_PX))
    dense_t = np.linspace(0.0, 1.0, _ARC_STEPS_PER_SAMPLE * n + 1)
    dense = np.asarray(segment.npoint(dense_t), dtype=np.float64)
    chord = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))))
    fractions = np.arange(1, n + 1) / n
    t = np.interp(fractions * chord[-1], chord, dense_t)
    return fractions, np.asarray(segment.npoint(t), dtype=np.float64), float(chord[-1])


def _numbers(text: str, where: Callable[[str], str], name: str) -> FloatArray:
    """The numbers of a whitespace- or comma-separated list attribute."""
    numbers = []
    for token in _SEPARATORS.split(text.strip()):
        if not token:
            continue
        try:
            numbers.append(float(token))
        except ValueError:
            raise InputError(
                f"{name} must be numbers separated by spaces or commas (got {token!r})",
                where=where(f" {name}"),
            ) from None
    values = np.array(numbers, dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError("not a finite number (NaN or infinity)", where=where(f" {name}[{i}]"))
    return values


def _unreadable_path(data: bytes | str) -> tuple[str, str | None]:
    """The message and place of the first ``<path>`` whose ``d`` svgelements cannot parse."""
    for element in ET.fromstring(data).iter():
        if element.tag.rsplit("}", 1)[-1] != "path":
            continue
        d = element.get("d")
        if d is not None and _parses(d):
            continue
        element_id = element.get("id")
        if element_id:
            where = f"<path id='{element_id}'>"
        elif d is None:
            where = "<path>"
        else:
            where = f"<path d='{d if len(d) <= 40 else d[:37] + '...'}'>"
        return ("'d' is not valid path data", where) if d is not None else ("has no 'd'", where)
    return "cannot be read as SVG", None


def _parses(d: str) -> bool:
    try:
        se.Path(d)
    except ValueError:
        return False
    return True
