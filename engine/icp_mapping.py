"""ICP re-mapping of a body line's joints onto its line of action (§3.5, §3.5.1, eq 3.3).

By default joint group ``g`` of a body line maps to ``s_g``, its cumulative projected rest
length (DESIGN.md "Mapping"): the line is read as if drawn with the body's own rhythm. A
line drawn with another rhythm — the upper S of a stance drawn large and the lower one
small, so the legs fill only the bottom of the stroke (Fig 3-9) — then puts the joints where
the animator did not mean them. The iterative closest point method of §3.5.1 finds the
mapping from the drawing instead:

1. start from the exact solution (the rigid pose the arc-length mapping gives);
2. re-map: solve eq 3.3 for the parameters ``s`` given the projected joints
   (:func:`solve_mapping`);
3. solve the pose with that mapping (the exact matcher, rigid bones, as problem 3.2 solves
   for bone angles only), project its joints, and go back to 2 until the mapping moves
   less than :data:`ICP_TOLERANCE` or :data:`ICP_MAX_ITERATIONS` passes
   (:func:`icp_mappings`).

Symbols (one body line of ``J`` joint groups, one line of action)

    x(s)      the line of action, ``s`` its normalised arc length (0 at the body line's
              ``from`` end), the polyline through the samples
    L         its length, pixels
    b_i       the projected position of joint group ``i`` in the current pose, pixels
    l_i       the length of bone ``i`` (``b_i`` to ``b_{i+1}``): its projected length in
              that pose, pixels
    s_i       the parameter group ``i`` maps to; bone ``i`` covers ``[s_i, s_{i+1}]``
    κ(s)      the line's curvature: turning angle per unit of ``s`` (radians), smoothed

Eq 3.3 as solved here (every term a residual of ``scipy.optimize.least_squares``, bounded
to ``0 ≤ s_i ≤ 1``; distances are fractions of ``L`` so the weights do not depend on the
size of the drawing):

    E_x  = w_x Σ_i ‖b_i − x(s_i)‖² / L²
    E_κ  = w_κ Σ_i ( ∫_{s_i}^{s_{i+1}} φ_i(s) |κ(s)| ds )²,  φ_i = 4u(1 − u),
           u = (s − s_i)/(s_{i+1} − s_i)
    E_C  = w_C Σ_i log²( (s_{i+1} − s_i) L / l_i )  +  w_< Σ_i min(0, s_{i+1} − s_i − δ)²
    E_tip = w_tip ( s_0² + (1 − s_{J−1})² )

How the thesis' terms are read (§3.5.1 leaves their exact form open):

- ``E_κ``. The thesis penalises the curvature ``‖∂²x_loa/∂s²‖²`` under the warping
  function ``w(s)``, which is piecewise linear, one piece per rigid bone, so that *bones*
  avoid covering high-curvature areas: a corner of the drawing is a joint of the skeleton.
  Taken at the joints' parameters alone, the penalty would push the joints *off* the
  corners, the opposite, so it is taken over each bone's interval instead, weighted by a
  window ``φ`` that vanishes at the bone's two joints: a corner costs nothing at a joint
  and most at the middle of a bone. A drawn polyline's curvature is concentrated in its
  vertices (a sum of deltas, whose square has no integral), so the curvature is smoothed
  over :attr:`MappingWeights.kernel` of the line, and the squared curvature becomes the
  square of the (windowed) turning angle the bone covers — in radians, whatever the size
  or sharpness of the corner, and about twice the angle the straight bone makes with the
  line there (the tangent error of eq 3.2).
- ``E_C``. The thesis' connectivity term ``w_C ‖s_{i+1} − s_i‖²`` keeps the bones of the
  tree together: in its piecewise-linear warping (a head and a tail parameter per bone)
  it pulls one bone's tail and the next bone's head together, so the mapping jumps only
  where the drawing asks (the hole at the pelvis of Fig 3-9). Taken literally here, with
  one parameter per joint, it would pull each joint onto the next and shrink the mapping
  to a point. One parameter per joint group keeps the bones connected by construction;
  what is left of the term is its purpose: each bone's interval spans what the rigid bone
  spans, ``l_i/L`` (a longer interval is a jump, the gap the rigid bone leaves; a shorter
  one overlaps the next bone). It is a log ratio, so a bone covering twice its span costs
  what one covering half of it does, and no bone collapses to a point. A one-sided term
  ``w_<`` keeps the parameters increasing by at least ``δ`` = :data:`MIN_SPACING` (the
  bones in the tree's order along the line), and the result is made strictly increasing
  in ``[0, 1]`` whatever the weights.
- ``E_tip``. "We expect the head and foot to remain close to the tips of the line (and be
  less flexible)": the body line's two ends are pulled toward the stroke's ends.
- ``E_x`` is the thesis' distance term; alone it lets the mapping slide along the line
  (Fig 3-9, third image): the other terms are the priors that stop it.

The loop (:func:`icp_mappings`) takes the exact matcher as problem 3.2's solver, with rigid
bones (``stretch=False``, :func:`rigid_pose_projector`): the mapping is where the body's
bones, at their own length, lie along the drawing. The pose written is then matched at
that mapping as at any other: with squash and stretch on, the joints land on the line at
the parameters found, so the parts of the body drawn at its size keep their length, and
the bones stretch only where the rigid fit left a gap. A line drawn longer than the body
as a whole is therefore not covered end to end (the ends farthest from the line's root fall
short of the stroke's tips, where the matcher's rigid chain could not reach); the default
mapping's even stretch is what such a line means.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .body_line import BodyLine
from .matcher import LineTargets, match_skeleton
from .skeleton import Skeleton, world_matrices
from .strokes import arc_length_parameter, polyline_length, sample_polyline
from .tolerances import TINY
from .view import View

FloatArray = NDArray[np.float64]

#: The least spacing of two consecutive joint parameters (of the line's length): the
#: mapping stays strictly increasing, the tree's order along the line.
MIN_SPACING = 1e-4
#: The ICP loop stops when no joint parameter moved more than this in a pass.
ICP_TOLERANCE = 1e-4
#: The most passes of the ICP loop (re-map, re-solve the pose) a key line takes.
ICP_MAX_ITERATIONS = 50
#: Uniform samples of the line of action its curvature is measured on.
CURVATURE_SAMPLES = 1024
#: Quadrature points per bone for the curvature a bone covers (the smoothed curvature is
#: several of their spacings wide for bones down to a twentieth of the line).
BONE_QUADRATURE = 33


@dataclass(frozen=True)
class MappingWeights:
    """The weights of eq 3.3 (:func:`solve_mapping`); distances are fractions of the line's
    length, parameters fractions of it, angles radians.

    Attributes
    ----------
    distance : float
        ``w_x``: each joint toward the line at its parameter (the closest-point term).
        Default 1.
    curvature : float
        ``w_κ``: a bone covering a turn of the line. Default 0.05: a bone whose middle
        covers a right-angle corner costs as much as a joint a third of the line off it,
        one covering a turn of a fifth of a radian (a tenth of a gentle S) as one 3 % off.
    connectivity : float
        ``w_C``: each bone's interval toward the span of the rigid bone. Default 0.3: a
        bone covering 10 % more than its span costs as much as a joint 5 % of the line
        off it, one covering twice its span as one 38 % off.
    tips : float
        ``w_tip``: the body line's ends toward the stroke's ends. Default 1, as strong as
        the distances (the ends are the least flexible part of the mapping).
    order : float
        ``w_<``: consecutive parameters closer than :data:`MIN_SPACING` (or reversed).
        Default 10⁴, a wall.
    kernel : float
        The width (standard deviation) of the curvature's smoothing, a fraction of the
        line's length. Default 0.01: a corner drawn in one sample spreads over about 4 %
        of the line, the pen's wobble is averaged out.
    """

    distance: float = 1.0
    curvature: float = 0.05
    connectivity: float = 0.3
    tips: float = 1.0
    order: float = 1e4
    kernel: float = 0.01

    def __post_init__(self) -> None:
        for name in ("distance", "curvature", "connectivity", "tips", "order"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} weight must be non-negative")
        if not self.kernel > 0:
            raise ValueError("the curvature kernel must be positive")


DEFAULT_WEIGHTS = MappingWeights()


def curvature_profile(loa: FloatArray, kernel: float) -> tuple[FloatArray, FloatArray]:
    """The smoothed curvature ``κ(s)`` of a line of action: turning angle per unit of its
    normalised arc length (radians), on :data:`CURVATURE_SAMPLES` + 1 uniform parameters.

    The line is resampled uniformly, each interior sample's turning angle spread by a
    Gaussian ``kernel`` (a fraction of the length) wide; signed, so the pen's wobble cancels
    before the magnitude is taken. A straight line gives 0 everywhere; a circle drawn end
    to end, 2π.

    Returns
    -------
    grid : (CURVATURE_SAMPLES + 1,) parameters in [0, 1]
    kappa : (CURVATURE_SAMPLES + 1,) ``|κ|`` there, radians per unit ``s``
    """
    grid = np.linspace(0.0, 1.0, CURVATURE_SAMPLES + 1)
    dense = sample_polyline(loa, arc_length_parameter(loa), grid)
    step = np.diff(dense, axis=0)
    heading = np.arctan2(step[:, 1], step[:, 0])
    turn = np.zeros(len(grid))
    turn[1:-1] = (np.diff(heading) + np.pi) % (2.0 * np.pi) - np.pi
    from scipy.ndimage import gaussian_filter1d  # (here: only an ICP conversion needs it)

    spacing = 1.0 / CURVATURE_SAMPLES
    smoothed = gaussian_filter1d(turn / spacing, kernel / spacing, mode="constant")
    return grid, np.abs(smoothed)


def solve_mapping(
    loa: FloatArray,
    bones: FloatArray,
    s0: FloatArray,
    weights: MappingWeights | None = None,
) -> FloatArray:
    """The joint parameters ``s`` on a line of action that minimise eq 3.3 (see the module
    docstring for its terms), from ``s0``.

    Independent of any pose solver: it takes the projected joints of whatever pose the
    caller has (the exact matcher's in :func:`icp_mappings`, an optimiser's between its
    outer iterations).

    Parameters
    ----------
    loa : (M, 2) float, pixels
        The line of action, ordered from the body line's ``from`` end; ``s`` is its
        normalised arc length (the polyline through the samples). At least two distinct
        points.
    bones : (J, 2) float, pixels
        The projected joint groups of the body line in line order (``from`` first), J ≥ 2.
    s0 : (J,) float
        The starting parameters (clipped into [0, 1]).
    weights : MappingWeights or None
        None: :data:`DEFAULT_WEIGHTS`.

    Returns
    -------
    (J,) float
        Strictly increasing (by at least :data:`MIN_SPACING`, within [0, 1]).

    Examples
    --------
    Joints lying on a straight line at its quarter points map there: on
    ``(0, 0) → (100, 0)``, the bones ``(0, 0), (25, 0), (50, 0), (75, 0), (100, 0)`` from any
    nearby start give ``s = 0, 0.25, 0.5, 0.75, 1``.
    """
    w = weights or DEFAULT_WEIGHTS
    loa = np.asarray(loa, dtype=np.float64)
    bones = np.asarray(bones, dtype=np.float64)
    n_joints = len(bones)
    length = max(polyline_length(loa), TINY)
    params = arc_length_parameter(loa)
    spans = np.maximum(np.linalg.norm(np.diff(bones, axis=0), axis=1) / length, MIN_SPACING)
    grid, kappa = curvature_profile(loa, w.kernel)
    u = np.linspace(0.0, 1.0, BONE_QUADRATURE)
    window = 4.0 * u * (1.0 - u)  # φ: 0 at the joints, 1 mid-bone
    quadrature = np.full(BONE_QUADRATURE, 1.0 / (BONE_QUADRATURE - 1))
    quadrature[[0, -1]] *= 0.5  # the trapezoid rule
    sqrt = {name: np.sqrt(getattr(w, name)) for name in ("distance", "curvature", "tips")}
    sqrt_c, sqrt_order = np.sqrt(w.connectivity), np.sqrt(w.order)

    def residuals(s: FloatArray) -> FloatArray:
        at = sample_polyline(loa, params, s)
        gap = np.diff(s)
        low, high = np.minimum(s[:-1], s[1:]), np.maximum(s[:-1], s[1:])
        along = low[:, None] + u[None, :] * (high - low)[:, None]  # (J-1, Q)
        covered = (np.interp(along, grid, kappa) * window) @ quadrature * (high - low)
        return np.concatenate(
            [
                sqrt["distance"] * ((bones - at) / length).ravel(),  # E_x
                sqrt["curvature"] * covered,  # E_κ
                sqrt_c * np.log(np.maximum(gap, MIN_SPACING) / spans),  # E_C
                sqrt_order * np.minimum(gap - MIN_SPACING, 0.0),  # the tree's order
                sqrt["tips"] * np.array([s[0], 1.0 - s[-1]]),  # E_tip
            ]
        )

    from scipy.optimize import least_squares  # (here: only an ICP conversion needs it)

    start = np.clip(np.asarray(s0, dtype=np.float64), 0.0, 1.0)
    solution = least_squares(
        residuals, start, bounds=(0.0, 1.0), method="trf", xtol=1e-10, ftol=1e-12, gtol=1e-12
    )
    return strictly_increasing(solution.x, n_joints)


def strictly_increasing(s: FloatArray, n_joints: int) -> FloatArray:
    """``s`` moved as little as a forward and a backward pass can so that consecutive values
    differ by at least :data:`MIN_SPACING` within [0, 1] (``n_joints`` of them)."""
    out = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    floor = np.arange(n_joints) * MIN_SPACING
    out = np.maximum.accumulate(out - floor) + floor  # each at least the one before + gap
    ceiling = 1.0 - floor[::-1]
    out = np.minimum(out, ceiling)
    out = (np.minimum.accumulate((out - floor)[::-1])[::-1]) + floor
    return np.clip(out, floor, ceiling)


@dataclass(frozen=True)
class IcpResult:
    """The mappings the ICP loop settled on, one per line of action.

    Attributes
    ----------
    mappings : (K, J) float
        Each line's joint parameters.
    iterations : (K,) int
        The passes each took.
    settled : (K,) bool
        Whether it moved less than the tolerance in its last pass (else it stopped at the
        cap).
    """

    mappings: FloatArray
    iterations: NDArray[np.int64]
    settled: NDArray[np.bool_]


def icp_mappings(
    project_rigid_pose: Callable[[FloatArray], FloatArray],
    lines_of_action: Sequence[FloatArray],
    arc_length: FloatArray,
    *,
    weights: MappingWeights | None = None,
    tolerance: float = ICP_TOLERANCE,
    max_iterations: int = ICP_MAX_ITERATIONS,
) -> IcpResult:
    """The ICP loop of §3.5.1 over ``K`` lines of action of one body line.

    Parameters
    ----------
    project_rigid_pose : callable
        ``(K', J, 2)`` targets (each line of action at its current parameters) →
        ``(K', J, 2)`` the projected joint groups of the pose solved for them (the exact
        matcher with rigid bones, vectorised over the lines).
    lines_of_action : sequence of (M_k, 2)
        Oriented from the body line's ``from`` end.
    arc_length : (J,) float
        The default mapping, the start.
    """
    loas = [np.asarray(p, dtype=np.float64) for p in lines_of_action]
    n_lines = len(loas)
    params = [arc_length_parameter(p) for p in loas]
    mappings = np.tile(np.asarray(arc_length, dtype=np.float64), (n_lines, 1))
    iterations = np.zeros(n_lines, dtype=np.int64)
    settled = np.zeros(n_lines, dtype=bool)
    active = np.arange(n_lines)
    for _ in range(max_iterations):
        if not active.size:
            break
        targets = np.stack([sample_polyline(loas[k], params[k], mappings[k]) for k in active])
        joints = project_rigid_pose(targets)
        still = []
        for k, bones in zip(active, joints, strict=True):
            iterations[k] += 1
            if not np.all(np.isfinite(bones)):  # a joint behind a perspective eye
                settled[k] = True
                continue
            new = solve_mapping(loas[k], bones, mappings[k], weights)
            moved = float(np.max(np.abs(new - mappings[k])))
            mappings[k] = new
            if moved < tolerance:
                settled[k] = True
            else:
                still.append(k)
        active = np.array(still, dtype=np.intp)
    return IcpResult(mappings=mappings, iterations=iterations, settled=settled)


def rigid_pose_projector(
    skeleton: Skeleton, line: BodyLine, view: View
) -> Callable[[FloatArray], FloatArray]:
    """Problem 3.2's pose for :func:`icp_mappings`: targets ``(K, J, 2)`` (the body line's
    groups on ``K`` lines of action) → the projected groups ``(K, J, 2)`` of the exact
    matcher's rigid pose (``stretch=False``, the line alone, primary).

    A segment the matcher carries rigidly instead of matching it (the root's offset: the
    pelvis to the thigh, Fig 3-5) displaces every group beyond it by where its child lands
    off its target; that displacement is taken out, so the distances measure how the
    matched bones follow the line, not the offset the line cannot move.
    """
    heads = [group[0] for group in line.groups]
    beyond = []  # (offset child group, the groups on its far side)
    for seg in line.segments:
        if seg.offset:
            side = range(seg.child_group + 1) if seg.child_group < seg.parent_group else None
            far = side if side is not None else range(seg.child_group, len(heads))
            beyond.append((seg.child_group, seg.parent_group, np.array(far, dtype=np.intp)))

    def project(targets: FloatArray) -> FloatArray:
        pose = match_skeleton(skeleton, [LineTargets(line, view, targets)], stretch=False)
        scales = np.broadcast_to(skeleton.scales, pose.translations.shape)
        world = world_matrices(skeleton, pose.rotations, pose.translations, scales)
        joints = view.project(world[:, heads][..., :3, 3])
        for child, parent, far in beyond:
            off = joints[:, child] - targets[:, child]
            chord = targets[:, child] - targets[:, parent]
            along = chord / np.maximum(np.linalg.norm(chord, axis=-1, keepdims=True), TINY)
            across = off - np.sum(off * along, axis=-1, keepdims=True) * along
            joints[:, far] -= across[:, None]
        return joints

    return project
