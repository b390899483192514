"""``--solver optimize``: the lines of action matched by space-time optimisation (chapter 3
§3, chapter 4 §3), all frames at once, with ``scipy.optimize.least_squares``.

The problem (eq 4.3 with eq 3.2's objective, the terms in
:mod:`~sketchanim.engine.objective_terms`):

    min  ∫ E_ẋ(t) + E_loa(t) [+ E_twist(t) + E_⊥(t)] dt

over, for every joint a line rotates, one angle ``θ_j(t)`` about its action plane's normal
and the root's in-plane translation ``(w_u, w_v)(t)`` (the viewing-plane constraint,
:mod:`~sketchanim.engine.solver_kinematics`), each trajectory reduced to a Hermite spline
on a few nodes (:mod:`~sketchanim.engine.hermite_reduction`: ``2N − 1`` for ``N`` keys).
Following §4.3.1 it is solved in two steps: the planar motion first (``E_ẋ + E_loa``),
then, when the sketch has twist cans or pinned joints, the 3D terms are added and the joints
they act on (each pinned joint with the two bones above it, each twisted line's joints) get
a full 3D rotation on top of the planar one: twist (eq 4.5, the can targets being the
planar solve twisted by :func:`~sketchanim.engine.twist.twist_pose`, the exact path's
reading of the cans) and contacts (eq 4.6, :mod:`~sketchanim.engine.contact_pins`), with a
weak pull towards the planar solve for what no term decides (a bone's spin about itself).
The 3D step starts from the exact path's two-bone IK of each pinned limb
(:func:`~sketchanim.engine.contacts.pin_contacts`) and its twist of the planar solve.

Initialised from the exact solution: its per-frame angles and root offsets are fitted by the
splines (least squares), so the optimiser starts next to it.

Jacobians are analytic and sparse: a residual at one frame depends on the four spline
coefficients around that frame of each unknown above it, and each derivative is a turn or
a translation of the joints below an unknown (:class:`~sketchanim.engine.solver_kinematics.
Motion`); ``least_squares`` runs its trust-region reflective method with LSMR on the
sparse matrix. (The thesis used finite differences and gradient descent, §3.3; finite
differences here would cost one evaluation of the whole clip per group of independent
coefficients, dozens per iteration.)

Stretch: the thesis' solver is rigid (§4.5, "solves only for piecewise rigid motion"). Here
the bones keep the lengths the exact solve gave them under the same ``--stretch`` (eq 5.10
per frame; rest lengths with ``--stretch off``, which is then the thesis' rigid solve), and
the optimiser solves the angles and the root for those lengths.

ICP (eq 3.3) is not here: the mapping of each line's joints to its line parameter is an
input of the solve (per frame), and :attr:`OptimizeOptions.remap`, when given, re-solves it
between rounds of the planar step (``remap(loa, bones, s0) -> s`` per line and frame).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from .body_line import BodyLine, Segment
from .clip import Clip
from .contact_pins import Pin, PinPlan, pin_targets, plan_contact_pins, plan_ground_pins
from .contacts import pin_contacts
from .hermite_reduction import HermiteBasis, hermite_weights, refined_nodes
from .matcher import MatchedPose, assign_segments
from .objective_terms import (
    SQRT3,
    SegmentIntegrals,
    StrokeMoments,
    position_residuals,
    segment_integrals,
    stroke_moments,
    tangent_residuals,
    trapezoid_weights,
)
from .options import OptimizeOptions, Remap
from .skeleton import Skeleton
from .sketch import Contact
from .solver_kinematics import (
    Chain,
    Motion,
    Posed,
    exp_rotations,
    inverse_jacobians,
    log_rotations,
    make_chain,
    pose_local,
    pose_planar,
    projection_jacobian,
    right_jacobian,
)
from .transforms import matrices_to_quaternions, quaternions_to_matrices
from .twist import twist_pose
from .view import View

FloatArray = NDArray[np.float64]

PIN_SLIDE_WARNING = 1e-3
"""A pinned joint that strays further than this fraction of the character's height from its
pin is reported (the pins are soft terms, eq 4.6; they hold to about 1e-5 where they can)."""
TERMS = ("position", "tangent", "smoothness", "twist", "contact", "planar")


@dataclass(frozen=True)
class SolverLine:
    """One body line as the optimiser sees it.

    Attributes
    ----------
    line : BodyLine
    view : View
    s : (S,) line parameters of the dynamic line's samples
    points : (T, S, 2) the dynamic line of action, pixels
    nodes : (K,) the Hermite nodes of its joints' trajectories, seconds
    twist : (T, G) or None
        The twist field at its groups (radians), None without cans.
    """

    line: BodyLine
    view: View
    s: FloatArray
    points: FloatArray
    nodes: FloatArray
    twist: FloatArray | None = None


@dataclass(frozen=True)
class StepReport:
    """One ``least_squares`` run: its name, work and costs per term before and after."""

    name: str
    unknowns: int
    residuals: int
    evaluations: int
    iterations: int
    status: int
    message: str
    seconds: float
    initial: dict[str, float]
    final: dict[str, float]


@dataclass(frozen=True)
class OptimizeReport:
    """What the optimiser did: its steps and the final cost of each term (the weighted
    integrals, what no pose can fit included), and the pins it held."""

    steps: tuple[StepReport, ...]
    costs: dict[str, float]
    pins: tuple[str, ...] = ()
    rounds: int = 1

    @property
    def total(self) -> float:
        return float(sum(self.costs.values()))


@dataclass(frozen=True)
class OptimizeResult:
    pose: MatchedPose
    report: OptimizeReport
    warnings: tuple[str, ...] = ()


# --- the unknowns ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Unknown:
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


def _layout(
    joints: Sequence[int], bases: dict[int, HermiteBasis], size: int, root: HermiteBasis
) -> tuple[list[_Unknown], _Unknown]:
    unknowns = []
    offset = 0
    for j in joints:
        unknowns.append(_Unknown(j, bases[j], size, offset))
        offset += unknowns[-1].n_columns
    return unknowns, _Unknown(-1, root, 2, offset)


# --- residual assembly -----------------------------------------------------------------


class _Assembly:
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
        unknown: _Unknown,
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
class _PointTerm:
    """A primary line's root on its stroke, where no matched segment starts at the root."""

    joint: int
    target: FloatArray  # (T, 2) pixels
    scale: float


@dataclass
class _Problem:
    """Everything fixed over the solve."""

    skeleton: Skeleton
    chain: Chain
    lines: Sequence[SolverLine]
    views: dict[int, View]  # segment term index -> its view
    segments: list[SegmentIntegrals]
    points: list[tuple[_PointTerm, View]]
    times: FloatArray
    weights: FloatArray  # (T,) trapezoid
    steps: FloatArray  # (T-1,)
    options: OptimizeOptions
    height: float
    axes: dict[int, FloatArray]  # solved joint -> its action plane's normal
    bases: dict[int, HermiteBasis]  # joint -> its spline
    root_basis: HermiteBasis
    mappings: list[FloatArray] = field(default_factory=list)  # per line (T, G)


def _motions_planar(
    problem: _Problem, unknowns: Sequence[_Unknown], root: _Unknown
) -> list[tuple[Motion, _Unknown, int]]:
    n_frames = len(problem.times)
    out = [
        (Motion(u.joint, np.broadcast_to(problem.axes[u.joint], (n_frames, 3))), u, 0)
        for u in unknowns
    ]
    for d in range(2):
        out.append((Motion(-1, np.broadcast_to(problem.chain.plane[d], (n_frames, 3))), root, d))
    return out


def _motions_local(
    problem: _Problem, unknowns: Sequence[_Unknown], root: _Unknown, posed: Posed, x: FloatArray
) -> list[tuple[Motion, _Unknown, int]]:
    n_frames = len(problem.times)
    out = []
    for u in unknowns:
        axes = posed.frames[:, u.joint] @ right_jacobian(u.values(x))  # (T, 3, 3)
        for i in range(3):
            out.append((Motion(u.joint, axes[:, :, i]), u, i))
    for d in range(2):
        out.append((Motion(-1, np.broadcast_to(problem.chain.plane[d], (n_frames, 3))), root, d))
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


def _line_terms(
    problem: _Problem,
    assembly: _Assembly,
    posed: Posed,
    motions: Sequence[tuple[Motion, _Unknown, int]],
) -> None:
    """Eq 3.2 (``E_loa``) on every matched segment, and the primary root's point term."""
    chain = problem.chain
    options = problem.options
    n_frames = len(problem.times)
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

    for index, term in enumerate(problem.segments):
        view = problem.views[index]
        pa, pb = pixels(term.joint, view), pixels(term.child, view)
        pz = pixels(term.anchor, view) if term.anchor is not None else None
        c_pos = np.sqrt(options.position_weight * problem.weights * term.length)
        c_tan = np.sqrt(options.tangent_weight * problem.weights * term.length)
        r_pos = position_residuals(term, pa, pb, pz) * c_pos[:, None]
        r_tan, unit_jac, _ = tangent_residuals(term, pa, pb)
        r_tan = r_tan * c_tan[:, None]
        rest_pos = float(
            np.sum(options.position_weight * problem.weights * term.length * term.position_rest)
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

    for point, view in problem.points:
        c = np.sqrt(options.position_weight * problem.weights)
        got = pixels(point.joint, view)
        r = (got - point.target) * point.scale * c[:, None]
        off = assembly.block("position", r)
        if not assembly.jacobian:
            continue
        for m_index, (motion, unknown, component) in enumerate(motions):
            if chain.moves(motion, point.joint):
                d = derivs.pixel(m_index, motion, point.joint, view) * (point.scale * c)[:, None]
                assembly.derivative(off, 2, frames, frames, d, unknown, component)


def _planar_smoothness(
    problem: _Problem,
    assembly: _Assembly,
    unknowns: Sequence[_Unknown],
    root: _Unknown,
    x: FloatArray,
) -> None:
    """Eq 4.4 on planar turns: a joint's local rotation turns by ``Δθ`` between frames —
    exactly, where every turn above the joint is about the same axis (lines in one view); a
    joint below a line of another view turns about an axis that moves in its parent's frame,
    and ``Δθ`` is then the planar part of its turn."""
    options = problem.options
    n = len(problem.steps)
    if n == 0:
        return
    before, after = np.arange(n), np.arange(1, n + 1)
    c = np.sqrt(options.smoothness_weight / problem.steps)
    for u in unknowns:
        theta = u.values(x)[:, 0]
        off = assembly.block("smoothness", (c * np.diff(theta))[:, None])
        if assembly.jacobian:
            assembly.derivative(off, 1, before, before, -c[:, None], u, 0)
            assembly.derivative(off, 1, before, after, c[:, None], u, 0)
    _root_smoothness(problem, assembly, root, x)


def _root_smoothness(problem: _Problem, assembly: _Assembly, root: _Unknown, x: FloatArray) -> None:
    n = len(problem.steps)
    before, after = np.arange(n), np.arange(1, n + 1)
    c = np.sqrt(problem.options.root_smoothness_weight / problem.steps) / problem.height
    w = root.values(x)
    off = assembly.block("smoothness", np.diff(w, axis=0) * c[:, None])
    if assembly.jacobian:
        for d in range(2):
            unit = np.zeros((n, 2))
            unit[:, d] = c
            assembly.derivative(off, 2, before, before, -unit, root, d)
            assembly.derivative(off, 2, before, after, unit, root, d)


def _local_smoothness(
    problem: _Problem,
    assembly: _Assembly,
    unknowns: Sequence[_Unknown],
    root: _Unknown,
    posed: Posed,
    x: FloatArray,
) -> None:
    """Eq 4.4 on full local rotations: ``log(q_j^{-1}(t_i) q_j(t_{i+1}))`` per step."""
    n = len(problem.steps)
    if n == 0:
        return
    before, after = np.arange(n), np.arange(1, n + 1)
    c = np.sqrt(problem.options.smoothness_weight / problem.steps)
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
    _root_smoothness(problem, assembly, root, x)


def _planar_prior(
    problem: _Problem, assembly: _Assembly, unknowns: Sequence[_Unknown], x: FloatArray
) -> None:
    """The 3D step's distance from the planar solve, ``w ∫ |φ_j|² dt``: it decides what no
    other term does (a bone's spin about itself, a knee's swing about the hip-to-foot line),
    keeping the planar solve's choice there, as the exact path's IK keeps the pose's own
    knee direction."""
    frames = np.arange(len(problem.times))
    c = np.sqrt(problem.options.planar_weight * problem.weights)
    for u in unknowns:
        off = assembly.block("planar", u.values(x) * c[:, None])
        if assembly.jacobian:
            for i in range(3):
                unit = np.zeros((len(frames), 3))
                unit[:, i] = c
                assembly.derivative(off, 3, frames, frames, unit, u, i)


def _orientation_term(
    problem: _Problem,
    assembly: _Assembly,
    term: str,
    weight: float,
    joint: int,
    target: FloatArray,
    frames: NDArray[np.intp],
    posed: Posed,
    motions: Sequence[tuple[Motion, _Unknown, int]],
) -> None:
    """``w |log(Q_target^{-1} Q_j)|²`` over ``frames`` (eqs 4.5, 4.6), ``target (n, 3, 3)``."""
    chain = problem.chain
    own = posed.frames[frames, joint]
    r = log_rotations(np.swapaxes(target, -1, -2) @ own)
    c = np.sqrt(weight * problem.weights[frames])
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


def _position_pin(
    problem: _Problem,
    assembly: _Assembly,
    pin: Pin,
    posed: Posed,
    motions: Sequence[tuple[Motion, _Unknown, int]],
) -> None:
    """``w_x |x_j − x_j^⊥|²`` over the pin's frames (eq 4.6), in character heights."""
    chain = problem.chain
    joint = pin.plan.joint
    frames = np.flatnonzero(pin.plan.frames)
    c = np.sqrt(problem.options.contact_weight * problem.weights[frames]) / problem.height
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


# --- the two steps ---------------------------------------------------------------------


class _Step:
    """One ``least_squares`` problem: evaluate residuals and the sparse Jacobian at ``x``,
    caching the last evaluation (``least_squares`` asks for both at each point)."""

    def __init__(
        self, name: str, n_columns: int, evaluate: Callable[[FloatArray, bool], _Assembly]
    ):
        self.name = name
        self.n_columns = n_columns
        self._evaluate = evaluate
        self._cache: tuple[bytes, _Assembly] | None = None

    def assembly(self, x: FloatArray, jacobian: bool) -> _Assembly:
        key = x.tobytes()
        if (
            self._cache is not None
            and self._cache[0] == key
            and (self._cache[1].jacobian or not jacobian)
        ):
            return self._cache[1]
        got = self._evaluate(x, jacobian)
        self._cache = (key, got)
        return got

    def fun(self, x: FloatArray) -> FloatArray:
        return self.assembly(x, True).residuals()

    def jac(self, x: FloatArray) -> csr_matrix:
        return self.assembly(x, True).matrix(self.n_columns)

    def solve(self, x0: FloatArray, options: OptimizeOptions) -> tuple[FloatArray, StepReport]:
        started = time.perf_counter()
        initial = dict(self.assembly(x0, True).terms)
        n_rows = self.assembly(x0, True).n_rows
        result = least_squares(
            self.fun,
            x0,
            jac=self.jac,
            method="trf",
            tr_solver="lsmr",
            x_scale="jac",
            ftol=options.tolerance,
            xtol=options.tolerance,
            gtol=options.tolerance,
            max_nfev=options.max_evaluations,
        )
        x = np.asarray(result.x, dtype=np.float64)
        final = dict(self.assembly(x, False).terms)
        report = StepReport(
            name=self.name,
            unknowns=len(x0),
            residuals=n_rows,
            evaluations=int(result.nfev),
            iterations=int(result.njev) if result.njev is not None else int(result.nfev),
            status=int(result.status),
            message=str(result.message),
            seconds=time.perf_counter() - started,
            initial=initial,
            final=final,
        )
        return x, report


def _planar_step(problem: _Problem, free: Sequence[int]) -> tuple[_Step, list[_Unknown], _Unknown]:
    unknowns, root = _layout(free, problem.bases, 1, problem.root_basis)
    n_columns = root.offset + root.n_columns

    def evaluate(x: FloatArray, jacobian: bool) -> _Assembly:
        theta = {u.joint: u.values(x)[:, 0] for u in unknowns}
        posed = pose_planar(problem.chain, problem.axes, theta, root.values(x))
        assembly = _Assembly(jacobian)
        motions = _motions_planar(problem, unknowns, root)
        _line_terms(problem, assembly, posed, motions)
        _planar_smoothness(problem, assembly, unknowns, root, x)
        return assembly

    return _Step("planar", n_columns, evaluate), unknowns, root


def _full_step(
    problem: _Problem,
    free: Sequence[int],
    planar_local: FloatArray,
    pins: Sequence[Pin],
    twists: dict[int, FloatArray],
) -> tuple[_Step, list[_Unknown], _Unknown]:
    unknowns, root = _layout(free, problem.bases, 3, problem.root_basis)
    n_columns = root.offset + root.n_columns
    options = problem.options
    all_frames = np.arange(len(problem.times))

    def local_rotations(x: FloatArray) -> FloatArray:
        local = np.array(planar_local)
        for u in unknowns:
            local[:, u.joint] = local[:, u.joint] @ exp_rotations(u.values(x))
        return local

    def evaluate(x: FloatArray, jacobian: bool) -> _Assembly:
        posed = pose_local(problem.chain, local_rotations(x), root.values(x))
        assembly = _Assembly(jacobian)
        motions = _motions_local(problem, unknowns, root, posed, x) if jacobian else []
        _line_terms(problem, assembly, posed, motions)
        _local_smoothness(problem, assembly, unknowns, root, posed, x)
        _planar_prior(problem, assembly, unknowns, x)
        for joint, target in twists.items():
            _orientation_term(
                problem,
                assembly,
                "twist",
                options.twist_weight,
                joint,
                target,
                all_frames,
                posed,
                motions,
            )
        for pin in pins:
            frames = np.flatnonzero(pin.plan.frames)
            _position_pin(problem, assembly, pin, posed, motions)
            held = np.broadcast_to(pin.frame, (len(frames), 3, 3))
            _orientation_term(
                problem,
                assembly,
                "contact",
                options.contact_orientation_weight,
                pin.plan.joint,
                held,
                frames,
                posed,
                motions,
            )
        return assembly

    return _Step("3D", n_columns, evaluate), unknowns, root


# --- set-up ----------------------------------------------------------------------------


def _matched(lines: Sequence[BodyLine]) -> list[list[Segment]]:
    """Each line's matched segments: the ones it rotates (DESIGN.md "Several lines")."""
    claims = assign_segments(lines)
    out: list[list[Segment]] = [[] for _ in lines]
    for index, seg in claims.values():
        if not seg.degenerate:
            out[index].append(seg)
    for line, segs in zip(lines, out, strict=True):
        segs.sort(key=line.segments.index)
    return out


def _anchor_group(line: BodyLine, seg: Segment, matched: Sequence[Segment]) -> int:
    """The group a run of matched segments starts at: walk from the segment's parent group
    towards the root while the segment reaching it is matched by this line."""
    by_child = {s.child_group: s for s in line.segments}
    group = seg.parent_group
    while group != line.root_group:
        above = by_child.get(group)
        if above is None or above not in matched:
            break
        group = above.parent_group
    return group


def _segment_terms(
    problem_lines: Sequence[SolverLine],
    mappings: Sequence[FloatArray],
    matched: Sequence[Sequence[Segment]],
    moments: Sequence[StrokeMoments],
) -> tuple[list[SegmentIntegrals], dict[int, View], list[tuple[_PointTerm, View]]]:
    terms: list[SegmentIntegrals] = []
    views: dict[int, View] = {}
    points: list[tuple[_PointTerm, View]] = []
    for index, (sl, mapping, segs, mom) in enumerate(
        zip(problem_lines, mappings, matched, moments, strict=True)
    ):
        line = sl.line
        scale = 1.0 / max(line.projected_length, 1e-12)
        starts_at_root = False
        for seg in segs:
            group = _anchor_group(line, seg, segs)
            absolute = index == 0 and group == line.root_group
            starts_at_root |= absolute
            anchor = None if absolute else line.groups[group][0]
            views[len(terms)] = sl.view
            terms.append(
                segment_integrals(
                    mom,
                    line=index,
                    joint=seg.joint,
                    child=seg.child,
                    s_joint=mapping[:, seg.parent_group],
                    s_child=mapping[:, seg.child_group],
                    anchor=anchor,
                    s_anchor=None if anchor is None else mapping[:, group],
                    scale=scale,
                )
            )
        if index == 0 and not starts_at_root:
            target = mom.point(mapping[:, line.root_group])
            points.append((_PointTerm(line.root, target, scale), sl.view))
    return terms, views, points


def _initial_turns(
    chain: Chain, exact: MatchedPose, axes: dict[int, FloatArray]
) -> dict[int, FloatArray]:
    """The exact solve's turn of each solved joint about its axis ``(T,)``, unwrapped."""
    posed = pose_local(
        chain, quaternions_to_matrices(exact.rotations), np.zeros((exact.rotations.shape[0], 2))
    )
    turns: dict[int, FloatArray] = {}
    world_turn: dict[int, FloatArray] = {}
    for j in chain.joints:
        world_turn[j] = posed.frames[:, j] @ chain.rest_frame[j].T
    for j, axis in axes.items():
        p = int(chain.parents[j])
        relative = world_turn[j] if p < 0 else world_turn[j] @ np.swapaxes(world_turn[p], -1, -2)
        turns[j] = np.unwrap(log_rotations(relative) @ axis)
    return turns


def optimize_pose(
    skeleton: Skeleton,
    lines: Sequence[SolverLine],
    exact: MatchedPose,
    times: FloatArray,
    *,
    contacts: Sequence[Contact] = (),
    ground: float | None = None,
    options: OptimizeOptions | None = None,
) -> OptimizeResult:
    """Solve the sketch's lines by space-time optimisation (module notes).

    Parameters
    ----------
    skeleton : Skeleton
        The rest pose the exact solve matched on.
    lines : sequence of SolverLine
        Sorted as the exact solve took them, the primary first.
    exact : MatchedPose
        The exact solve *without* twist (the optimiser's starting point and its bone
        lengths).
    times : (T,) seconds
    contacts : the file's contacts (eq 4.6)
    ground : float or None
        The ground row (pixels) in each line's view; None: no ground.
    """
    options = options or OptimizeOptions()
    times = np.asarray(times, dtype=np.float64)
    n_frames = len(times)
    body_lines = [sl.line for sl in lines]
    matched = _matched(body_lines)
    claims = assign_segments(body_lines)
    axes = {
        seg.joint: lines[index].view.forward for index, segs in enumerate(matched) for seg in segs
    }
    free = sorted(axes)
    primary = lines[0]
    root_joint = primary.line.root
    tree_root = skeleton.ancestors(root_joint)[-1]
    rest = skeleton.rest_positions()
    height = float(max(np.ptp(rest[:, 1]), np.ptp(rest, axis=0).max(), 1e-9))
    plane = np.stack([primary.view.right, primary.view.camera_up])

    contact_plans = plan_contact_pins(skeleton, contacts, times) if contacts else []
    # the joints on each line: the points whose positions the terms read
    wanted: set[int] = set()
    for sl in lines:
        wanted.update(sl.line.joints)
    for plan in contact_plans:
        wanted.update(plan.limb)
    chain = make_chain(skeleton, exact.translations, sorted(wanted), tree_root, plane)

    bases: dict[int, HermiteBasis] = {}
    line_bases = [hermite_weights(sl.nodes, times) for sl in lines]
    for index, sl in enumerate(lines):
        for j in sl.line.joints:
            bases.setdefault(j, line_bases[index])
    root_basis = line_bases[0]
    for j in chain.joints:
        bases.setdefault(j, root_basis)

    mappings = [np.broadcast_to(sl.line.s, (n_frames, len(sl.line.s))).copy() for sl in lines]
    moments = [stroke_moments(sl.s, sl.points) for sl in lines]
    segments, views, points = _segment_terms(lines, mappings, matched, moments)
    problem = _Problem(
        skeleton=skeleton,
        chain=chain,
        lines=lines,
        views=views,
        segments=segments,
        points=points,
        times=times,
        weights=trapezoid_weights(times),
        steps=np.diff(times),
        options=options,
        height=height,
        axes=axes,
        bases=bases,
        root_basis=root_basis,
        mappings=mappings,
    )

    # Step 1: the planar motion, from the exact solve's angles and root offsets.
    step, unknowns, root = _planar_step(problem, free)
    initial = _initial_turns(chain, exact, axes)
    x = np.zeros(step.n_columns)
    for u in unknowns:
        x[u.offset : u.offset + u.n_columns] = u.basis.fit(initial[u.joint][:, None]).ravel()
    offsets = (exact.translations[:, tree_root] - chain.root_rest) @ plane.T
    x[root.offset : root.offset + root.n_columns] = root.basis.fit(offsets).ravel()
    x, report = step.solve(x, options)
    reports = [report]
    rounds = 1
    if options.remap is not None:
        for _ in range(options.remap_rounds):
            posed = _planar_posed(problem, unknowns, root, x)
            problem.mappings = _remapped(problem, posed, options.remap)
            problem.segments, problem.views, problem.points = _segment_terms(
                lines, problem.mappings, matched, moments
            )
            step, unknowns, root = _planar_step(problem, free)
            x, report = step.solve(x, options)
            reports.append(replace(report, name=f"planar (round {rounds + 1})"))
            rounds += 1
    planar = _planar_posed(problem, unknowns, root, x)
    root_values = root.values(x)
    root_coefficients = x[root.offset : root.offset + root.n_columns]

    # Step 2: twist cans and pins, on full 3D rotations.
    claimed = {j: index for j, (index, _) in claims.items()}
    twists, twisted_local = _twist_targets(skeleton, problem, planar, exact, claimed)
    ground_plans: list[PinPlan] = []
    if ground is not None:
        group_points = [
            np.stack([m.point(mp[:, g]) for g in range(mp.shape[1])], axis=1)
            for m, mp in zip(moments, problem.mappings, strict=True)
        ]
        ground_plans = plan_ground_pins(
            skeleton,
            [(sl.line, sl.view, pts) for sl, pts in zip(lines, group_points, strict=True)],
            ground,
            {p.joint for p in contact_plans},
        )
    plans = [*contact_plans, *ground_plans]
    pins = pin_targets(plans, planar.positions, planar.frames)
    final_local = planar.local
    warnings: list[str] = []
    if pins or twists:
        # The 3D step frees what its terms act on: each pinned limb and each twisted line's
        # joints; every other joint keeps its planar solution.
        free3 = sorted({j for p in plans for j in p.limb} | set(twists))
        for plan in plans:  # a pinned limb moves on a finer spline inside its pin
            held = times[plan.frames]
            for j in plan.limb:
                nodes = refined_nodes(
                    problem.bases[j].nodes,
                    float(held[0]),
                    float(held[-1]),
                    options.pin_node_spacing,
                )
                problem.bases[j] = hermite_weights(nodes, times)
        full, unknowns3, root3 = _full_step(problem, free3, planar.local, pins, twists)
        # Started where the exact path would put the limbs and twist the lines: its
        # two-bone IK on each pinned limb, its twist of the planar solve.
        start = _ik_start(skeleton, chain, exact, planar, root_values, plans, times)
        start.update({j: twisted_local[:, j] for j in twists if j not in start})
        x3 = np.zeros(full.n_columns)
        for u in unknowns3:
            if u.joint in start:
                turn = log_rotations(np.swapaxes(planar.local[:, u.joint], -1, -2) @ start[u.joint])
                x3[u.offset : u.offset + u.n_columns] = u.basis.fit(turn).ravel()
        x3[root3.offset : root3.offset + root3.n_columns] = root_coefficients
        x3, report3 = full.solve(x3, options)
        reports.append(report3)
        final_local = np.array(planar.local)
        for u in unknowns3:
            final_local[:, u.joint] = final_local[:, u.joint] @ exp_rotations(u.values(x3))
        root_values = root3.values(x3)

    warnings.extend(
        f"--solver optimize: the {r.name} step stopped after {r.evaluations} evaluations "
        "before it converged; its result is used as it is"
        for r in reports
        if r.status == 0
    )
    if pins:
        placed = pose_local(chain, final_local, root_values).positions
        for pin in pins:
            held = placed[pin.plan.frames, pin.plan.joint]
            slide = float(np.linalg.norm(held - pin.position, axis=-1).max())
            if slide > PIN_SLIDE_WARNING * height:
                warnings.append(
                    f"{pin.plan.where} is held only within {slide:.3g} m (the lines pull it "
                    "away, or the limb cannot reach); the joint slides there"
                )
    pose = _to_pose(skeleton, chain, exact, final_local, root_values)
    report_out = OptimizeReport(
        steps=tuple(reports),
        costs=dict(reports[-1].final),
        pins=tuple(p.plan.where for p in pins),
        rounds=rounds,
    )
    return OptimizeResult(pose=pose, report=report_out, warnings=tuple(warnings))


def _planar_posed(
    problem: _Problem, unknowns: Sequence[_Unknown], root: _Unknown, x: FloatArray
) -> Posed:
    theta = {u.joint: u.values(x)[:, 0] for u in unknowns}
    return pose_planar(problem.chain, problem.axes, theta, root.values(x))


def _remapped(problem: _Problem, posed: Posed, remap: Remap) -> list[FloatArray]:
    """Each line's mapping re-solved per frame by ``remap`` (the ICP seam, eq 3.3)."""
    out = []
    for sl, mapping in zip(problem.lines, problem.mappings, strict=True):
        groups = [g[0] for g in sl.line.groups]
        bones = sl.view.project(posed.positions[:, groups])
        new = np.empty_like(mapping)
        for t in range(len(problem.times)):
            new[t] = remap(sl.points[t], bones[t], mapping[t])
        out.append(new)
    return out


def _twist_targets(
    skeleton: Skeleton,
    problem: _Problem,
    planar: Posed,
    exact: MatchedPose,
    claimed: dict[int, int],
) -> tuple[dict[int, FloatArray], FloatArray]:
    """Eq 4.5's targets ``q_j^can(t)``: the planar solve twisted by the cans as the exact
    path twists (:func:`~sketchanim.engine.twist.twist_pose`), for every joint a line with
    cans turns; and the twisted pose's local rotations ``(T, J, 3, 3)``."""
    lines = problem.lines
    twists = [sl.twist for sl in lines]
    if not any(t is not None and np.any(t) for t in twists):
        return {}, planar.local
    chain = problem.chain
    local = np.array(quaternions_to_matrices(exact.rotations))
    local[:, list(chain.joints)] = planar.local[:, list(chain.joints)]
    quats = matrices_to_quaternions(local)
    translations = np.array(exact.translations)
    translations[:, chain.tree_root] = planar.positions[:, chain.tree_root]
    twisted, _ = twist_pose(
        skeleton, quats, translations, [sl.line for sl in lines], twists, claimed
    )
    twisted_local = quaternions_to_matrices(twisted)
    posed = pose_local(chain, twisted_local, np.zeros((len(problem.times), 2)))
    targets: dict[int, FloatArray] = {}
    for sl in lines:
        if sl.twist is None or not np.any(sl.twist):
            continue
        for j in sl.line.joints:
            if j in chain.below and not np.allclose(
                posed.frames[:, j], planar.frames[:, j], atol=1e-12
            ):
                targets[j] = posed.frames[:, j]
    return targets, twisted_local


def _ik_start(
    skeleton: Skeleton,
    chain: Chain,
    exact: MatchedPose,
    planar: Posed,
    root: FloatArray,
    plans: Sequence[PinPlan],
    times: FloatArray,
) -> dict[int, FloatArray]:
    """The local rotations ``(T, 3, 3)`` the exact path's two-bone IK
    (:func:`~sketchanim.engine.contacts.pin_contacts`) gives each pinned limb of three
    joints on the planar solve: where the 3D step starts them."""
    limbs = [p for p in plans if len(p.limb) == 3]
    if not limbs:
        return {}
    local = np.array(quaternions_to_matrices(exact.rotations))
    local[:, list(chain.joints)] = planar.local[:, list(chain.joints)]
    translations = np.array(exact.translations)
    translations[:, chain.tree_root] = chain.root_rest + root @ chain.plane
    clip = Clip(
        fps=1.0,
        times=times - times[0],
        rotations=matrices_to_quaternions(local),
        translations=translations,
        scales=np.broadcast_to(skeleton.scales, translations.shape),
        joint_names=skeleton.names,
    )
    contacts = [
        Contact(
            joint=skeleton.names[p.joint],
            start=float(clip.times[p.frames][0]),
            end=float(clip.times[p.frames][-1]),
            where=p.where,
        )
        for p in limbs
    ]
    pinned = pin_contacts(skeleton, clip, contacts, [])
    solved = quaternions_to_matrices(pinned.rotations)
    return {j: solved[:, j] for p in limbs for j in p.limb}


def _to_pose(
    skeleton: Skeleton,
    chain: Chain,
    exact: MatchedPose,
    local: FloatArray,
    root: FloatArray,
) -> MatchedPose:
    """The solved pose in the matcher's form (local rotations and translations)."""
    rotations = np.array(exact.rotations)
    joints = list(chain.joints)
    solved = matrices_to_quaternions(local[:, joints])
    # keep the exact solve's quaternion signs (a zero turn is then the same quaternion)
    flip = np.sum(solved * rotations[:, joints], axis=-1) < 0
    rotations[:, joints] = np.where(flip[..., None], -solved, solved)
    translations = np.array(exact.translations)
    translations[:, chain.tree_root] = chain.root_rest + root @ chain.plane
    return MatchedPose(
        rotations=rotations,
        translations=translations,
        stretched=exact.stretched,
        claimed=exact.claimed,
        inexact_frames=exact.inexact_frames,
        idle_lines=exact.idle_lines,
    )
