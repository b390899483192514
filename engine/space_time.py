"""Dynamic lines of action from one space-time curve (§5.2.2): path, bounce, roll.

The stroke ``c(u)`` is read as a function of its normalised drawing time ``u`` (piecewise
linear between samples), so the speed it was drawn at becomes squash and stretch.

- **path** (eqs 5.4–5.6): ``x(s, t) = c(w(s, t))`` with the moving window
  ``w = (1 − b)·t + b·σ(s)`` (the erratum for eq 5.5), ``b`` the body's projected rest
  length over the curve's length (eq 5.6) and ``σ(s)`` putting the leading end ahead: ``to``
  leads, unless the stroke runs against the body's rest chord (the orientation rule).
- **bounce**: at each cusp (a contact) a landing key is the window of the curve just
  before the contact, a take-off key the window just after, both standing on the contact
  with the body's lower tip (the end lower in the rest pose). The keys are interpolated in
  polar form (eq 5.3); during a contact the tip follows the pen (it rests on the cusp for
  the dwell); in flight a correction ``Δx(t)`` (eq 5.7) moves the point ``s*(t)`` — the
  tip for shallow take-offs, sliding to the middle for vertical ones — along a ballistic
  trajectory through take-off, apex ``c(u_air)`` with ``u_air = (u1 + u2)/2`` (erratum)
  and landing.
- **roll**: over a hop holding a loop ``(u1, u2)`` a path-following line runs through the
  loop; it is blended (eq 5.8, with Hermite weights on the polar form of eq 5.3) with the
  take-off and landing keys, and then its centre of mass is moved onto the ballistic
  trajectory through take-off, ``c(u_air)`` and landing, which never runs backwards.

Several hops chain through their contacts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .analysis import BOUNCE, PATH, ROLL, Hop, StrokeAnalysis
from .body_line import BodyLine
from .errors import InputError
from .keyframes import hermite_basis, interpolate_hermite
from .polar import decompose_polar, reconstruct_polar
from .tolerances import (
    FLAT_PARABOLA,
    KEY_TIME_NUDGE,
    MIN_CONTACT,
    MIN_DURATION,
    SHALLOW_TAKEOFF_DEG,
    TIE_RAD,
    TINY,
    ZERO_LENGTH_PX,
    ZERO_TRAVEL_PX,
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
        return np.stack(
            [np.interp(q, self.u, self.points[:, 0]), np.interp(q, self.u, self.points[:, 1])],
            axis=-1,
        )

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


@dataclass(frozen=True)
class _Key:
    time: float  # clip time
    points: FloatArray  # (S, 2)
    tip_u: float


def hop_line(
    curve: SpaceTimeCurve,
    analysis: StrokeAnalysis,
    hops: Sequence[Hop],
    line: BodyLine,
    s: FloatArray,
    times: FloatArray,
) -> FloatArray:
    """Bouncing and rolling dynamic line ``(T, S, 2)`` of a stroke split into hops.

    The keys' windows span ``b`` of the time the pen moves (eq 5.6 with the contacts'
    dwell left out), so the body keeps its length on average in flight and squashes and
    stretches with the drawing speed around that.
    """
    dwell = sum(c.dwell for c in analysis.cusps)
    moving = max(1.0 - dwell / (analysis.t_end - analysis.t_start), 0.05)
    b = window_scale(line, curve) * moving
    tip_from = lower_tip_is_from(line)
    s_tip = s if tip_from else 1.0 - s  # distance from the lower tip along the line
    tip_index = 0 if tip_from else len(s) - 1

    # Contacts: the cusps between hops, each from the landing (pen arrives) to take-off.
    contacts = []
    for c in analysis.cusps:
        u_in = float(analysis.u_of_time(c.t_in))
        u_out = float(analysis.u_of_time(c.t_out))
        u_out = max(u_out, u_in + MIN_CONTACT / (analysis.t_end - analysis.t_start))
        contacts.append((u_in, u_out))
    take_offs = [0.0] + [c[1] for c in contacts]
    landings = [c[0] for c in contacts] + [1.0]
    if len(take_offs) != len(hops):
        raise ValueError("hops and cusps disagree")

    keys: list[_Key] = []
    for u_up, u_down in zip(take_offs, landings, strict=True):
        reach = min(b, u_down - u_up)
        take_off_line = curve.at(u_up + reach * s_tip)
        landing_line = curve.at(u_down - reach * s_tip)
        keys.append(_Key(float(curve.clip_time(u_up)), take_off_line, u_up))
        keys.append(_Key(float(curve.clip_time(u_down)), landing_line, u_down))

    # Polar form of the keys, each winding shifted to follow the one before; a roll adds
    # the loop's turn between its take-off and landing.
    polar = [decompose_polar(k.points) for k in keys]
    angles = [p[0] for p in polar]
    rolls: dict[int, tuple[FloatArray, FloatArray, FloatArray]] = {}
    for k in range(1, len(keys)):
        hop_index = (k - 1) // 2
        if k % 2 == 1 and hops[hop_index].behaviour == ROLL:
            # Landing after a roll: follow the path-following line's winding at the loop's end.
            hop = hops[hop_index]
            assert hop.loop is not None
            roll_times = _hop_times(times, keys[k - 1].time, keys[k].time)
            rolled = _roll_path_polar(curve, hop, b, s_tip, roll_times, angles[k - 1])
            rolls[hop_index] = rolled
            rolled_angles = rolled[0]
            spin = float(np.sign(np.mean(rolled_angles[-1]) - np.mean(rolled_angles[0])) or 1.0)
            # After the loop the body keeps turning the way it rolled into the landing pose.
            angles[k] = _continue_turning(angles[k], rolled_angles[-1], spin)
        else:
            angles[k] = angles[k] + 2 * np.pi * _turns_through_up(
                keys[k - 1].points, keys[k].points, angles[k - 1], angles[k], tip_from
            )

    n_seg = len(s) - 1
    key_times = np.array([k.time for k in keys])
    stacked = np.stack(
        [np.concatenate([angles[i], polar[i][1], polar[i][2]]) for i in range(len(keys))]
    )
    values = _interpolate_keys(key_times, stacked, times)
    theta = values[:, :n_seg]
    length = values[:, n_seg : 2 * n_seg]
    origin = values[:, 2 * n_seg :]

    # Rolls: blend the path through the loop with the keys (eq 5.8).
    for hop_index, (r_theta, r_length, r_origin) in rolls.items():
        t_up, t_down = keys[2 * hop_index].time, keys[2 * hop_index + 1].time
        hop = hops[hop_index]
        assert hop.loop is not None
        sel = (times >= t_up) & (times <= t_down)
        if not np.any(sel):
            continue
        w = _roll_key_weight(
            times[sel],
            t_up,
            float(curve.clip_time(hop.loop.u1)),
            float(curve.clip_time(hop.loop.u2)),
            t_down,
        )[:, None]
        theta[sel] = w * theta[sel] + (1 - w) * r_theta
        length[sel] = w * length[sel] + (1 - w) * r_length
        origin[sel] = w * origin[sel] + (1 - w) * r_origin
    points = reconstruct_polar(theta, np.maximum(length, 0.0), origin)

    # Trajectory: contacts hold the tip on the pen, flights follow ballistic arcs.
    correction = np.zeros((len(times), 2))
    for hop_index, hop in enumerate(hops):
        up, down = keys[2 * hop_index], keys[2 * hop_index + 1]
        sel = (times > up.time) & (times < down.time)
        if not np.any(sel):
            continue
        t_sel = times[sel]
        u_air = 0.5 * (up.tip_u + down.tip_u)
        if hop.behaviour == ROLL:
            assert hop.loop is not None
            u_air = 0.5 * (hop.loop.u1 + hop.loop.u2)
            # The centre of mass flies from where it is at take-off, through the loop's
            # middle c(u_air), to where it is at landing.
            centre = _centroid(points[sel])
            p1 = _centroid(up.points[None])[0]
            p2 = _centroid(down.points[None])[0]
            t_air = float(curve.clip_time(u_air))
            target = _ballistic(t_sel, up.time, t_air, down.time, p1, curve.at(u_air), p2)
            correction[sel] = target - centre
        else:
            s1 = _flight_point(curve, up.tip_u, u_air)
            s2 = _flight_point(curve, down.tip_u, u_air)
            tau = (t_sel - up.time) / (down.time - up.time)
            s_star = (1.0 - tau) * s1 + tau * s2  # along the line from the tip
            on_line = _sample_along(points[sel], s_tip, s_star)
            p1 = _sample_along(up.points[None], s_tip, np.array([s1]))[0]
            p2 = _sample_along(down.points[None], s_tip, np.array([s2]))[0]
            offset_air = 0.5 * ((p1 - curve.at(up.tip_u)) + (p2 - curve.at(down.tip_u)))
            target = _ballistic(
                t_sel,
                up.time,
                float(curve.clip_time(u_air)),
                down.time,
                p1,
                curve.at(u_air) + offset_air,
                p2,
            )
            correction[sel] = target - on_line
    for k in range(len(contacts)):
        landing, take_off = keys[2 * k + 1], keys[2 * k + 2]
        sel = (times >= landing.time) & (times <= take_off.time)
        if np.any(sel):
            pen = curve.at(curve.u_at(times[sel]))
            correction[sel] = pen - points[sel, tip_index]
    return points + correction[:, None, :]


def _turns_through_up(
    before: FloatArray,
    after: FloatArray,
    angles_before: FloatArray,
    angles_after: FloatArray,
    tip_from: bool,
) -> int:
    """Whole turns to add to a key so the line, turning from the key before, sweeps through
    "up" (away from the ground it bounces on) rather than through the ground: of the
    windings near the shortest, the one whose halfway direction is nearest upright, unless
    that costs a much longer sweep."""
    nearest = -np.round(np.mean(angles_after - angles_before) / (2 * np.pi))
    chord_a = before[-1] - before[0]
    chord_b = after[-1] - after[0]
    phi_a = float(np.arctan2(chord_a[1], chord_a[0]))
    phi_b = float(np.arctan2(chord_b[1], chord_b[0]))
    # Upright on the canvas (y down) is −π/2 from the lower tip to the top; the line runs
    # from `from` to `to`, so it points down when its lower tip is `to`.
    upright = -np.pi / 2 if tip_from else np.pi / 2
    shift = float(np.mean(angles_before) - phi_a)  # the keys' winding relative to the chord
    best, best_cost = int(nearest), np.inf
    for k in (nearest - 1, nearest, nearest + 1):
        phi_b_k = phi_b + float(np.mean(angles_after) - phi_b) + 2 * np.pi * k - shift
        sweep = abs(phi_b_k - phi_a)
        mid = 0.5 * (phi_a + phi_b_k)
        off_up = abs((mid - upright + np.pi) % (2 * np.pi) - np.pi)
        cost = sweep + off_up
        if cost < best_cost - TIE_RAD:
            best, best_cost = int(k), cost
    return best


def _interpolate_keys(key_times: FloatArray, values: FloatArray, times: FloatArray) -> FloatArray:
    """eq 5.3 over keys that may share a time (a contact of no duration): equal times are
    nudged apart by a microsecond so the spline is defined."""
    t = np.array(key_times, dtype=np.float64)
    for i in range(1, len(t)):
        if t[i] <= t[i - 1]:
            t[i] = t[i - 1] + KEY_TIME_NUDGE
    return interpolate_hermite(t, values, times)


def _hop_times(times: FloatArray, t_up: float, t_down: float) -> FloatArray:
    return times[(times >= t_up) & (times <= t_down)]


def _roll_path_polar(
    curve: SpaceTimeCurve,
    hop: Hop,
    b: float,
    s_tip: FloatArray,
    times: FloatArray,
    start_angles: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Polar form ``(T_hop, S−1)``, ``(T_hop, S−1)``, ``(T_hop, 2)`` of the path-following
    line through a hop's loop, its winding continuous in time and starting near
    ``start_angles`` (the take-off key). Before the loop it waits at the loop's entry,
    after it at the loop's exit."""
    loop = hop.loop
    assert loop is not None
    span = loop.u2 - loop.u1
    b_loop = min(b / span, 1.0)
    t1, t2 = float(curve.clip_time(loop.u1)), float(curve.clip_time(loop.u2))
    if len(times) == 0:
        times = np.array([t1, t2])
    tau = np.clip((times - t1) / max(t2 - t1, MIN_DURATION), 0.0, 1.0)
    # A dense time grid keeps the winding continuous however few output frames fall in.
    grid = np.linspace(0.0, 1.0, 721)
    w = loop.u1 + span * ((1.0 - b_loop) * grid[:, None] + b_loop * s_tip[None, :])
    angles, lengths, origins = decompose_polar(curve.at(w))
    angles = np.unwrap(angles, axis=0)
    angles -= 2 * np.pi * np.round(np.mean(angles[0] - start_angles) / (2 * np.pi))
    index = tau * (len(grid) - 1)
    lo = np.minimum(index.astype(np.int64), len(grid) - 2)
    frac = (index - lo)[:, None]

    def lerp(a: FloatArray) -> FloatArray:
        return a[lo] * (1 - frac) + a[lo + 1] * frac

    return lerp(angles), lerp(lengths), lerp(origins)


def _continue_turning(angles: FloatArray, reference: FloatArray, spin: float) -> FloatArray:
    """``angles`` shifted by whole turns to lie the least way past ``reference`` in the
    direction ``spin`` (+1 or −1) — a rolling body does not turn back — allowing a small
    step back (under 60°) rather than a turn of nearly a revolution more."""
    gap = float(np.mean(angles - reference)) * spin
    turns = np.floor((gap + np.pi / 3) / (2 * np.pi))  # gap - 2π·turns in [−π/3, 5π/3)
    return angles - spin * 2 * np.pi * turns


def _roll_key_weight(
    times: FloatArray, t_up: float, t1: float, t2: float, t_down: float
) -> FloatArray:
    """The keys' weight in a roll (eq 5.8): 1 at take-off, easing (Hermite ``h01``) to 0 as
    the loop begins, 0 through the loop, easing back to 1 at landing."""

    def h01(x: FloatArray) -> FloatArray:
        return hermite_basis(np.clip(x, 0.0, 1.0))[2]

    w = np.zeros_like(times)
    before = times < t1
    after = times > t2
    w[before] = 1.0 - h01((times[before] - t_up) / max(t1 - t_up, MIN_DURATION))
    w[after] = h01((times[after] - t2) / max(t_down - t2, MIN_DURATION))
    return w


def _flight_point(curve: SpaceTimeCurve, u_contact: float, u_air: float) -> float:
    """``s*`` at a take-off or landing: 0 (the lower tip) for shallow angles, rising to 0.5
    (the middle) for a vertical one (§5.2.2). The angle is read towards the apex ``u_air``,
    so a landing (``u_air`` before the contact) looks back along the curve."""
    du = 0.25 * (u_air - u_contact)
    a = curve.at(u_contact)
    b = curve.at(u_contact + du)
    d = b - a
    angle = np.degrees(np.arctan2(-d[1], abs(d[0]) + TINY))  # above the canvas horizontal
    angle = float(np.clip(angle, 0.0, 90.0))
    if angle <= SHALLOW_TAKEOFF_DEG:
        return 0.0
    return 0.5 * (angle - SHALLOW_TAKEOFF_DEG) / (90.0 - SHALLOW_TAKEOFF_DEG)


def _sample_along(points: FloatArray, s_tip: FloatArray, at: FloatArray) -> FloatArray:
    """Points ``(T, 2)`` at distance-from-tip parameters ``at (T,)`` of lines ``(T, S, 2)``."""
    order = np.argsort(s_tip)
    s_sorted = s_tip[order]
    idx = np.clip(np.searchsorted(s_sorted, at, side="right") - 1, 0, len(s_sorted) - 2)
    span = s_sorted[idx + 1] - s_sorted[idx]
    frac = np.clip((at - s_sorted[idx]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    rows = np.arange(points.shape[0])
    a = points[rows, order[idx]]
    b = points[rows, order[idx + 1]]
    return a * (1 - frac)[:, None] + b * frac[:, None]


def _centroid(points: FloatArray) -> FloatArray:
    """Centres of mass ``(T, 2)`` of polylines ``(T, S, 2)`` (uniform density along them)."""
    mid = 0.5 * (points[:, 1:] + points[:, :-1])
    w = np.linalg.norm(np.diff(points, axis=1), axis=-1)
    total = w.sum(axis=1, keepdims=True)
    flat = total[:, 0] <= ZERO_LENGTH_PX
    w = np.where(flat[:, None], 1.0, w)
    return np.sum(mid * w[..., None], axis=1) / np.sum(w, axis=1, keepdims=True)


def _ballistic(
    times: FloatArray,
    t1: float,
    t_air: float,
    t2: float,
    p1: FloatArray,
    p_air: FloatArray,
    p2: FloatArray,
) -> FloatArray:
    """A ballistic trajectory ``(T, 2)`` through ``p1`` at ``t1``, ``p_air`` at ``t_air`` and
    ``p2`` at ``t2``.

    Across the travel direction (``p1 → p2``) it is the parabola through the three points.
    Along it, it is that parabola too when it moves monotonically from ``p1`` to ``p2``,
    else uniform motion (a ballistic body never moves backwards).
    """
    travel = p2 - p1
    n = float(np.linalg.norm(travel))
    along = travel / n if n > ZERO_TRAVEL_PX else np.array([1.0, 0.0])
    across = np.array([-along[1], along[0]])
    ts = np.array([t1, t_air, t2])
    if not (t1 < t_air < t2):
        ts[1] = 0.5 * (t1 + t2)
    pts = np.stack([p1, p_air, p2])
    a_vals, c_vals = pts @ along, pts @ across
    c = np.polyval(np.polyfit(ts, c_vals, 2), times)
    coeffs = np.polyfit(ts, a_vals, 2)
    # The parabola's turning point, if inside the hop, would make it go back.
    monotone = True
    if abs(coeffs[0]) > FLAT_PARABOLA:
        vertex = -coeffs[1] / (2 * coeffs[0])
        monotone = not (t1 < vertex < t2)
    a = (
        np.polyval(coeffs, times)
        if monotone
        else np.interp(times, [t1, t2], [a_vals[0], a_vals[2]])
    )
    return a[:, None] * along + c[:, None] * across


BEHAVIOUR_NAMES = {PATH: "path", BOUNCE: "bounce", ROLL: "roll"}
