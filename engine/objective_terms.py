"""The terms of the optimiser's objective (eqs 3.2, 4.3–4.6), as least-squares residuals.

Line of action (eq 3.2, ``E_loa`` of eq 4.3). On a matched segment of a body line, from
joint ``a`` at line parameter ``s_a`` to joint ``b`` at ``s_b``, the body line is the
straight bone between the projected joints, ``x(s) = (1 − τ) P_a + τ P_b`` with
``τ = (s − s_a) / (s_b − s_a)``, and the line of action ``x_loa(s)`` is the dynamic line,
piecewise linear between its samples. Both integrals of eq 3.2 over the segment are taken
exactly, not sampled:

- position: ``∫ |x(s) − x_loa(s)|² ds = |Δs| (|L^T [A; B] − L^{-1} m|² + c)``, with
  ``[A; B]`` the two end points, ``G = L L^T = [[1/3, 1/6], [1/6, 1/3]]`` the Gram matrix of
  the two hat functions, ``m = (∫(1−τ) x_loa dτ, ∫τ x_loa dτ)`` and ``c ≥ 0`` what no bone
  can fit (the stroke's own bend inside the segment): two residuals per coordinate and a
  constant;
- tangent: the bone's tangent ``∂Px/∂s = (P_b − P_a) / Δs`` is constant along it, so
  ``∫ |∂Px/∂s − ∂x_loa/∂s|² ds = |Δs| |∂Px/∂s − c/Δs|² + const`` with ``c`` the line's
  chord ``x_loa(s_b) − x_loa(s_a)``: the rigid bone's best tangent is the chord's. The
  thesis normalises the tangents so long bones do not weigh more (§3.3); they are normalised
  after this integral, ``|Δs| |d̂ − ĉ|²`` (``d̂``, ``ĉ`` the unit bone and chord): two
  residuals. Normalising before integrating, ``∫ |d̂ − t̂_loa(s)|² ds``, would weigh every
  wiggle of the pen inside a bone as much as its run (a 1 px hook where the pen came down
  turns the humanoid fixture's head 0.8° off its chord), and the exact matcher's chords would
  no longer be the optimum of the shape term.

Positions are in units of the line's projected rest length, so lines and canvases of any
size weigh alike. Past an offset (the hips' thigh segment, Fig 3-5) and on secondary lines
the line of action dictates shape, not position (DESIGN.md "Several lines"): positions
there are measured from the *anchor*, the joint where the run of matched segments starts,
against the stroke's point at the anchor's parameter. Only the primary line's run from its
root is absolute (its root touches its stroke).

Time enters as ``∫ dt`` (trapezoid weights over the output times), and smoothness (eq 4.4)
as ``∫ |ω|² dt``: each frame step's rotation ``log(q_i^{-1} q_{i+1})`` and root step divided
by the step's duration, the frame-rate-free form of the thesis' consecutive differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .tolerances import TINY

FloatArray = NDArray[np.float64]

SQRT3 = float(np.sqrt(3.0))


@dataclass(frozen=True)
class SegmentIntegrals:
    """A matched segment's part of eq 3.2, precomputed from the stroke for every frame.

    Attributes
    ----------
    joint, child : int
        The bone's joints ``a`` (nearer the line's root) and ``b``.
    anchor : int or None
        The joint positions are measured from (None: absolute canvas positions).
    length : (T,) float
        ``|s_b − s_a|``: the segment's share of the line (its weight in the integral); 0
        where the line's chord over it has no length.
    targets : (T, 2, 2) float
        ``L^{-1} m`` in units of the line's length: rows for the two residuals, columns x, y,
        measured from ``origin``.
    origin : (T, 2) float, pixels
        What positions are measured from when ``anchor`` is None (the stroke's centroid).
    anchor_target : (T, 2) float, pixels
        The stroke at the anchor's parameter (positions are then measured from it on the
        stroke and from the anchor joint on the body).
    chord : (T, 2) float
        ``ĉ``: the unit chord of the line of action from ``s_a`` to ``s_b``.
    position_rest : (T,) float
        The position constant ``c`` (units of the line's length, squared).
    scale : float
        One over the line's projected rest length, pixels.
    """

    line: int
    joint: int
    child: int
    anchor: int | None
    length: FloatArray
    targets: FloatArray
    origin: FloatArray
    anchor_target: FloatArray
    chord: FloatArray
    position_rest: FloatArray
    scale: float


@dataclass(frozen=True)
class StrokeMoments:
    """Running integrals of a dynamic line ``x(s, t)`` over ``s``, piecewise linear between
    its samples, so any segment's moments are differences of two look-ups.

    ``x`` is measured from ``origin (T, 2)`` (each frame's centroid, which keeps the squared
    integrals small). At sample ``k``: ``c0 = ∫_0^s x``, ``c1 = ∫_0^s s' x``, ``cq = ∫_0^s |x|²``,
    ``(T, S, ·)``.
    """

    s: FloatArray
    points: FloatArray
    slope: FloatArray
    origin: FloatArray
    c0: FloatArray
    c1: FloatArray
    cq: FloatArray

    def at(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The three running integrals at parameters ``s (T,)`` (one per frame)."""
        query = np.clip(np.asarray(s, dtype=np.float64), self.s[0], self.s[-1])
        k = np.clip(np.searchsorted(self.s, query, side="right") - 1, 0, len(self.s) - 2)
        frames = np.arange(len(query))
        h = (query - self.s[k])[:, None]
        x = self.points[frames, k]
        m = self.slope[frames, k]
        sk = self.s[k][:, None]
        c0 = self.c0[frames, k] + h * x + 0.5 * h * h * m
        c1 = self.c1[frames, k] + sk * h * x + 0.5 * h * h * (sk * m + x) + h**3 * m / 3.0
        cq = (
            self.cq[frames, k]
            + h[:, 0] * np.sum(x * x, axis=-1)
            + h[:, 0] ** 2 * np.sum(x * m, axis=-1)
            + h[:, 0] ** 3 * np.sum(m * m, axis=-1) / 3.0
        )
        return c0, c1, cq

    def point(self, s: FloatArray) -> FloatArray:
        """The line ``(T, 2)`` at parameters ``s (T,)``, pixels (not measured from origin)."""
        query = np.clip(np.asarray(s, dtype=np.float64), self.s[0], self.s[-1])
        k = np.clip(np.searchsorted(self.s, query, side="right") - 1, 0, len(self.s) - 2)
        frames = np.arange(len(query))
        h = (query - self.s[k])[:, None]
        out: FloatArray = self.points[frames, k] + h * self.slope[frames, k] + self.origin
        return out


def stroke_moments(s: FloatArray, points: FloatArray) -> StrokeMoments:
    """The running integrals of a dynamic line sampled at ``s (S,)`` as ``points (T, S, 2)``."""
    s = np.asarray(s, dtype=np.float64)
    origin = points.mean(axis=1)
    x = points - origin[:, None]
    h = np.diff(s)  # (S-1,)
    dx = np.diff(x, axis=1)
    safe = np.where(h > 0, h, 1.0)
    slope = np.where(h[None, :, None] > 0, dx / safe[None, :, None], 0.0)
    xk, m, sk = x[:, :-1], slope, s[:-1][None, :, None]
    hh = h[None, :, None]
    piece0 = hh * xk + 0.5 * hh * hh * m
    piece1 = sk * hh * xk + 0.5 * hh * hh * (sk * m + xk) + hh**3 * m / 3.0
    pieceq = (
        h * np.sum(xk * xk, axis=-1)
        + h**2 * np.sum(xk * m, axis=-1)
        + h**3 * np.sum(m * m, axis=-1) / 3.0
    )

    def running(piece: FloatArray) -> FloatArray:
        zero = np.zeros((piece.shape[0], 1, *piece.shape[2:]))
        return np.concatenate([zero, np.cumsum(piece, axis=1)], axis=1)

    return StrokeMoments(
        s=s,
        points=x,
        slope=slope,
        origin=origin,
        c0=running(piece0),
        c1=running(piece1),
        cq=running(pieceq),
    )


def segment_integrals(
    moments: StrokeMoments,
    *,
    line: int,
    joint: int,
    child: int,
    s_joint: FloatArray,
    s_child: FloatArray,
    anchor: int | None,
    s_anchor: FloatArray | None,
    scale: float,
) -> SegmentIntegrals:
    """Precompute one matched segment's eq 3.2 integrals over ``[s_joint, s_child]`` (each
    ``(T,)``: the mapping may change per frame), positions measured from the stroke at
    ``s_anchor`` when ``anchor`` is given."""
    a = np.asarray(s_joint, dtype=np.float64)
    b = np.asarray(s_child, dtype=np.float64)
    delta = b - a
    length = np.abs(delta)
    safe = np.where(length > 0, delta, 1.0)
    c0a, c1a, cqa = moments.at(a)
    c0b, c1b, cqb = moments.at(b)
    i0 = c0b - c0a  # signed ∫_a^b x ds
    i1 = c1b - c1a  # signed ∫_a^b s x ds
    iq = cqb - cqa
    # τ-moments: ∫ x dτ = I0/Δs, ∫ τ x dτ = (I1 − s_a I0)/Δs², ∫ |x|² dτ = IQ/Δs
    mean = i0 / safe[:, None]
    m1 = (i1 - a[:, None] * i0) / (safe * safe)[:, None]
    m0 = mean - m1
    q = iq / safe
    if anchor is not None:
        assert s_anchor is not None
        shift = moments.point(s_anchor) - moments.origin  # the anchor's point, from origin
        anchor_target = shift + moments.origin
        m0 = m0 - 0.5 * shift
        m1 = m1 - 0.5 * shift
        q = q - 2.0 * np.sum(shift * mean, axis=-1) + np.sum(shift * shift, axis=-1)
    else:
        anchor_target = moments.origin.copy()
    u1 = SQRT3 * m0
    u2 = 2.0 * m1 - m0
    position_rest = np.maximum(q - np.sum(u1 * u1 + u2 * u2, axis=-1), 0.0) * scale * scale
    chord = moments.point(b) - moments.point(a)
    chord_length = np.linalg.norm(chord, axis=-1)
    unit_chord = chord / np.where(chord_length > 0, chord_length, 1.0)[:, None]
    # a segment mapped onto one point of the line weighs nothing; a chord of no length has
    # no direction to follow (its unit is zero, and so is its weight)
    length = np.where(chord_length > 0, length, 0.0)
    position_rest = np.where(length > 0, position_rest, 0.0)
    return SegmentIntegrals(
        line=line,
        joint=joint,
        child=child,
        anchor=anchor,
        length=length,
        targets=np.stack([u1, u2], axis=1) * scale,
        origin=moments.origin,
        anchor_target=anchor_target,
        chord=unit_chord,
        position_rest=position_rest,
        scale=scale,
    )


def position_residuals(
    term: SegmentIntegrals, p_joint: FloatArray, p_child: FloatArray, p_anchor: FloatArray | None
) -> FloatArray:
    """The position residuals ``(T, 4)`` of a segment before weighting: ``L^T [A; B] −
    L^{-1} m`` for x then y, from projected joints ``(T, 2)`` pixels (``p_anchor`` the
    anchor's projection when the segment has one)."""
    ref = term.origin if p_anchor is None else p_anchor
    a = (p_joint - ref) * term.scale
    b = (p_child - ref) * term.scale
    r1 = a / SQRT3 + b / (2.0 * SQRT3) - term.targets[:, 0]
    r2 = 0.5 * b - term.targets[:, 1]
    return np.concatenate([r1, r2], axis=1)


def tangent_residuals(
    term: SegmentIntegrals, p_joint: FloatArray, p_child: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The tangent residuals ``(T, 2)`` ``d̂ − ĉ`` before weighting, with ``d̂``'s
    derivative: ``(I − d̂ d̂^T) / |d|`` ``(T, 2, 2)``, and ``|d|`` ``(T,)`` pixels."""
    d = p_child - p_joint
    norm = np.linalg.norm(d, axis=-1)
    safe = np.maximum(norm, TINY)
    unit = d / safe[:, None]
    jac = (np.eye(2)[None] - unit[:, :, None] * unit[:, None, :]) / safe[:, None, None]
    return unit - term.chord, jac, norm


def trapezoid_weights(times: FloatArray) -> FloatArray:
    """Each frame's share ``(T,)`` of ``∫ dt`` (the trapezoid rule on the output times)."""
    t = np.asarray(times, dtype=np.float64)
    if len(t) < 2:
        return np.ones(len(t))
    steps = np.diff(t)
    weights = np.zeros(len(t))
    weights[:-1] += 0.5 * steps
    weights[1:] += 0.5 * steps
    return weights


def smoothness_energy(
    rotations: FloatArray,
    root_positions: FloatArray,
    times: FloatArray,
    joints: list[int],
    *,
    rotation_weight: float,
    root_weight: float,
    height: float,
) -> float:
    """Eq 4.4 integrated over the clip: ``∫ Σ_j |log(q_j^{-1}(t_i) q_j(t_{i+1}))|² / Δt² +
    |ẋ_root|² dt`` as ``Σ_i (…)/Δt_i``, rotations weighted by ``rotation_weight`` and the
    root (in character heights) by ``root_weight``.

    Parameters
    ----------
    rotations : (T, J, 4) local rotations, xyzw
    root_positions : (T, 3) the root's world positions, metres
    times : (T,) seconds
    joints : the joints of Ω (the constrained bones)
    """
    steps = np.diff(np.asarray(times, dtype=np.float64))
    if not len(steps):
        return 0.0
    total = 0.0
    for j in joints:
        q = Rotation.from_quat(rotations[:, j])
        turn = (q[:-1].inv() * q[1:]).magnitude()
        total += rotation_weight * float(np.sum(turn * turn / steps))
    move = np.diff(root_positions, axis=0) / height
    total += root_weight * float(np.sum(np.sum(move * move, axis=-1) / steps))
    return total
