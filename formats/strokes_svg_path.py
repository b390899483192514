"""SVG path data (``d``) and point lists (``points``), parsed and sampled with numpy.

The SVG reader lets svgelements work out the document (groups, transforms, ``<use>``, the
viewBox) and reads each stroke's geometry itself: svgelements makes a Python object of
every segment and samples them one at a time, minutes for a path of a few megabytes;
here a path is a few arrays, and its curves are sampled together in batches.

Segments follow SVG 1.1 (§8.3) as svgelements reads them: a moveto starts the list (and
each subpath), the pairs after it are lines, ``Z`` closes back to the subpath's start (a
segment of its own, even of no length), ``S``/``T`` reflect the control point before them.
An arc whose radii are zero, or whose ends coincide, is a straight line (SVG F.6.2);
radii too small to reach its end are scaled up (F.6.6).

A stroke's *nodes* are its start point and the end of each segment; a line keeps its end,
and each curve (arc, quadratic or cubic Bézier) is sampled at equal steps of canvas arc
length, about every ``spacing`` pixels, at least twice.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.sketch import FloatArray

from .stroke_fields import MAX_COORDINATE_PX

# Segment kinds: the curves are those from QUADRATIC on.
MOVE, LINE, CLOSE, QUADRATIC, CUBIC, ARC = range(6)

#: Dense parameter steps per sample, for the table that inverts a curve's arc length.
ARC_STEPS_PER_SAMPLE = 16
#: The samples a curve's table is that dense for: a longer curve (over 8,000 px at the
#: reader's 2 px spacing, far beyond any canvas) gets a table of this many times
#: :data:`ARC_STEPS_PER_SAMPLE` points, enough to place its samples within 0.01 px, at a
#: cost that no longer grows with its length.
DENSE_TABLE_SAMPLES = 4096
#: Chords a curve's length is first estimated with (to count its samples before any is
#: made).
ESTIMATE_STEPS = 64
#: Dense points evaluated at once (bounds the temporary arrays of a long path).
BATCH_POINTS = 1 << 20

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: A number, or any other character that is not a separator (float() refuses it).
_TOKENS = re.compile(rf"{_NUMBER}|[^\s,]")
_COMMANDS = re.compile(r"([MmZzLlHhVvCcSsQqTtAa])")
_SEPARATORS = re.compile(r"[\s,]*")
_SEP = r"[\s,]*"
_ARC_ARGUMENTS = re.compile(
    rf"{_SEP}({_NUMBER}){_SEP}({_NUMBER}){_SEP}({_NUMBER}){_SEP}([01]){_SEP}([01])"
    rf"{_SEP}({_NUMBER}){_SEP}({_NUMBER})"
)
#: Numbers each command takes (one set; more sets repeat it).
_ARITY = {"m": 2, "l": 2, "h": 1, "v": 1, "c": 6, "s": 4, "q": 4, "t": 2, "a": 7, "z": 0}

IntArray = NDArray[np.int8]


class PathDataError(ValueError):
    """Path data that does not parse (the reader says where, in its own words)."""


@dataclass(frozen=True)
class Outline:
    """A stroke's segments in its own user units, before any transform.

    Attributes
    ----------
    kinds : (S,) int8
        ``MOVE``, ``LINE``, ``CLOSE``, ``QUADRATIC``, ``CUBIC`` or ``ARC``; the first is a
        ``MOVE``.
    ends : (S, 2) float
        Where each segment ends (segment ``j`` starts where ``j - 1`` ends).
    controls : (S, 4) float
        Bézier control points: ``(c1x, c1y, c2x, c2y)`` for a cubic, ``(cx, cy, ·, ·)``
        for a quadratic; arcs: ``(rx, ry, x-axis rotation in radians, large-arc | 2 *
        sweep)``.
    """

    kinds: IntArray
    ends: FloatArray
    controls: FloatArray

    @property
    def n_nodes(self) -> int:
        return int(self.kinds.shape[0])

    @property
    def n_subpaths(self) -> int:
        return int(np.count_nonzero(self.kinds == MOVE))


def parse_path_data(d: str) -> Outline | None:
    """The outline of path data ``d``; None when it holds no segment (white space only).

    The first segment is a ``MOVE`` only when the data starts with a moveto (the reader
    says, for the stroke, that it must).

    Raises
    ------
    PathDataError
        Anything that does not follow the grammar, or a coordinate beyond
        :data:`MAX_COORDINATE_PX`.
    """
    parts = _COMMANDS.split(d)
    if len(parts) == 1 and not parts[0].strip(" \t\r\n,"):
        return None
    if parts[0].strip(" \t\r\n"):
        raise PathDataError("is not valid path data")
    builder = _Builder()
    for letter, arguments in zip(parts[1::2], parts[2::2], strict=True):
        builder.command(letter, arguments)
    return builder.outline()


def parse_points(text: str) -> Outline | None:
    """The outline of a ``<polyline>``'s (or ``<polygon>``'s) ``points``: a moveto to the
    first point and lines to the others; None when it holds no point.

    Raises
    ------
    PathDataError
        Text other than numbers, an odd count of numbers, or a number out of range.
    """
    try:
        numbers = np.array(_numbers(text), dtype=np.float64)
    except ValueError:
        raise PathDataError("is not a list of numbers") from None
    if not numbers.size:
        return None
    if numbers.size % 2:
        raise PathDataError(f"holds {numbers.size} numbers; each point is two, x and y")
    ends = numbers.reshape(-1, 2)
    _check_range(ends)
    kinds = np.full(len(ends), LINE, dtype=np.int8)
    kinds[0] = MOVE
    return Outline(kinds, ends, np.zeros((len(ends), 4)))


def closed(outline: Outline) -> Outline:
    """A polygon's outline: the polyline's, with a closing segment back to its start."""
    return Outline(
        np.append(outline.kinds, np.int8(CLOSE)),
        np.vstack([outline.ends, outline.ends[:1]]),
        np.vstack([outline.controls, np.zeros((1, 4))]),
    )


def line_outline(points: FloatArray) -> Outline:
    """An outline of straight segments through ``points (N, 2)``."""
    kinds = np.full(len(points), LINE, dtype=np.int8)
    kinds[0] = MOVE
    return Outline(kinds, np.asarray(points, dtype=np.float64), np.zeros((len(points), 4)))


def _numbers(text: str) -> list[float]:
    """The numbers of an argument list, separated by white space or commas (a sign or a
    second decimal point starts the next); anything else is a ValueError (``float`` of
    the stray character)."""
    return list(map(float, _TOKENS.findall(text)))


def _check_range(values: FloatArray) -> None:
    """Refuse a coordinate beyond :data:`MAX_COORDINATE_PX` (or not a number)."""
    magnitude = np.abs(values)
    if values.size and not magnitude.max() <= MAX_COORDINATE_PX:  # NaN is refused too
        worst = float(values.flat[np.argmax(np.where(magnitude <= MAX_COORDINATE_PX, 0, 1))])
        raise PathDataError(
            f"reaches the coordinate {worst:.6g}, beyond the ±{MAX_COORDINATE_PX:g} "
            "sketchanim reads"
        )


class _Builder:
    """Path data read command by command, segment by segment, in Python floats (numpy
    arrays of a few numbers cost more than the arithmetic); the arrays are made once."""

    def __init__(self) -> None:
        self.kinds: list[int] = []
        self.ends: list[float] = []  # x, y a segment
        self.controls: list[float] = []  # four a segment
        self.x = self.y = 0.0  # the current point
        self.start_x = self.start_y = 0.0  # the current subpath's start
        self.last_kind = MOVE
        self.control_x = self.control_y = 0.0  # the last Bézier control point (S, T)

    def outline(self) -> Outline:
        ends = np.array(self.ends, dtype=np.float64).reshape(-1, 2)
        controls = np.array(self.controls, dtype=np.float64).reshape(-1, 4)
        _check_range(ends)
        beziers = np.isin(self.kinds, (QUADRATIC, CUBIC))
        _check_range(controls[beziers])
        _check_range(controls[np.equal(self.kinds, ARC), :2])
        return Outline(np.array(self.kinds, dtype=np.int8), ends, controls)

    def segment(self, kind: int, x: float, y: float, *controls: float) -> None:
        self.kinds.append(kind)
        self.ends += (x, y)
        self.controls += controls or (0.0, 0.0, 0.0, 0.0)
        self.x, self.y = x, y
        self.last_kind = kind

    def command(self, letter: str, arguments: str) -> None:
        lower = letter.lower()
        relative = letter.islower()
        if lower == "a":
            self.arcs(arguments, relative)
            return
        try:
            values = _numbers(arguments)
        except ValueError:
            raise PathDataError("is not valid path data") from None
        if lower == "z":
            if values:
                raise PathDataError("is not valid path data")
            self.segment(CLOSE, self.start_x, self.start_y)
            return
        arity = _ARITY[lower]
        if not values or len(values) % arity:
            raise PathDataError("is not valid path data")
        for k in range(0, len(values), arity):
            self.one(lower, relative, values[k : k + arity], first=k == 0)

    def one(self, lower: str, relative: bool, v: list[float], *, first: bool) -> None:
        """One set of a command's numbers: one segment."""
        dx, dy = (self.x, self.y) if relative else (0.0, 0.0)
        if lower == "m":
            if first:
                self.segment(MOVE, v[0] + dx, v[1] + dy)
                self.start_x, self.start_y = self.x, self.y
            else:  # the pairs after a moveto are lines
                self.segment(LINE, v[0] + dx, v[1] + dy)
        elif lower == "l":
            self.segment(LINE, v[0] + dx, v[1] + dy)
        elif lower == "h":
            self.segment(LINE, v[0] + dx, self.y)
        elif lower == "v":
            self.segment(LINE, self.x, v[0] + dy)
        elif lower == "c":
            c2x, c2y = v[2] + dx, v[3] + dy
            self.segment(CUBIC, v[4] + dx, v[5] + dy, v[0] + dx, v[1] + dy, c2x, c2y)
            self.control_x, self.control_y = c2x, c2y
        elif lower == "s":
            # The first control point reflects the one before, after a cubic (SVG 1.1 §8.3.6).
            c1x, c1y = self.reflected(CUBIC)
            c2x, c2y = v[0] + dx, v[1] + dy
            self.segment(CUBIC, v[2] + dx, v[3] + dy, c1x, c1y, c2x, c2y)
            self.control_x, self.control_y = c2x, c2y
        elif lower == "q":
            cx, cy = v[0] + dx, v[1] + dy
            self.segment(QUADRATIC, v[2] + dx, v[3] + dy, cx, cy, 0.0, 0.0)
            self.control_x, self.control_y = cx, cy
        else:  # "t"
            cx, cy = self.reflected(QUADRATIC)
            self.segment(QUADRATIC, v[0] + dx, v[1] + dy, cx, cy, 0.0, 0.0)
            self.control_x, self.control_y = cx, cy

    def reflected(self, kind: int) -> tuple[float, float]:
        """The last control point reflected about the current point, when the segment
        before is of ``kind``; else the current point (SVG 1.1 §8.3.6, §8.3.7)."""
        if self.last_kind != kind:
            return self.x, self.y
        return 2 * self.x - self.control_x, 2 * self.y - self.control_y

    def arcs(self, arguments: str, relative: bool) -> None:
        """``A``: rx ry rotation large-arc sweep x y, repeated (flags may touch: ``1050``)."""
        pos = 0
        found = False
        while True:
            match = _ARC_ARGUMENTS.match(arguments, pos)
            if match is None:
                break
            rx, ry, rotation, large, sweep, x, y = map(float, match.groups())
            dx, dy = (self.x, self.y) if relative else (0.0, 0.0)
            flags = large + 2 * sweep
            self.segment(
                ARC, x + dx, y + dy, abs(rx), abs(ry), math.radians(rotation % 360.0), flags
            )
            pos = match.end()
            found = True
        if not found or _SEPARATORS.fullmatch(arguments, pos) is None:
            raise PathDataError("is not valid path data")


# Sampling ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sampled:
    """A stroke's samples in canvas pixels.

    Attributes
    ----------
    points : (N, 2) float
    node_at : (N,) float
        Where each sample lies between the nodes: node ``j`` is at ``j``, a sample a
        quarter of the way (by arc length) along segment ``j`` (from node ``j - 1``) at
        ``j - 0.75``.
    arc : (N,) float
        The distance drawn up to each sample, a jump between subpaths counted as a line.
    """

    points: FloatArray
    node_at: FloatArray
    arc: FloatArray


class Placed:
    """An outline under an affine transform to canvas pixels, its curves' sample counts
    known (:meth:`n_samples`) before any sample is made (:meth:`sample`).

    ``matrix`` is ``(a, b, c, d, e, f)``: ``x' = a x + c y + e``, ``y' = b x + d y + f``.
    Béziers are mapped by their control points (an affine map of a Bézier is the Bézier of
    the mapped points); arcs are evaluated in their own units and their points mapped.
    """

    def __init__(self, outline: Outline, matrix: tuple[float, ...], spacing: float):
        self.outline = outline
        self.spacing = spacing
        a, b, c, d, e, f = matrix
        self.linear = np.array([[a, c], [b, d]], dtype=np.float64)
        self.offset = np.array([e, f], dtype=np.float64)
        with np.errstate(all="ignore"):  # checked just below
            self.ends = self.to_canvas(outline.ends)
            self.starts = np.vstack([self.ends[:1], self.ends[:-1]])
            kinds = outline.kinds
            self.arcs: _ArcSet | None = None
            if (kinds == ARC).any():
                local_starts = np.vstack([outline.ends[:1], outline.ends[:-1]])
                self.arcs = _ArcSet(local_starts, outline)
                kinds = np.where((kinds == ARC) & self.arcs.straight, np.int8(LINE), kinds)
            self.kinds = kinds.astype(np.int8)
            self.curves = np.flatnonzero(self.kinds >= QUADRATIC)
            finite = np.isfinite(self.ends).all() and np.isfinite(self.linear).all()
            self.estimates = self.bounds = np.zeros(0)
            if len(self.curves):
                self._polynomials()
                # Upper bounds of the curves' canvas lengths: a Bézier is no longer than
                # its control polygon, an arc than its angle times its larger radius,
                # stretched.
                self.estimates = self.bounds = self._bounds()
        if not finite or not np.abs(self.ends).max(initial=0.0) <= MAX_COORDINATE_PX:
            raise PathDataError(f"its transform takes it beyond ±{MAX_COORDINATE_PX:g} px")
        if not np.isfinite(self.bounds).all():
            raise PathDataError("holds an arc or curve too large to sample")

    def to_canvas(self, points: FloatArray) -> FloatArray:
        return np.asarray(points @ self.linear.T + self.offset, dtype=np.float64)

    def n_samples(self, *, precise: bool = False) -> float:
        """How many samples :meth:`sample` makes at most: counted from the curves' length
        bounds, or, ``precise``, from their lengths measured on :data:`ESTIMATE_STEPS`
        chords (which :meth:`sample` then uses). A float: a count can be huge."""
        if precise and self.estimates is self.bounds:
            with np.errstate(all="ignore"):
                self.estimates = np.minimum(self.bounds, self._lengths(ESTIMATE_STEPS))
        lines = self.outline.n_nodes - len(self.curves)
        steps = np.ceil(self.estimates / self.spacing)
        return float(lines + np.maximum(2.0, steps).sum())

    def _polynomials(self) -> None:
        """Each Bézier's power-basis coefficients in canvas pixels (``((A t + B) t + C) t
        + D``), so a point costs a few multiplications."""
        controls = self.outline.controls
        p0, p3 = self.starts, self.ends
        c1, c2 = self.to_canvas(controls[:, :2]), self.to_canvas(controls[:, 2:])
        cubic = self.kinds == CUBIC
        # A quadratic with control q is the cubic with controls p0 + 2/3 (q - p0), p3 + 2/3
        # (q - p3): one form for both.
        c2 = np.where(cubic[:, None], c2, p3 + 2.0 / 3.0 * (c1 - p3))
        c1 = np.where(cubic[:, None], c1, p0 + 2.0 / 3.0 * (c1 - p0))
        self.c1, self.c2 = c1, c2
        self.coefficients = (
            -p0 + 3 * c1 - 3 * c2 + p3,
            3 * p0 - 6 * c1 + 3 * c2,
            -3 * p0 + 3 * c1,
            p0,
        )

    def _bounds(self) -> FloatArray:
        curves = self.curves
        polygon = (
            np.linalg.norm(self.c1[curves] - self.starts[curves], axis=1)
            + np.linalg.norm(self.c2[curves] - self.c1[curves], axis=1)
            + np.linalg.norm(self.ends[curves] - self.c2[curves], axis=1)
        )
        if self.arcs is None:
            return np.asarray(polygon, dtype=np.float64)
        stretch = (
            float(np.linalg.norm(self.linear, 2)) if np.isfinite(self.linear).all() else np.inf
        )
        arc = (
            np.abs(self.arcs.delta[curves])
            * np.maximum(self.arcs.rx[curves], self.arcs.ry[curves])
            * stretch
        )
        return np.asarray(np.where(self.kinds[curves] == ARC, arc, polygon), dtype=np.float64)

    def sample(self) -> Sampled:
        """The samples: line ends as they are, curves at equal canvas arc-length steps."""
        n_segments = self.outline.n_nodes
        if not len(self.curves):  # lines only: the nodes are the samples
            steps = np.linalg.norm(self.ends - self.starts, axis=1)
            return Sampled(self.ends, np.arange(n_segments, dtype=np.float64), np.cumsum(steps))
        with np.errstate(all="ignore"):
            xy_curves, fractions, per_curve, lengths = self._curve_samples()
            counts = np.ones(n_segments, dtype=np.int64)
            counts[self.curves] = per_curve
            first = np.concatenate([[0], np.cumsum(counts)[:-1]])
            total = int(counts.sum())
            points = np.empty((total, 2))
            node_at = np.empty(total)
            steps = np.empty(total)
            lines = np.setdiff1d(np.arange(1, n_segments), self.curves)
            points[0], node_at[0], steps[0] = self.ends[0], 0.0, 0.0
            points[first[lines]] = self.ends[lines]
            node_at[first[lines]] = lines
            steps[first[lines]] = np.linalg.norm(self.ends[lines] - self.starts[lines], axis=1)
            if len(self.curves):
                slots = np.repeat(first[self.curves], per_curve) + _ranks(per_curve)
                segment = np.repeat(self.curves, per_curve)
                points[slots] = xy_curves
                node_at[slots] = segment - 1 + fractions
                previous = np.where(_ranks(per_curve) > 0, np.roll(fractions, 1), 0.0)
                steps[slots] = (fractions - previous) * np.repeat(lengths, per_curve)
        return Sampled(points, node_at, np.cumsum(steps))

    def _lengths(self, steps: int) -> FloatArray:
        """The canvas chord length of each curve on ``steps`` equal parameter steps."""
        out = np.empty(len(self.curves))
        for batch in _batches(np.full(len(self.curves), steps + 1)):
            t = np.tile(np.linspace(0.0, 1.0, steps + 1), len(batch))
            which = np.repeat(self.curves[batch], steps + 1)
            dense = self._evaluate(which, t).reshape(len(batch), steps + 1, 2)
            out[batch] = np.linalg.norm(np.diff(dense, axis=1), axis=2).sum(axis=1)
        return out

    def _curve_samples(self) -> tuple[FloatArray, FloatArray, NDArray[np.int64], FloatArray]:
        """Every curve sampled at ``n`` equal arc-length steps, ``n = max(2, ⌈length /
        spacing⌉)`` with the length measured on a dense table of
        :data:`ARC_STEPS_PER_SAMPLE` × the estimated count (at most
        :data:`DENSE_TABLE_SAMPLES` of it): the samples ``(M, 2)``, their
        arc-length fractions ``k / n`` (``k = 1 … n``, curve after curve), each curve's
        ``n`` and its length."""
        estimate = np.maximum(2, np.ceil(self.estimates / self.spacing)).astype(np.int64)
        dense_counts = ARC_STEPS_PER_SAMPLE * np.minimum(estimate, DENSE_TABLE_SAMPLES) + 1
        xy, fractions, counts, lengths = [], [], [], []
        for batch in _batches(dense_counts):
            size = dense_counts[batch]
            t = _ranks(size) / np.repeat(size - 1, size)
            # One table for the batch: the curves' chords end to end, a gap of 1 between
            # curves so each query falls inside its own curve's part.
            step = self._chords(self.curves[batch], size, t)
            starts_of = np.concatenate([[0], np.cumsum(size)[:-1]])
            step[starts_of[1:] - 1] = 1.0
            table = np.concatenate([[0.0], np.cumsum(step)])
            length = table[starts_of + size - 1] - table[starts_of]
            n = np.maximum(2, np.ceil(length / self.spacing)).astype(np.int64)
            f = (_ranks(n) + 1) / np.repeat(n, n)
            query = np.repeat(table[starts_of], n) + f * np.repeat(length, n)
            at = np.interp(query, table, t)
            xy.append(self._evaluate(np.repeat(self.curves[batch], n), at))
            fractions.append(f)
            counts.append(n)
            lengths.append(length)
        if not xy:
            empty = np.zeros(0)
            return np.zeros((0, 2)), empty, np.zeros(0, dtype=np.int64), empty
        return (
            np.concatenate(xy),
            np.concatenate(fractions),
            np.concatenate(counts),
            np.concatenate(lengths),
        )

    def _chords(
        self, curves: NDArray[np.int64], size: NDArray[np.int64], t: FloatArray
    ) -> FloatArray:
        """The lengths of the chords between consecutive points of curves ``curves`` at
        parameters ``t`` (``size`` of them each, curve after curve), the points made
        :data:`BATCH_POINTS` at a time: a batch is one curve when that curve alone is
        longer, and its dense points are never all held at once."""
        ends = np.cumsum(size)
        step = np.empty(max(len(t) - 1, 0))
        for k in range(0, len(t) - 1, BATCH_POINTS):
            stop = min(k + BATCH_POINTS + 1, len(t))
            which = curves[np.searchsorted(ends, np.arange(k, stop), side="right")]
            dense = self._evaluate(which, t[k:stop])
            step[k : stop - 1] = np.linalg.norm(np.diff(dense, axis=0), axis=1)
        return step

    def _evaluate(self, which: NDArray[np.int64], t: FloatArray) -> FloatArray:
        """Canvas points of curves ``which`` (segment indices) at parameters ``t``."""
        if self.arcs is None:
            return self._bezier(which, t)
        arc = self.kinds[which] == ARC
        out = np.empty((len(t), 2))
        out[arc] = self.to_canvas(self.arcs.at(which[arc], t[arc]))
        out[~arc] = self._bezier(which[~arc], t[~arc])
        return out

    def _bezier(self, which: NDArray[np.int64], t: FloatArray) -> FloatArray:
        """Canvas points of Béziers ``which`` at ``t``, by Horner's rule on the power basis."""
        a, b, c, d = (k[which] for k in self.coefficients)
        u = t[:, None]
        return np.asarray(((a * u + b) * u + c) * u + d, dtype=np.float64)


class _ArcSet:
    """The arcs of an outline in centre form (SVG F.6.5), in the outline's own units."""

    def __init__(self, starts: FloatArray, outline: Outline):
        controls = outline.controls
        ends = outline.ends
        rx, ry, phi = controls[:, 0].copy(), controls[:, 1].copy(), controls[:, 2]
        large = (controls[:, 3] % 2) == 1
        sweep = controls[:, 3] >= 2
        cos, sin = np.cos(phi), np.sin(phi)
        half = (starts - ends) / 2.0
        x1 = cos * half[:, 0] + sin * half[:, 1]
        y1 = -sin * half[:, 0] + cos * half[:, 1]
        chord = np.hypot(half[:, 0], half[:, 1])
        # F.6.2: zero radii or coincident ends are a line; so are radii so thin beside the
        # chord that the ellipse is a line, for sampling.
        self.straight = (rx <= 1e-9 * chord) | (ry <= 1e-9 * chord) | (chord == 0)
        rx = np.where(self.straight, 1.0, rx)
        ry = np.where(self.straight, 1.0, ry)
        scale = np.hypot(x1 / rx, y1 / ry)  # F.6.6: radii too small are scaled up
        grow = np.where(scale > 1.0, scale, 1.0)
        rx, ry = rx * grow, ry * grow
        numerator = np.maximum(0.0, (rx * ry) ** 2 - (rx * y1) ** 2 - (ry * x1) ** 2)
        denominator = (rx * y1) ** 2 + (ry * x1) ** 2
        root = np.sqrt(numerator / np.where(denominator > 0, denominator, 1.0))
        root = np.where(large == sweep, -root, root)
        cx1 = root * rx * y1 / ry
        cy1 = -root * ry * x1 / rx
        mid = (starts + ends) / 2.0
        self.centre = np.column_stack(
            [cos * cx1 - sin * cy1 + mid[:, 0], sin * cx1 + cos * cy1 + mid[:, 1]]
        )
        theta1 = np.arctan2((y1 - cy1) / ry, (x1 - cx1) / rx)
        theta2 = np.arctan2((-y1 - cy1) / ry, (-x1 - cx1) / rx)
        delta = theta2 - theta1
        delta = np.where(sweep & (delta < 0), delta + 2 * np.pi, delta)
        delta = np.where(~sweep & (delta > 0), delta - 2 * np.pi, delta)
        self.rx, self.ry, self.cos, self.sin = rx, ry, cos, sin
        self.theta1, self.delta = theta1, delta

    def at(self, which: NDArray[np.int64], t: FloatArray) -> FloatArray:
        """Points of arcs ``which`` at parameters ``t`` (0 the start, 1 the end)."""
        angle = self.theta1[which] + t * self.delta[which]
        x = self.rx[which] * np.cos(angle)
        y = self.ry[which] * np.sin(angle)
        cos, sin = self.cos[which], self.sin[which]
        return np.column_stack([cos * x - sin * y, sin * x + cos * y]) + self.centre[which]


def _ranks(counts: NDArray[np.int64]) -> NDArray[np.int64]:
    """``0 … c - 1`` for each count ``c``, end to end: ``[2, 3]`` gives ``[0, 1, 0, 1, 2]``."""
    total = int(counts.sum())
    return np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)


def _batches(counts: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """Indices of ``counts`` grouped in order so each group sums to at most
    :data:`BATCH_POINTS` (a single larger count is a group of its own)."""
    if not len(counts):
        return []
    edges = np.cumsum(counts) // BATCH_POINTS
    groups = np.flatnonzero(np.diff(edges)) + 1
    return np.split(np.arange(len(counts)), groups)
