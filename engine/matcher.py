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

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .body_line import BodyLine, Segment
from .skeleton import Skeleton
from .transforms import axis_rotation_matrices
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
    """

    line: BodyLine
    view: View
    points: FloatArray


@dataclass(frozen=True)
class MatchedPose:
    """The matcher's result: local transforms per frame.

    Attributes
    ----------
    rotations : (T, J, 3, 3) local rotation matrices
    translations : (T, J, 3) local translations, metres
    stretched : tuple of (parent, child)
        Joint pairs whose bone length was solved: ``child``'s local translation (in
        ``parent``'s frame) was scaled along itself.
    claimed : dict joint -> line index
        Which line rotated (or kept at rest, as degenerate) each claimed joint.
    inexact_frames : int
        Perspective frames where a target ray missed the bone's cone, so the child was
        placed at its rest depth instead (its pixel is still exact; the rotation is then
        not purely about ``f``).
    idle_lines : tuple of int
        Lines left with nothing to match (every segment claimed by earlier lines).
    """

    rotations: FloatArray
    translations: FloatArray
    stretched: tuple[tuple[int, int], ...]
    claimed: dict[int, int] = field(default_factory=dict)
    inexact_frames: int = 0
    idle_lines: tuple[int, ...] = ()


def assign_segments(lines: Sequence[BodyLine]) -> dict[int, tuple[int, Segment]]:
    """Which line and segment rotates each joint (DESIGN.md "Several lines").

    Lines are taken in order (the caller sorts them root-side first); a joint claimed by an
    earlier line, rotated or kept at rest as degenerate, is not rotated again, and an offset
    segment claims nothing.
    """
    claims: dict[int, tuple[int, Segment]] = {}
    for index, line in enumerate(lines):
        for seg in line.segments:
            if seg.offset or seg.joint in claims:
                continue
            claims[seg.joint] = (index, seg)
    return claims


def match_skeleton(
    skeleton: Skeleton,
    targets: Sequence[LineTargets],
    *,
    stretch: bool = True,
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
    """
    if not targets:
        raise ValueError("match_skeleton needs at least one line")
    n_frames = targets[0].points.shape[0]
    n_joints = skeleton.n_joints
    parents = skeleton.parents
    rest_rot = skeleton.rest_rotation_matrices()
    rest_t = np.asarray(skeleton.translations)
    rest_s = np.asarray(skeleton.scales)
    rest_world = skeleton.rest_world_matrices()
    uniform = bool(
        np.all(np.abs(rest_s - rest_s.mean(axis=1, keepdims=True)) <= 1e-9 * np.abs(rest_s).max())
    )
    # Cumulative uniform scale of each joint's world frame (exact when `uniform`).
    world_scale = np.cbrt(np.abs(np.linalg.det(rest_world[:, :3, :3])))

    lines = [t.line for t in targets]
    claims = assign_segments(lines)
    claimed_lines = {j: li for j, (li, _) in claims.items()}
    idle = tuple(i for i in range(len(lines)) if not any(li == i for li, _ in claims.values()))

    rotations = np.empty((n_frames, n_joints, 3, 3))
    rotations[:] = rest_rot
    translations = np.empty((n_frames, n_joints, 3))
    translations[:] = rest_t

    # The primary line's root touches its stroke: translate the tree's root in the action
    # plane (the plane through the line's rest root with normal f).
    primary = targets[0]
    root = primary.line.root
    tree_root = skeleton.ancestors(root)[-1]
    root_rest = rest_world[root, :3, 3]
    on_plane = primary.view.unproject(primary.points[:, primary.line.root_group], root_rest)
    translations[:, tree_root] += on_plane - root_rest

    # Joints whose world transform the solve needs: claimed joints, their segment children,
    # each line's root, and all their ancestors.
    wanted: set[int] = set()
    for j, (_, seg) in claims.items():
        wanted.update(skeleton.ancestors(j))
        wanted.update(skeleton.ancestors(seg.child))
    for line in lines:
        wanted.update(skeleton.ancestors(line.root))

    world_lin: dict[int, FloatArray] = {}
    world_pos: dict[int, FloatArray] = {}
    stretched: list[tuple[int, int]] = []
    inexact = 0
    for j in sorted(wanted):
        p = int(parents[j])
        local_lin = rotations[:, j] * rest_s[j]
        if p < 0:
            lin, pos = local_lin, translations[:, j]
        else:
            lin = world_lin[p] @ local_lin
            pos = world_pos[p] + np.einsum("tij,tj->ti", world_lin[p], translations[:, j])
        claim = claims.get(j)
        if claim is not None and not claim[1].degenerate:
            line_index, seg = claim
            tgt = targets[line_index]
            child = seg.child
            mid = int(parents[child])  # the bottom member of the parent group
            chain = _rest_chain(skeleton, j, mid)
            lin_mid = lin @ chain[:3, :3]
            pos_mid = pos + lin @ chain[:3, 3]
            bone = np.einsum("tij,tj->ti", lin_mid, translations[:, child])
            chord = tgt.points[:, seg.child_group] - tgt.points[:, seg.parent_group]
            goal_px = tgt.view.project(pos) + chord
            turn, child_pos, missed = solve_bone(tgt.view, pos, bone, goal_px, stretch=stretch)
            inexact += missed
            if p < 0:
                rotations[:, j] = turn @ rotations[:, j]
                lin = rotations[:, j] * rest_s[j]
            else:
                # A world turn about f, expressed in the parent's frame.
                frame = _orthonormal(world_lin[p], world_scale[p], uniform)
                rotations[:, j] = np.swapaxes(frame, 1, 2) @ turn @ frame @ rotations[:, j]
                lin = world_lin[p] @ (rotations[:, j] * rest_s[j])
            if stretch:
                lin_mid = lin @ chain[:3, :3]
                pos_mid = pos + lin @ chain[:3, 3]
                inverse = _inverse_linear(lin_mid, world_scale[mid], uniform)
                translations[:, child] = np.einsum("tij,tj->ti", inverse, child_pos - pos_mid)
                stretched.append((mid, child))
        world_lin[j] = lin
        world_pos[j] = pos

    return MatchedPose(
        rotations=rotations,
        translations=translations,
        stretched=tuple(stretched),
        claimed=claimed_lines,
        inexact_frames=inexact,
        idle_lines=idle,
    )


def solve_bone(
    view: View,
    pivot: FloatArray,
    bone: FloatArray,
    goal_px: FloatArray,
    *,
    stretch: bool,
) -> tuple[FloatArray, FloatArray, int]:
    """Rotate a bone about ``f`` through its parent joint (and scale it) to meet a pixel.

    Parameters
    ----------
    view : View
    pivot : (T, 3) parent joint world positions
    bone : (T, 3) bone vectors (child − parent) in world space, before solving
    goal_px : (T, 2) where the child joint must project
    stretch : bool
        Scale the bone so the child projects exactly onto ``goal_px``; otherwise keep its
        length and match the direction from the parent's projection to ``goal_px``.

    Returns
    -------
    turn : (T, 3, 3) world rotations about ``f``
    child : (T, 3) the child joint's new world position
    missed : int
        Frames where a perspective solution does not exist (see :class:`MatchedPose`).
    """
    f = view.forward
    b_f = bone @ f
    b_perp = bone - b_f[:, None] * f
    a = np.linalg.norm(b_perp, axis=1)
    # A bone seen end-on in this view has no direction on the canvas: it stays as it is.
    end_on = a <= 1e-9 * np.maximum(np.linalg.norm(bone, axis=1), 1e-300)
    if np.any(end_on):
        a = np.where(end_on, 1.0, a)
    missed = 0
    if stretch:
        origins, directions = view.rays(goal_px)
        if view.projection == ORTHOGRAPHIC:
            v = origins - pivot
            v_perp = v - (v @ f)[:, None] * f
            k = np.linalg.norm(v_perp, axis=1) / a  # eq 5.10: a(t) / a(0)
            # The point on the ray at depth k·b_f from the pivot.
            lam = k * b_f - v @ f
            child = origins + lam[:, None] * directions
        else:
            child, missed = _meet_cone(pivot, b_f, a, origins, directions, f)
        w = child - pivot
        w_perp = w - (w @ f)[:, None] * f
    else:
        w_perp, missed = _direction_only(view, pivot, bone, b_f, b_perp, goal_px, f)
        child = None
    cross = np.cross(b_perp, w_perp) @ f
    dot = np.einsum("ti,ti->t", b_perp, w_perp)
    theta = np.arctan2(cross, dot)
    # A chord of zero length has no direction: keep the bone where it is.
    theta = np.where(np.linalg.norm(w_perp, axis=1) > 1e-12 * np.maximum(a, 1e-300), theta, 0.0)
    theta = np.where(end_on, 0.0, theta)
    turn = axis_rotation_matrices(f, theta)
    if child is None:
        child = pivot + np.einsum("tij,tj->ti", turn, bone)
    elif np.any(end_on):
        child = np.where(end_on[:, None], pivot + bone, child)
    return turn, child, missed


def _meet_cone(
    pivot: FloatArray,
    b_f: FloatArray,
    a: FloatArray,
    origins: FloatArray,
    directions: FloatArray,
    f: FloatArray,
) -> tuple[FloatArray, int]:
    """Where perspective rays meet the cone swept by a bone rotated about ``f`` and scaled.

    A point ``w`` (relative to the pivot) is on the cone when ``a·w_f = b_f·|w_⊥|`` with
    ``w_f`` of the sign of ``b_f``; on the ray ``w(λ) = v + λd`` that is the quadratic
    ``Aλ² + Bλ + C = 0`` with ``A = a²d_f² − b_f²|d_⊥|²``, ``B = 2(a²v_f d_f − b_f² v_⊥·d_⊥)``,
    ``C = a²v_f² − b_f²|v_⊥|²``. Of the roots in front of the eye, the one that stretches
    the bone least is taken. Where there is none, the child goes on the ray at its rest
    depth relative to the pivot.
    """
    v = origins - pivot
    v_f = v @ f
    d_f = directions @ f
    v_perp = v - v_f[:, None] * f
    d_perp = directions - d_f[:, None] * f
    a2, bf2 = a * a, b_f * b_f
    qa = a2 * d_f**2 - bf2 * np.einsum("ti,ti->t", d_perp, d_perp)
    qb = 2.0 * (a2 * v_f * d_f - bf2 * np.einsum("ti,ti->t", v_perp, d_perp))
    qc = a2 * v_f**2 - bf2 * np.einsum("ti,ti->t", v_perp, v_perp)
    scale = np.maximum(np.abs(qb) ** 2, np.abs(qa * qc)) + 1e-300
    disc = qb * qb - 4.0 * qa * qc
    disc = np.where(disc < 0.0, np.where(disc > -1e-9 * scale, 0.0, np.nan), disc)
    root_disc = np.sqrt(disc)
    linear = np.abs(qa) <= 1e-12 * np.sqrt(scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        # Numerically stable roots of the quadratic.
        q = -0.5 * (qb + np.copysign(root_disc, qb))
        lam1 = np.where(linear, -qc / qb, q / qa)
        lam2 = np.where(linear, np.nan, qc / q)
    candidates = np.stack([lam1, lam2])  # (2, T)
    w_f = v_f + candidates * d_f
    w_perp_len = np.linalg.norm(v_perp + candidates[..., None] * d_perp, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = w_perp_len / a
    valid = (
        np.isfinite(candidates)
        & (candidates > 0.0)
        & (w_f * np.sign(b_f) >= -1e-9 * (np.abs(v_f) + 1.0))
        & np.isfinite(k)
    )
    cost = np.where(valid, np.abs(np.log(np.maximum(k, 1e-300))), np.inf)
    best = np.argmin(cost, axis=0)
    lam = np.take_along_axis(candidates, best[None], axis=0)[0]
    ok = np.isfinite(np.min(cost, axis=0))
    if not np.all(ok):
        lam_rest = (b_f - v_f) / np.where(np.abs(d_f) > 1e-12, d_f, 1e-12)
        lam = np.where(ok, lam, lam_rest)
    return origins + lam[:, None] * directions, int(np.count_nonzero(~ok))


def _direction_only(
    view: View,
    pivot: FloatArray,
    bone: FloatArray,
    b_f: FloatArray,
    b_perp: FloatArray,
    goal_px: FloatArray,
    f: FloatArray,
) -> tuple[FloatArray, int]:
    """The in-plane direction a rigid bone must turn to so its projection points at
    ``goal_px`` from its parent's projection (``--stretch off``)."""
    r, u = view.right, view.camera_up
    pivot_px = view.project(pivot)
    d_px = goal_px - pivot_px
    # Pixel y grows downwards; camera up is +y.
    planar = d_px[:, 0:1] * r - d_px[:, 1:2] * u
    if view.projection == ORTHOGRAPHIC:
        return planar, 0
    # Perspective: the child lies on the circle pivot + b_f f + R(θ) b_⊥ and must lie in the
    # plane through the eye, the pivot and the goal ray: α cos θ + β sin θ = −γ.
    _, directions = view.rays(goal_px)
    n = np.cross(pivot - view.eye, directions)
    side = np.cross(f, b_perp)
    alpha = np.einsum("ti,ti->t", n, b_perp)
    beta = np.einsum("ti,ti->t", n, side)
    gamma = b_f * (n @ f)
    rho = np.hypot(alpha, beta)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = -gamma / rho
    ok = np.isfinite(ratio) & (np.abs(ratio) <= 1.0)
    phi = np.arctan2(beta, alpha)
    spread = np.arccos(np.clip(ratio, -1.0, 1.0))
    best = np.zeros(len(pivot))
    best_score = np.full(len(pivot), -np.inf)
    for theta in (phi + spread, phi - spread):
        c, s = np.cos(theta), np.sin(theta)
        w = c[:, None] * b_perp + s[:, None] * side
        child_px = view.project(pivot + b_f[:, None] * f + w)
        score = np.einsum("ti,ti->t", child_px - pivot_px, d_px)
        better = score > best_score
        best = np.where(better, theta, best)
        best_score = np.where(better, score, best_score)
    ok &= best_score > 0.0
    c, s = np.cos(best), np.sin(best)
    w_perp = c[:, None] * b_perp + s[:, None] * side
    w_perp = np.where(ok[:, None], w_perp, planar)
    return w_perp, int(np.count_nonzero(~ok))


def _rest_chain(skeleton: Skeleton, top: int, bottom: int) -> FloatArray:
    """Rest transform ``(4, 4)`` from joint ``top``'s frame to its descendant ``bottom``'s
    (identity when they are the same joint)."""
    chain = np.eye(4)
    if bottom == top:
        return chain
    local = skeleton.rest_local_matrices()
    path = []
    j = bottom
    while j != top:
        path.append(j)
        j = int(skeleton.parents[j])
    for k in reversed(path):
        chain = chain @ local[k]
    return chain


def _orthonormal(linear: FloatArray, scale: float, uniform: bool) -> FloatArray:
    """Rotation part of world linear maps ``(T, 3, 3)``."""
    if uniform:
        return linear / scale
    u, _, vt = np.linalg.svd(linear)
    return u @ vt


def _inverse_linear(linear: FloatArray, scale: float, uniform: bool) -> FloatArray:
    if uniform:
        return np.swapaxes(linear, 1, 2) / (scale * scale)
    return np.linalg.inv(linear)
