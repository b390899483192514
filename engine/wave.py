"""Wave curves (§5.3.2, eq 5.9, Fig 5-10): a periodic wave layered on a body line's motion.

A ``wave`` stroke is drawn over a body line. Its shape is read as angles relative to its
reference ``x_ref = c(1) − c(0)`` (eq 5.9), and those angles travel through the line over
time, added to the angles of whatever moves the line below — keys, a path, a bounce, a
roll, or the rest pose — with the temporal basis ``b_wave(t) = 1`` (§5.3.2): segment
lengths and the line's anchor (its root, or a hop's standing tip) are left as they are.

- **Period and travel**: the stroke is one period of the wave. It travels through the
  line once every ``period`` seconds (default: its drawing duration, so it moves at the
  speed it was drawn), in the direction it was drawn, and at clip time ``start`` (default
  0) the line holds the stroke as drawn. The warping is
  ``w_π(σ, t) = σ − d·(t − start)/period``, ``d = ±1`` the drawing direction along the line
  and σ the parameter along the wave's body line, over the periodic extension of the
  stroke ``c(u + 1) = c(u) + x_ref`` (so the wave wraps without a jump).
- **Angles** (eq 5.9): the segment between line samples ``σ_j`` and ``σ_{j+1}`` turns by
  ``gain · ∠(x_ref, c(w_π(σ_{j+1}, t)) − c(w_π(σ_j, t)))``: the derivative of eq 5.9 at the
  line's own resolution, which also keeps the pen's jitter below it out of the line.
- **Parameter**: ``u`` is the stroke's normalised drawing time (``speed: as-drawn``, where
  the pen was slow the feature covers more of the line) or its normalised arc length
  (``speed: uniform``); a stroke drawn in no time is parameterised by arc length.
- **Span**: a wave on a body line that is part of another line's (the tail of a
  head-to-tail path) rides on that line, over the parameters its joints take there; the
  other segments are not turned.
- The orientation rule of key strokes applies: a wave drawn from its line's ``to`` end is
  read end for end (``"orient": "as-drawn"`` keeps it), and still travels the way it was
  drawn.
- Removing the wave gives the motion below back exactly; a frame whose offsets are all
  zero (``gain`` 0) is the motion below bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .body_line import BodyLine
from .errors import InputError
from .sketch import ORIENT_AS_DRAWN, SPEED_UNIFORM, Stroke
from .strokes import arc_length_parameter, sample_polyline
from .tolerances import TINY

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class WaveLayer:
    """A wave stroke placed on the body line it rides on.

    Attributes
    ----------
    stroke : Stroke
        Cleaned, as read.
    points : (N, 2) canvas pixels
        The stroke with ``σ = 0`` at its body line's ``from`` end.
    u : (N,) non-decreasing, 0 to 1
        Their parameter (normalised drawing time, or arc length).
    direction : +1 or -1
        The way the wave travels along σ: the way it was drawn.
    span : (float, float)
        The parameters ``s`` of its body line's ``from`` and ``to`` joints on the line it
        rides on (``(0, 1)`` when that is its own).
    period, start, gain : float
        Seconds per travel through the line, the clip time of phase 0, amplitude scale.
    rest : (G, 2) canvas pixels or None
        The line's projected rest pose at its joint groups, the motion below on a line
        that only waves move (None when it rides on another layer).
    """

    stroke: Stroke
    points: FloatArray
    u: FloatArray
    direction: int
    span: tuple[float, float]
    period: float
    start: float
    gain: float
    rest: FloatArray | None = None

    @property
    def reference(self) -> FloatArray:
        """``x_ref = c(1) − c(0)`` (eq 5.9)."""
        return np.asarray(self.points[-1] - self.points[0], dtype=np.float64)


def plan_wave(
    stroke: Stroke,
    line: BodyLine,
    span: tuple[float, float],
    rest: FloatArray | None = None,
) -> WaveLayer:
    """A cleaned ``wave`` stroke on its body line ``line`` (mapped in its view), riding on
    a line over ``span`` (see :class:`WaveLayer`).

    Raises
    ------
    InputError
        (located at the stroke) When its ends coincide (no reference ``x_ref``), or it was
        drawn in no time and gives no ``period``.
    """
    points = np.asarray(stroke.points, dtype=np.float64)
    times = np.asarray(stroke.times, dtype=np.float64)
    chord = points[-1] - points[0]
    extent = float(np.ptp(points, axis=0).max())
    if float(np.hypot(*chord)) <= 1e-6 * max(extent, TINY):
        raise InputError(
            "a wave's two ends are its reference direction x_ref = c(1) − c(0) (§5.3.2); "
            "this one ends where it starts",
            where=stroke.where,
        )
    duration = float(times[-1] - times[0])
    period = stroke.period if stroke.period is not None else duration
    if not period > 0:
        raise InputError(
            "the wave was drawn in no time: give its 'period' (seconds)", where=stroke.where
        )
    if stroke.speed == SPEED_UNIFORM or not duration > 0:
        u = arc_length_parameter(points)
    else:
        u = (times - times[0]) / duration
    reversed_ = stroke.orient != ORIENT_AS_DRAWN and float(chord @ line.rest_chord) < 0
    direction = 1
    if reversed_:
        points, u, direction = points[::-1].copy(), 1.0 - u[::-1], -1
    return WaveLayer(
        stroke=stroke,
        points=points,
        u=u,
        direction=direction,
        span=span,
        period=float(period),
        start=float(stroke.start),
        gain=float(stroke.gain),
        rest=rest,
    )


def sub_line_span(host: BodyLine, joints: Sequence[int]) -> tuple[float, float] | None:
    """The parameters on ``host`` of the ends of a joint path lying along it (consecutive
    joints of the host's path, either way), or None when the path does not lie along it."""
    path = list(host.joints)
    where = {j: i for i, j in enumerate(path)}
    if not all(j in where for j in joints):
        return None
    index = [where[j] for j in joints]
    step = np.diff(index)
    if not (np.all(step == 1) or np.all(step == -1)):
        return None
    group_of = {j: g for g, members in enumerate(host.groups) for j in members}
    first, last = (float(host.s[group_of[j]]) for j in (joints[0], joints[-1]))
    if first == last:
        return None
    return first, last


def rest_motion(layer: WaveLayer, line: BodyLine, s: FloatArray, n_frames: int) -> FloatArray:
    """The motion below a line only waves move: its projected rest pose ``(T, S, 2)``."""
    assert layer.rest is not None
    held = sample_polyline(layer.rest, line.s, s)
    return np.broadcast_to(held, (n_frames, *held.shape)).copy()


def wave_offsets(layer: WaveLayer, s: FloatArray, times: FloatArray) -> FloatArray:
    """The angle offsets ``(T, S−1)`` (radians, ``gain`` applied) one wave adds to the
    segments between consecutive line parameters ``s (S,)`` at clip ``times (T,)``
    (eq 5.9, the warping of the module docstring); zero outside its span."""
    s = np.asarray(s, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    s_from, s_to = layer.span
    sigma = (s - s_from) / (s_to - s_from)  # along the wave's own line, from -> to
    middle = 0.5 * (sigma[1:] + sigma[:-1])
    inside = (middle > 0.0) & (middle < 1.0)
    phase = layer.direction * (times - layer.start) / layer.period
    ends = periodic_points(layer, sigma[None, :] - phase[:, None])  # (T, S, 2)
    chords = np.diff(ends, axis=1)
    # The host's segments run the other way along the wave when its span decreases.
    ref = layer.reference * np.sign(s_to - s_from)
    cross = ref[0] * chords[..., 1] - ref[1] * chords[..., 0]
    dot = ref[0] * chords[..., 0] + ref[1] * chords[..., 1]
    angles = np.arctan2(cross, dot)
    return np.where(inside[None, :], layer.gain * angles, 0.0)


def periodic_points(layer: WaveLayer, w: FloatArray) -> FloatArray:
    """``c(w)`` on the periodic extension ``c(u + k) = c(u) + k·x_ref`` of the stroke."""
    turns = np.floor(w)
    frac = w - turns
    x, y = layer.points[:, 0], layer.points[:, 1]
    ref = layer.reference
    column_x = np.interp(frac, layer.u, x) + turns * ref[0]
    return np.stack([column_x, np.interp(frac, layer.u, y) + turns * ref[1]], axis=-1)


def apply_waves(
    points: FloatArray,
    waves: Sequence[WaveLayer],
    s: FloatArray,
    times: FloatArray,
    anchor: int,
) -> FloatArray:
    """The motion ``points (T, S, 2)`` with every wave's angle offsets added (eq 5.3 with
    ``b_wave = 1``): each segment turned by its offsets, lengths kept, the sample
    ``anchor`` where it was. Frames no wave turns are returned as they came."""
    if not waves:
        return points
    offsets = sum((wave_offsets(w, s, times) for w in waves), np.zeros((len(times), len(s) - 1)))
    turned = np.any(offsets != 0.0, axis=1)
    if not np.any(turned):
        return points
    out = np.array(points, dtype=np.float64)
    below = out[turned]
    seg = np.diff(below, axis=1)
    cos, sin = np.cos(offsets[turned]), np.sin(offsets[turned])
    seg = np.stack(
        [cos * seg[..., 0] - sin * seg[..., 1], sin * seg[..., 0] + cos * seg[..., 1]], axis=-1
    )
    rebuilt = np.concatenate([np.zeros_like(below[:, :1]), np.cumsum(seg, axis=1)], axis=1)
    out[turned] = below[:, anchor : anchor + 1] + rebuilt - rebuilt[:, anchor : anchor + 1]
    return out
