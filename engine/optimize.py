"""``--solver optimize``: the lines of action matched by space-time optimisation (chapter 3
§3, chapter 4 §3), all frames at once, with ``scipy.optimize.least_squares``.

The problem (eq 4.3 with eq 3.2's objective; the terms' mathematics in
:mod:`~sketchanim.engine.objective_terms`, their residuals and Jacobian rows in
:mod:`~sketchanim.engine.residual_blocks`):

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

Tracks (§4.3, dynamic bone sets ``Ω(t)``): a line may hold in some frames only
(:attr:`SolverLine.frames`, a weight on its shape terms per frame), and several lines may
be one owner's (:attr:`SolverLine.owner`): a track's keys' lines and shared lines
(:func:`~sketchanim.engine.optimize_inputs.track_solver_lines`), each matching its own
segments in its frames. A joint some frames leave outside every holding line is pulled
there towards the exact solution (:func:`~sketchanim.engine.residual_blocks.loose_pull`),
smoothness carrying it between.

ICP (eq 3.3) is not here: the mapping of each line's joints to its line parameter is an
input of the solve (per frame), and :attr:`OptimizeOptions.remap`, when given, re-solves it
between rounds of the planar step (``remap(loa, bones, s0) -> s`` per line and frame).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from .body_line import BodyLine, Segment
from .clip import Clip
from .contact_pins import Pin, PinPlan, pin_targets, plan_contact_pins, plan_ground_pins
from .contacts import pin_contacts
from .hermite_reduction import HermiteBasis, hermite_weights, refined_nodes
from .matcher import MatchedPose
from .objective_terms import (
    SegmentIntegrals,
    StrokeMoments,
    segment_integrals,
    stroke_moments,
    trapezoid_weights,
)
from .options import OptimizeOptions, Remap
from .residual_blocks import (
    Assembly,
    Objective,
    PointTerm,
    Unknown,
    layout_unknowns,
    line_terms,
    local_motions,
    local_smoothness,
    loose_pull,
    orientation_term,
    planar_motions,
    planar_prior,
    planar_smoothness,
    position_pin,
)
from .skeleton import Skeleton
from .sketch import Contact
from .solver_kinematics import (
    Chain,
    Posed,
    exp_rotations,
    log_rotations,
    make_chain,
    pose_local,
    pose_planar,
)
from .tolerances import TINY
from .transforms import matrices_to_quaternions, quaternions_to_matrices
from .twist import twist_pose
from .view import View

FloatArray = NDArray[np.float64]

PIN_SLIDE_WARNING = 1e-3
"""A pinned joint that strays further than this fraction of the character's height from its
pin is reported (the pins are soft terms, eq 4.6; they hold to about 1e-5 where they can)."""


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
    remap : bool
        Whether :attr:`OptimizeOptions.remap` re-solves its mapping (the lines whose keys
        ask for the ICP mapping); the others keep theirs.
    frames : (T,) float or None
        How much each frame's shape term weighs (a factor on its share of ``∫ dt``); None:
        1 in every frame. A track's lines (§4.3) each hold in the frames where they are
        ``Ω(t)``, 0 elsewhere.
    owner : int or None
        The planned line it is part of; None: its own. The solver lines of one owner (a
        track's key and shared lines) each match their own segments, and together claim
        their joints from the lines after them (:func:`_matched`); the primary line's are
        all primary.
    """

    line: BodyLine
    view: View
    s: FloatArray
    points: FloatArray
    nodes: FloatArray
    twist: FloatArray | None = None
    remap: bool = True
    frames: FloatArray | None = None
    owner: int | None = None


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
    """The optimised pose (in the matcher's form, for :func:`~sketchanim.engine.clip.
    pose_to_clip`), what the solve did, and what the user should hear about it."""

    pose: MatchedPose
    report: OptimizeReport
    warnings: tuple[str, ...] = ()
    #: Each line's mapping ``(T, G)`` at the end of the solve (the rest-pose one, or as
    #: the ICP rounds left it): where its joints' targets on the line are.
    mappings: tuple[FloatArray, ...] = ()


# --- the two steps ---------------------------------------------------------------------


class _Step:
    """One ``least_squares`` problem: evaluate residuals and the sparse Jacobian at ``x``,
    caching the last evaluation (``least_squares`` asks for both at each point)."""

    def __init__(self, name: str, n_columns: int, evaluate: Callable[[FloatArray, bool], Assembly]):
        self.name = name
        self.n_columns = n_columns
        self._evaluate = evaluate
        self._cache: tuple[bytes, Assembly] | None = None

    def assembly(self, x: FloatArray, jacobian: bool) -> Assembly:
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


def _planar_step(
    objective: Objective,
    free: Sequence[int],
    bases: dict[int, HermiteBasis],
    root_basis: HermiteBasis,
) -> tuple[_Step, list[Unknown], Unknown]:
    """Step 1: one angle per solved joint, and the root; ``E_ẋ + E_loa``."""
    unknowns, root = layout_unknowns(free, bases, 1, root_basis)

    def evaluate(x: FloatArray, jacobian: bool) -> Assembly:
        posed = _planar_posed(objective, unknowns, root, x)
        assembly = Assembly(jacobian)
        motions = planar_motions(objective, unknowns, root)
        line_terms(objective, assembly, posed, motions)
        planar_smoothness(objective, assembly, unknowns, root, x)
        loose_pull(objective, assembly, unknowns, x)
        return assembly

    return _Step("planar", root.offset + root.n_columns, evaluate), unknowns, root


def _planar_posed(
    objective: Objective, unknowns: Sequence[Unknown], root: Unknown, x: FloatArray
) -> Posed:
    theta = {u.joint: u.values(x)[:, 0] for u in unknowns}
    return pose_planar(objective.chain, objective.axes, theta, root.values(x))


def _full_step(
    objective: Objective,
    free: Sequence[int],
    bases: dict[int, HermiteBasis],
    root_basis: HermiteBasis,
    planar_local: FloatArray,
    pins: Sequence[Pin],
    twists: dict[int, FloatArray],
) -> tuple[_Step, list[Unknown], Unknown]:
    """Step 2: a 3D rotation on top of the planar one for each joint the 3D terms act on,
    and the root; the planar terms plus twist (eq 4.5) and contacts (eq 4.6)."""
    unknowns, root = layout_unknowns(free, bases, 3, root_basis)
    options = objective.options
    all_frames = np.arange(len(objective.times))

    def evaluate(x: FloatArray, jacobian: bool) -> Assembly:
        posed = pose_local(objective.chain, _turned(planar_local, unknowns, x), root.values(x))
        assembly = Assembly(jacobian)
        motions = local_motions(objective, unknowns, root, posed, x) if jacobian else []
        line_terms(objective, assembly, posed, motions)
        local_smoothness(objective, assembly, unknowns, root, posed, x)
        planar_prior(objective, assembly, unknowns, x)
        for joint, target in twists.items():
            orientation_term(
                objective,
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
            position_pin(objective, assembly, pin, posed, motions)
            held = np.broadcast_to(pin.frame, (len(frames), 3, 3))
            orientation_term(
                objective,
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

    return _Step("3D", root.offset + root.n_columns, evaluate), unknowns, root


def _turned(planar_local: FloatArray, unknowns: Sequence[Unknown], x: FloatArray) -> FloatArray:
    """The planar solve's local rotations ``(T, J, 3, 3)`` times each unknown's
    ``exp(φ_j)``."""
    local = np.array(planar_local)
    for u in unknowns:
        local[:, u.joint] = local[:, u.joint] @ exp_rotations(u.values(x))
    return local


# --- set-up ----------------------------------------------------------------------------


def _matched(
    lines: Sequence[SolverLine],
) -> tuple[list[list[Segment]], dict[int, tuple[int, Segment]]]:
    """Each line's matched segments: the ones it rotates (DESIGN.md "Several lines"), and
    which line and segment claims each joint.

    Owners (:attr:`SolverLine.owner`) are taken in order, as
    :func:`~sketchanim.engine.matcher.assign_segments` takes lines: a joint an earlier owner
    claims is not rotated again, an offset segment claims nothing, and within one line a
    joint is rotated by its first segment. The lines of one owner (a track's, each of which
    holds in its own frames) each rotate their own segments: a joint on two keys' lines is
    matched by both, each in its frames, and claimed by the first."""
    owners = [index if sl.owner is None else sl.owner for index, sl in enumerate(lines)]
    claims: dict[int, tuple[int, Segment]] = {}
    out: list[list[Segment]] = [[] for _ in lines]
    for owner in dict.fromkeys(owners):
        took: dict[int, tuple[int, Segment]] = {}
        for index in (i for i, o in enumerate(owners) if o == owner):
            own: set[int] = set()
            for seg in lines[index].line.segments:
                if seg.offset or seg.joint in claims or seg.joint in own:
                    continue
                own.add(seg.joint)
                took.setdefault(seg.joint, (index, seg))
                if not seg.degenerate:
                    out[index].append(seg)
        claims.update(took)
    return out, claims


def _loose_frames(
    lines: Sequence[SolverLine], matched: Sequence[Sequence[Segment]]
) -> dict[int, FloatArray]:
    """The joints some frames leave outside ``Ω(t)``: each matched joint's ``(T,)`` mask of
    the frames where no line holding there matches it (only a track's lines, which hold in
    some frames, leave any)."""
    if all(sl.frames is None for sl in lines):
        return {}
    n_frames = lines[0].points.shape[0]
    held: dict[int, FloatArray] = {}  # the frames where a line holding there matches it
    for sl, segs in zip(lines, matched, strict=True):
        on = np.ones(n_frames) if sl.frames is None else (sl.frames > 0).astype(np.float64)
        for seg in segs:
            held[seg.joint] = np.maximum(held.get(seg.joint, np.zeros(n_frames)), on)
    return {j: 1.0 - on for j, on in sorted(held.items()) if on.min() < 1.0}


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
    lines: Sequence[SolverLine],
    mappings: Sequence[FloatArray],
    matched: Sequence[Sequence[Segment]],
    moments: Sequence[StrokeMoments],
) -> tuple[list[tuple[SegmentIntegrals, View]], list[tuple[PointTerm, View]]]:
    """Each matched segment's eq 3.2 integrals under the lines' ``mappings`` (per line
    ``(T, G)``), and the primary root's point term when no run starts at it."""
    terms: list[tuple[SegmentIntegrals, View]] = []
    points: list[tuple[PointTerm, View]] = []
    owners = [index if sl.owner is None else sl.owner for index, sl in enumerate(lines)]
    for index, (sl, mapping, segs, mom) in enumerate(
        zip(lines, mappings, matched, moments, strict=True)
    ):
        line = sl.line
        scale = 1.0 / max(line.projected_length, TINY)
        primary = owners[index] == owners[0]
        starts_at_root = False
        for seg in segs:
            group = _anchor_group(line, seg, segs)
            absolute = primary and group == line.root_group
            starts_at_root |= absolute
            anchor = None if absolute else line.groups[group][0]
            integrals = segment_integrals(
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
            if sl.frames is not None:  # Ω(t): the line holds in its frames only
                integrals = replace(integrals, length=integrals.length * sl.frames)
            terms.append((integrals, sl.view))
        if primary and not starts_at_root:
            target = mom.point(mapping[:, line.root_group])
            points.append((PointTerm(line.root, target, scale, sl.frames), sl.view))
    return terms, points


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
    options : OptimizeOptions or None
        Weights and stopping rules (None: the defaults).

    Returns
    -------
    OptimizeResult
        Warnings name a step that stopped before it converged and a pin that lets its
        joint stray more than :data:`PIN_SLIDE_WARNING` of the character's height.

    Raises
    ------
    InputError
        For a contact the exact path would refuse (an unknown joint, one without two bones
        above it, an interval outside the clip), naming it.
    """
    options = options or OptimizeOptions()
    times = np.asarray(times, dtype=np.float64)
    n_frames = len(times)
    matched, claims = _matched(lines)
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
    segments, points = _segment_terms(lines, mappings, matched, moments)
    initial = _initial_turns(chain, exact, axes)
    objective = Objective(
        chain=chain,
        segments=segments,
        points=points,
        times=times,
        weights=trapezoid_weights(times),
        steps=np.diff(times),
        options=options,
        height=height,
        axes=axes,
        loose={j: (initial[j], mask) for j, mask in _loose_frames(lines, matched).items()},
    )

    # Step 1: the planar motion, from the exact solve's angles and root offsets.
    step, unknowns, root = _planar_step(objective, free, bases, root_basis)
    x = np.zeros(step.n_columns)
    for u in unknowns:
        x[u.offset : u.offset + u.n_columns] = u.basis.fit(initial[u.joint][:, None]).ravel()
    offsets = (exact.translations[:, tree_root] - chain.root_rest) @ plane.T
    x[root.offset : root.offset + root.n_columns] = root.basis.fit(offsets).ravel()
    x, report = step.solve(x, options)
    reports = [report]
    if options.remap is not None:
        for round_ in range(2, options.remap_rounds + 2):
            posed = _planar_posed(objective, unknowns, root, x)
            mappings = _remapped(lines, mappings, posed, options.remap)
            segments, points = _segment_terms(lines, mappings, matched, moments)
            objective = replace(objective, segments=segments, points=points)
            step, unknowns, root = _planar_step(objective, free, bases, root_basis)
            x, report = step.solve(x, options)
            reports.append(replace(report, name=f"planar (round {round_})"))
    planar = _planar_posed(objective, unknowns, root, x)
    root_values = root.values(x)
    root_coefficients = x[root.offset : root.offset + root.n_columns]

    # Step 2: twist cans and pins, on full 3D rotations.
    claimed = {j: index for j, (index, _) in claims.items()}
    twists, twisted_local = _twist_targets(skeleton, lines, chain, planar, exact, claimed)
    ground_plans: list[PinPlan] = []
    if ground is not None:
        group_points = [
            np.stack([m.point(mp[:, g]) for g in range(mp.shape[1])], axis=1)
            for m, mp in zip(moments, mappings, strict=True)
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
    if pins or twists:
        # The 3D step frees what its terms act on: each pinned limb and each twisted line's
        # joints; every other joint keeps its planar solution.
        free3 = sorted({j for p in plans for j in p.limb} | set(twists))
        for plan in plans:  # a pinned limb moves on a finer spline inside its pin
            held = times[plan.frames]
            for j in plan.limb:
                nodes = refined_nodes(
                    bases[j].nodes, float(held[0]), float(held[-1]), options.pin_node_spacing
                )
                bases[j] = hermite_weights(nodes, times)
        full, unknowns3, root3 = _full_step(
            objective, free3, bases, root_basis, planar.local, pins, twists
        )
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
        final_local = _turned(planar.local, unknowns3, x3)
        root_values = root3.values(x3)

    warnings = [
        f"--solver optimize: the {r.name} step stopped after {r.evaluations} evaluations "
        "before it converged; its result is used as it is"
        for r in reports
        if r.status == 0
    ]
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
        rounds=1 + (options.remap_rounds if options.remap is not None else 0),
    )
    return OptimizeResult(
        pose=pose, report=report_out, warnings=tuple(warnings), mappings=tuple(mappings)
    )


def _remapped(
    lines: Sequence[SolverLine], mappings: Sequence[FloatArray], posed: Posed, remap: Remap
) -> list[FloatArray]:
    """Each line's mapping re-solved per frame by ``remap`` (the ICP seam, eq 3.3), for
    the lines that ask for it. A secondary line's line of action is handed over moved so
    that it passes through its root joint, as the exact matcher moves it (it dictates shape,
    not position). ``remap`` reads parameters as normalised arc length along the polyline it
    is given; the dynamic line's own parameters ``sl.s`` need not be (a line between two
    keys is not drawn at an even pace), so they are carried there and back through each
    frame's arc length."""
    out = []
    for index, (sl, mapping) in enumerate(zip(lines, mappings, strict=True)):
        if not sl.remap:
            out.append(mapping)
            continue
        groups = [g[0] for g in sl.line.groups]
        bones = sl.view.project(posed.positions[:, groups])
        root = sl.line.root_group
        new = np.empty_like(mapping)
        for t in range(len(mapping)):
            points = np.asarray(sl.points[t])
            if index > 0:
                on_line = [np.interp(mapping[t, root], sl.s, points[:, k]) for k in (0, 1)]
                points = points + (bones[t, root] - np.array(on_line))
            steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
            arc = np.concatenate([[0.0], np.cumsum(steps)])
            if not arc[-1] > 0:  # a line drawn as a point: nothing to map onto
                new[t] = mapping[t]
                continue
            arc /= arc[-1]
            found = remap(points, bones[t], np.interp(mapping[t], sl.s, arc))
            new[t] = np.interp(found, arc, sl.s)
        out.append(new)
    return out


def _twist_targets(
    skeleton: Skeleton,
    lines: Sequence[SolverLine],
    chain: Chain,
    planar: Posed,
    exact: MatchedPose,
    claimed: dict[int, int],
) -> tuple[dict[int, FloatArray], FloatArray]:
    """Eq 4.5's targets ``q_j^can(t)``: the planar solve twisted by the cans as the exact
    path twists (:func:`~sketchanim.engine.twist.twist_pose`), for every joint a line with
    cans turns; and the twisted pose's local rotations ``(T, J, 3, 3)``."""
    twists = [sl.twist for sl in lines]
    if not any(t is not None and np.any(t) for t in twists):
        return {}, planar.local
    local = np.array(quaternions_to_matrices(exact.rotations))
    local[:, list(chain.joints)] = planar.local[:, list(chain.joints)]
    quats = matrices_to_quaternions(local)
    translations = np.array(exact.translations)
    translations[:, chain.tree_root] = planar.positions[:, chain.tree_root]
    twisted, _ = twist_pose(
        skeleton, quats, translations, [sl.line for sl in lines], twists, claimed
    )
    twisted_local = quaternions_to_matrices(twisted)
    posed = pose_local(chain, twisted_local, np.zeros((len(exact.rotations), 2)))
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
