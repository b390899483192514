"""The residual blocks of the optimiser's objective (eqs 3.2, 4.3–4.6) and their rows of
the sparse Jacobian, evaluated on a posed skeleton (:mod:`~sketchanim.engine.optimize` runs
the solve; :mod:`~sketchanim.engine.objective_terms` holds the terms' mathematics).

An *unknown* is a Hermite-reduced trajectory (:mod:`~sketchanim.engine.hermite_reduction`);
a residual at frame ``t`` depends on it through the four spline weights at ``t``, so each
derivative with respect to the unknown's value at ``t`` (a turn or a translation of the
joints below it, :class:`~sketchanim.engine.solver_kinematics.Motion`) is spread over those
four coefficients (:meth:`Assembly.derivative`). Every block is weighted so its sum of
squares is its term's share of the objective: ``∫ … dt`` by the trapezoid rule over the
output times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix

from .contact_pins import Pin
from .hermite_reduction import HermiteBasis
from .objective_terms import SQRT3, SegmentIntegrals, position_residuals, tangent_residuals
from .options import OptimizeOptions
from .solver_kinematics import (
    Chain,
    Motion,
    Posed,
    inverse_jacobians,
    log_rotations,
    projection_jacobian,
    right_jacobian,
)
from .view import View

FloatArray = NDArray[np.float64]

#: The terms, in the order they are reported.
TERMS = ("position", "tangent", "smoothness", "twist", "contact", "planar")


@dataclass(frozen=True)
class Unknown:
    """A Hermite-reduced trajectory of ``size`` components: a joint's (``joint`` ≥ 0) or the
    root's (``joint`` −1), its coefficients at ``offset`` in the parameter vector."""

    joint: int
    basis: HermiteBasis
    size: int
    offset: int

    @property
    def n_columns(self) -> int:
        return self.basis.n_coefficients * self.size

    def values(self, x: FloatArray) -> FloatArray:
        block = x[self.offset : self.offset + self.n_columns]
        return self.basis.evaluate(block.reshape(-1, self.size))


def layout_unknowns(
    joints: Sequence[int], bases: dict[int, HermiteBasis], size: int, root: HermiteBasis
) -> tuple[list[Unknown], Unknown]:
    unknowns = []
    offset = 0
    for j in joints:
        unknowns.append(Unknown(j, bases[j], size, offset))
        offset += unknowns[-1].n_columns
    return unknowns, Unknown(-1, root, 2, offset)


class Assembly:
    """Residual blocks and the triplets of their sparse Jacobian."""

    def __init__(self, jacobian: bool):
        self.jacobian = jacobian
        self.blocks: list[FloatArray] = []
        self.terms: dict[str, float] = dict.fromkeys(TERMS, 0.0)
        self.n_rows = 0
        self.rows: list[NDArray[np.intp]] = []
        self.cols: list[NDArray[np.intp]] = []
        self.vals: list[FloatArray] = []

    def block(self, term: str, values: FloatArray, rest: float = 0.0) -> int:
        """Add residuals ``(n, R)`` of ``term`` (plus a constant cost ``rest``); their first
        row."""
        offset = self.n_rows
        self.blocks.append(values.ravel())
        self.n_rows += values.size
        self.terms[term] += float(np.sum(values * values)) + rest
        return offset

    def derivative(
        self,
        offset: int,
        width: int,
        row_frames: NDArray[np.intp],
        frames: NDArray[np.intp],
        deriv: FloatArray,
        unknown: Unknown,
        component: int,
    ) -> None:
        """``∂ r / ∂ (unknown's component at frames)``: ``deriv (n, R)`` for the block's rows
        ``row_frames`` (its row groups), spread over the spline's coefficients."""
        basis = unknown.basis
        rows = offset + row_frames[:, None, None] * width + np.arange(width)[None, :, None]
        cols = unknown.offset + basis.columns[frames][:, None, :] * unknown.size + component
        vals = deriv[:, :, None] * basis.weights[frames][:, None, :]
        shape = vals.shape
        self.rows.append(np.broadcast_to(rows, shape).ravel())
        self.cols.append(np.broadcast_to(cols, shape).ravel())
        self.vals.append(vals.ravel())

    def residuals(self) -> FloatArray:
        return np.concatenate(self.blocks) if self.blocks else np.zeros(0)

    def matrix(self, n_columns: int) -> csr_matrix:
        if not self.rows:
            return csr_matrix((self.n_rows, n_columns))
        return csr_matrix(
            (np.concatenate(self.vals), (np.concatenate(self.rows), np.concatenate(self.cols))),
            shape=(self.n_rows, n_columns),
        )


@dataclass(frozen=True)
class PointTerm:
    """A primary line's root on its stroke, where no matched segment starts at the root."""

    joint: int
    target: FloatArray  # (T, 2) pixels
    scale: float
    frames: FloatArray | None = None  # (T,) a factor on each frame's weight; None: 1


@dataclass
class Objective:
    """What the terms read, fixed over a solve (the segments and points change only when a
    line is re-mapped between rounds).

    Attributes
    ----------
    chain : Chain
    segments : list of (SegmentIntegrals, View)
        Every matched segment's eq 3.2 integrals, with the view its line is drawn in.
    points : list of (PointTerm, View)
    times : (T,) seconds
    weights : (T,) each frame's share of ``∫ dt``
    steps : (T − 1,) the frame steps, seconds
    options : OptimizeOptions
    height : float
        The character's height, metres (root and contact positions are in heights).
    axes : dict joint -> (3,)
        Each planar unknown's axis: its line's action-plane normal.
    loose : dict joint -> ((T,), (T,))
        A track's joints outside ``Ω(t)`` (§4.3): each one's turn in the exact track
        solution, and 1 in the frames where no line's shape term holds its bone (0 where
        one does); the planar step pulls them there (:func:`loose_pull`).
    """

    chain: Chain
    segments: list[tuple[SegmentIntegrals, View]]
    points: list[tuple[PointTerm, View]]
    times: FloatArray
    weights: FloatArray
    steps: FloatArray
    options: OptimizeOptions
    height: float
    axes: dict[int, FloatArray]
    loose: dict[int, tuple[FloatArray, FloatArray]] = field(default_factory=dict)


def planar_motions(
    objective: Objective, unknowns: Sequence[Unknown], root: Unknown
) -> list[tuple[Motion, Unknown, int]]:
    n_frames = len(objective.times)
    out = [
        (Motion(u.joint, np.broadcast_to(objective.axes[u.joint], (n_frames, 3))), u, 0)
        for u in unknowns
    ]
    for d in range(2):
        out.append((Motion(-1, np.broadcast_to(objective.chain.plane[d], (n_frames, 3))), root, d))
    return out


def local_motions(
    objective: Objective, unknowns: Sequence[Unknown], root: Unknown, posed: Posed, x: FloatArray
) -> list[tuple[Motion, Unknown, int]]:
    n_frames = len(objective.times)
    out = []
    for u in unknowns:
        axes = posed.frames[:, u.joint] @ right_jacobian(u.values(x))  # (T, 3, 3)
        for i in range(3):
            out.append((Motion(u.joint, axes[:, :, i]), u, i))
    for d in range(2):
        out.append((Motion(-1, np.broadcast_to(objective.chain.plane[d], (n_frames, 3))), root, d))
    return out


class _Derivatives:
    """Per-evaluation caches of how each motion moves each point, in the world and on a
    view's canvas."""

    def __init__(self, chain: Chain, posed: Posed):
        self.chain = chain
        self.posed = posed
        self._world: dict[tuple[int, int], FloatArray] = {}
        self._pixel: dict[tuple[int, int, int], FloatArray] = {}
        self._jp: dict[tuple[int, int], FloatArray] = {}

    def world(self, index: int, motion: Motion, joint: int) -> FloatArray:
        key = (index, joint)
        got = self._world.get(key)
        if got is None:
            if motion.pivot < 0:
                got = motion.axis
            else:
                arm = self.posed.positions[:, joint] - self.posed.positions[:, motion.pivot]
                got = np.cross(motion.axis, arm)
            self._world[key] = got
        return got

    def pixel(self, index: int, motion: Motion, joint: int, view: View) -> FloatArray:
        key = (index, joint, id(view))
        got = self._pixel.get(key)
        if got is None:
            jp = self.projection(joint, view)
            got = np.einsum("tij,tj->ti", jp, self.world(index, motion, joint))
            self._pixel[key] = got
        return got

    def projection(self, joint: int, view: View) -> FloatArray:
        key = (joint, id(view))
        got = self._jp.get(key)
        if got is None:
            got = projection_jacobian(view, self.posed.positions[:, joint])
            self._jp[key] = got
        return got


def line_terms(
    objective: Objective,
    assembly: Assembly,
    posed: Posed,
    motions: Sequence[tuple[Motion, Unknown, int]],
) -> None:
    """Eq 3.2 (``E_loa``) on every matched segment, and the primary root's point term."""
    chain = objective.chain
    options = objective.options
    n_frames = len(objective.times)
    frames = np.arange(n_frames)
    derivs = _Derivatives(chain, posed)
    projected: dict[tuple[int, int], FloatArray] = {}

    def pixels(joint: int, view: View) -> FloatArray:
        key = (joint, id(view))
        got = projected.get(key)
        if got is None:
            got = view.project(posed.positions[:, joint])
            projected[key] = got
        return got

    for term, view in objective.segments:
        pa, pb = pixels(term.joint, view), pixels(term.child, view)
        pz = pixels(term.anchor, view) if term.anchor is not None else None
        c_pos = np.sqrt(options.position_weight * objective.weights * term.length)
        c_tan = np.sqrt(options.tangent_weight * objective.weights * term.length)
        r_pos = position_residuals(term, pa, pb, pz) * c_pos[:, None]
        r_tan, unit_jac, _ = tangent_residuals(term, pa, pb)
        r_tan = r_tan * c_tan[:, None]
        rest_pos = float(
            np.sum(options.position_weight * objective.weights * term.length * term.position_rest)
        )
        off_pos = assembly.block("position", r_pos, rest_pos)
        off_tan = assembly.block("tangent", r_tan)
        if not assembly.jacobian:
            continue
        touched = [term.joint, term.child] + ([term.anchor] if term.anchor is not None else [])
        for m_index, (motion, unknown, component) in enumerate(motions):
            moved = [chain.moves(motion, k) for k in touched]
            if not any(moved):
                continue
            zero = np.zeros((n_frames, 2))
            da = derivs.pixel(m_index, motion, term.joint, view) if moved[0] else zero
            db = derivs.pixel(m_index, motion, term.child, view) if moved[1] else zero
            if term.anchor is not None:
                dz = derivs.pixel(m_index, motion, term.anchor, view) if moved[2] else zero
                d_a, d_b = da - dz, db - dz
            else:
                d_a, d_b = da, db
            if np.any(d_a) or np.any(d_b):
                d_pos = np.concatenate([d_a / SQRT3 + d_b / (2.0 * SQRT3), 0.5 * d_b], axis=1)
                d_pos = d_pos * (term.scale * c_pos)[:, None]
                assembly.derivative(off_pos, 4, frames, frames, d_pos, unknown, component)
            d_dir = np.einsum("tij,tj->ti", unit_jac, db - da) * c_tan[:, None]
            if np.any(d_dir):
                assembly.derivative(off_tan, 2, frames, frames, d_dir, unknown, component)

    for point, view in objective.points:
        weights = objective.weights if point.frames is None else objective.weights * point.frames
        c = np.sqrt(options.position_weight * weights)
        got = pixels(point.joint, view)
        r = (got - point.target) * point.scale * c[:, None]
        off = assembly.block("position", r)
        if not assembly.jacobian:
            continue
        for m_index, (motion, unknown, component) in enumerate(motions):
            if chain.moves(motion, point.joint):
                d = derivs.pixel(m_index, motion, point.joint, view) * (point.scale * c)[:, None]
                assembly.derivative(off, 2, frames, frames, d, unknown, component)


def planar_smoothness(
    objective: Objective,
    assembly: Assembly,
    unknowns: Sequence[Unknown],
    root: Unknown,
    x: FloatArray,
) -> None:
    """Eq 4.4 on planar turns: a joint's local rotation turns by ``Δθ`` between frames —
    exactly, where every turn above the joint is about the same axis (lines in one view); a
    joint below a line of another view turns about an axis that moves in its parent's frame,
    and ``Δθ`` is then the planar part of its turn."""
    options = objective.options
    n = len(objective.steps)
    if n == 0:
        return
    before, after = np.arange(n), np.arange(1, n + 1)
    c = np.sqrt(options.smoothness_weight / objective.steps)
    for u in unknowns:
        theta = u.values(x)[:, 0]
        off = assembly.block("smoothness", (c * np.diff(theta))[:, None])
        if assembly.jacobian:
            assembly.derivative(off, 1, before, before, -c[:, None], u, 0)
            assembly.derivative(off, 1, before, after, c[:, None], u, 0)
    _root_smoothness(objective, assembly, root, x)


def _root_smoothness(
    objective: Objective, assembly: Assembly, root: Unknown, x: FloatArray
) -> None:
    n = len(objective.steps)
    before, after = np.arange(n), np.arange(1, n + 1)
    c = np.sqrt(objective.options.root_smoothness_weight / objective.steps) / objective.height
    w = root.values(x)
    off = assembly.block("smoothness", np.diff(w, axis=0) * c[:, None])
    if assembly.jacobian:
        for d in range(2):
            unit = np.zeros((n, 2))
            unit[:, d] = c
            assembly.derivative(off, 2, before, before, -unit, root, d)
            assembly.derivative(off, 2, before, after, unit, root, d)


def local_smoothness(
    objective: Objective,
    assembly: Assembly,
    unknowns: Sequence[Unknown],
    root: Unknown,
    posed: Posed,
    x: FloatArray,
) -> None:
    """Eq 4.4 on full local rotations: ``log(q_j^{-1}(t_i) q_j(t_{i+1}))`` per step."""
    n = len(objective.steps)
    if n == 0:
        return
    before, after = np.arange(n), np.arange(1, n + 1)
    c = np.sqrt(objective.options.smoothness_weight / objective.steps)
    for u in unknowns:
        local = posed.local[:, u.joint]
        step = np.swapaxes(local[:-1], -1, -2) @ local[1:]
        r = log_rotations(step)
        off = assembly.block("smoothness", r * c[:, None])
        if not assembly.jacobian:
            continue
        jr = right_jacobian(u.values(x))
        inv_r, inv_l = inverse_jacobians(r)
        d_before = -(inv_l @ jr[:-1]) * c[:, None, None]
        d_after = (inv_r @ jr[1:]) * c[:, None, None]
        for i in range(3):
            assembly.derivative(off, 3, before, before, d_before[:, :, i], u, i)
            assembly.derivative(off, 3, before, after, d_after[:, :, i], u, i)
    _root_smoothness(objective, assembly, root, x)


def planar_prior(
    objective: Objective, assembly: Assembly, unknowns: Sequence[Unknown], x: FloatArray
) -> None:
    """The 3D step's distance from the planar solve, ``w ∫ |φ_j|² dt``: it decides what no
    other term does (a bone's spin about itself, a knee's swing about the hip-to-foot line),
    keeping the planar solve's choice there, as the exact path's IK keeps the pose's own
    knee direction."""
    frames = np.arange(len(objective.times))
    c = np.sqrt(objective.options.planar_weight * objective.weights)
    for u in unknowns:
        off = assembly.block("planar", u.values(x) * c[:, None])
        if assembly.jacobian:
            for i in range(3):
                unit = np.zeros((len(frames), 3))
                unit[:, i] = c
                assembly.derivative(off, 3, frames, frames, unit, u, i)


def loose_pull(
    objective: Objective, assembly: Assembly, unknowns: Sequence[Unknown], x: FloatArray
) -> None:
    """The planar step's pull of a track's joints outside ``Ω(t)`` towards the exact track
    solution, ``w ∫ m_j(t) (θ_j − θ_j^exact)² dt`` (``w`` the loose weight, ``m_j`` the
    frames where no shape term holds the joint's bone): with the smoothness term it decides
    a joint that joins or leaves the line, which smoothness alone would hold at its pose at
    the nearest key it is on, however far away."""
    frames = np.arange(len(objective.times))
    for u in unknowns:
        if u.joint not in objective.loose:
            continue
        target, mask = objective.loose[u.joint]
        c = np.sqrt(objective.options.loose_weight * objective.weights * mask)
        off = assembly.block("planar", ((u.values(x)[:, 0] - target) * c)[:, None])
        if assembly.jacobian:
            assembly.derivative(off, 1, frames, frames, c[:, None], u, 0)


def orientation_term(
    objective: Objective,
    assembly: Assembly,
    term: str,
    weight: float,
    joint: int,
    target: FloatArray,
    frames: NDArray[np.intp],
    posed: Posed,
    motions: Sequence[tuple[Motion, Unknown, int]],
) -> None:
    """``w |log(Q_target^{-1} Q_j)|²`` over ``frames`` (eqs 4.5, 4.6), ``target (n, 3, 3)``."""
    chain = objective.chain
    own = posed.frames[frames, joint]
    r = log_rotations(np.swapaxes(target, -1, -2) @ own)
    c = np.sqrt(weight * objective.weights[frames])
    off = assembly.block(term, r * c[:, None])
    if not assembly.jacobian:
        return
    inv_r, _ = inverse_jacobians(r)
    rows = np.arange(len(frames))
    lift = (inv_r @ np.swapaxes(own, -1, -2)) * c[:, None, None]
    for motion, unknown, component in motions:
        if chain.turns(motion, joint):
            d = np.einsum("tij,tj->ti", lift, motion.axis[frames])
            assembly.derivative(off, 3, rows, frames, d, unknown, component)


def position_pin(
    objective: Objective,
    assembly: Assembly,
    pin: Pin,
    posed: Posed,
    motions: Sequence[tuple[Motion, Unknown, int]],
) -> None:
    """``w_x |x_j − x_j^⊥|²`` over the pin's frames (eq 4.6), in character heights."""
    chain = objective.chain
    joint = pin.plan.joint
    frames = np.flatnonzero(pin.plan.frames)
    c = np.sqrt(objective.options.contact_weight * objective.weights[frames]) / objective.height
    r = (posed.positions[frames, joint] - pin.position) * c[:, None]
    off = assembly.block("contact", r)
    if not assembly.jacobian:
        return
    rows = np.arange(len(frames))
    for motion, unknown, component in motions:
        if not chain.moves(motion, joint):
            continue
        if motion.pivot < 0:
            d = np.broadcast_to(motion.axis[frames], (len(frames), 3))
        else:
            arm = posed.positions[frames, joint] - posed.positions[frames, motion.pivot]
            d = np.cross(motion.axis[frames], arm)
        assembly.derivative(off, 3, rows, frames, d * c[:, None], unknown, component)
