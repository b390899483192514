"""Stroke files as SVG (DESIGN.md "Stroke file", "SVG"), read into a :class:`Sketch`.

Conventions (``STROKE_FORMATS.md`` documents every attribute):

- ``<path>``, ``<polyline>``, ``<polygon>`` and ``<line>`` elements are strokes, in document
  order, with every ``<g>`` and element transform applied (svgelements works out the
  document's structure and transforms; :mod:`.strokes_svg_path` reads and samples the
  paths and point lists). ``<rect>``, ``<circle>``, ``<ellipse>``, ``<text>`` and
  ``<image>`` are passed over with a note; what ``<defs>`` holds is not drawn.
- The file is parsed without entities or DTDs (:func:`~.strokes_xml.parse_xml`); ``<use>``
  elements may copy elements :attr:`~sketchanim.engine.limits.Limits.max_strokes` times
  in all (checked before any copy is made, a circle of ``<use>`` refused), and the strokes
  and samples they make count against the limits like any others.
- The canvas is the ``viewBox`` (else the ``<svg>`` width and height in px, else
  1000 × 1000): canvas pixels are the SVG's user units with the viewBox origin at (0, 0),
  +y down, whatever ``width``, ``height`` and ``preserveAspectRatio`` say.
- A stroke's *nodes* are its start point and the end of each of its segments (a polyline's
  vertices; a polygon's vertices and its return to the first). A polyline keeps its
  vertices and a path keeps its line segments' end points; each curve segment (arcs,
  quadratic and cubic Béziers) is sampled by canvas arc length, about every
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
import re
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import svgelements as se

from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.sketch import FloatArray, Sketch, Stroke
from sketchanim.engine.view import check_canvas

from .files import read_input
from .stroke_fields import (
    FIELDS,
    MAX_COORDINATE_PX,
    SampleCount,
    check_samples,
    check_stroke_count,
    positive,
    stroke_fields,
)
from .strokes_svg_path import (
    MOVE,
    Outline,
    PathDataError,
    Placed,
    closed,
    line_outline,
    parse_path_data,
    parse_points,
)
from .strokes_xml import parse_xml

#: Elements read as strokes.
STROKE_TAGS = ("path", "polyline", "polygon", "line")
#: Drawable elements passed over with a note.
SKIPPED_TAGS = ("rect", "circle", "ellipse", "text", "image")
#: The sketchanim attributes of a stroke element.
ATTRIBUTES = (
    "data-id", "data-kind", "data-body-line", "data-key-time", "data-view", "data-times",
    "data-duration", "data-pressure", "data-behaviour", "data-start", "data-time-scale",
    "data-orient", "data-smooth",
    # wave curves and the space-time parameterisation (§5.3.2, §5.2.2)
    "data-period", "data-gain", "data-speed",
    "data-influence", "data-loop",  # §5.3.1: over-sketched keys, looping key lines
    "data-twist",  # twist cans: "s angle; …" on a key, "s u angle; …" on a space-time curve
    "data-interpolation", "data-stiffness", "data-damping",  # elastic key lines (§4.2)
    "data-mapping",  # ICP re-mapping of key lines (§3.5.1)
    "data-track",  # keys whose body lines change over time (§4.3)
)  # fmt: skip
#: The arc-length spacing (canvas pixels) curve segments are sampled at.
SAMPLE_SPACING_PX = 2.0
#: How long an untimed stroke takes to draw (seconds), unless ``data-duration`` says.
DEFAULT_DURATION_S = 1.0

NO_TIMING_NOTE = "no data-times: strokes drawn at constant speed, one after another"

SVG_NS = "{http://www.w3.org/2000/svg}"
XLINK_HREF = "{http://www.w3.org/1999/xlink}href"
#: The attribute that ties an element svgelements returns to the outline read here (the
#: geometry svgelements is given is a stand-in: it reads only the document's structure).
_OUTLINE = "sketchanim-outline"
#: The geometry attribute of each element whose outline is read here, and its stand-in.
_GEOMETRY = {"path": ("d", "M0,0"), "polyline": ("points", "0,0"), "polygon": ("points", "0,0")}

_SEPARATORS = re.compile(r"[\s,]+")


def read_sketch_svg(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> Sketch:
    """Read an SVG stroke file (InputError naming the file and the element in it), within
    ``limits``."""
    path = Path(path)
    return read_input(path, lambda data: decode_sketch_svg(data, limits=limits), limits=limits)


def decode_sketch_svg(data: bytes | str, *, limits: Limits = DEFAULT_LIMITS) -> Sketch:
    """A :class:`Sketch` from the text of an SVG file.

    Parameters
    ----------
    data : bytes or str
        The SVG document (bytes are decoded as its XML declaration says).
    limits : Limits
        The ``<use>`` copies, strokes and samples are counted against them before they
        are made.

    Returns
    -------
    Sketch
        ``canvas`` the viewBox size, one stroke per path, polyline, polygon or line, and
        ``notes`` on what was passed over.
    """
    root = parse_xml(data)
    if root.tag not in (f"{SVG_NS}svg", "svg"):
        namespace = root.tag[1:].partition("}")[0] if root.tag.startswith("{") else ""
        inside = f" in the namespace {namespace!r}" if namespace else ""
        raise InputError(
            f"is not an SVG document (the root element is <{_local(root.tag)}>{inside})"
        )
    outlines = _read_outlines(root)
    _check_copies(root, limits)
    try:
        document = se.SVG.parse(io.BytesIO(ET.tostring(root)), on_error="raise", reify=False)
    except (ValueError, TypeError, ArithmeticError, LookupError) as err:
        raise InputError(f"cannot be read as SVG ({type(err).__name__}: {err})") from None
    if not isinstance(document, se.SVG):
        raise InputError("is not an SVG document (svgelements finds no <svg> at its root)")
    canvas, to_canvas = _canvas(document)

    strokes: list[Stroke] = []
    notes: list[str] = []
    assumed: list[str] = []
    first_of_id: dict[str, str] = {}
    counts = dict.fromkeys(STROKE_TAGS + SKIPPED_TAGS, 0)
    copies: Counter[str] = Counter()
    counted = SampleCount(limits)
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
        placed = _placed(element, outlines, to_canvas, describe)
        if placed is None:
            notes.append(f"ignored {describe} (no path data)")
            continue
        check_stroke_count(limits, len(strokes) + 1, where=describe)
        stroke, element_notes = _stroke(
            placed, attributes, tag, default_id, describe, clock, counted
        )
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


def _local(tag: Any) -> str:
    """An element's name without its namespace."""
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _read_outlines(root: ET.Element) -> list[Outline | None]:
    """The outline of every ``<path>``, ``<polyline>`` and ``<polygon>`` of the document
    (an InputError naming the first that cannot be read), each element marked with its
    outline's index and its geometry replaced by a stand-in for svgelements."""
    outlines: list[Outline | None] = []
    for element in root.iter():
        tag = _local(element.tag)
        if tag not in _GEOMETRY or not element.tag.startswith((SVG_NS, tag)):
            continue
        attribute, stand_in = _GEOMETRY[tag]
        text = element.get(attribute)
        try:
            if text is None and tag == "path":
                raise InputError("has no 'd'", where="<path>")
            if text is None:
                outline = None
            elif tag == "path":
                outline = parse_path_data(text)
            else:
                outline = parse_points(text)
                if outline is not None and tag == "polygon":
                    outline = closed(outline)
        except PathDataError as err:
            raise InputError(f"'{attribute}' {err}", where=_describe(element, tag)) from None
        element.set(_OUTLINE, str(len(outlines)))
        if text is not None:
            element.set(attribute, stand_in)
        outlines.append(outline)
    return outlines


def _shown(text: Any) -> Any:
    """Attribute text as a message quotes it: at most 40 characters."""
    return text if not isinstance(text, str) or len(text) <= 40 else text[:37] + "..."


def _describe(element: ET.Element, tag: str) -> str:
    """An element as a message names it before svgelements has numbered it: by its id, else
    by the start of its geometry."""
    if element.get("id"):
        return f"<{tag} id='{element.get('id')}'>"
    attribute = _GEOMETRY.get(tag, ("d", ""))[0]
    text = element.get(attribute)
    if text is None:
        return f"<{tag}>"
    return f"<{tag} {attribute}='{_shown(text)}'>"


#: Elements whose content is drawn only where a ``<use>`` (or a reference) names it.
NOT_DRAWN = frozenset(
    "defs symbol clipPath mask pattern marker linearGradient radialGradient filter "
    "metadata title desc style script".split()
)


def _check_copies(root: ET.Element, limits: Limits) -> None:
    """Refuse, before svgelements makes any copy, a document whose ``<use>`` elements would
    copy more than ``limits.max_strokes`` elements in all, or that holds a circle of them.

    An element is drawn once for each path to it from the root, through the parents that
    draw their content and through the ``<use>`` elements that name it or a parent of it;
    the copies are the draws made through a ``<use>``. Counted in topological order
    (Kahn's algorithm), so the walk is linear in the document and nothing is expanded.
    """
    elements = list(root.iter())
    position = {id(e): i for i, e in enumerate(elements)}
    by_id: dict[str, int] = {}
    for i, element in enumerate(elements):
        key = element.get("id")
        if key and key not in by_id:
            by_id[key] = i
    children = [[position[id(child)] for child in element] for element in elements]
    draws_children = [_local(element.tag) not in NOT_DRAWN for element in elements]
    named: list[int | None] = [None] * len(elements)  # what each <use> names
    for i, element in enumerate(elements):
        if _local(element.tag) == "use":
            href = element.get(XLINK_HREF) or element.get("href") or ""
            named[i] = by_id.get(href[1:]) if href.startswith("#") else None
    if all(target is None for target in named):
        return
    incoming = [0] * len(elements)
    for i in range(len(elements)):
        for j in children[i]:
            incoming[j] += 1
        if (target := named[i]) is not None:
            incoming[target] += 1
    draws = [0] * len(elements)  # all draws
    copies = [0] * len(elements)  # the draws made through a <use>
    draws[0] = 1
    ready = [0]
    done = 0
    cap = 1 << 62  # a count past any limit (fan-outs grow exponentially)

    def reached(j: int) -> None:
        incoming[j] -= 1
        if incoming[j] == 0:
            ready.append(j)

    while ready:
        i = ready.pop()
        done += 1
        for j in children[i]:
            if draws_children[i]:
                draws[j] = min(cap, draws[j] + draws[i])
                copies[j] = min(cap, copies[j] + copies[i])
            reached(j)
        if (target := named[i]) is not None:
            draws[target] = min(cap, draws[target] + draws[i])
            copies[target] = min(cap, copies[target] + draws[i])
            reached(target)
    if done < len(elements):
        stuck = next(
            i for i, e in enumerate(elements) if incoming[i] > 0 and _local(e.tag) == "use"
        )
        raise InputError(
            "the <use> refers to an element that holds it: its copies would never end",
            where=_describe(elements[stuck], "use"),
        )
    made = sum(copies)
    if made > limits.max_strokes:
        most = max(range(len(elements)), key=copies.__getitem__)
        raise InputError(
            f"<use> elements draw it {draws[most]} times and make {made} copies of elements "
            f"in all; the limit is {limits.max_strokes}, set by --max-strokes",
            where=_describe(elements[most], _local(elements[most].tag)),
        )


def _placed(
    element: Any, outlines: list[Outline | None], to_canvas: se.Matrix, describe: str
) -> Placed | None:
    """A stroke element's outline on the canvas (None when it holds no path data)."""
    attributes = element.values[se.SVG_STRUCT_ATTRIB]
    try:
        if _OUTLINE in attributes:
            outline = outlines[int(attributes[_OUTLINE])]
            if outline is None:
                return None
            m = se.Matrix(element.transform) * to_canvas
            return Placed(outline, (m.a, m.b, m.c, m.d, m.e, m.f), SAMPLE_SPACING_PX)
        # A <line>: svgelements has its two ends (with their units), on the canvas.
        ends = [tuple(s.end) for s in (element * to_canvas).segments()]
        if not ends:
            return None
        return Placed(line_outline(np.array(ends, dtype=np.float64)), (1, 0, 0, 1, 0, 0), 1.0)
    except PathDataError as err:
        raise InputError(str(err), where=describe) from None


def _canvas(document: se.SVG) -> tuple[tuple[float, float], se.Matrix]:
    """The canvas size and the matrix from svgelements' viewport pixels to canvas pixels.

    The viewBox and the width and height are within :data:`MAX_COORDINATE_PX` (a viewBox
    of 1e219 makes a viewport transform of no size, which cannot be undone)."""
    viewbox = document.viewbox
    bound = MAX_COORDINATE_PX
    if viewbox is not None:
        sizes = (viewbox.x, viewbox.y, viewbox.width, viewbox.height)
        if any(v is None for v in sizes) or not (viewbox.width > 0 and viewbox.height > 0):
            raise InputError(
                "the viewBox must be 'min-x min-y width height' with a positive width and "
                f"height (got {_shown(document.values.get(se.SVG_ATTR_VIEWBOX))!r})",
                where="<svg>",
            )
        if not max(abs(float(v)) for v in sizes) <= bound:
            raise InputError(
                f"the viewBox must be within ±{bound:g} "
                f"(got {_shown(document.values.get(se.SVG_ATTR_VIEWBOX))!r})",
                where="<svg>",
            )
    if not (document.width > 0 and document.height > 0):
        raise InputError("the <svg> width and height must be positive", where="<svg>")
    if not (document.width <= bound and document.height <= bound):
        raise InputError(f"the <svg> width and height must be at most {bound:g} px", where="<svg>")
    if viewbox is None:
        check_canvas(float(document.width), float(document.height), where="<svg>")
        return (float(document.width), float(document.height)), se.Matrix()
    check_canvas(float(viewbox.width), float(viewbox.height), where="<svg> viewBox")
    # svgelements maps the viewBox onto the viewport; undo that, keeping user units.
    viewport = se.Matrix(document.viewbox_transform)
    if not abs(viewport.a * viewport.d - viewport.b * viewport.c) > 0:
        raise InputError("the viewBox and the viewport size give no area to draw in", where="<svg>")
    to_canvas = ~viewport * se.Matrix.translate(-viewbox.x, -viewbox.y)
    return (float(viewbox.width), float(viewbox.height)), to_canvas


def _stroke(
    placed: Placed,
    attributes: dict[str, Any],
    tag: str,
    default_id: str,
    describe: str,
    clock: float,
    counted: SampleCount,
) -> tuple[Stroke, list[str]]:
    """One stroke element, from its outline on the canvas, and the notes it gives rise to;
    its samples are counted (``counted``) before they are made."""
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
    outline = placed.outline
    if outline.kinds[0] != MOVE:
        raise InputError("path data must start with a moveto (M or m)", where=where(" d"))
    n_subpaths = outline.n_subpaths
    if n_subpaths > 1:
        notes.append(
            f"{describe} has {n_subpaths} subpaths: read as one stroke, the pen jumping "
            "between them"
        )
    asked = placed.n_samples()  # from bounds of the curves' lengths: cheap, never short
    if asked > counted.room():
        asked = placed.n_samples(precise=True)
    counted.check(asked, where())
    sampled = placed.sample()
    counted.total += len(sampled.points)
    points, node_at, arc = sampled.points, sampled.node_at, sampled.arc
    n_nodes = outline.n_nodes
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

    check_samples(points, times, sample_where or (lambda i: where()), pressure)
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
