"""Twist cans (§4.3.1, §5.3.3) and the differential twist of the matcher (eq 5.12).

A *twist can* sets a twist angle ``γ`` at a parameter ``s`` of a body line (0 at its
``from`` joint, 1 at ``to``, whichever end the stroke was drawn from), on a key stroke or,
with the curve parameter ``u`` it applies at, on a space-time curve. The cans of one key
(or of one ``u`` of a curve) are interpolated along the line into a smooth ``γ_k(s)``:
the Catmull-Rom Hermite spline the keys use (C1, exact at the cans, held beyond the first
and last can; one can twists the whole line by its angle). These profiles are then blended
over time with the same Hermite basis as the key lines (eq 5.3): a key without cans
has ``γ ≡ 0``; a curve's profiles sit at the clip times of their ``u``. The result is the
twist field ``γ(s, t)`` of the dynamic line.

The matcher applies it after its exact solve (:func:`twist_pose`): every joint a line
with cans rotates turns about its own solved bone by ``γ(s_i, t)`` relative to the
untwisted solve, the bone's end joint staying where it is, and joints off every line inherit
the turn (wings on a twisting spine, §5.4.1 "Secondary parts"). In local terms that is
eq 5.12, ``q̂_i = q_i Q(Δγ_i, x̄)`` with ``Δγ_i = γ(s_i) − γ(s_{i−1})`` about the bone's own
axis ``x̄``, where ``q_i`` is the bone solved in its twisted parent's frame: on a chain
collinear at rest (a worm, a tail, a neck) exactly §5.4.1's turn about the view direction;
elsewhere the turn that keeps the direction the line gave the bone (a turn about ``f`` alone
would swing it out of the action plane). Joints of lines without cans keep the frames the
solve gave them, so a secondary line drawn on a twisting body still follows its strokes.
So every line's joints stay exactly where the untwisted solve put them.

Positive angles turn right-handed about the line's direction from ``from`` to ``to``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .errors import InputError
from .keyframes import interpolate_hermite
from .skeleton import Skeleton, world_matrices
from .transforms import matrices_to_quaternions, quaternions_to_matrices

if TYPE_CHECKING:  # body_line imports sketch, which holds the cans of its strokes
    from .body_line import BodyLine

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TwistCan:
    """One twist can.

    Attributes
    ----------
    s : float in [0, 1]
        Line parameter, 0 at the body line's ``from`` joint.
    angle : float
        Radians, right-handed about the line's ``from → to`` direction.
    u : float in [0, 1] or None
        On a space-time curve: the curve parameter (normalised drawing time) it applies at;
        None on a key stroke.
    """

    s: float
    angle: float
    u: float | None = None


def twist_profile(cans: Sequence[TwistCan], s: FloatArray) -> FloatArray:
    """``γ(s)`` ``(S,)`` radians at line parameters ``s``: the cans interpolated along the
    line by the Catmull-Rom Hermite spline (exact at each can, zero slope at the first and
    last, held beyond them). No cans: zeros.

    Examples
    --------
    Cans of 0 at s = 0 and 90° at s = 1 give 45° at s = 0.5 (the Hermite basis is
    symmetric), and 90° at every s when the second can alone is given.
    """
    query = np.asarray(s, dtype=np.float64)
    if not cans:
        return np.zeros(query.shape)
    ordered = sorted(cans, key=lambda can: can.s)
    at = np.array([can.s for can in ordered])
    angles = np.array([[can.angle] for can in ordered])
    return interpolate_hermite(at, angles, query)[:, 0]


def key_twist_field(
    key_times: FloatArray, key_cans: Sequence[Sequence[TwistCan]], s: FloatArray, times: FloatArray
) -> FloatArray:
    """The twist field ``(T, S)`` of key lines at ``key_times (M,)`` carrying ``key_cans``:
    each key's profile (:func:`twist_profile`, zeros for a key without cans) blended over
    ``times`` with the keys' Hermite basis (eq 5.3). All zeros when no key has a can."""
    if not any(key_cans):
        return np.zeros((len(times), len(s)))
    profiles = np.stack([twist_profile(cans, s) for cans in key_cans])
    return interpolate_hermite(np.asarray(key_times, dtype=np.float64), profiles, times)


def curve_twist_field(
    cans: Sequence[TwistCan],
    clip_time: Callable[[float], float],
    s: FloatArray,
    times: FloatArray,
) -> FloatArray:
    """The twist field ``(T, S)`` of a space-time curve's cans: the cans of each ``u`` make
    a profile at the clip time ``clip_time(u)``, and the profiles are blended over ``times``
    with the Hermite basis of the keys (eq 5.3), held before the first and after the last.
    All zeros without cans."""
    if not cans:
        return np.zeros((len(times), len(s)))
    by_u: dict[float, list[TwistCan]] = {}
    for can in cans:
        assert can.u is not None
        by_u.setdefault(float(can.u), []).append(can)
    us = sorted(by_u)
    at = np.array([float(clip_time(u)) for u in us])
    profiles = np.stack([twist_profile(by_u[u], s) for u in us])
    if len(at) > 1 and np.any(np.diff(at) <= 0):
        # Curve parameters a time scale puts at one instant: the later profile wins.
        keep = np.append(np.diff(at) > 0, True)
        at, profiles = at[keep], profiles[keep]
    return interpolate_hermite(at, profiles, times)


def twist_pose(
    skeleton: Skeleton,
    rotations: FloatArray,
    translations: FloatArray,
    lines: Sequence[BodyLine],
    twists: Sequence[FloatArray | None],
    claimed: dict[int, int],
) -> tuple[FloatArray, FloatArray]:
    """Twist a matched pose about its lines' bones (eq 5.12, see the module notes).

    Parameters
    ----------
    skeleton : Skeleton
        The rest pose the pose was matched on.
    rotations : (T, J, 4) xyzw, translations : (T, J, 3)
        The untwisted solve's local transforms (not modified).
    lines : sequence of BodyLine
        In solving order, as the matcher took them.
    twists : sequence of (T, G) radians or None
        ``γ(s_g, t)`` at each line's groups; None (or all zeros) for a line without cans.
    claimed : dict joint -> line index
        Which line rotated each joint (:attr:`MatchedPose.claimed`).

    Returns
    -------
    rotations, translations
        The twisted pose; the inputs themselves when no line twists (bit for bit).

    Notes
    -----
    Each group a twisted line rotates turns about its bone ``d`` (from its joint to the
    joint the line puts at the bone's end): its world rotation becomes ``R(γ, d) W``. An
    end group of the line that no line rotates turns about the bone that reaches it. A joint
    of a line without cans (or of a bone seen end-on) keeps the world rotation the solve
    gave it, so a secondary line drawn on a twisting body still follows its strokes. Every
    other joint keeps its local rotation, so it inherits its parent's turn; and every joint
    of every line keeps its world position (its local translation re-expressed in its
    turned parent's frame: the same translation where the joint lies on the parent's
    axis, a new direction for an offset such as the hips' thighs).
    """
    active = [
        (index, line, gamma)
        for index, (line, gamma) in enumerate(zip(lines, twists, strict=True))
        if gamma is not None and np.any(gamma != 0.0)
    ]
    if not active:
        return rotations, translations
    n_frames = rotations.shape[0]
    scales = np.broadcast_to(skeleton.scales, translations.shape)
    world = world_matrices(skeleton, rotations, translations, scales)
    positions = world[..., :3, 3]
    linear = world[..., :3, :3]
    local_rot = quaternions_to_matrices(rotations)

    # joint -> its world turn (T, 3, 3) about its own bone; None: it keeps the world frame
    # the solve gave it (a joint of a line without cans, or of a bone seen end-on)
    turns: dict[int, FloatArray | None] = dict.fromkeys(claimed)
    for index, line, gamma in active:
        for g, axis in _twist_axes(line, positions, index, claimed).items():
            rotvec = axis * gamma[:, g, None]
            turns[line.groups[g][0]] = Rotation.from_rotvec(rotvec).as_matrix()
    pinned = {j for line in lines for j in line.joints}  # every line keeps its geometry

    world_rot = np.empty((n_frames, skeleton.n_joints, 3, 3))  # untwisted, orthonormal
    delta: dict[int, FloatArray] = {}  # joint -> (T, 3, 3) turn of its world frame
    new_pos = positions.copy()
    out_rot = np.array(rotations)
    out_t = np.array(translations)
    for j, p in enumerate(skeleton.parents):
        p = int(p)
        world_rot[:, j] = local_rot[:, j] if p < 0 else world_rot[:, p] @ local_rot[:, j]
        parent_delta = delta.get(p) if p >= 0 else None
        own = turns.get(j)
        if own is None and parent_delta is None:
            continue  # neither it nor anything above it turns
        if parent_delta is not None:
            if j in pinned:  # stays where the solve put it, in its parent's turned frame
                offset = np.einsum("tji,tj->ti", parent_delta, positions[:, j] - new_pos[:, p])
                out_t[:, j] = np.linalg.solve(linear[:, p], offset[..., None])[..., 0]
            else:
                new_pos[:, j] = new_pos[:, p] + np.einsum(
                    "tij,tj->ti", parent_delta, positions[:, j] - positions[:, p]
                )
        if j not in turns:
            assert parent_delta is not None
            delta[j] = parent_delta  # local rotation kept: the parent's turn is inherited
            continue
        if own is not None:
            delta[j] = own  # else its world frame, and all below it, stay as solved
        twisted = world_rot[:, j] if own is None else own @ world_rot[:, j]
        if p >= 0:
            parent = world_rot[:, p] if parent_delta is None else parent_delta @ world_rot[:, p]
            twisted = np.swapaxes(parent, -1, -2) @ twisted
        local = matrices_to_quaternions(twisted)
        # the sign the untwisted solve chose, so a zero turn is the same quaternion
        flip = np.sum(local * rotations[:, j], axis=-1) < 0
        out_rot[:, j] = np.where(flip[:, None], -local, local)
    return out_rot, out_t


def _twist_axes(
    line: BodyLine, positions: FloatArray, index: int, claimed: dict[int, int]
) -> dict[int, FloatArray]:
    """The groups of line ``index`` that turn with the twist, and the unit axis ``(T, 3)``
    of each: the bone the line rotates it to (towards its child group), oriented from
    ``from`` to ``to``; an end group no line rotates takes the bone that reaches it."""
    axes: dict[int, FloatArray] = {}
    for seg in line.segments:
        if seg.offset or seg.degenerate or claimed.get(seg.joint) != index:
            continue
        sign = 1.0 if seg.child_group > seg.parent_group else -1.0
        axes[seg.parent_group] = _unit(positions[:, seg.child] - positions[:, seg.joint]) * sign
    last = len(line.groups) - 1
    for end, inner in ((0, 1), (last, last - 1)):
        if end == line.root_group or line.groups[end][0] in claimed:
            continue
        seg_in = next(
            (seg for seg in line.segments if seg.child_group == end and not seg.degenerate), None
        )
        if seg_in is None or claimed.get(seg_in.joint) != index:
            continue
        sign = 1.0 if end > inner else -1.0
        axes[end] = _unit(positions[:, seg_in.child] - positions[:, seg_in.joint]) * sign
    return axes


def _unit(vectors: FloatArray) -> FloatArray:
    """Unit vectors ``(T, 3)``; a zero vector (a bone squashed to a point) stays zero, so it
    does not turn."""
    norm = np.linalg.norm(vectors, axis=-1, keepdims=True)
    unit: FloatArray = np.where(norm > 0, vectors / np.where(norm > 0, norm, 1.0), 0.0)
    return unit


def check_cans(cans: Sequence[TwistCan], *, on_curve: bool, where: str) -> None:
    """Refuse cans that do not fit the stroke they are on (InputError at ``where``): a
    space-time curve's cans each say the curve parameter ``u`` they apply at, a key line's
    say none; two cans of one key (or one ``u``) at the same ``s`` are ambiguous."""
    seen: set[tuple[float | None, float]] = set()
    for i, can in enumerate(cans):
        if on_curve and can.u is None:
            raise InputError(
                f"twist can {i} (s {can.s:g}) gives no 'u': the cans of a space-time curve "
                "say where along the curve they apply",
                where=where,
            )
        if not on_curve and can.u is not None:
            raise InputError(
                f"twist can {i} (s {can.s:g}) gives 'u', which only a space-time curve's "
                "cans take; this stroke is a key line",
                where=where,
            )
        if (can.u, can.s) in seen:
            raise InputError(
                f"twist can {i} is at s {can.s:g}"
                + (f", u {can.u:g}" if can.u is not None else "")
                + " like an earlier can of the stroke; give each place one angle",
                where=where,
            )
        seen.add((can.u, can.s))
