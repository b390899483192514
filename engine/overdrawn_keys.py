"""Keys over-sketched on a space-time curve (§5.3.1, eqs 5.3 and 5.8).

A ``key`` stroke drawn on a body line that a space-time curve drives is a refinement of the
curve's motion, not a keyframe of its own track:

- **its time** ``t*``: the key's ``key_time`` when it gives one; otherwise the clip time of
  the curve point ``c(u*)`` closest to the key stroke, the curve read as the polyline
  through its samples (a point may lie between two samples, its time interpolated) and the
  key as its samples: ``u* = argmin_u min_j ‖c(u) − k_j‖``. Of points at the same least
  distance (within :data:`TIE_PX`) the earliest along the curve wins.
- **its influence interval** ``[t_{k−1}, t_{k+1}]``: ``[t* − influence, t* + influence]``
  when the stroke gives ``influence`` (seconds), else from the neighbouring event before
  and after ``t*`` — another over-sketched key of the curve, a contact (cusp) between the
  curve's hops, or the curve's start or end. A key at the curve's very start (end) has no
  room to blend in (out): it holds before (after) it.
- **the blend** (eq 5.8 with the Hermite basis of eq 5.3): over ``[t_{k−1}, t*]`` the key's
  weight rises ``w = h01(τ)``, over ``[t*, t_{k+1}]`` it falls ``w = h00(τ)``, 0 outside;
  the line is blended in polar form (segment angles, lengths and origin, eq 5.2), so a
  segment as long in the key as in the curve keeps its length. Several keys add their
  weights (normalised where they would sum past 1, which only explicit overlapping
  ``influence`` intervals can make): between two neighbouring keys the weights sum to 1 and
  the line goes from one key to the other. Outside every interval the curve's line is kept
  as it is, bit for bit; at ``t*`` (weight 1) the line is the key stroke.

The key is drawn over the line the curve gives at ``t*``, so its ends are read against that
line's: its first sample is the ``from`` end unless its ends lie nearer the line's ends the
other way round (``|k_0 − x(0)| + |k_N − x(1)| > |k_N − x(0)| + |k_0 − x(1)|``), or
``"orient": "as-drawn"`` keeps it as drawn. Its angles take the curve's winding at ``t*``
(the curve's angles made continuous in time by whole turns), so the blend turns the short
way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .analysis import Hop
from .keyframes import hermite_basis
from .polar import decompose_polar, reconstruct_polar
from .sketch import ORIENT_AS_DRAWN, Stroke
from .smoothing import fit_hermite_curve
from .space_time import SpaceTimeCurve
from .strokes import arc_length_parameter, sample_polyline
from .tolerances import MIN_DURATION, SAME_KEY_TIME

FloatArray = NDArray[np.float64]

#: Distances (canvas pixels) to the key stroke this close are a tie: the earlier wins.
TIE_PX = 1e-9
#: Key samples compared with the curve's segments at once (bounds the work arrays to a few
#: megabytes whatever the strokes' sizes).
BLOCK_PAIRS = 1 << 18


@dataclass(frozen=True)
class OverdrawnKey:
    """A key stroke over-sketched on a space-time curve, placed on the timeline.

    Attributes
    ----------
    stroke : Stroke
        The key stroke, cleaned, ``key_time`` as the file gave it (None: found).
    time : float
        ``t*``, clip seconds.
    found : bool
        Whether ``time`` was found on the curve (no ``key_time``).
    interval : (float, float)
        The influence interval ``[t_{k−1}, t_{k+1}]``, clip seconds.
    """

    stroke: Stroke
    time: float
    found: bool
    interval: tuple[float, float]


def closest_curve_u(curve: SpaceTimeCurve, key_points: FloatArray) -> float:
    """``u*``: the parameter of the curve point closest to the key's samples ``(N, 2)``
    (see the module docstring; ties within :data:`TIE_PX` go to the earliest ``u``).

    >>> c = SpaceTimeCurve(np.array([[0.0, 0], [10, 0]]), np.array([0.0, 1]), 0.0, 1.0)
    >>> closest_curve_u(c, np.array([[2.5, 3.0], [7.5, 1.0]]))
    0.75
    """
    p = np.asarray(curve.points, dtype=np.float64)
    a, d = p[:-1], np.diff(p, axis=0)  # segments a + f·d, f in [0, 1]
    dd = np.einsum("ij,ij->i", d, d)
    du = np.diff(curve.u)
    seg_dist = np.full(len(a), np.inf)  # per segment: the least distance to a key sample
    seg_u = np.ones(len(a))  # and the curve parameter where it is reached
    keys = np.asarray(key_points, dtype=np.float64)
    step = max(1, BLOCK_PAIRS // max(len(a), 1))
    for first in range(0, len(keys), step):
        rel = keys[first : first + step, None, :] - a[None]  # (B, M, 2)
        frac = np.einsum("bmj,mj->bm", rel, d) / np.where(dd > 0, dd, 1.0)
        frac = np.clip(np.where(dd > 0, frac, 0.0), 0.0, 1.0)
        gap = rel - frac[..., None] * d[None]
        dist = np.sqrt(np.einsum("bmj,bmj->bm", gap, gap))
        nearest = np.argmin(dist, axis=0)
        columns = np.arange(len(a))
        d_block = dist[nearest, columns]
        u_block = curve.u[:-1] + frac[nearest, columns] * du
        better = (d_block < seg_dist - TIE_PX) | (
            (d_block <= seg_dist + TIE_PX) & (u_block < seg_u)
        )
        seg_dist = np.where(better, np.minimum(d_block, seg_dist), seg_dist)
        seg_u = np.where(better, u_block, seg_u)
    low = float(seg_dist.min())
    return float(seg_u[seg_dist <= low + TIE_PX].min())


def curve_events(curve: SpaceTimeCurve, hops: Sequence[Hop]) -> FloatArray:
    """The clip times an over-sketched key's default influence stops at, besides the other
    keys: the curve's start and end and the contacts between its hops."""
    u = [0.0, 1.0, *(h.u_start for h in hops[1:])]
    return np.unique(np.asarray(curve.clip_time(np.array(u)), dtype=np.float64))


def plan_overdrawn_keys(
    curve: SpaceTimeCurve, hops: Sequence[Hop], strokes: Sequence[Stroke]
) -> tuple[OverdrawnKey, ...]:
    """The key strokes over-sketched on ``curve`` with their times and influence intervals
    (see the module docstring), in time order (ties in ``strokes`` order)."""
    times = []
    for stroke in strokes:
        if stroke.key_time is not None:
            times.append(float(stroke.key_time))
        else:
            times.append(float(curve.clip_time(closest_curve_u(curve, stroke.points))))
    order = sorted(range(len(strokes)), key=lambda i: times[i])
    events = curve_events(curve, hops)
    out = []
    for i in order:
        t, stroke = times[i], strokes[i]
        if stroke.influence is not None:
            interval = (t - stroke.influence, t + stroke.influence)
        else:
            marks = np.concatenate([events, [times[j] for j in range(len(strokes)) if j != i]])
            before = marks[marks < t - SAME_KEY_TIME]
            after = marks[marks > t + SAME_KEY_TIME]
            interval = (
                float(before.max()) if len(before) else t,
                float(after.min()) if len(after) else t,
            )
        out.append(OverdrawnKey(stroke, t, stroke.key_time is None, interval))
    return tuple(out)


def key_weights(keys: Sequence[OverdrawnKey], times: FloatArray) -> FloatArray:
    """Each key's blending weight ``(M, T)`` at ``times`` (eq 5.8, Hermite basis of eq 5.3):
    ``h01`` rising over ``[t_{k−1}, t*]``, ``h00`` falling over ``[t*, t_{k+1}]``, 0 outside;
    normalised where the weights sum past 1."""
    t = np.asarray(times, dtype=np.float64)
    out = np.zeros((len(keys), len(t)))
    for k, key in enumerate(keys):
        lo, hi = key.interval
        w = np.zeros(len(t))
        rising = (t >= lo) & (t <= key.time)
        falling = (t >= key.time) & (t <= hi)
        if key.time - lo > MIN_DURATION:
            w[rising] = hermite_basis((t[rising] - lo) / (key.time - lo))[2]
        else:  # no room to blend in: the key holds before
            w[t <= key.time] = 1.0
        if hi - key.time > MIN_DURATION:
            w[falling] = hermite_basis((t[falling] - key.time) / (hi - key.time))[0]
        else:
            w[t >= key.time] = 1.0
        out[k] = w
    total = out.sum(axis=0)
    return np.where(total > 1.0, out / np.where(total > 1.0, total, 1.0), out)


def overdrawn_key_line(
    key: OverdrawnKey, s: FloatArray, ends: FloatArray, *, smooth: int = 0
) -> FloatArray:
    """The key stroke as a line ``(S, 2)`` at parameters ``s`` (arc length), its ``s = 0``
    end at the curve line's ``from`` end: reversed when its ends lie nearer the curve line's
    ``ends (2, 2)`` at ``t*`` (``x(0)``, ``x(1)``) the other way round, unless the stroke
    says ``"orient": "as-drawn"``; C/S-smoothed as ``smooth`` asks (§3.1)."""
    points = np.asarray(key.stroke.points, dtype=np.float64)
    first, last = points[0], points[-1]
    kept = np.linalg.norm(first - ends[0]) + np.linalg.norm(last - ends[1])
    turned = np.linalg.norm(last - ends[0]) + np.linalg.norm(first - ends[1])
    if key.stroke.orient != ORIENT_AS_DRAWN and turned < kept:
        points = points[::-1].copy()
    if smooth:
        points = fit_hermite_curve(points, smooth)
    return sample_polyline(points, arc_length_parameter(points), s)


def continuous_windings(angles: FloatArray) -> FloatArray:
    """Segment angles ``(T, S−1)`` of a line over time shifted row by row by whole turns so
    each row's mean is within half a turn of the row before (a row's own segments stay
    together, as decomposed)."""
    means = angles.mean(axis=1)
    slips = np.round(np.diff(means) / (2 * np.pi))
    return angles - 2 * np.pi * np.concatenate([[0.0], np.cumsum(slips)])[:, None]


def blend_overdrawn_keys(
    points: FloatArray,
    times: FloatArray,
    s: FloatArray,
    keys: Sequence[OverdrawnKey],
) -> FloatArray:
    """The curve's dynamic line ``points (T, S, 2)`` at ``times`` with the over-sketched
    ``keys`` blended in (eq 5.8 in polar form, see the module docstring); frames outside
    every key's influence interval are returned as they are."""
    t = np.asarray(times, dtype=np.float64)
    weights = key_weights(keys, t)
    touched = weights.sum(axis=0) > 0
    if not np.any(touched) or not keys:
        return points
    angles, lengths, origins = decompose_polar(points)
    angles = continuous_windings(angles)
    key_angles, key_lengths, key_origins = [], [], []
    for key in keys:
        near = int(np.argmin(np.abs(t - key.time)))  # the curve's line at t*
        ends = points[near, [0, -1]]
        line = overdrawn_key_line(key, s, ends, smooth=key.stroke.smooth)
        a, length, origin = decompose_polar(line)
        turns = np.round(np.mean(a - angles[near]) / (2 * np.pi))  # the curve's winding
        key_angles.append(a - 2 * np.pi * turns)
        key_lengths.append(length)
        key_origins.append(origin)
    w = weights[:, touched]  # (M, T')
    rest = 1.0 - w.sum(axis=0)  # the curve's own weight
    theta = rest[:, None] * angles[touched] + np.einsum("mt,mj->tj", w, np.stack(key_angles))
    length = rest[:, None] * lengths[touched] + np.einsum("mt,mj->tj", w, np.stack(key_lengths))
    origin = rest[:, None] * origins[touched] + np.einsum("mt,mj->tj", w, np.stack(key_origins))
    out = np.array(points, dtype=np.float64)
    out[touched] = reconstruct_polar(theta, np.maximum(length, 0.0), origin)
    return out
