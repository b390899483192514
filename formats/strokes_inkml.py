"""InkML (W3C Ink Markup Language 2011) traces, read into a :class:`Sketch`.

Conventions (``STROKE_FORMATS.md`` has the details):

- Every pen-down ``<trace>`` outside ``<definitions>`` is a stroke, in document order
  (inside ``<traceGroup>`` elements too); ``type="penUp"`` traces are passed over with a note.
  Elements may be in the InkML namespace ``http://www.w3.org/2003/InkML`` or in none.
- A trace's ``<traceFormat>`` names the channels of its points, in order. It is the
  format of the ``<context>`` the trace's (or an enclosing trace group's) ``contextRef``
  names, else of the last ``<context>`` at the top of the document before it, else the
  document's first ``<traceFormat>``, else InkML's default, X Y. A context gives its
  format directly, through ``traceFormatRef``, through its ``<inkSource>`` (or
  ``inkSourceRef``) or through its own ``contextRef``.
- Channels read: X and Y (required), T (time: ``units`` ``s``, ``ms`` (the default) or
  ``us``) and F (force: pressure ``(F - min) / (max - min)`` with the channel's ``min``
  (default 0) and ``max`` (default the trace's largest F), clipped to [0, 1]); the others
  are skipped. ``'`` and ``"`` before a value make it a first or second difference, ``!``
  explicit again; a prefix holds for its channel until the next one.
- X and Y are device units, +y down. A ``resolution`` ``<channelProperty>`` in a length
  unit (``1/in``, ``1/cm``, ``1/mm``), or a channel whose ``units`` are a length, converts
  them to CSS pixels (96 per inch), which also squares up devices whose X and Y
  resolutions differ; otherwise one device unit is one pixel. The canvas is then the
  traces' bounding box padded by 10 % on each side, shifted to start at (0, 0).
- Times are seconds from the document's first T value (its earliest), so a device clock
  counting from 1970 still starts the sketch at 0. A trace without T is drawn at constant
  speed over :data:`TRACE_DURATION_S`, starting when the trace before it ends (a trace's
  ``timeOffset`` is not used).
- Each stroke is ``kind="auto"`` with no body line and ``key_time`` its first time.
"""

from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.sketch import AUTO, FloatArray, Sketch, Stroke

from .files import read_input
from .stroke_fields import SampleCount, check_samples, check_stroke_count
from .strokes_quickdraw import padded_canvas
from .strokes_xml import parse_xml

INKML_NS = "http://www.w3.org/2003/InkML"
XML_ID = "{http://www.w3.org/XML/1998/namespace}id"
#: Seconds per unit of the T channel, by its ``units``.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
DEFAULT_TIME_UNITS = "ms"
#: CSS pixels per length unit (96 per inch).
PX_PER_UNIT = {"px": 1.0, "in": 96.0, "cm": 96.0 / 2.54, "mm": 96.0 / 25.4, "pt": 96.0 / 72.0}
#: How long a trace without a T channel takes to draw (seconds).
TRACE_DURATION_S = 1.0

NO_TIME_NOTE = "no T (time) channel: traces drawn at constant speed, 1 s each, one after another"

_VALUE = re.compile(r"""\s*([!'"]?)\s*(?:([-+]?\s*(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|([TF]))""")


@dataclass(frozen=True)
class _TraceFormat:
    """What the points of a trace hold and how to convert them."""

    channels: tuple[str, ...]  # the regular channels, in point order
    n_intermittent: int
    px_per_unit: tuple[float, float]  # X, Y device units -> canvas pixels
    seconds_per_unit: float | None  # None: no T channel
    force_range: tuple[float, float | None] | None  # (min, max or None); None: no F channel


_XY_FORMAT = _TraceFormat(("X", "Y"), 0, (1.0, 1.0), None, None)


def _where(stroke_id: str, index: int, sub: str = "") -> str:
    """Where a trace (or a point of it, ``sub=", point 3"``) is, for messages."""
    return f"stroke {stroke_id!r} (<trace> {index}{sub})"


Where = Callable[..., str]


def _where_point(where: Where, i: int) -> str:
    """Where point ``i`` of a trace is (the stroke's samples are its points)."""
    return where(f", point {i}")


def read_sketch_inkml(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> Sketch:
    """Read an InkML file (InputError naming the file and the trace in it), within
    ``limits``."""
    path = Path(path)
    return read_input(path, lambda data: decode_sketch_inkml(data, limits=limits), limits=limits)


def decode_sketch_inkml(data: bytes | str, *, limits: Limits = DEFAULT_LIMITS) -> Sketch:
    """A :class:`Sketch` from the text of an InkML file.

    Parameters
    ----------
    data : bytes or str
        The InkML document (bytes are decoded as its XML declaration says), parsed without
        entities or DTDs (:func:`~.strokes_xml.parse_xml`).
    limits : Limits
        The traces and their points are counted against them before they are decoded.

    Returns
    -------
    Sketch
        One stroke per pen-down trace, on a canvas fitted to them.
    """
    root = parse_xml(data)
    if _name(root) != "ink":
        local = root.tag.rsplit("}", 1)[-1]
        raise InputError(f"is not an InkML document (the root element is <{local}>)")
    resolver = _Resolver(root)

    decoded = []
    notes = []
    first_of_id: dict[str, int] = {}
    traces = resolver.traces()
    check_stroke_count(limits, sum(t.get("type") != "penUp" for t, _ in traces))
    counted = SampleCount(limits)
    for index, (trace, trace_format) in enumerate(traces):
        stroke_id = trace.get(XML_ID) or trace.get("id") or f"trace{index}"
        where = partial(_where, stroke_id, index)
        if trace.get("type") == "penUp":
            notes.append(f"ignored <trace> {index} (type='penUp': the pen was lifted)")
            continue
        if stroke_id in first_of_id:
            raise InputError(
                f"id {stroke_id!r} is also the id of <trace> {first_of_id[stroke_id]}",
                where=where(),
            )
        first_of_id[stroke_id] = index
        text = trace.text or ""
        counted.add(text.count(",") + 1, where())
        values = _decode_trace(text, trace_format, where)
        decoded.append((stroke_id, where, trace_format, values))
    if not decoded:
        raise InputError("has no <trace> to read as a stroke")

    # The earliest T, not merely the first: times that decrease (refused, located at the
    # point) are then still reported on a clock that starts at 0.
    timed = [
        values[:, trace_format.channels.index("T")].min() * trace_format.seconds_per_unit
        for _, _, trace_format, values in decoded
        if trace_format.seconds_per_unit is not None
    ]
    origin = min(timed) if timed else 0.0
    untimed = len(decoded) - len(timed)
    assumed: list[str] = []
    if untimed == len(decoded):
        assumed.append(NO_TIME_NOTE)
    elif untimed:
        assumed.append(
            f"{untimed} of {len(decoded)} traces have no T (time) channel: each drawn at "
            "constant speed over 1 s, starting when the trace before it ends"
        )

    samples = []
    clock = 0.0
    for stroke_id, where, trace_format, values in decoded:
        with np.errstate(all="ignore"):  # device values of 1e300 in inches: refused just below
            points, times, pressure = _samples(values, trace_format, origin, clock, where)
        check_samples(points, times, partial(_where_point, where), pressure)
        samples.append((stroke_id, where, points, times, pressure))
        clock = float(times[-1])
    canvas, shift = padded_canvas([points for _, _, points, _, _ in samples])
    strokes = tuple(
        Stroke(
            id=stroke_id,
            kind=AUTO,
            points=points + shift,
            times=times,
            pressure=pressure,
            key_time=float(times[0]),
            where=where(),
            sample_where=partial(_where_point, where),
        )
        for stroke_id, where, points, times, pressure in samples
    )
    return Sketch(
        canvas=canvas,
        fps=None,
        views={},
        body_lines={},
        strokes=strokes,
        notes=tuple(notes),
        warnings=tuple(assumed),
    )


def _samples(
    values: FloatArray, trace_format: _TraceFormat, origin: float, clock: float, where: Where
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """A decoded trace's points (canvas pixels before the shift), times and pressure."""
    column = {name: values[:, i] for i, name in enumerate(trace_format.channels)}
    points = np.column_stack([column["X"], column["Y"]]) * trace_format.px_per_unit
    if trace_format.seconds_per_unit is None:
        steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
        arc = np.concatenate(([0.0], np.cumsum(steps)))
        progress = arc / arc[-1] if arc[-1] > 0 else np.linspace(0.0, 1.0, arc.shape[0])
        times = clock + TRACE_DURATION_S * progress
    else:
        t = column["T"]
        recorded = t * trace_format.seconds_per_unit
        # Differences within the trace first, so a large device clock loses no precision.
        times = (t - t[0]) * trace_format.seconds_per_unit + (recorded[0] - origin)
    pressure = None
    if trace_format.force_range is not None:
        low, high = trace_format.force_range
        force = column["F"]
        top = float(force.max()) if high is None else high
        if top > low:
            pressure = np.clip((force - low) / (top - low), 0.0, 1.0)
        else:
            pressure = np.zeros_like(force)
    return points, times, pressure


#: Value prefixes, by the codes the decoder gives them: 0 none (the channel's prefix holds),
#: 1 ``!`` explicit, 2 ``'`` first difference, 3 ``"`` second difference.
_PREFIXES = ("", "!", "'", '"')
NONE, EXPLICIT, FIRST, SECOND = range(4)
#: A trace's text is decoded this many characters at a time (split at a point's end), so
#: the first bad point of a large trace is found and named without reading the rest.
_CHUNK_CHARS = 1 << 22

IntArray = NDArray[np.int8]


@dataclass
class _Decoding:
    """Where the decoding of a trace is between chunks: each channel's prefix in force,
    the last two points decoded (second differences need them), the points so far."""

    n: int
    modes: list[int] = field(default_factory=list)
    last: list[FloatArray] = field(default_factory=list)
    count: int = 0

    def __post_init__(self) -> None:
        self.modes = [EXPLICIT] * self.n


def _decode_trace(text: str, trace_format: _TraceFormat, where: Where) -> FloatArray:
    """The points of a trace, ``(N, channels)``, differences resolved.

    A prefix sets how its channel's values read until the next prefix: ``!`` explicit (the
    start), ``'`` first differences (``x[i] = x[i-1] + d``), ``"`` second differences
    (``x[i] = 2 x[i-1] - x[i-2] + d``; right after the first point, ``x[1] = x[0] + d``).

    Chunks of points are read by numpy (:func:`_fast_values`) and their differences
    resolved a run of one prefix at a time, so time grows linearly with the trace; a chunk
    numpy cannot read is read point by point (:func:`_point_by_point`), which names the
    first point it cannot read.
    """
    if not text.strip():
        raise InputError("the stroke has no samples", where=where())
    n = len(trace_format.channels)
    most = n + trace_format.n_intermittent
    state = _Decoding(n)
    parts = []
    with np.errstate(all="ignore"):  # a value of 1e999 is refused below, as not finite
        for chunk in _chunks(text):
            fast = _fast_values(chunk, n, most)
            codes, values = fast or _point_by_point(chunk, trace_format, where, state.count)
            parts.append(_resolve(codes, values, state, where))
    rows = np.concatenate(parts)
    bad = ~np.isfinite(rows).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError("not a finite number (NaN or infinity)", where=where(f", point {i}"))
    return rows


def _chunks(text: str) -> Iterator[str]:
    """The text in pieces of about :data:`_CHUNK_CHARS`, each ending at a point's end."""
    start = 0
    while start <= len(text):
        end = text.find(",", start + _CHUNK_CHARS)
        if end < 0:
            yield text[start:]
            return
        yield text[start:end]
        start = end + 1


#: The characters the fast reader takes (ASCII white space, commas, numbers, prefixes and
#: T/F), deleted to see whether a chunk holds any other.
_FAST_CHARACTERS = str.maketrans("", "", " \t\n\r,0123456789.eE+-!'\"TF")
_SPACES = str.maketrans("\t\n\r", "   ")
#: The marks prefixes become: a value starts after each.
_MARKS = {"!": "\x01", "'": "\x02", '"': "\x03"}
_MARK_WITHOUT_VALUE = re.compile("[\x01\x02\x03][\x01\x02\x03,]")


def _fast_values(chunk: str, n: int, most: int) -> tuple[IntArray, FloatArray] | None:
    """The prefix codes and values ``(P, n)`` of a chunk's points, read by numpy after text
    replacements (string methods only: regular expressions cost more than the reading)
    that split the values as the grammar does and put a prefix code before each; None
    where the chunk is not plainly regular (the point-by-point reader then reads it, or
    names what is wrong)."""
    if chunk.translate(_FAST_CHARACTERS):
        return None
    # A sign starts a value (``1-2`` is 1 and -2), except in an exponent (``1e-2``).
    text = chunk.translate(_SPACES)
    for sign in "-+":
        if sign in text:
            text = text.replace(sign, f" {sign}")
            for exponent in (f"e {sign}", f"E {sign}"):
                if exponent in text:
                    text = text.replace(exponent, exponent.replace(" ", ""))
    text = text.strip()
    if not any(c in text for c in "!'\"TF"):  # explicit values only: no codes needed
        table = _load_table(text)
        if table is None or not n <= table.shape[1] <= most:
            return None
        return np.zeros((table.shape[0], n), dtype=np.int8), table[:, :n]
    # Every value gets a code: \x00 marks where a value starts, a prefix's mark replaces it.
    text = text.replace("T", " T ").replace("F", " F ")
    for prefix, mark in _MARKS.items():
        text = text.replace(prefix, f" {mark}")
    for mark in _MARKS.values():
        while f"{mark} " in text:  # the value follows its prefix
            text = text.replace(f"{mark} ", mark)
    text = text.strip()
    if text.endswith(tuple(_MARKS.values())) or _MARK_WITHOUT_VALUE.search(text):
        return None  # a prefix without a value: the point-by-point reader says where
    text = "\x00" + text.replace(" ", " \x00").replace(",", ",\x00")
    for old, new in (
        ("\x00 ", " "),  # a run of white space: one mark, at the value after it
        ("\x00,", ","),
        ("\x00\x01", "\x01"),
        ("\x00\x02", "\x02"),
        ("\x00\x03", "\x03"),
        ("\x00", "0 "),
        ("\x01", "1 "),
        ("\x02", "2 "),
        ("\x03", "3 "),
        ("T", "1"),
        ("F", "0"),
    ):
        text = text.replace(old, new)
    table = _load_table(text)
    if table is None or table.shape[1] % 2 or not n <= table.shape[1] // 2 <= most:
        return None
    codes = table[:, 0 : 2 * n : 2]
    if not np.isin(codes, (NONE, EXPLICIT, FIRST, SECOND)).all():
        return None
    return codes.astype(np.int8), table[:, 1 : 2 * n : 2]


def _load_table(text: str) -> FloatArray | None:
    """The rows (one a point, ``,`` between them) of white-space separated numbers; None
    when numpy cannot read them, when the rows differ in length or a point is empty."""
    n_points = text.count(",") + 1
    if not text.strip():
        return None
    try:
        table = np.loadtxt(
            io.StringIO(text.replace(",", "\n")), dtype=np.float64, ndmin=2, comments=None
        )
    except ValueError:
        return None
    return table if table.shape[0] == n_points else None


def _point_by_point(
    chunk: str, trace_format: _TraceFormat, where: Where, offset: int
) -> tuple[IntArray, FloatArray]:
    """The prefix codes and values of a chunk's points read one by one by the grammar's
    regular expression; the first point it cannot read is an InputError naming it."""
    n = len(trace_format.channels)
    most = n + trace_format.n_intermittent
    channels = " ".join(trace_format.channels)
    counted = f"{n} channels ({channels})" if most == n else f"{n} to {most} values ({channels} …)"
    points = chunk.split(",")
    codes = np.zeros((len(points), n), dtype=np.int8)
    values = np.empty((len(points), n), dtype=np.float64)
    for i, point in enumerate(points):
        at = where(f", point {offset + i}")
        pairs = _point_values(point, at)
        if not n <= len(pairs) <= most:
            raise InputError(
                f"a point has {len(pairs)} values but the traceFormat has {counted}", where=at
            )
        for c, (prefix, value) in enumerate(pairs[:n]):
            codes[i, c] = _PREFIXES.index(prefix)
            values[i, c] = value
    return codes, values


def _resolve(codes: IntArray, values: FloatArray, state: _Decoding, where: Where) -> FloatArray:
    """The points of a chunk, ``(P, n)``: each channel's differences resolved, a run of one
    prefix at a time (a run's values are cumulative sums), continuing ``state``."""
    n_points, n = values.shape
    rows = np.empty_like(values)
    index = np.arange(n_points)
    for c in range(n):
        # The prefix in force at each point: the last one given, on this chunk or before.
        given = codes[:, c] != NONE
        last_given = np.maximum.accumulate(np.where(given, index, -1))
        mode = np.where(last_given >= 0, codes[np.maximum(last_given, 0), c], state.modes[c])
        starts = np.flatnonzero(np.diff(mode, prepend=-1))
        history = [float(r[c]) for r in state.last]  # the last two values decoded, oldest first
        for a, b in zip(starts, [*starts[1:], n_points], strict=True):
            v = values[a:b, c]
            m = int(mode[a])
            if m == EXPLICIT:
                out = v
            elif state.count + a == 0:
                raise InputError(
                    f"the first point is a difference ({_PREFIXES[m]}); a trace starts with "
                    "explicit values",
                    where=where(", point 0"),
                )
            elif m == FIRST:
                out = np.cumsum(np.concatenate(([history[-1]], v)))[1:]
            else:
                # x[i] = 2 x[i-1] - x[i-2] + d: the step grows by d; after the first point
                # the step before is 0 (x[1] = x[0] + d).
                step = history[-1] - history[-2] if len(history) > 1 else 0.0
                out = history[-1] + np.cumsum(step + np.cumsum(v))
            rows[a:b, c] = out
            history = [*history, *map(float, out[-2:])][-2:]
        state.modes[c] = int(mode[-1])
    state.last = [*state.last, *rows[-2:]][-2:]
    state.count += n_points
    return rows


def _point_values(point: str, where: str) -> list[tuple[str, float]]:
    """The ``(prefix, value)`` pairs of one point: ``T``/``F`` read as 1/0."""
    values = []
    pos, end = 0, len(point.rstrip())
    while pos < end:
        match = _VALUE.match(point, pos)
        if match is None:
            raise InputError(
                f"cannot read {point[pos:end].strip()[:12]!r} (values are numbers, each "
                """perhaps after a ', " or ! prefix)""",
                where=where,
            )
        prefix, number, boolean = match.groups()
        value = float(re.sub(r"\s", "", number)) if number else float(boolean == "T")
        values.append((prefix, value))
        pos = match.end()
    return values


class _Resolver:
    """Finds the traces of a document and the trace format each one uses."""

    def __init__(self, root: ET.Element):
        self.root = root
        self.by_id = {key: e for e in root.iter() if (key := e.get(XML_ID) or e.get("id"))}
        self.parent = {child: parent for parent in root.iter() for child in parent}
        self.formats: dict[int, _TraceFormat] = {}
        first = next((e for e in root.iter() if _name(e) == "traceFormat"), None)
        self.default = _XY_FORMAT if first is None else self.trace_format(first)

    def traces(self) -> list[tuple[ET.Element, _TraceFormat]]:
        """The drawn traces in document order, each with its format (a walk with a stack of
        trace groups, not recursion: nesting has no bound of the interpreter's)."""
        found: list[tuple[ET.Element, _TraceFormat]] = []
        stack = [(iter(self.root), self.default, True)]
        while stack:
            children, current, at_root = stack[-1]
            child = next(children, None)
            if child is None:
                stack.pop()
                continue
            name = _name(child)
            if name == "context" and at_root:
                current = self.context_format(child) or current
                stack[-1] = (children, current, at_root)
            elif name == "traceGroup":
                stack.append((iter(child), self.referenced(child) or current, False))
            elif name == "trace":
                found.append((child, self.referenced(child) or current))
        return found

    def referenced(self, element: ET.Element) -> _TraceFormat | None:
        """The format of the context an element's ``contextRef`` names, if it has one."""
        ref = element.get("contextRef")
        if ref is None:
            return None
        return self.context_format(self.lookup(ref, "context", element))

    def context_format(self, context: ET.Element) -> _TraceFormat | None:
        """The format a ``<context>`` gives, or None when it leaves the format as it was
        (a chain of ``contextRef`` followed in a loop, a circle refused)."""
        seen: set[int] = set()
        while True:
            if id(context) in seen:
                raise InputError(
                    "contexts refer to each other in a circle", where=_describe(context)
                )
            seen.add(id(context))
            own = _child(context, "traceFormat")
            if own is not None:
                return self.trace_format(own)
            if context.get("traceFormatRef"):
                found = self.lookup(context.get("traceFormatRef", ""), "traceFormat", context)
                return self.trace_format(found)
            source = _child(context, "inkSource")
            if source is None and context.get("inkSourceRef"):
                source = self.lookup(context.get("inkSourceRef", ""), "inkSource", context)
            if source is not None and (inner := _child(source, "traceFormat")) is not None:
                return self.trace_format(inner)
            if not context.get("contextRef"):
                return None
            context = self.lookup(context.get("contextRef", ""), "context", context)

    def lookup(self, ref: str, kind: str, referrer: ET.Element) -> ET.Element:
        found = self.by_id.get(ref.lstrip("#"))
        if found is None or _name(found) != kind:
            raise InputError(f"{ref!r} names no <{kind}>", where=_describe(referrer))
        return found

    def trace_format(self, element: ET.Element) -> _TraceFormat:
        if id(element) not in self.formats:
            self.formats[id(element)] = self._parse_format(element)
        return self.formats[id(element)]

    def _parse_format(self, element: ET.Element) -> _TraceFormat:
        where = _describe(element)
        regular: list[ET.Element] = []
        intermittent: list[ET.Element] = []
        for child in element:
            name = _name(child)
            if name == "channel":
                regular.append(child)
            elif name in ("regularChannels", "intermittentChannels"):
                group = regular if name == "regularChannels" else intermittent
                group.extend(c for c in child if _name(c) == "channel")
        channel = {c.get("name", ""): c for c in regular}
        if "X" not in channel or "Y" not in channel:
            raise InputError("the traceFormat has no X and Y channels", where=where)
        resolutions = self.resolutions(element)
        px_per_unit = (
            _px_per_unit(channel["X"], resolutions.get("X")),
            _px_per_unit(channel["Y"], resolutions.get("Y")),
        )
        seconds = None
        if "T" in channel:
            units = channel["T"].get("units", DEFAULT_TIME_UNITS)
            if units not in TIME_UNITS:
                raise InputError(
                    f"the T channel's units {units!r} are not a time unit (s, ms or us)",
                    where=where,
                )
            seconds = TIME_UNITS[units]
        force = None
        if "F" in channel:
            low = _float_attribute(channel["F"], "min", where)
            force = (0.0 if low is None else low, _float_attribute(channel["F"], "max", where))
        return _TraceFormat(
            channels=tuple(c.get("name", "") for c in regular),
            n_intermittent=len(intermittent),
            px_per_unit=px_per_unit,
            seconds_per_unit=seconds,
            force_range=force,
        )

    def resolutions(self, trace_format: ET.Element) -> dict[str, tuple[float, str | None]]:
        """Channel name -> (resolution, its units), from the ``<channelProperties>`` beside
        the trace format (in its ``<inkSource>``)."""
        parent = self.parent.get(trace_format)
        found: dict[str, tuple[float, str | None]] = {}
        if parent is None:
            return found
        for group in (c for c in parent if _name(c) == "channelProperties"):
            for prop in (p for p in group if _name(p) == "channelProperty"):
                if prop.get("name") == "resolution" and prop.get("channel"):
                    value = _float_attribute(prop, "value", _describe(prop))
                    if value is not None and value > 0:
                        found[prop.get("channel", "")] = (value, prop.get("units"))
        return found


def _px_per_unit(channel: ET.Element, resolution: tuple[float, str | None] | None) -> float:
    """Canvas pixels per device unit of an X or Y channel."""
    units = channel.get("units")
    if resolution is not None:
        value, per = resolution
        length = per[2:] if per is not None and per.startswith("1/") else units
        if length in PX_PER_UNIT:
            return PX_PER_UNIT[length] / value
    return PX_PER_UNIT.get(units or "", 1.0)


def _float_attribute(element: ET.Element, name: str, where: str) -> float | None:
    text = element.get(name)
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        raise InputError(
            f"{name}={text!r} of <{_name(element)}> is not a number", where=where
        ) from None


def _name(element: ET.Element) -> str | None:
    """The local name of an InkML (or namespace-less) element; None for other namespaces."""
    tag = element.tag
    if not isinstance(tag, str):
        return None
    if tag.startswith("{"):
        namespace, _, local = tag[1:].partition("}")
        return local if namespace == INKML_NS else None
    return tag


def _child(element: ET.Element, name: str) -> ET.Element | None:
    return next((c for c in element if _name(c) == name), None)


def _describe(element: ET.Element) -> str:
    key = element.get(XML_ID) or element.get("id")
    return f"<{_name(element)} xml:id='{key}'>" if key else f"<{_name(element)}>"
