"""Space-time curves (§5.2.2) and the path-following dynamic line.

The stroke ``c(u)`` is read as a function of its normalised drawing time ``u`` (piecewise
linear between samples), so the speed it was drawn at becomes squash and stretch.

- **path** (eqs 5.4–5.6): ``x(s, t) = c(w(s, t))`` with the moving window
  ``w = (1 − b)·t + b·σ(s)`` (the erratum for eq 5.5), ``b`` the body's projected rest
  length over the curve's length (eq 5.6) and ``σ(s)`` putting the leading end ahead: ``to``
  leads, unless the stroke runs against the body's rest chord (the orientation rule).
- **bounce** and **roll**: :mod:`sketchanim.engine.hop_motion`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from .analysis import BOUNCE, PATH, ROLL, StrokeAnalysis
from .body_line import BodyLine
from .errors import InputError
from .tolerances import (
    TINY,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SpaceTimeCurve:
    """``c(u)``: a stroke as a function of normalised drawing time.

    Attributes
    ----------
    points : (N, 2) canvas pixels
    u : (N,) strictly increasing, 0 to 1
    t_start, t_end : drawing times of ``u`` = 0 and 1 (seconds)
    start, time_scale : where it plays: drawing time ``t`` is clip time
        ``start + (t − t_start) · time_scale``
    """

    points: FloatArray
    u: FloatArray
    t_start: float
    t_end: float
    start: float = 0.0
    time_scale: float = 1.0

    def at(self, u: FloatArray | float) -> FloatArray:
        q = np.asarray(u, dtype=np.float64)
        x, y = self._columns
        return np.stack([np.interp(q, self.u, x), np.interp(q, self.u, y)], axis=-1)

    @cached_property
    def _columns(self) -> tuple[FloatArray, FloatArray]:
        """The points' x and y, each contiguous: ``np.interp`` copies a strided column on
        every call, which made each look-up cost the whole stroke."""
        return np.ascontiguousarray(self.points[:, 0]), np.ascontiguousarray(self.points[:, 1])

    def clip_time(self, u: FloatArray | float) -> FloatArray:
        """Clip time (seconds) at curve parameter ``u``."""
        drawing = self.t_start + np.asarray(u, dtype=np.float64) * (self.t_end - self.t_start)
        return self.start + (drawing - self.t_start) * self.time_scale

    def u_at(self, clip_times: FloatArray) -> FloatArray:
        """Curve parameter at clip times (clamped to [0, 1])."""
        drawing = (np.asarray(clip_times, dtype=np.float64) - self.start) / self.time_scale
        return np.clip(drawing / (self.t_end - self.t_start), 0.0, 1.0)

    @property
    def end(self) -> float:
        return float(self.clip_time(1.0))

    @property
    def length(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))


def space_time_curve(
    points: FloatArray,
    times: FloatArray,
    analysis: StrokeAnalysis,
    *,
    start: float = 0.0,
    time_scale: float = 1.0,
) -> SpaceTimeCurve:
    """The curve of a cleaned timed stroke over the part its analysis kept (hooks cut)."""
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    t0, t1 = analysis.t_start, analysis.t_end
    inside = (t > t0) & (t < t1)
    ends = np.array([t0, t1])
    ends_p = np.stack([np.interp(ends, t, p[:, 0]), np.interp(ends, t, p[:, 1])], axis=1)
    tt = np.concatenate([[t0], t[inside], [t1]])
    pp = np.vstack([ends_p[:1], p[inside], ends_p[1:]])
    return SpaceTimeCurve(pp, (tt - t0) / (t1 - t0), t0, t1, start, time_scale)


def uniform_speed(curve: SpaceTimeCurve) -> SpaceTimeCurve:
    """The curve played as if drawn at constant speed (``"speed": "uniform"``, §5.2.2):
    ``u`` re-parameterised by normalised arc length, so a path's moving window spans the
    same arc length — the body's — at every time; its timing on the clip is kept (it plays
    from ``start`` over its drawing duration times ``time_scale``). Samples the pen paused
    on (no arc length between them) are merged into the first."""
    step = np.linalg.norm(np.diff(curve.points, axis=0), axis=1)
    keep = np.concatenate([[True], step > 0])
    points = curve.points[keep]
    arc = np.concatenate([[0.0], np.cumsum(step[step > 0])])
    u = arc / max(arc[-1], TINY)
    return replace(curve, points=points, u=u)


def window_scale(line: BodyLine, curve: SpaceTimeCurve) -> float:
    """``b`` of eq 5.6: the body's projected rest length over the curve's length."""
    b = line.projected_length / max(curve.length, TINY)
    return float(b)


def lower_tip_is_from(line: BodyLine) -> bool:
    """Whether the body line's ``from`` end is its lower tip (the end lower on the canvas in
    the rest pose: pixel y grows downwards)."""
    return bool(line.rest_chord[1] < 0)


def path_line(
    curve: SpaceTimeCurve,
    line: BodyLine,
    s: FloatArray,
    times: FloatArray,
    *,
    as_drawn: bool,
    lead_to: bool | None = None,
) -> FloatArray:
    """Path-following dynamic line ``(T, S, 2)`` (eqs 5.4–5.6); ``lead_to`` (when not None)
    says which end leads instead of the orientation rule (a character turned to face its
    travel, engine/facing.py)."""
    b = window_scale(line, curve)
    if b >= 1.0:
        raise InputError(
            f"the space-time curve is shorter than its body line {line.label} "
            f"(the body spans {b:.2f} times the curve's length); draw a longer path"
        )
    forward = as_drawn or float((curve.points[-1] - curve.points[0]) @ line.rest_chord) >= 0
    if lead_to is not None and not as_drawn:
        forward = lead_to
    sigma = s if forward else 1.0 - s
    tau = curve.u_at(times)
    w = (1.0 - b) * tau[:, None] + b * sigma[None, :]  # eq 5.5 (erratum)
    return curve.at(w)


BEHAVIOUR_NAMES = {PATH: "path", BOUNCE: "bounce", ROLL: "roll"}
