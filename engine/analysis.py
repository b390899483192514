"""Space-time stroke analysis and classification (§5.1, §5.2.2).

A space-time curve's geometry says what motion it draws: singular points (cusps, where the
pen reverses and usually slows to a stop) mean bouncing, self-intersections (loops) mean
rolling, neither means following a path. This module finds those events, robustly to what
real pens record — a few pixels of jitter, duplicated and dropped samples, 60 to 240 Hz,
speed changing along the stroke, a hook at either end — and splits the stroke into hops.

How:

- every length is a fraction of the stroke's own size ``D`` (its bounding-box diagonal) or
  arc length ``L``, every time a ratio with its own timing (engine/tolerances.py): the same
  stroke scaled about any point, or drawn uniformly faster or slower, analyses the same;
- the stroke is resampled at constant arc length and smoothed by a Gaussian at the pen's
  jitter scale ``σ`` (a fraction of ``D``), so the geometry no longer depends on the
  sampling;
- a cusp is a local maximum of the turn between the chords ``c(s) − c(s − δ)`` and
  ``c(s + δ) − c(s)`` above :attr:`AnalysisOptions.cusp_turn_deg`, with ``δ`` a few percent
  of the stroke's length (a smooth curve turns little over δ, a reversal nearly 180°); a
  shallower corner (above :attr:`AnalysisOptions.paused_turn_deg`) is a cusp when the pen
  pauses on it, for a time long against the stroke's own median speed;
- a cusp within a hook's length of either end is a hook, and that end is trimmed;
- self-intersections come from a k-d tree of segment midpoints (scipy's ``cKDTree``,
  ``O(n log n)``) and an exact segment test; a crossing closes a loop when the sub-curve
  between its two passes encloses a real area (not a thin there-and-back), whatever its
  size against the stroke; round a sharp reversal it must be rounder, as noise crossing a
  hairpin's two passes closes only a sliver, which is the cusp; a loop so small and fast
  that it is shorter than the chord scale turns like a cusp pointing up, and is found on
  the pen's own samples round it (a contact's cusp points down);
- the dwell at a cusp is the time the pen spends within a small radius of it, read from
  the timestamps.

Parameters ``u`` are normalised drawing time over the kept (untrimmed) part of the stroke.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .tolerances import (
    ARC_NUDGE_FRACTION,
    CUSP_TURN_DEG,
    HAIRPIN_LOOP_EFFICIENCY,
    HOOK_FRACTION,
    JITTER_FRACTION,
    LOOP_EFFICIENCY,
    LOOP_MIN_SCALES,
    MAX_JITTER_FRACTION,
    NEIGHBOUR_SLACK_PX,
    NOISE_JITTERS,
    PARALLEL_FRACTION,
    PAUSE_SCALES,
    PAUSED_CUSP_TURN_DEG,
    RESAMPLE_STEP_FRACTION,
    SCALE_FRACTION,
    SCALE_MAX_FRACTION,
    SCALE_MIN_JITTERS,
    SMALL_LOOP_SIGMAS,
    TINY,
)

FloatArray = NDArray[np.float64]

PATH = "path"
BOUNCE = "bounce"
ROLL = "roll"
BEHAVIOURS = (PATH, BOUNCE, ROLL)


@dataclass(frozen=True)
class AnalysisOptions:
    """Tolerances of the analysis, in one place; all relative to the stroke's own scale
    (defaults and their meaning: engine/tolerances.py).

    Attributes
    ----------
    jitter_fraction : float
        The least pen noise to smooth away: the Gaussian's sigma ``σ`` as a fraction of the
        stroke's size ``D`` (its bounding-box diagonal).
    noise_jitters : float
        ``σ`` is at least this many times the noise the samples show (their roughness), up
        to ``MAX_JITTER_FRACTION`` of ``D``.
    scale_fraction : float
        ``δ`` as a fraction of the stroke's arc length, at least ``scale_min_jitters`` times
        ``σ`` and at most ``scale_max_fraction`` of the stroke's width across its principal
        direction (a long stroke of many hops has hops no bigger).
    scale_min_jitters, scale_max_fraction : float
    cusp_turn_deg : float
        The least turn at scale ``δ`` that is a cusp.
    paused_turn_deg : float
        The least turn at scale ``δ`` that is a cusp when the pen pauses on it.
    pause_scales : float
        A pause: the pen rests (within ``3σ``) at least as long as it takes to draw this many
        ``δ`` at the stroke's median speed.
    hook_fraction : float
        A cusp nearer an end than this fraction of the length (or ``2δ``) is a hook.
    loop_efficiency : float
        A loop's area over that of a circle of the same perimeter, at least.
    hairpin_loop_efficiency : float
        The least efficiency of a loop round a turn sharper than ``cusp_turn_deg``.
    """

    jitter_fraction: float = JITTER_FRACTION
    noise_jitters: float = NOISE_JITTERS
    scale_fraction: float = SCALE_FRACTION
    scale_min_jitters: float = SCALE_MIN_JITTERS
    scale_max_fraction: float = SCALE_MAX_FRACTION
    cusp_turn_deg: float = CUSP_TURN_DEG
    paused_turn_deg: float = PAUSED_CUSP_TURN_DEG
    pause_scales: float = PAUSE_SCALES
    hook_fraction: float = HOOK_FRACTION
    loop_efficiency: float = LOOP_EFFICIENCY
    hairpin_loop_efficiency: float = HAIRPIN_LOOP_EFFICIENCY


@dataclass(frozen=True)
class Cusp:
    """A singular point: the pen reverses (a contact between two hops).

    ``u`` and ``time`` are the middle of the contact, ``t_in``/``t_out`` when the pen comes
    within the contact radius and leaves it, ``dwell = t_out − t_in``.
    """

    u: float
    time: float
    t_in: float
    t_out: float
    point: FloatArray

    @property
    def dwell(self) -> float:
        return self.t_out - self.t_in


@dataclass(frozen=True)
class Loop:
    """A self-intersection closing a loop: the pen passes ``point`` at ``u1`` and ``u2``.

    ``turn`` is +1 for a loop drawn counter-clockwise on the canvas (y down), −1 clockwise.
    """

    u1: float
    u2: float
    t1: float
    t2: float
    point: FloatArray
    area_px2: float
    turn: int


@dataclass(frozen=True)
class Hop:
    """A stretch of the stroke between two cusps (or an end), and how it moves."""

    behaviour: str
    u_start: float
    u_end: float
    loop: Loop | None = None


@dataclass(frozen=True)
class StrokeAnalysis:
    """What a space-time stroke holds.

    Attributes
    ----------
    length_px : float
        Arc length of the kept part.
    t_start, t_end : float
        Drawing times the kept part spans (``u`` = 0 and 1).
    trimmed_start, trimmed_end : bool
        Whether a hook was cut off that end.
    cusps, loops : tuples, in drawing order
    smoothing_px, scale_px : float
        The stroke's own jitter scale ``σ`` and chord scale ``δ`` the events were found at
        (pixels; both proportional to the stroke's size).
    """

    length_px: float
    t_start: float
    t_end: float
    trimmed_start: bool
    trimmed_end: bool
    cusps: tuple[Cusp, ...] = field(default_factory=tuple)
    loops: tuple[Loop, ...] = field(default_factory=tuple)
    smoothing_px: float = 0.0
    scale_px: float = 0.0

    def u_of_time(self, t: FloatArray | float) -> FloatArray:
        return (np.asarray(t, dtype=np.float64) - self.t_start) / (self.t_end - self.t_start)


def analyse_stroke(
    points: FloatArray, times: FloatArray, options: AnalysisOptions | None = None
) -> StrokeAnalysis:
    """Find the cusps, loops and hooks of a stroke.

    Parameters
    ----------
    points : (N, 2) canvas pixels
    times : (N,) seconds, non-decreasing, spanning a positive duration
    """
    options = options or AnalysisOptions()
    pts = np.asarray(points, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    # The stroke's own size: every length below is a fraction of it.
    size = max(float(np.hypot(*np.ptp(pts, axis=0))), TINY)
    width = _width(pts)
    # The smoothing is the larger of a fraction of the size and the noise the recording
    # itself shows (a tablet's integer units on a stroke a few dozen units long), never
    # more than a percent of the size: both are proportional to the stroke's scale.
    sigma = float(
        np.clip(
            options.noise_jitters * _roughness(pts),
            options.jitter_fraction * size,
            MAX_JITTER_FRACTION * size,
        )
    )
    # Where the pen moves slowly its samples crowd within the jitter and trace a random
    # walk; merging each crowd into its centroid first keeps the arc length honest, and the
    # time each crowd lasts is how long the pen rested there.
    pts, t, rest = _merge_crowds(pts, t, 3.0 * sigma)
    # (a crowd's mean time can round an ulp past the next sample's, on repeated stamps)
    ordered = bool(np.all(t[1:] >= t[:-1]))
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    raw_arc = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(raw_arc[-1])
    dt = np.diff(t)
    moving = dt > 0.0
    with np.errstate(over="ignore"):  # samples a few ulps of time apart move "instantly"
        speeds = seg[moving] / dt[moving]
    median_speed = float(np.median(speeds)) if moving.any() else 0.0
    if not np.isfinite(median_speed):  # most samples at one instant: the mean speed
        median_speed = length / max(float(t[-1] - t[0]), TINY)

    # Constant arc-length resampling, then a Gaussian at the jitter scale.
    n = int(np.clip(length / (RESAMPLE_STEP_FRACTION * sigma), 64, 6000))
    arc = np.linspace(0.0, length, n)
    step = length / (n - 1)
    dense = np.stack(
        [np.interp(arc, raw_arc, pts[:, 0]), np.interp(arc, raw_arc, pts[:, 1])], axis=1
    )
    smooth = _gaussian_smooth(dense, sigma / step)
    # A long stroke of many hops has hops no bigger than one hop does: its width across its
    # main direction bounds the chord scale, not its length.
    lo = options.scale_min_jitters * sigma
    delta = float(
        np.clip(options.scale_fraction * length, lo, max(lo, options.scale_max_fraction * width))
    )
    m = max(int(round(delta / step)), 1)
    time_at_arc = _time_at_arc(arc, raw_arc, t)
    radius = max(0.5 * delta, 2.0 * sigma)

    turn = _turn_profile(smooth, m)
    corners = _cusp_indices(turn, m, options.paused_turn_deg)
    # A shallow corner is a contact only when the pen rested on it: for at least the time
    # it takes to draw ``pause_scales`` chord scales at the stroke's median speed.
    least_rest = options.pause_scales * delta / median_speed if median_speed > 0 else np.inf
    cusp_idx = [
        i
        for i in corners
        if turn[i] >= options.cusp_turn_deg
        or _rest_at(pts, t, rest, smooth[i], float(time_at_arc[i]), radius, ordered=ordered)
        >= least_rest
    ]
    hook_len = max(options.hook_fraction * length, 2.0 * delta)
    start_i, end_i = 0, n - 1
    trimmed_start = trimmed_end = False
    kept = []
    for i in cusp_idx:
        if arc[i] < hook_len:
            start_i, trimmed_start = max(start_i, i), True
        elif length - arc[i] < hook_len:
            end_i, trimmed_end = min(end_i, i), True
        else:
            kept.append(i)
    t_start = float(time_at_arc[start_i]) if trimmed_start else float(t[0])
    t_end = float(time_at_arc[end_i]) if trimmed_end else float(t[-1])
    if not t_end > t_start:
        t_start, t_end = float(t[0]), float(t[-1])
    span = t_end - t_start

    def u_of(time: float) -> float:
        return float((time - t_start) / span)

    # Loops first: a loop's tight top can turn like a cusp, and a cusp inside a real loop
    # (one that encloses area) is that top, not a contact.
    loop_spans = _loops(
        smooth,
        arc,
        (start_i, end_i),
        _LoopRule(
            options.loop_efficiency,
            LOOP_MIN_SCALES * delta,
            turn >= options.cusp_turn_deg,
            options.hairpin_loop_efficiency,
        ),
    )
    kept = [i for i in kept if not any(a <= i <= b for a, b, _, _ in loop_spans)]
    kept = _merge_close(kept, smooth, 2.0 * delta, arc, 3.0 * delta)
    # A loop drawn so small and fast that the smoothing closes it shows as a cusp; where
    # the pen's own path loops round a cusp whose tip points up (a contact's tip points
    # down, onto the ground), that cusp is the loop.
    raw_loops = _small_loops(pts, t, kept, smooth, time_at_arc, m, sigma, options)
    kept = [i for i in kept if i not in raw_loops]

    cusps = []
    for i in kept:
        t_in, t_out = _contact_interval(
            pts, t, smooth[i], float(time_at_arc[i]), radius, rest, ordered=ordered
        )
        middle = 0.5 * (t_in + t_out)
        cusps.append(
            Cusp(u=u_of(middle), time=middle, t_in=t_in, t_out=t_out, point=smooth[i].copy())
        )

    loops = []
    spans = [
        (float(np.interp(i_a, np.arange(n), time_at_arc)),
         float(np.interp(i_b, np.arange(n), time_at_arc)), point, area)
        for i_a, i_b, point, area in loop_spans
    ]  # fmt: skip
    for t1, t2, point, area in [*spans, *raw_loops.values()]:
        loops.append(
            Loop(
                u1=u_of(t1),
                u2=u_of(t2),
                t1=t1,
                t2=t2,
                point=point,
                area_px2=abs(area),
                turn=1 if area < 0 else -1,  # canvas y points down: negative shoelace = CCW
            )
        )
    kept_length = float(arc[end_i] - arc[start_i])
    return StrokeAnalysis(
        length_px=kept_length,
        t_start=t_start,
        t_end=t_end,
        trimmed_start=trimmed_start,
        trimmed_end=trimmed_end,
        cusps=tuple(cusps),
        loops=tuple(sorted(loops, key=lambda lp: lp.u1)),
        smoothing_px=sigma,
        scale_px=delta,
    )


def split_hops(analysis: StrokeAnalysis, behaviour: str | None = None) -> tuple[Hop, ...]:
    """The hops of a classified stroke (§5.2.2).

    Without an override: a stroke with neither cusp nor loop is one ``path`` hop; otherwise
    it is split at its cusps, and each hop is a ``roll`` when it holds a loop, else a
    ``bounce``. ``behaviour="path"`` makes it one path hop whatever it holds;
    ``"bounce"`` makes every hop a bounce; ``"roll"`` makes the hops that hold a loop rolls
    (and the others bounces).
    """
    if behaviour == PATH or (behaviour is None and not analysis.cusps and not analysis.loops):
        return (Hop(PATH, 0.0, 1.0),)
    edges = [0.0, *(c.u for c in analysis.cusps), 1.0]
    hops = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        inside = [lp for lp in analysis.loops if a <= lp.u1 and lp.u2 <= b]
        if inside and behaviour != BOUNCE:
            hops.append(Hop(ROLL, a, b, max(inside, key=lambda lp: lp.area_px2)))
        else:
            hops.append(Hop(BOUNCE, a, b))
    return tuple(hops)


def _roughness(points: FloatArray) -> float:
    """The pen's noise as the recording shows it: the median distance of a sample from the
    midpoint of its two neighbours (repeated positions left out). Smooth, dense samples
    give a fraction of a pixel; jitter or coarse units give about their size."""
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    moved = points[np.concatenate([[True], step > 0.0])]
    if len(moved) < 3:
        return 0.0
    middle = 0.5 * (moved[:-2] + moved[2:])
    return float(np.median(np.linalg.norm(moved[1:-1] - middle, axis=1)))


def _width(points: FloatArray) -> float:
    """The extent of a polyline across its main (principal) direction."""
    centred = points - points.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    across = centred @ axes[-1]
    return float(np.ptp(across))


def _merge_crowds(
    points: FloatArray, times: FloatArray, radius: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Replace each run of consecutive samples that stay within ``radius`` of the run's
    running centroid by that centroid (at their mean time). The first and last samples
    stay. Also returns, per kept sample, how long its run lasted (0 for a lone sample)."""
    if radius <= 0 or len(points) < 3:
        return points, times, np.zeros(len(points))
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.all(step > radius):
        return points, times, np.zeros(len(points))
    starts, ends = [], []
    start = 1
    n = len(points)
    xs, ys = points[:, 0].tolist(), points[:, 1].tolist()
    while start < n - 1:
        end = start + 1
        sx, sy, count = xs[start], ys[start], 1
        while end < n - 1:
            cx, cy = sx / count, sy / count
            if (xs[end] - cx) ** 2 + (ys[end] - cy) ** 2 > radius * radius:
                break
            sx, sy, count = sx + xs[end], sy + ys[end], count + 1
            end += 1
        starts.append(start)
        ends.append(end)
        start = end
    first, stop = np.array(starts, dtype=np.intp), np.array(ends, dtype=np.intp)
    # A run of one sample is that sample (its mean, exactly); only real crowds are averaged.
    out_p, out_t = points[first], times[first]
    for k in np.flatnonzero(stop - first > 1):
        out_p[k] = points[first[k] : stop[k]].mean(axis=0)
        out_t[k] = times[first[k] : stop[k]].mean()
    out_rest = times[stop - 1] - times[first]
    return (
        np.concatenate([points[:1], out_p, points[-1:]]),
        np.concatenate([times[:1], out_t, times[-1:]]),
        np.concatenate([[0.0], out_rest, [0.0]]),
    )


def _gaussian_smooth(points: FloatArray, sigma: float) -> FloatArray:
    """Gaussian smoothing along a polyline (sigma in samples), ends held by reflection."""
    if sigma < 0.3:
        return points.copy()
    radius = int(np.ceil(3.0 * sigma))
    k = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (k / sigma) ** 2)
    kernel /= kernel.sum()
    pad = min(radius, len(points) - 1)
    # Odd reflection about the end points keeps the ends where they are.
    head = 2 * points[0] - points[pad:0:-1]
    tail = 2 * points[-1] - points[-2 : -pad - 2 : -1]
    padded = np.vstack([head, points, tail])
    out = np.empty_like(points)
    for axis in range(2):
        full = np.convolve(padded[:, axis], kernel, mode="same")
        out[:, axis] = full[pad : pad + len(points)]
    return out


def _time_at_arc(arc: FloatArray, raw_arc: FloatArray, times: FloatArray) -> FloatArray:
    """Drawing time at arc positions; a pause (samples at one place) counts at its end."""
    # np.interp needs increasing x: nudge repeated arc values apart by a hair.
    x = raw_arc + np.arange(len(raw_arc)) * ARC_NUDGE_FRACTION * max(raw_arc[-1], TINY)
    return np.interp(arc, x, times)


def _turn_profile(points: FloatArray, m: int) -> FloatArray:
    """Degrees the curve turns at each sample between the chords to the samples ``m``
    before and after it (0 within ``m`` of either end)."""
    n = len(points)
    turn = np.zeros(n)
    if n < 2 * m + 3:
        return turn
    before = points[m:-m] - points[: -2 * m]
    after = points[2 * m :] - points[m:-m]
    cross = before[:, 0] * after[:, 1] - before[:, 1] * after[:, 0]
    dot = np.sum(before * after, axis=1)
    turn[m:-m] = np.degrees(np.abs(np.arctan2(cross, dot)))
    return turn


def _cusp_indices(turn: FloatArray, m: int, turn_deg: float) -> list[int]:
    """Samples where ``turn`` peaks above ``turn_deg``: one per run of high turning (within
    ``2m`` samples), the sharpest."""
    candidates = np.flatnonzero(turn > turn_deg)
    found: list[int] = []
    order = candidates[np.argsort(-turn[candidates], kind="stable")]
    taken = np.zeros(len(turn), dtype=bool)
    for c in order:
        if taken[max(0, c - 2 * m) : c + 2 * m + 1].any():
            continue
        taken[c] = True
        found.append(int(c))
    return sorted(found)


def _rest_at(
    points: FloatArray,
    times: FloatArray,
    rest: FloatArray,
    corner: FloatArray,
    corner_time: float,
    radius: float,
    *,
    ordered: bool,
) -> float:
    """The longest the pen rested (a merged crowd's duration) while in contact with
    ``corner`` (within ``radius`` of it, around ``corner_time``); ``ordered``: see
    :func:`_contact_interval`."""
    t_in, t_out = _contact_interval(points, times, corner, corner_time, radius, ordered=ordered)
    if ordered:  # the samples between two times are the ones between two indices
        lo = int(np.searchsorted(times, t_in, side="left"))
        hi = int(np.searchsorted(times, t_out, side="right"))
        return float(rest[lo:hi].max()) if hi > lo else 0.0
    during = (times >= t_in) & (times <= t_out)
    return float(rest[during].max()) if during.any() else 0.0


#: Samples either side of a cusp's time that :func:`_contact_run` reads first (doubled
#: until they hold the answer).
CONTACT_WINDOW = 32


def _contact_interval(
    points: FloatArray,
    times: FloatArray,
    cusp: FloatArray,
    cusp_time: float,
    radius: float,
    rest: FloatArray | None = None,
    *,
    ordered: bool,
) -> tuple[float, float]:
    """When the pen comes within ``radius`` of the cusp and when it leaves, around
    ``cusp_time``. ``rest`` (per sample, the time a merged crowd lasted about its mean
    time) extends the interval by the first and last samples' own rests. ``ordered`` says
    ``times`` never decrease, so the search can stay round the cusp's time."""
    run = _contact_run(points, times, cusp, cusp_time, radius, ordered=ordered)
    if run is None:
        return cusp_time, cusp_time
    lo, hi = run
    if rest is None:
        return float(times[lo]), float(times[hi])
    return float(times[lo] - 0.5 * rest[lo]), float(times[hi] + 0.5 * rest[hi])


def _contact_run(
    points: FloatArray,
    times: FloatArray,
    cusp: FloatArray,
    cusp_time: float,
    radius: float,
    *,
    ordered: bool,
) -> tuple[int, int] | None:
    """The first and last indices of the run of samples within ``radius`` of ``cusp`` that
    holds the one nearest ``cusp_time`` (the first of equally near ones), or None when no
    sample is that close.

    With ``ordered`` times the samples are read in a window round ``cusp_time``, doubled
    until no sample outside it can be nearer in time and the run ends inside it: the same
    answer as reading them all, at a cost that grows with the run, not with the stroke."""
    n = len(points)
    pos = int(np.searchsorted(times, cusp_time)) if ordered else 0
    width = CONTACT_WINDOW if ordered else n
    while True:
        a, b = max(pos - width, 0), min(pos + width, n)
        near = np.linalg.norm(points[a:b] - cusp, axis=1) <= radius
        if near.any():
            gap = np.where(near, np.abs(times[a:b] - cusp_time), np.inf)
            centre = int(np.argmin(gap))
            # times before the window are earlier, after it later: none nearer (a tie
            # after the window loses to the first found)
            settled = (a == 0 or abs(times[a - 1] - cusp_time) > gap[centre]) and (
                b == n or abs(times[b] - cusp_time) >= gap[centre]
            )
            if settled:
                lo = hi = centre
                while lo > 0 and near[lo - 1]:
                    lo -= 1
                while hi < len(near) - 1 and near[hi + 1]:
                    hi += 1
                if (lo > 0 or a == 0) and (hi < len(near) - 1 or b == n):
                    return a + lo, a + hi
        elif a == 0 and b == n:
            return None
        width *= 2


#: The most pen samples the small-loop search round one cusp reads: every pair of them is
#: tested, and a stroke so long that its analysis resamples it coarser than its chord
#: scale puts hundreds of samples of a scribble in a cusp's few steps (a loop that
#: smoothing closes holds a few dozen).
SMALL_LOOP_SAMPLES = 384


def _small_loops(
    pts: FloatArray,
    times: FloatArray,
    cusps: list[int],
    smooth: FloatArray,
    time_at_arc: FloatArray,
    m: int,
    sigma: float,
    options: AnalysisOptions,
) -> dict[int, tuple[float, float, FloatArray, float]]:
    """The cusps (indices of the smoothed curve) that are loops too small for the
    smoothing: the tip points up the canvas (both sides ``m`` samples away lie lower) and
    a round loop of the raw samples spans the cusp's time. Each maps to that loop as
    ``(t1, t2, point, signed area)``."""
    n = len(smooth)
    up = [
        i
        for i in cusps
        if smooth[i, 1] < min(smooth[max(i - m, 0), 1], smooth[min(i + m, n - 1), 1])
    ]
    if not up:
        return {}
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    raw_arc = np.concatenate([[0.0], np.cumsum(seg)])
    rule = _LoopRule(
        options.loop_efficiency,
        SMALL_LOOP_SIGMAS * sigma,
        np.zeros(len(pts), dtype=bool),
        options.hairpin_loop_efficiency,
    )
    found = {}
    for i in up:
        # only the pen's samples drawn round the cusp, 2m resampled steps either side (a loop
        # shorter than 2δ lies within them): the search stays local however long the stroke
        t_lo = float(time_at_arc[max(i - 2 * m, 0)])
        t_hi = float(time_at_arc[min(i + 2 * m, n - 1)])
        a = max(int(np.searchsorted(times, t_lo, side="left")) - 1, 0)
        b = min(int(np.searchsorted(times, t_hi, side="right")), len(pts) - 1)
        if b - a + 1 > SMALL_LOOP_SAMPLES:  # the samples drawn nearest the cusp's time
            c = int(np.searchsorted(times, float(time_at_arc[i])))
            a = min(max(a, c - SMALL_LOOP_SAMPLES // 2), b - SMALL_LOOP_SAMPLES + 1)
            b = a + SMALL_LOOP_SAMPLES - 1
        index, around = np.arange(a, b + 1, dtype=np.float64), times[a : b + 1]
        for i_a, i_b, point, area in _loops(pts, raw_arc, (a, b), rule):
            t1, t2 = float(np.interp(i_a, index, around)), float(np.interp(i_b, index, around))
            if t1 <= float(time_at_arc[i]) <= t2:
                found[i] = (t1, t2, point, area)
                break
    return found


def _merge_close(
    indices: list[int], points: FloatArray, distance: float, arc: FloatArray, along: float
) -> list[int]:
    """Cusps closer together than ``distance`` on the canvas and ``along`` along the stroke
    are one (the pen fumbling at a contact; two contacts a short hop apart are close on the
    canvas, not along the stroke); the one of each group in the middle of it is kept."""
    groups: list[list[int]] = []
    for i in indices:
        last = groups[-1][-1] if groups else -1
        if (
            groups
            and np.hypot(*(points[i] - points[last])) < distance
            and arc[i] - arc[last] < along
        ):
            groups[-1].append(i)
        else:
            groups.append([i])
    return [g[len(g) // 2] for g in groups]


@dataclass(frozen=True)
class _LoopRule:
    """What a self-intersection's sub-curve needs to be a loop: ``efficiency`` of a circle's
    area for its perimeter, ``min_length`` of arc, and, when it holds a sample of ``sharp``
    (a reversal), ``hairpin_efficiency``."""

    efficiency: float
    min_length: float
    sharp: NDArray[np.bool_]
    hairpin_efficiency: float


#: Candidate segment pairs :func:`_loops` tests at once: a scribble whose every segment
#: reaches every other gives millions of pairs, tested a block at a time in bounded memory.
PAIR_BLOCK = 1 << 18


def _loops(
    points: FloatArray, arc: FloatArray, kept_range: tuple[int, int], rule: _LoopRule
) -> list[tuple[float, float, FloatArray, float]]:
    """Loops closed by self-intersections: ``(index_a, index_b, point, signed area)`` with
    fractional sample indices of the two passes."""
    from scipy.spatial import cKDTree

    lo, hi = kept_range
    p = points[lo : hi + 1]
    if len(p) < 4:
        return []
    a, b = p[:-1], p[1:]
    mid = 0.5 * (a + b)
    half = 0.5 * float(np.max(np.linalg.norm(b - a, axis=1)))
    pairs = cKDTree(mid).query_pairs(2.0 * half + NEIGHBOUR_SLACK_PX, output_type="ndarray")
    if len(pairs) == 0:
        return []
    # Every candidate's crossing, arc length, enclosed area (the shoelace sum of its ring
    # from prefix sums) and roundness at once, a block of pairs at a time: a scribble
    # crossing itself a million times is filtered in numpy, and only the loops that pass
    # are chosen one by one.
    segments = _Segments(
        p=p,
        arc=arc[lo : hi + 1],
        ax=np.ascontiguousarray(a[:, 0]),
        ay=np.ascontiguousarray(a[:, 1]),
        rx=b[:, 0] - a[:, 0],
        ry=b[:, 1] - a[:, 1],
        length=np.linalg.norm(b - a, axis=1),
        cross=np.concatenate([[0.0], np.cumsum(p[:-1, 0] * p[1:, 1] - p[1:, 0] * p[:-1, 1])]),
        sharp=np.concatenate([[0], np.cumsum(rule.sharp[lo : hi + 1])]),
    )
    blocks = [
        _loop_candidates(pairs[k : k + PAIR_BLOCK], segments, rule)
        for k in range(0, len(pairs), PAIR_BLOCK)
    ]
    ia = np.concatenate([blk[0] for blk in blocks])
    ib = np.concatenate([blk[1] for blk in blocks])
    point = np.concatenate([blk[2] for blk in blocks])
    area = np.concatenate([blk[3] for blk in blocks])
    found: list[tuple[float, float, FloatArray, float]] = []
    starts: list[float] = []  # the chosen loops, disjoint, sorted by start
    ends: list[float] = []
    for k in np.argsort(ib - ia, kind="stable"):  # smallest first
        at = bisect.bisect_left(starts, ia[k])
        if (at > 0 and ends[at - 1] > ia[k]) or (at < len(starts) and starts[at] < ib[k]):
            continue  # overlaps a smaller loop already chosen
        starts.insert(at, float(ia[k]))
        ends.insert(at, float(ib[k]))
        found.append((float(ia[k]), float(ib[k]), point[k], float(area[k])))
    return [(fa + lo, fb + lo, pt, ar) for fa, fb, pt, ar in found]


@dataclass(frozen=True)
class _Segments:
    """The segments of a polyline ``p (N, 2)`` as :func:`_loop_candidates` reads them:
    starts ``(ax, ay)``, vectors ``(rx, ry)`` and lengths ``(N − 1,)``; its arc length and
    the prefix sums of its shoelace terms and of a rule's ``sharp`` ``(N,)``."""

    p: FloatArray
    arc: FloatArray
    ax: FloatArray
    ay: FloatArray
    rx: FloatArray
    ry: FloatArray
    length: FloatArray
    cross: FloatArray
    sharp: NDArray[np.intp]


def _loop_candidates(
    pairs: NDArray[np.intp], seg: _Segments, rule: _LoopRule
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The pairs of segments (``(K, 2)`` indices) that cross and close a loop by ``rule``:
    the crossing's fractional indices on the first and second pass, its point and the
    loop's signed area."""
    i, j = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    far = j > i + 1
    i, j = i[far], j[far]
    rx, ry, dx, dy = seg.rx[i], seg.ry[i], seg.rx[j], seg.ry[j]
    denom = rx * dy - ry * dx
    qx, qy = seg.ax[j] - seg.ax[i], seg.ay[j] - seg.ay[i]
    with np.errstate(divide="ignore", invalid="ignore"):
        ti = (qx * dy - qy * dx) / denom
        tj = (qx * ry - qy * rx) / denom
    scale = seg.length[i] * seg.length[j]
    hit = (np.abs(denom) > PARALLEL_FRACTION * scale) & (ti >= 0) & (ti < 1) & (tj >= 0) & (tj < 1)
    i, j, ti, tj = i[hit], j[hit], ti[hit], tj[hit]
    p = seg.p
    ia, ib = i + ti, j + tj
    index = np.arange(len(p))
    length = np.interp(ib, index, seg.arc) - np.interp(ia, index, seg.arc)
    point = p[i] + ti[:, None] * np.stack([seg.rx[i], seg.ry[i]], axis=1)
    area = 0.5 * (
        seg.cross[j] - seg.cross[i + 1]
        + point[:, 0] * p[i + 1, 1] - p[i + 1, 0] * point[:, 1]
        + p[j, 0] * point[:, 1] - point[:, 0] * p[j, 1]
    )  # fmt: skip
    with np.errstate(divide="ignore", invalid="ignore"):
        efficiency = 4.0 * np.pi * np.abs(area) / (length * length)
    holds_reversal = seg.sharp[j + 1] > seg.sharp[i + 1]
    keep = (
        (length >= rule.min_length)
        & (efficiency >= rule.efficiency)
        & ~(holds_reversal & (efficiency < rule.hairpin_efficiency))
    )
    return ia[keep], ib[keep], point[keep], area[keep]
