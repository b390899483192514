"""Bounces and rolls from one space-time curve (§5.2.2, eqs 5.7–5.8), on real pen timing.

A stroke split into hops at its cusps (contacts) is turned into a dynamic line of action:

- **keys**: at each take-off a key line is the window of the curve just after the contact,
  at each landing the window just before it, standing on the contact with the body's lower
  tip (the semicircles give the shapes, Fig 5-2). A window spans ``b`` of the pen's moving
  time (eq 5.6, so drawing speed still stretches the body) but never less than the body's
  own projected length in arc length: where the pen is slow (into and out of a contact, at
  the ends) a window taken by drawing time alone would cover a pixel of jitter and collapse
  the body. Keys are sampled at constant arc length within their window.
- **contacts**: between a landing and the next take-off the body squashes, more for a
  sharp cusp the pen dwelt on (a squash key halfway, the body's rest length ×
  :func:`contact_squash`),
  and turns from the landing to the take-off shape. A contact lasts the pen's dwell, but at
  least :data:`MIN_CONTACT_FRACTION` of the shorter flight beside it, so the turn never
  happens in an instant.
- **flight**: keys are interpolated in polar form (eq 5.3) with monotone cubic Hermite
  tangents (PCHIP, scipy), so the line turns smoothly from the take-off to the landing
  shape, through "up", with no overshoot — Catmull-Rom tangents across a short contact
  whip the body round in a few frames. A point ``s*`` of the line (the lower tip for a
  shallow take-off, sliding to the middle for a vertical one) then follows a ballistic
  trajectory through take-off, the apex ``c(u_air)`` and landing (eq 5.7).
- **roll**: over a hop holding loops, a path-following line (eq 5.4) runs through them: its
  window, a fraction of each loop's own length (so a loop smaller than the body rolls it
  too, the shape scaled up to the body's length), turns once per loop in the loop's
  direction (over at least :data:`ROLL_SPREAD` of the hop). It is blended with the
  take-off and landing keys by the Hermite weight of eq
  5.8; the landing key's winding is the take-off's plus the loops' turns, so the body never
  unwinds; the line's centre of mass flies the ballistic trajectory.

Every duration here is a fraction of the stroke's own (hop, flight, contact) durations and
every length a fraction of the body's or the curve's, so a drawing played uniformly faster
or slower, or drawn larger or smaller, gives the same poses at corresponding times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .analysis import ROLL, Hop, Loop, StrokeAnalysis
from .body_line import BodyLine, bone_length, joint_samples
from .keyframes import hermite_basis
from .polar import decompose_polar, reconstruct_polar
from .space_time import SpaceTimeCurve, lower_tip_is_from, window_scale
from .tolerances import (
    APEX_TIME_MARGIN,
    FLAT_PARABOLA,
    KEY_TIME_NUDGE,
    MIN_DURATION,
    SHALLOW_TAKEOFF_DEG,
    TINY,
    ZERO_LENGTH_PX,
    ZERO_TRAVEL_PX,
)

FloatArray = NDArray[np.float64]

#: A contact lasts at least this fraction of the shorter flight beside it.
MIN_CONTACT_FRACTION = 0.2
#: The most a contact squashes the body (a sharp cusp the pen dwelt on): lengths × (1 − this).
MAX_SQUASH = 0.35
#: A cusp's sharpness is read over this many of the analysis's chord scales either side.
SHARPNESS_SCALES = 2.0
#: A dwell this fraction of the flights' mean duration counts as a full stop.
FULL_DWELL_FRACTION = 0.25
#: A roll's path-following window spans at most this fraction of a loop's arc length.
LOOP_WINDOW_FRACTION = 0.5
#: The body turns through a hop's loops over their drawing time, but over at least this
#: fraction of the hop, plus this much per loop (a loop dashed off in a tenth of a second
#: would otherwise spin the body a third of a turn per frame at 30 fps); fractions, so
#: timing stays scale-free...
ROLL_SPREAD = 0.3
ROLL_SPREAD_PER_LOOP = 0.25
#: ...leaving this fraction of the hop at each end to blend from and to the keys.
ROLL_EDGE = 0.1
#: The slope (a fraction of the total per sample count) that makes arc length strictly
#: increasing through a contact where the pen rests.
ARC_SLOPE = 1e-9
#: Samples of the dense time grid a roll's winding is unwrapped on.
ROLL_GRID = 721


@dataclass(frozen=True)
class _Key:
    time: float  # clip time
    points: FloatArray  # (S, 2), the line from `from` to `to`
    tip_u: float  # where the lower tip stands on the curve


@dataclass(frozen=True)
class HopMotion:
    """The bouncing and rolling dynamic line of a stroke split into hops (see the module
    docstring), planned once whatever the output times: the keys (their times and points),
    the contacts, the keys' polar interpolant and each roll's path through its loops.
    :meth:`at` gives the line at any times; a conversion that adds output samples where
    the body turns fast evaluates it again rather than planning it again.

    Attributes
    ----------
    curve : the space-time curve the hops are on
    s_tip : (S,) distance from the lower tip along the line
    tip_index : the line sample at the lower tip
    hops, keys, contacts : a take-off and a landing key per hop, a contact between hops
    keyed : the polar interpolant (angles, lengths, origin) through the keys
    rolls : per roll hop (by index), its path through the loops
    """

    curve: SpaceTimeCurve
    analysis: StrokeAnalysis
    s_tip: FloatArray
    tip_index: int
    hops: tuple[Hop, ...]
    keys: tuple[_Key, ...]
    contacts: tuple[_Contact, ...]
    keyed: _KeyInterpolant
    rolls: dict[int, _RollPath]

    def at(self, times: FloatArray) -> FloatArray:
        """The dynamic line ``(T, S, 2)`` at ``times`` (clip seconds)."""
        curve, s_tip, keys = self.curve, self.s_tip, self.keys
        n_seg = len(s_tip) - 1
        values = self.keyed(times)
        theta = values[:, :n_seg]
        length = values[:, n_seg : 2 * n_seg]
        origin = values[:, 2 * n_seg :]

        # Rolls: blend the path through the loops with the keys (eq 5.8).
        # (The origins stay keyed: the roll's trajectory is set by its centre of mass below.)
        for roll in self.rolls.values():
            sel, w, r_theta, r_length = roll.at(times)
            theta[sel] = w[:, None] * theta[sel] + (1 - w[:, None]) * r_theta
            length[sel] = w[:, None] * length[sel] + (1 - w[:, None]) * r_length
        points = reconstruct_polar(theta, np.maximum(length, 0.0), origin)

        # Trajectory: contacts hold the tip on the pen, flights follow ballistic arcs.
        correction = np.zeros((len(times), 2))
        for h, hop in enumerate(self.hops):
            up, down = keys[2 * h], keys[2 * h + 1]
            sel = (times > up.time) & (times < down.time)
            if not np.any(sel):
                continue
            t_sel = times[sel]
            if h in self.rolls:
                loops = _hop_loops(self.analysis, hop)
                u_air = 0.5 * (loops[0].u1 + loops[-1].u2)
                centre = _centroid(points[sel])
                p1 = _centroid(up.points[None])[0]
                p2 = _centroid(down.points[None])[0]
                t_air = float(curve.clip_time(u_air))
                target = _ballistic(t_sel, up.time, t_air, down.time, p1, curve.at(u_air), p2)
                correction[sel] = target - centre
                continue
            u_air = 0.5 * (up.tip_u + down.tip_u)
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
        for k, contact in enumerate(self.contacts):
            arrive, leave = keys[2 * k + 1].time, keys[2 * k + 2].time
            sel = (times >= arrive) & (times <= leave)
            if np.any(sel):
                correction[sel] = contact.point - points[sel, self.tip_index]
        return points + correction[:, None, :]


def plan_hop_motion(
    curve: SpaceTimeCurve,
    analysis: StrokeAnalysis,
    hops: Sequence[Hop],
    line: BodyLine,
    s: FloatArray,
) -> HopMotion:
    """The keys, contacts and roll paths of a stroke split into hops, for the line
    sampled at ``s`` (see :class:`HopMotion`)."""
    arc = _ArcLength(curve, analysis.smoothing_px)
    body_px = max(line.projected_length, ZERO_LENGTH_PX)
    dwell = sum(c.dwell for c in analysis.cusps)
    moving = max(1.0 - dwell / (analysis.t_end - analysis.t_start), 0.05)
    b = window_scale(line, curve) * moving
    tip_from = lower_tip_is_from(line)
    s_tip = s if tip_from else 1.0 - s  # distance from the lower tip along the line
    tip_index = 0 if tip_from else len(s) - 1
    # the samples at the body's joints: its length is its bones' (a curled window of a
    # one-bone body is as long as its chord, not its arc)
    joints = joint_samples(line, s)

    contacts = _contacts(curve, analysis, arc)
    if len(contacts) + 1 != len(hops):
        raise ValueError("hops and cusps disagree")
    # Each hop runs from the contact before it to the contact after it (or an end): its
    # keys stand on the contacts' points and are timed at the contacts' edges.
    anchors = [0.0, *(c.u for c in contacts), 1.0]
    key_u = [0.0]
    for c in contacts:
        key_u += [c.u_in, c.u_out]
    key_u.append(1.0)

    keys: list[_Key] = []
    for h in range(len(hops)):
        u_from, u_to = anchors[h], anchors[h + 1]
        for forward, u_key in ((True, key_u[2 * h]), (False, key_u[2 * h + 1])):
            points = _window(arc, u_from, u_to, b, body_px, s_tip, forward=forward)
            tip = u_from if forward else u_to
            keys.append(_Key(float(curve.clip_time(u_key)), points, tip))
    flights = [key_u[2 * h + 1] - key_u[2 * h] for h in range(len(hops))]  # in u

    # every key at once (each line's polar form is its own)
    all_angles, all_lengths, all_origins = decompose_polar(np.stack([k.points for k in keys]))
    angles, lengths, origins = list(all_angles), list(all_lengths), list(all_origins)
    upright = -np.pi / 2 if tip_from else np.pi / 2  # canvas y is down

    rolls: dict[int, _RollPath] = {}
    holds: list[tuple[float, int]] = []  # (time, key): a roll's keys held through its loops
    for h, hop in enumerate(hops):
        i_up, i_down = 2 * h, 2 * h + 1
        if h > 0:  # the take-off after a contact: the short way from the landing before it
            angles[i_up] = _nearest_winding(angles[i_up], angles[i_up - 1])
        loops = _hop_loops(analysis, hop)
        if hop.behaviour == ROLL and loops:
            between = (key_u[i_up], key_u[i_down])  # the hop between its contacts
            # The way the loops turn (canvas y is down: a counter-clockwise loop turns the
            # angles negatively).
            turning = sum(loop.turn for loop in loops)
            spin = -float(np.sign(turning)) if turning else -1.0
            roll = _roll_path(curve, arc, loops, between, body_px, s_tip, joints,
                              angles[i_up], keys[i_up].time, keys[i_down].time,
                              spin)  # fmt: skip
            rolls[h] = roll
            holds.append((roll.t1w, i_up))  # the keys wait for the loops: no dip before
            holds.append((roll.t2w, i_down))
            # The landing after a roll: one revolution per loop from the take-off, never
            # turning back from where the path through them ends.
            angles[i_down] = _landing_winding(
                angles[i_down], angles[i_up], roll.angles[-1], spin, max(abs(turning), 1)
            )
        else:
            angles[i_down] = _through_up(angles[i_up], angles[i_down], upright)

    # Contacts: a squash key halfway, its winding between the landing's and the take-off's.
    key_times = [k.time for k in keys]
    stacked = [np.concatenate([angles[i], lengths[i], origins[i]]) for i in range(len(keys))]
    extra_times: list[float] = []
    extra_values: list[FloatArray] = []
    for k, contact in enumerate(contacts):
        landing, take_off = 2 * k + 1, 2 * k + 2
        middle = 0.5 * (angles[landing] + angles[take_off])
        squash = contact_squash(contact, flights[k], flights[k + 1])
        # the shape between the landing's and the take-off's, its length the body's rest
        # length squashed (however fast the pen came in and left)
        length = 0.5 * (lengths[landing] + lengths[take_off])
        origin = 0.5 * (origins[landing] + origins[take_off])
        shape = reconstruct_polar(middle[None], length[None], origin[None])
        length *= squash * body_px / max(float(bone_length(shape, joints)[0]), ZERO_LENGTH_PX)
        extra_times.append(0.5 * (key_times[landing] + key_times[take_off]))
        extra_values.append(np.concatenate([middle, length, origin]))
    for time, index in holds:
        extra_times.append(time)
        extra_values.append(stacked[index])
    all_times = np.array(key_times + extra_times)
    all_values = np.stack(stacked + extra_values)
    order = np.argsort(all_times, kind="stable")
    return HopMotion(
        curve=curve,
        analysis=analysis,
        s_tip=s_tip,
        tip_index=tip_index,
        hops=tuple(hops),
        keys=tuple(keys),
        contacts=tuple(contacts),
        keyed=_KeyInterpolant(all_times[order], all_values[order]),
        rolls=rolls,
    )


# contacts ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Contact:
    """A contact between two hops: the pen arrives at ``u_in`` and leaves at ``u_out``;
    ``sharpness`` is how far it reverses (0 a straight line, 1 straight back)."""

    u: float
    u_in: float
    u_out: float
    dwell_fraction: float  # of the drawing's duration
    sharpness: float
    point: FloatArray


def _contacts(curve: SpaceTimeCurve, analysis: StrokeAnalysis, arc: _ArcLength) -> list[_Contact]:
    """The contacts, each lasting at least :data:`MIN_CONTACT_FRACTION` of the shorter
    flight beside it (widened evenly round the cusp, never past a neighbour's middle)."""
    cusps = analysis.cusps
    duration = analysis.t_end - analysis.t_start
    raw = []
    for c in cusps:
        u_in = float(analysis.u_of_time(c.t_in))
        u_out = float(analysis.u_of_time(c.t_out))
        raw.append((min(u_in, c.u), max(u_out, c.u), c))
    out = []
    for k, (u_in, u_out, c) in enumerate(raw):
        before = u_in - (raw[k - 1][1] if k > 0 else 0.0)
        after = (raw[k + 1][0] if k + 1 < len(raw) else 1.0) - u_out
        least = MIN_CONTACT_FRACTION * max(min(before, after), 0.0)
        if u_out - u_in < least:
            grow = 0.5 * (least - (u_out - u_in))
            u_in, u_out = u_in - min(grow, 0.5 * before), u_out + min(grow, 0.5 * after)
        out.append(
            _Contact(
                u=float(c.u),
                u_in=u_in,
                u_out=u_out,
                dwell_fraction=c.dwell / duration,
                sharpness=_sharpness(arc, c.u, SHARPNESS_SCALES * analysis.scale_px),
                point=np.asarray(c.point, dtype=np.float64),
            )
        )
    return out


def _sharpness(arc: _ArcLength, u: float, reach_px: float) -> float:
    """How far the pen reverses at a cusp: ``(1 − cos turn) / 2`` between the directions it
    arrives and leaves in, read over ``reach_px`` of arc either side of it (a few of the
    analysis's chord scales: the cusp's own turn, not the hop's)."""
    a_cusp = float(arc.at_u(u))
    a, m, z = arc.points_at_arc(np.array([a_cusp - reach_px, a_cusp, a_cusp + reach_px]))
    d_in, d_out = m - a, z - m
    n_in, n_out = np.linalg.norm(d_in), np.linalg.norm(d_out)
    if n_in < TINY or n_out < TINY:
        return 1.0
    cos = float(d_in @ d_out) / (n_in * n_out)
    return float(np.clip((1.0 - cos) / 2.0, 0.0, 1.0))


def contact_squash(contact: _Contact, flight_before: float, flight_after: float) -> float:
    """The length factor at a contact's middle: ``1 − MAX_SQUASH × sharpness × dwell``,
    where ``dwell`` runs from ½ (no pause) to 1 (a pause of :data:`FULL_DWELL_FRACTION` of
    the flights beside it, or more). Flights and dwell are fractions of the drawing."""
    mean_flight = max(0.5 * (flight_before + flight_after), MIN_DURATION)
    dwell = contact.dwell_fraction / (mean_flight * FULL_DWELL_FRACTION)
    weight = 0.5 + 0.5 * min(max(dwell, 0.0), 1.0)
    return 1.0 - MAX_SQUASH * contact.sharpness * weight


# key windows ------------------------------------------------------------------------------


class _ArcLength:
    """Arc length along a curve, with the pen's jitter where it is slow left out: walking
    the samples, distance counts from the last counted sample once the pen is twice the
    jitter (the analysis's smoothing scale, relative to the stroke's size) away from it,
    so a pen resting in a contact adds no length while a pen moving slowly still does.
    Samples within that radius share its arc length, plus a vanishing slope (a billionth
    of the total per sample) that keeps the map from arc to ``u`` well defined."""

    def __init__(self, curve: SpaceTimeCurve, jitter_px: float) -> None:
        points = curve.points
        radius = 2.0 * jitter_px
        n = len(points)
        xs, ys = points[:, 0], points[:, 1]
        step = np.hypot(np.diff(xs), np.diff(ys)).tolist()
        arc = np.zeros(n)
        anchor, anchor_arc = 0, 0.0
        i = 1
        while i < n:
            if anchor == i - 1:  # the pen moving on: one step from the last counted sample
                if step[anchor] >= radius:
                    anchor, anchor_arc = i, anchor_arc + step[anchor]
                arc[i] = anchor_arc
                i += 1
                continue
            # the pen near the last counted sample: the samples until it leaves share its arc
            away, gap = _first_away(xs, ys, anchor, i, radius)
            arc[i:away] = anchor_arc
            if away < n:
                anchor, anchor_arc = away, anchor_arc + gap
                arc[away] = anchor_arc
            i = away + 1
        total = max(float(arc[-1]), ZERO_LENGTH_PX)
        self.u = curve.u
        self.arc = arc + ARC_SLOPE * total * np.arange(len(points)) / max(len(points) - 1, 1)
        self.curve = curve

    def at_u(self, u: FloatArray | float) -> FloatArray:
        return np.interp(np.asarray(u, dtype=np.float64), self.u, self.arc)

    def u_at(self, a: FloatArray | float) -> FloatArray:
        # arc is non-decreasing; np.interp on it picks the first u of a flat stretch
        return np.interp(np.asarray(a, dtype=np.float64), self.arc, self.u)

    def points_at_arc(self, a: FloatArray) -> FloatArray:
        return self.curve.at(self.u_at(a))


def _first_away(
    xs: FloatArray, ys: FloatArray, anchor: int, start: int, radius: float
) -> tuple[int, float]:
    """The first sample from ``start`` on at least ``radius`` from sample ``anchor``, and
    its distance (``len(xs)`` and 0 when none is), read a doubling block at a time."""
    n, block = len(xs), 16
    while start < n:
        stop = min(start + block, n)
        gap = np.hypot(xs[start:stop] - xs[anchor], ys[start:stop] - ys[anchor])
        away = np.flatnonzero(gap >= radius)
        if len(away):
            return start + int(away[0]), float(gap[away[0]])
        start, block = stop, 2 * block
    return n, 0.0


def _window(
    arc: _ArcLength,
    u_from: float,
    u_to: float,
    b: float,
    body_px: float,
    s_tip: FloatArray,
    *,
    forward: bool,
) -> FloatArray:
    """A key line ``(S, 2)`` of the hop from contact ``u_from`` to contact ``u_to``: the
    curve forwards from the first (a take-off) or back from the second (a landing) over
    ``b`` of the drawing time, or the body's projected length if that is longer, never past
    the hop; sampled at constant arc length, the lower tip on the contact."""
    u_contact = u_from if forward else u_to
    u_far = min(u_from + b, u_to) if forward else max(u_to - b, u_from)
    a_from, a_to = float(arc.at_u(u_from)), float(arc.at_u(u_to))
    a_contact = float(arc.at_u(u_contact))
    span = abs(float(arc.at_u(u_far)) - a_contact)
    span = min(max(span, body_px), a_to - a_from)
    if span <= ZERO_LENGTH_PX:  # a hop with no length: the body stands on the contact
        u = u_from + (u_to - u_from) * s_tip if forward else u_to - (u_to - u_from) * s_tip
        return arc.curve.at(u)
    along = a_contact + (span if forward else -span) * s_tip
    return arc.points_at_arc(along)


# polar interpolation and windings --------------------------------------------------------


class _KeyInterpolant:
    """eq 5.3 with monotone cubic Hermite tangents (PCHIP): between two keys each value
    moves one way only, so no overshoot. Keys at equal times are nudged apart. Built once,
    evaluated at any times (clamped to the keys' span)."""

    def __init__(self, key_times: FloatArray, values: FloatArray) -> None:
        t = np.array(key_times, dtype=np.float64)
        for i in range(1, len(t)):
            if t[i] <= t[i - 1]:
                t[i] = t[i - 1] + KEY_TIME_NUDGE
        self.t, self.values = t, values
        self.pchip = None
        if len(t) > 1:
            from scipy.interpolate import PchipInterpolator  # 90 ms to import: bounces only

            self.pchip = PchipInterpolator(t, values, axis=0)

    def __call__(self, times: FloatArray) -> FloatArray:
        query = np.clip(np.asarray(times, dtype=np.float64), self.t[0], self.t[-1])
        if self.pchip is None:
            return np.broadcast_to(self.values[0], (len(query), self.values.shape[1])).copy()
        return np.asarray(self.pchip(query))


def _nearest_winding(
    angles: FloatArray, reference: FloatArray | None, *, mean: float | None = None
) -> FloatArray:
    """``angles`` shifted by whole turns so their mean is nearest ``reference``'s mean (or
    the given ``mean``)."""
    goal = float(np.mean(reference)) if reference is not None else float(mean or 0.0)
    turns = np.round((float(np.mean(angles)) - goal) / (2 * np.pi))
    return angles - 2 * np.pi * turns


def _through_up(before: FloatArray, after: FloatArray, upright: float) -> FloatArray:
    """The landing key's winding after a take-off: of the windings within a turn of the
    shortest, the one whose halfway heading is nearest upright — a hopping body turns
    through "up", away from the ground — unless that costs a much longer sweep."""
    base = _nearest_winding(after, before)
    start = float(np.mean(before))
    best, best_cost = base, np.inf
    for k in (-1, 0, 1):
        candidate = base + 2 * np.pi * k
        end = float(np.mean(candidate))
        mid = 0.5 * (start + end)
        off_up = abs((mid - upright + np.pi) % (2 * np.pi) - np.pi)
        cost = abs(end - start) + off_up
        if cost < best_cost - 1e-9:
            best, best_cost = candidate, cost
    return best


# rolls ------------------------------------------------------------------------------------


#: Before and through its loops a rolling body leans back at most this far (anticipation).
MAX_LEAN_BACK_RAD = np.radians(60.0)
#: After a roll a landing may sit this far back against the roll's turn from where the path
#: through the loops ends (a settle, not an unwinding).
SETTLE_BACK_RAD = np.pi / 3


def _landing_winding(
    landing: FloatArray, take_off: FloatArray, path_end: FloatArray, spin: float, loops: int
) -> FloatArray:
    """The landing key after a roll, shifted by whole turns: of the windings that do not
    turn back from where the path through the loops ends by more than
    :data:`SETTLE_BACK_RAD` (no unwinding), the one whose turn from the take-off is nearest
    one revolution per loop in the direction ``spin`` (+1 or −1)."""
    start, end = float(np.mean(take_off)), float(np.mean(path_end))
    base = float(np.mean(landing))
    best, best_cost = 0, np.inf
    for k in range(-loops - 2, loops + 3):
        mean = base + 2 * np.pi * k
        back = -(mean - end) * spin  # > 0: turning back against the roll
        if back > SETTLE_BACK_RAD:
            continue
        cost = abs((mean - start) * spin - 2 * np.pi * loops)
        if cost < best_cost:
            best, best_cost = k, cost
    if not np.isfinite(best_cost):  # nothing settles: the least way on past the path's end
        gap = (base - end) * spin
        best = int(-spin * np.floor((gap + SETTLE_BACK_RAD) / (2 * np.pi)))
    return landing + 2 * np.pi * best


def _hop_loops(analysis: StrokeAnalysis, hop: Hop) -> list[Loop]:
    """The loops inside a hop, in drawing order (every one of them rolls)."""
    inside = [lp for lp in analysis.loops if hop.u_start <= lp.u1 and lp.u2 <= hop.u_end]
    if hop.loop is not None and hop.loop not in inside:
        inside.append(hop.loop)
    return sorted(inside, key=lambda lp: lp.u1)


def _roll_path(
    curve: SpaceTimeCurve,
    arc: _ArcLength,
    loops: list[Loop],
    between: tuple[float, float],
    body_px: float,
    s_tip: FloatArray,
    joints: NDArray[np.intp],
    start_angles: FloatArray,
    t_up: float,
    t_down: float,
    spin: float,
) -> _RollPath:
    """The path-following line through a hop's loops from take-off ``t_up`` to landing
    ``t_down`` (clip seconds): its segment angles and lengths on a dense time grid — its
    winding continuous in time from ``start_angles`` (the take-off key), scaled to the
    body's length — and when the body turns through the loops (see :func:`_spread_roll`).

    The window is centred on the pen and spans the body's length, but at most
    :data:`LOOP_WINDOW_FRACTION` of the loop the pen is in, so it always travels round a
    loop and turns the body once with it."""
    grid_t = np.linspace(t_up, t_down, ROLL_GRID)
    t1 = float(curve.clip_time(loops[0].u1))
    t2 = float(curve.clip_time(loops[-1].u2))
    t1w, t2w = _spread_roll(t_up, t1, t2, t_down, len(loops))
    # The pen's time for each time of the roll: the loops' stretch of the drawing played
    # over [t1w, t2w] (monotone and C1), the rest of the hop squeezed round it.
    u_pen = curve.u_at(_time_warp([t_up, t1w, t2w, t_down], [t_up, t1, t2, t_down], grid_t))
    a_pen = arc.at_u(u_pen)
    # The window stays off the contacts' cusps, where the pen turns back on itself.
    a_lo, a_hi = float(arc.at_u(between[0])), float(arc.at_u(between[1]))
    # The window's length as the pen goes: the body's, narrowing to a fraction of each
    # loop inside it, over a body's length of arc before and after (continuously: a jump
    # in the window's length would jump its shape).
    span = np.full(ROLL_GRID, body_px)
    for loop in loops:
        a1, a2 = float(arc.at_u(loop.u1)), float(arc.at_u(loop.u2))
        narrow = min(body_px, LOOP_WINDOW_FRACTION * (a2 - a1))
        profile = np.interp(
            a_pen, [a1 - body_px, a1, a2, a2 + body_px], [body_px, narrow, narrow, body_px]
        )
        span = np.minimum(span, profile)
    span = np.maximum(span, ZERO_LENGTH_PX)
    # The window runs with the pen: from behind it at the hop's start to ahead at its end,
    # as the path window of eq 5.5 does.
    tau = (grid_t - t_up) / max(t_down - t_up, MIN_DURATION)
    start = np.clip(a_pen - span * (1.0 - tau), a_lo, np.maximum(a_hi - span, a_lo))
    along = start[:, None] + span[:, None] * s_tip[None, :]
    window = arc.points_at_arc(along)
    angles, lengths, _ = decompose_polar(window)
    # Each row is continuous along the line; rows are made continuous in time by whole
    # turns of their mean (unwrapping each segment on its own would let a segment that
    # sweeps fast past a sharp bend slip a turn from its neighbours).
    means = angles.mean(axis=1)
    slips = np.round(np.diff(means) / (2 * np.pi))
    angles -= 2 * np.pi * np.concatenate([[0.0], np.cumsum(slips)])[:, None]
    angles -= 2 * np.pi * np.round(np.mean(angles[0] - start_angles) / (2 * np.pi))
    angles += _held_back(angles.mean(axis=1), spin)[:, None]
    scale = body_px / np.maximum(bone_length(window, joints)[:, None], ZERO_LENGTH_PX)
    lengths = lengths * scale
    return _RollPath(grid_t, angles, lengths, t_up, t_down, t1w, t2w)


@dataclass(frozen=True)
class _RollPath:
    """A roll's path-following line through its loops: segment ``angles`` and ``lengths``
    ``(G, S − 1)`` at the times ``grid_t (G,)`` from take-off ``t_up`` to landing
    ``t_down``; the body turns through the loops over ``[t1w, t2w]``."""

    grid_t: FloatArray
    angles: FloatArray
    lengths: FloatArray
    t_up: float
    t_down: float
    t1w: float
    t2w: float

    def at(self, times: FloatArray) -> tuple[NDArray[np.bool_], FloatArray, FloatArray, FloatArray]:
        """At the output times of the hop, which times ``sel``: the keys' blending weight
        there (eq 5.8) and the line's segment angles and lengths."""
        sel = (times >= self.t_up) & (times <= self.t_down)
        t_sel = times[sel]
        grid_t, angles, lengths = self.grid_t, self.angles, self.lengths
        if not len(t_sel):  # a hop between two frames (a scribble has thousands)
            none = np.zeros((0, angles.shape[1]))
            return sel, np.zeros(0), none, none.copy()
        theta = np.stack(
            [np.interp(t_sel, grid_t, angles[:, i]) for i in range(angles.shape[1])], 1
        )
        length = np.stack(
            [np.interp(t_sel, grid_t, lengths[:, i]) for i in range(lengths.shape[1])], 1
        )
        weight = _roll_key_weight(t_sel, self.t_up, self.t1w, self.t2w, self.t_down)
        return sel, weight, theta, length


def _time_warp(knots: list[float], values: list[float], at: FloatArray) -> FloatArray:
    """The monotone, C1 warp (PCHIP, scipy) through ``knots → values`` at ``at``; knots that
    coincide (a loop drawn in no time, a hop of one instant) are merged, and with fewer than
    two left the warp is the constant ``values[0]``."""
    xs, ys = [knots[0]], [values[0]]
    for x, y in zip(knots[1:], values[1:], strict=True):
        if x > xs[-1]:
            xs.append(x)
            ys.append(max(y, ys[-1]))
    if len(xs) < 2:
        return np.full_like(at, ys[0])
    from scipy.interpolate import PchipInterpolator

    return np.asarray(PchipInterpolator(xs, ys)(at), dtype=np.float64)


def _held_back(heading: FloatArray, spin: float) -> FloatArray:
    """What to add to a roll path's heading ``(G,)`` so that it never falls more than
    :data:`MAX_LEAN_BACK_RAD` behind the furthest it has turned the roll's way (``spin``):
    a curve that bends back before its loop leans the body back in anticipation, not
    round the wrong way. The correction is smoothed along the grid so no kink shows."""
    q = spin * (heading - heading[0])
    floor = np.maximum.accumulate(q) - MAX_LEAN_BACK_RAD
    lift = np.maximum(floor - q, 0.0)
    if not np.any(lift > 0):
        return np.zeros_like(heading)
    width = max(len(q) // 40, 1)  # a fortieth of the hop either way
    kernel = np.exp(-0.5 * (np.arange(-3 * width, 3 * width + 1) / width) ** 2)
    padded = np.pad(lift, 3 * width, mode="edge")
    smooth = np.convolve(padded, kernel / kernel.sum(), mode="valid")
    return spin * np.maximum(smooth, lift)


def _spread_roll(
    t_up: float, t1: float, t2: float, t_down: float, n_loops: int
) -> tuple[float, float]:
    """When the body turns through the loops: their drawing times ``[t1, t2]``, widened
    round their middle to at least :data:`ROLL_SPREAD` of the hop plus
    :data:`ROLL_SPREAD_PER_LOOP` per loop, within it."""
    hop = t_down - t_up
    least = hop * min(1.0 - 2 * ROLL_EDGE, ROLL_SPREAD + ROLL_SPREAD_PER_LOOP * n_loops)
    if t2 - t1 >= least:
        return t1, t2
    middle = 0.5 * (t1 + t2)
    lo = min(max(middle - 0.5 * least, t_up + ROLL_EDGE * hop), t_down - ROLL_EDGE * hop - least)
    return lo, lo + least


def _roll_key_weight(
    times: FloatArray, t_up: float, t1: float, t2: float, t_down: float
) -> FloatArray:
    """The keys' weight in a roll (eq 5.8): 1 at take-off, easing (Hermite ``h01``) to 0 as
    the first loop begins, 0 through the loops, easing back to 1 at landing."""

    def h01(x: FloatArray) -> FloatArray:
        return hermite_basis(np.clip(x, 0.0, 1.0))[2]

    w = np.zeros_like(times)
    before = times < t1
    after = times > t2
    w[before] = 1.0 - h01((times[before] - t_up) / max(t1 - t_up, MIN_DURATION))
    w[after] = h01((times[after] - t2) / max(t_down - t2, MIN_DURATION))
    return w


# trajectory -------------------------------------------------------------------------------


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
    duration = t2 - t1
    if not duration > APEX_TIME_MARGIN * max(abs(t1), abs(t2), 1.0):
        # A hop drawn in no time: no parabola through three instants; the straight move.
        if duration > 0:
            part = np.interp(times, [t1, t2], [0.0, 1.0])
        else:
            part = (times >= t2).astype(np.float64)
        return part[:, None] * travel + p1
    ts = np.array([t1, t_air, t2])
    margin = APEX_TIME_MARGIN * duration
    if not (t1 + margin < t_air < t2 - margin):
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
