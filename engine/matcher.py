"""The exact dynamic line matcher (§5.4.1), vectorised over frames.

Every frame starts from the rest pose (no drift). The primary line's root is translated in
its action plane onto its stroke; then, walking the joints parents first, each joint that a
body-line segment claims is rotated about the view direction ``f`` so its bone follows the
line, and the bone's child joint is moved along the bone so its length matches too (eq 5.10,
squash and stretch). The target of a segment on the canvas is the projection of its parent
joint plus the stroke's chord ``x(s_child) − x(s_parent)``: where the parent lies on the
stroke that is the stroke point itself, after an offset (or for a secondary line) the chord
is carried rigidly with the joint, which is how a line of action dictates shape rather than
position (§3.1, Fig 3-5).

Orthographic views are solved exactly by eq 5.10 (``l(t) = l(0)·a(t)/a(0)``, the erratum
for eq 5.11). In a perspective view the bone rotation about ``f`` and its length are solved
in closed form so the child joint projects exactly onto its target pixel: the rotated,
scaled bone sweeps a cone with its apex at the parent joint, and the target pixel's ray
meets that cone where a quadratic vanishes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .body_line import BodyLine, Segment
from .skeleton import Skeleton
from .tolerances import (
    CONE_BEHIND_FRACTION,
    CONE_DISCRIMINANT_FRACTION,
    CONE_LINEAR_FRACTION,
    END_ON_FRACTION,
    MIN_DEPTH_FRACTION,
    TINY,
    ZERO_LENGTH_PX,
)
from .transforms import axis_angle_quaternions, axis_rotation_matrices, multiply_quaternions
from .twist import twist_pose
from .view import ORTHOGRAPHIC, View

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LineTargets:
    """One body line and where its groups go on the canvas over time.

    Attributes
    ----------
    line : BodyLine
    view : View
    points : (T, G, 2) float, pixels
        The dynamic line of action evaluated at the line's group parameters ``line.s``.
    twist : (T, G) float, radians, or None
        The twist field ``γ(s, t)`` at the groups (:mod:`sketchanim.engine.twist`); None
        for a line without twist cans.
    """

    line: BodyLine
    view: View
    points: FloatArray
    twist: FloatArray | None = None


@dataclass(frozen=True)
class MatchedPose:
    """The matcher's result: local transforms per frame.

    Attributes
    ----------
    rotations : (T, J, 4) local rotations, xyzw unit quaternions
    translations : (T, J, 3) local translations, metres
    stretched : tuple of (parent, child)
        Joint pairs whose bone length was solved: ``child``'s local translation (in
        ``parent``'s frame) was set so the child lands on its target.
    claimed : dict joint -> line index
        Which line rotated (or kept at rest, as degenerate) each claimed joint.
    inexact_frames : int
        Perspective frames where a target ray missed the bone's cone, so the child was
        placed at its rest depth instead (its pixel is still exact; the rotation is then
        not purely about ``f``).
    idle_lines : tuple of int
        Lines left with nothing to match (every segment claimed by earlier lines).
    angles : dict joint -> (T,) float, radians
        The turn about its view's ``f`` each joint was given relative to its parent (the
        solved ``θ`` of a claimed joint, the given one of an eased joint): its local rotation
        is that turn about the parent's image of ``f``, composed before its rest rotation.
    """

    rotations: FloatArray
    translations: FloatArray
    stretched: tuple[tuple[int, int], ...]
    claimed: dict[int, int] = field(default_factory=dict)
    inexact_frames: int = 0
    idle_lines: tuple[int, ...] = ()
    angles: dict[int, FloatArray] = field(default_factory=dict)


@dataclass(frozen=True)
class EasedJoints:
    """Joints whose pose is given rather than solved (a track's joints joining or leaving
    its line, :mod:`sketchanim.engine.tracks`).

    Attributes
    ----------
    axis : (3,) float
        The world axis the turns are about: the view's ``f`` (the same array object, so
        turns about it compose as angles).
    line : int
        The index of the line (in the matcher's targets) they belong to: no later line
        claims them or ``held``.
    angles : dict joint -> (T,) float, radians
        Each joint's turn about ``axis`` relative to its parent, as :attr:`MatchedPose.angles`.
    translations : dict joint -> (T, 3) float
        Local translations set as given (a stretched bone's child easing back to its rest
        length).
    held : frozenset of int
        Joints kept at rest for the line (a track's joints off its line at that time).
    """

    axis: FloatArray
    line: int
    angles: dict[int, FloatArray] = field(default_factory=dict)
    translations: dict[int, FloatArray] = field(default_factory=dict)
    held: frozenset[int] = frozenset()


def assign_segments(
    lines: Sequence[BodyLine], reserved: Mapping[int, int] | None = None
) -> dict[int, tuple[int, Segment]]:
    """Which line and segment rotates each joint (DESIGN.md "Several lines").

    Lines are taken in order (the caller sorts them root-side first); a joint claimed by an
    earlier line, rotated or kept at rest as degenerate, is not rotated again, and an offset
    segment claims nothing. A joint ``reserved`` for line ``i`` (a track's joint off its
    current line) is claimed by no line after ``i``.
    """
    reserved = reserved or {}
    claims: dict[int, tuple[int, Segment]] = {}
    for index, line in enumerate(lines):
        for seg in line.segments:
            if seg.offset or seg.joint in claims or reserved.get(seg.joint, index) < index:
                continue
            claims[seg.joint] = (index, seg)
    return claims


class _Turn:
    """The world rotation a joint has accumulated from the turns of its claimed ancestors.

    Turns about one view axis compose by adding angles, so a skeleton posed in one view is
    tracked as an angle per frame about a fixed axis (cheap); turns about several axes (lines
    in several views) fall back to ``(T, 3, 3)`` matrices.
    """

    __slots__ = ("axis", "angle", "matrix", "_cos", "_sin", "_skew")

    def __init__(
        self,
        axis: FloatArray | None = None,
        angle: FloatArray | None = None,
        matrix: FloatArray | None = None,
    ):
        self.axis = axis
        self.angle = angle
        self.matrix = matrix
        if angle is not None and axis is not None:
            self._cos = np.cos(angle)[:, None]
            self._sin = np.sin(angle)[:, None]
            x, y, z = axis
            self._skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])

    @property
    def identity(self) -> bool:
        return self.angle is None and self.matrix is None

    def then(self, axis: FloatArray, angle: FloatArray) -> _Turn:
        """This turn followed by a world turn of ``angle (T,)`` about ``axis (3,)``."""
        if self.identity:
            return _Turn(axis=axis, angle=angle)
        if self.matrix is None and self.axis is axis:
            assert self.angle is not None
            return _Turn(axis=axis, angle=self.angle + angle)
        return _Turn(matrix=axis_rotation_matrices(axis, angle) @ self.as_matrix())

    def as_matrix(self) -> FloatArray:
        if self.matrix is not None:
            return self.matrix
        assert self.axis is not None and self.angle is not None
        return axis_rotation_matrices(self.axis, self.angle)

    def apply(self, vector: FloatArray, n_frames: int) -> FloatArray:
        """Turn one rest vector ``(3,)`` (Rodrigues) in every frame; returns ``(T, 3)``."""
        v = np.asarray(vector, dtype=np.float64)
        if self.identity:
            return np.broadcast_to(v, (n_frames, 3))
        if self.matrix is not None:
            return self.matrix @ v
        k = self.axis
        assert k is not None
        cross = self._skew @ v
        along = (v @ k) * k
        return (v - along) * self._cos + cross * self._sin + along

    def apply_each(self, vectors: FloatArray) -> FloatArray:
        """Turn one vector a frame, ``(T, 3)`` (Rodrigues, or the matrices)."""
        return vectors if self.identity else self._each(vectors, inverse=False)

    def inverse_apply(self, vectors: FloatArray) -> FloatArray:
        """Undo the turn (never the identity: a claimed joint has turned) on ``(T, 3)``."""
        return self._each(vectors, inverse=True)

    def _each(self, vectors: FloatArray, *, inverse: bool) -> FloatArray:
        if self.matrix is not None:
            return np.einsum("tji,tj->ti" if inverse else "tij,tj->ti", self.matrix, vectors)
        k = self.axis
        assert k is not None
        cross = vectors @ self._skew.T
        along = (vectors @ k)[:, None] * k
        sin = -self._sin if inverse else self._sin  # the reverse turn: sin(−θ) = −sin θ
        return (vectors - along) * self._cos + cross * sin + along

    def local_axis(self, axis: FloatArray, parent_rest: FloatArray, n_frames: int) -> FloatArray:
        """A world axis in the parent's local frame: ``U_rest^T G^T axis``, ``(3,)`` when
        this turn is about the same axis (it then leaves the axis alone), else ``(T, 3)``."""
        if self.identity or (self.matrix is None and self.axis is axis):
            return parent_rest.T @ axis
        return self.inverse_apply(np.broadcast_to(axis, (n_frames, 3))) @ parent_rest


def match_skeleton(
    skeleton: Skeleton,
    targets: Sequence[LineTargets],
    *,
    stretch: bool = True,
    eased: Sequence[EasedJoints] = (),
) -> MatchedPose:
    """Solve the pose of every frame so the body lines follow their dynamic lines.

    Parameters
    ----------
    skeleton : Skeleton
    targets : sequence of LineTargets, all with the same T
        Sorted root-side first; the first is the primary line (its root touches its stroke),
        the others are secondary (they match shape where the lines above put their roots).
    stretch : bool
        Solve bone lengths (squash and stretch, eq 5.10); False keeps rest lengths and
        matches directions only.
    eased : sequence of EasedJoints
        Joints turned by given angles and translations set as given, in place of the rest
        pose, where no earlier line claims them (its claim wins); the joints below them are
        matched from where they put them, and no later line claims them.

    Notes
    -----
    A turn of joint ``j`` about a world axis ``f`` is, in its parent's frame, a turn about
    ``U_p^T f`` (``U_p`` the parent's world rotation), composed before its rest rotation.
    That is exact where the parents' world frames are rotations times a uniform scale (every
    rig we know); a parent with non-uniform world scale would need shear to turn a child
    rigidly, which a TRS joint cannot hold.
    """
    if not targets:
        raise ValueError("match_skeleton needs at least one line")
    n_frames = targets[0].points.shape[0]
    parents = skeleton.parents
    rest_world = skeleton.rest_world_matrices()
    rest_pos = rest_world[:, :3, 3]
    rest_linear = rest_world[:, :3, :3]
    rest_frame = _orthonormal_factors(rest_linear)
    rest_inverse = np.linalg.inv(rest_linear)

    lines = [t.line for t in targets]
    reserved = {j: e.line for e in eased for j in (*e.held, *e.angles)}
    claims = assign_segments(lines, reserved)
    idle = tuple(i for i in range(len(lines)) if not any(li == i for li, _ in claims.values()))

    rotations = np.empty((n_frames, skeleton.n_joints, 4))
    rotations[:] = skeleton.rotations
    translations = np.empty((n_frames, skeleton.n_joints, 3))
    translations[:] = skeleton.translations

    # The primary line's root touches its stroke: translate its tree's root in the action
    # plane (the plane through the line's rest root with normal f).
    primary = targets[0]
    root = primary.line.root
    tree_root = skeleton.ancestors(root)[-1]
    on_plane = primary.view.unproject(primary.points[:, primary.line.root_group], rest_pos[root])
    translations[:, tree_root] += on_plane - rest_pos[root]

    # Joints whose world position the solve needs: claimed joints, their segment children,
    # each line's root, and all their ancestors.
    wanted: set[int] = set()
    for j, (_, seg) in claims.items():
        wanted.update(skeleton.ancestors(j))
        wanted.update(skeleton.ancestors(seg.child))
    for line in lines:
        wanted.update(skeleton.ancestors(line.root))
    given: dict[int, tuple[FloatArray, FloatArray]] = {}  # joint -> (axis, angles)
    placed: dict[int, FloatArray] = {}  # joint -> its given local translations
    lengthened = {seg.child for _, seg in claims.values() if stretch and not seg.degenerate}
    for ease in eased:
        for j, angle in ease.angles.items():
            if j not in claims:
                given[j] = (ease.axis, angle)
                wanted.update(skeleton.ancestors(j))
        for j, moved in ease.translations.items():
            if j in lengthened:  # a line solves its length
                continue
            placed[j] = moved
            translations[:, j] = moved
            wanted.update(skeleton.ancestors(j))
    rest_linear_t = rest_linear.transpose(0, 2, 1)
    angles: dict[int, FloatArray] = {}

    turns: dict[int, _Turn] = {}
    positions: dict[int, FloatArray] = {}
    solved: dict[int, FloatArray] = {}  # child joint -> its solved world position
    stretched: list[tuple[int, int]] = []
    inexact = 0
    no_turn = _Turn()
    for j in sorted(wanted):
        p = int(parents[j])
        parent_turn = turns.get(p, no_turn) if p >= 0 else no_turn
        if j in solved:
            pos = solved[j]
        elif p < 0:
            pos = translations[:, j]
        elif j in placed:  # a given length: the rest offset in the parent's frame, moved
            pos = positions[p] + parent_turn.apply_each(placed[j] @ rest_linear_t[p])
        else:
            pos = positions[p] + parent_turn.apply(rest_pos[j] - rest_pos[p], n_frames)
        turn = parent_turn
        claim = claims.get(j)
        if j in given:
            f, theta = given[j]
            turn = parent_turn.then(f, theta)
            axis = f if p < 0 else parent_turn.local_axis(f, rest_frame[p], n_frames)
            rotations[:, j] = multiply_quaternions(
                axis_angle_quaternions(axis, theta), skeleton.rotations[j]
            )
            angles[j] = theta
        elif claim is not None and not claim[1].degenerate:
            line_index, seg = claim
            tgt = targets[line_index]
            view = tgt.view
            child = seg.child
            bone = parent_turn.apply(rest_pos[child] - rest_pos[j], n_frames)
            chord = tgt.points[:, seg.child_group] - tgt.points[:, seg.parent_group]
            theta, child_pos, k, missed = solve_bone(view, pos, bone, chord, stretch=stretch)
            angles[j] = theta
            inexact += missed
            f = view.forward
            turn = parent_turn.then(f, theta)
            axis = f if p < 0 else parent_turn.local_axis(f, rest_frame[p], n_frames)
            rotations[:, j] = multiply_quaternions(
                axis_angle_quaternions(axis, theta), skeleton.rotations[j]
            )
            if stretch:
                # The child's local translation, in the frame of its parent (the bottom of
                # the group), so it lands exactly on its solved position.
                mid = int(parents[child])
                if mid == j and not missed:
                    # The solved bone is the turned rest bone scaled by k (eq 5.10).
                    translations[:, child] = translations[:, child] * k[:, None]
                else:
                    mid_pos = pos + turn.apply(rest_pos[mid] - rest_pos[j], n_frames)
                    local = turn.inverse_apply(child_pos - mid_pos)
                    translations[:, child] = local @ rest_inverse[mid].T
                solved[child] = child_pos
                stretched.append((mid, child))
        turns[j] = turn
        positions[j] = pos

    claimed = {j: li for j, (li, _) in claims.items()}
    stretched.extend((int(parents[j]), j) for j in placed)
    # The differential twist of eq 5.12, about each bone the line solved.
    rotations, translations = twist_pose(
        skeleton, rotations, translations, lines, [t.twist for t in targets], claimed
    )
    return MatchedPose(
        rotations=rotations,
        translations=translations,
        stretched=tuple(stretched),
        claimed=claimed,
        inexact_frames=inexact,
        idle_lines=idle,
        angles=angles,
    )


def solve_bone(
    view: View,
    pivot: FloatArray,
    bone: FloatArray,
    chord_px: FloatArray,
    *,
    stretch: bool,
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """Turn a bone about ``f`` through its parent joint (and scale it) to follow a chord.

    The goal is the parent's projection plus ``chord_px``; the solve works in camera
    coordinates ``(x, y, z)`` along ``(r, u, f)`` and *image coordinates* ``ξ``: ``(x, y)``
    in an orthographic view, ``(x/z, y/z)`` in a perspective one, so a pixel offset
    ``(dx, dy)`` is ``(dx, −dy) / F``.

    Parameters
    ----------
    view : View
    pivot : (T, 3) parent joint world positions
    bone : (T, 3) bone vectors (child − parent) in world space, before solving
    chord_px : (T, 2) the stroke's chord the bone must follow on the canvas
    stretch : bool
        Scale the bone so the child projects exactly onto the goal; otherwise keep its
        length and match the direction only.

    Returns
    -------
    theta : (T,) the world turn about ``f``, radians
    child : (T, 3) the child joint's new world position
    k : (T,) the bone's length over its length before (1 without stretch); the child is
        the parent plus the turned bone times ``k`` except in missed frames
    missed : int
        Frames where a perspective solution does not exist (see :class:`MatchedPose`).
    """
    if stretch and view.projection == ORTHOGRAPHIC:
        return _solve_orthographic(view, pivot, bone, chord_px)
    basis = view.basis
    pc = (pivot - view.eye) @ basis.T
    bc = bone @ basis.T
    bx, by, bz = bc[:, 0], bc[:, 1], bc[:, 2]
    a = np.sqrt(bx * bx + by * by)
    scale = 1.0 / view.focal
    orthographic = view.projection == ORTHOGRAPHIC
    if orthographic:
        pivot_img_x, pivot_img_y = pc[:, 0], pc[:, 1]
    else:
        pivot_img_x, pivot_img_y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    goal_x = pivot_img_x + chord_px[:, 0] * scale
    goal_y = pivot_img_y - chord_px[:, 1] * scale
    # A bone seen end-on has no direction on the canvas, a chord of zero length none to
    # follow: such frames keep the bone as it is.
    end_on = a <= END_ON_FRACTION * np.sqrt(bx * bx + by * by + bz * bz)
    flat = np.hypot(chord_px[:, 0], chord_px[:, 1]) <= ZERO_LENGTH_PX
    a = np.where(end_on, 1.0, a)
    missed = 0
    if stretch:
        # Perspective (orthographic views with stretch were solved above).
        child, missed = _meet_cone(pc, a, bz, goal_x, goal_y)
        wx, wy = child[:, 0] - pc[:, 0], child[:, 1] - pc[:, 1]
        k = np.where(end_on, 1.0, np.sqrt(wx * wx + wy * wy) / a)
    else:
        wx, wy, missed = _direction_only(pc, bx, by, bz, goal_x, goal_y, orthographic)
        child = None
        k = np.ones_like(a)
    # The world turn about +f from b to w: f·(b × w) = −(bx wy − by wx) since r × u = −f.
    theta = np.arctan2(-(bx * wy - by * wx), bx * wx + by * wy)
    keep = end_on | flat if not stretch else end_on
    theta = np.where(keep, 0.0, theta)
    if child is None:
        c, s = np.cos(theta), np.sin(theta)
        # A turn by θ about f maps r to cos θ r − sin θ u.
        child = pc + np.stack([bx * c + by * s, -bx * s + by * c, bz], axis=1)
    elif np.any(end_on):
        child = np.where(end_on[:, None], pc + bc, child)
    return theta, view.eye + child @ basis, k, missed


def _solve_orthographic(
    view: View, pivot: FloatArray, bone: FloatArray, chord_px: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """:func:`solve_bone` with stretch in an orthographic view, in complex numbers.

    In the image plane ``(x, y)`` (camera right and up) the bone is ``b = bx + i·by`` and the
    goal offset from the pivot is the chord itself, ``w = (dx − i·dy) / F``. eq 5.10 scales the
    bone by ``k = |w| / |b|``; a world turn by θ about ``f`` multiplies image vectors by
    ``e^{−iθ}`` (``r × u = −f``), so ``θ = arg(b · conj(w))``.
    """
    basis = view.basis
    scale = 1.0 / view.focal
    bc = bone @ basis.T
    b = bc[:, 0] + 1j * bc[:, 1]
    w = (chord_px[:, 0] - 1j * chord_px[:, 1]) * scale
    a = np.abs(b)
    # A bone seen end-on has no direction on the canvas: it stays as it is.
    end_on = a <= END_ON_FRACTION * np.abs(bc[:, 2])
    if np.any(end_on):
        a = np.where(end_on, 1.0, a)
        w = np.where(end_on, b, w)
    k = np.abs(w) / a
    theta = np.angle(b * np.conj(w))
    child = pivot + w.real[:, None] * basis[0] + w.imag[:, None] * basis[1]
    child += (k * bc[:, 2])[:, None] * basis[2]
    return theta, child, k, 0


def _meet_cone(
    pc: FloatArray, a: FloatArray, b_f: FloatArray, goal_x: FloatArray, goal_y: FloatArray
) -> tuple[FloatArray, int]:
    """Where perspective rays meet the cone swept by a bone turned about ``f`` and scaled
    (camera coordinates, the eye at the origin).

    A point ``w`` relative to the pivot is on the cone when ``a·w_f = b_f·|w_⊥|`` with ``w_f``
    of the sign of ``b_f``; on the ray ``w(λ) = v + λd`` (``v = −pivot``, ``d = (ξx, ξy, 1)``)
    that is the quadratic ``Aλ² + Bλ + C = 0`` with ``A = a²d_f² − b_f²|d_⊥|²``,
    ``B = 2(a²v_f d_f − b_f² v_⊥·d_⊥)``, ``C = a²v_f² − b_f²|v_⊥|²``. Of the roots in front of
    the eye the one that stretches the bone least is taken; where there is none, the child
    goes on the ray at its rest depth relative to the pivot.
    """
    vx, vy, v_f = -pc[:, 0], -pc[:, 1], -pc[:, 2]
    dx, dy = goal_x, goal_y  # d_f = 1
    a2, bf2 = a * a, b_f * b_f
    qa = a2 - bf2 * (dx * dx + dy * dy)
    qb = 2.0 * (a2 * v_f - bf2 * (vx * dx + vy * dy))
    qc = a2 * v_f * v_f - bf2 * (vx * vx + vy * vy)
    size = np.maximum(qb * qb, np.abs(qa * qc)) + TINY
    disc = qb * qb - 4.0 * qa * qc
    disc = np.where(
        disc < 0.0, np.where(disc > -CONE_DISCRIMINANT_FRACTION * size, 0.0, np.nan), disc
    )
    root_disc = np.sqrt(disc)
    linear = np.abs(qa) <= CONE_LINEAR_FRACTION * np.sqrt(size)
    with np.errstate(divide="ignore", invalid="ignore"):
        # The numerically stable pair of roots.
        q = -0.5 * (qb + np.copysign(root_disc, qb))
        lam1 = np.where(linear, -qc / qb, q / qa)
        lam2 = np.where(linear, np.nan, qc / q)
        candidates = np.stack([lam1, lam2])  # (2, T)
        w_f = v_f + candidates
        wx = vx + candidates * dx
        wy = vy + candidates * dy
        k = np.sqrt(wx * wx + wy * wy) / a
        valid = (
            np.isfinite(candidates)
            & (candidates > 0.0)
            & (w_f * np.sign(b_f) >= -CONE_BEHIND_FRACTION * (np.abs(v_f) + 1.0))
            & np.isfinite(k)
        )
        cost = np.where(valid, np.abs(np.log(np.maximum(k, TINY))), np.inf)
    best = np.argmin(cost, axis=0)
    lam = np.take_along_axis(candidates, best[None], axis=0)[0]
    ok = np.isfinite(np.min(cost, axis=0))
    if not np.all(ok):
        # The ray at the pivot's depth plus the bone's, kept in front of the eye.
        lam = np.where(ok, lam, np.maximum(b_f - v_f, MIN_DEPTH_FRACTION * (np.abs(v_f) + TINY)))
    return np.stack([lam * dx, lam * dy, lam], axis=1), int(np.count_nonzero(~ok))


def _direction_only(
    pc: FloatArray,
    bx: FloatArray,
    by: FloatArray,
    bz: FloatArray,
    goal_x: FloatArray,
    goal_y: FloatArray,
    orthographic: bool,
) -> tuple[FloatArray, FloatArray, int]:
    """The in-plane direction ``(wx, wy)`` a rigid bone turns to so its projection points
    at the goal (``--stretch off``), camera coordinates."""
    if orthographic:
        return goal_x - pc[:, 0], goal_y - pc[:, 1], 0
    # The child lies on the circle pivot + (0, 0, b_f) + R(θ) b_⊥ and must lie in the plane
    # through the eye (the origin), the pivot and the goal ray: α cos θ + β sin θ = −γ.
    px_, py_, pz_ = pc[:, 0], pc[:, 1], pc[:, 2]
    nx = py_ - pz_ * goal_y
    ny = pz_ * goal_x - px_
    nz = px_ * goal_y - py_ * goal_x
    alpha = nx * bx + ny * by
    beta = nx * by - ny * bx
    gamma = nz * bz
    rho = np.hypot(alpha, beta)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = -gamma / rho
    ok = np.isfinite(ratio) & (np.abs(ratio) <= 1.0)
    phi = np.arctan2(beta, alpha)
    spread = np.arccos(np.clip(ratio, -1.0, 1.0))
    pivot_x, pivot_y = px_ / pz_, py_ / pz_
    want_x, want_y = goal_x - pivot_x, goal_y - pivot_y
    best_x, best_y = goal_x - px_, goal_y - py_
    best_score = np.full(len(pz_), -np.inf)
    for theta in (phi + spread, phi - spread):
        c, s = np.cos(theta), np.sin(theta)
        wx, wy = bx * c + by * s, -bx * s + by * c
        cz = pz_ + bz
        with np.errstate(divide="ignore", invalid="ignore"):
            score = ((px_ + wx) / cz - pivot_x) * want_x + ((py_ + wy) / cz - pivot_y) * want_y
        score = np.where(np.isfinite(score), score, -np.inf)
        better = score > best_score
        best_x = np.where(better, wx, best_x)
        best_y = np.where(better, wy, best_y)
        best_score = np.where(better, score, best_score)
    ok &= best_score > 0.0
    # Where no turn reaches the goal's direction, fall back to the orthographic answer.
    best_x = np.where(ok, best_x, goal_x - pivot_x)
    best_y = np.where(ok, best_y, goal_y - pivot_y)
    return best_x, best_y, int(np.count_nonzero(~ok))


def _orthonormal_factors(linear: FloatArray) -> FloatArray:
    """The rotation of each rest world frame ``(J, 3, 3)``: its columns normalised (exact for
    a rotation times a scale along its own axes, which is what TRS joints compose to when
    their scales are uniform)."""
    frames: FloatArray = linear / np.linalg.norm(linear, axis=1, keepdims=True)
    return frames
