"""Contacts on the exact path: a foot (or hand) pinned in the world while the line drives the
body — beyond the thesis, which pins contacts only in its optimiser (eq 4.6, §4.3).

A post-pass on the clip the exact matcher made. Over a contact's interval ``[from, to]`` the
pinned joint keeps the world position and orientation it has at ``from``; the limb's two
bones above it (thigh and shin, upper arm and forearm) are re-aimed by closed-form two-bone
IK: the law of cosines places the knee, bending it towards the pose's own knee direction
(the knee's offset from the hip-to-foot line, with the foot's toe direction breaking the tie
when the leg is straight), and the pinned joint's local rotation is re-solved so its world
orientation is held. For :data:`BLEND_SECONDS` either side of the interval the pin blends in
and out (a smoothstep weight on the target position and a slerp on the orientation), so
nothing pops. Only the three limb joints' local rotations change: translations (so bone
lengths, stretched or not) and every other joint's transforms stay as matched.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .clip import Clip
from .errors import InputError
from .skeleton import Skeleton, forward_kinematics, resolve_joint
from .sketch import Contact
from .tolerances import TIME_TOLERANCE
from .transforms import make_hemisphere_continuous, quaternions_to_matrices

FloatArray = NDArray[np.float64]

BLEND_SECONDS = 0.1
"""How long a contact takes to blend in before its ``from`` and out after its ``to``."""

STRAIGHT_HINT = 0.1
"""Weight (in thigh lengths) of the toe direction in the knee's pole: small enough that a
bent knee keeps its own direction, large enough to choose one for a straight leg."""

MISS_WARNING = 1e-6
"""Metres a pinned joint may miss its pin inside the interval before it is reported."""

IK_PASSES = 8
"""At most this many IK solves per contact, each aimed by the last one's error."""

SOLVED_M = 1e-9
"""Metres from its target at which a pinned joint counts as placed."""

REACH_SLACK = 1e-9
"""The fraction of the limb's full reach kept back, so the knee never lies exactly straight."""


def resolve_contacts(
    skeleton: Skeleton, contacts: Sequence[Contact], duration: float
) -> list[tuple[Contact, int]]:
    """Each contact with the index of its joint; :class:`InputError` naming the contact
    (``contacts[0].joint``) for an unknown joint, one without two bones above it, or an
    interval outside the clip's ``[0, duration]``."""
    resolved = []
    for contact in contacts:
        try:
            joint = resolve_joint(skeleton, contact.joint)
        except InputError as err:
            raise err.located(where=f"{contact.where}.joint") from None
        knee = int(skeleton.parents[joint])
        if knee < 0 or skeleton.parents[knee] < 0:
            raise InputError(
                f"joint {contact.joint!r} has fewer than two bones above it; a contact pins "
                "the end of a limb (a foot, a hand)",
                where=f"{contact.where}.joint",
            )
        if contact.start < -TIME_TOLERANCE or contact.end > duration + TIME_TOLERANCE:
            raise InputError(
                f"the interval {contact.start:g} to {contact.end:g} s is outside the clip "
                f"(0 to {duration:g} s)",
                where=f"{contact.where}.to" if contact.start >= 0 else f"{contact.where}.from",
            )
        resolved.append((contact, joint))
    return resolved


def contact_weights(times: FloatArray, start: float, end: float) -> FloatArray:
    """The pin's weight at ``times``: 1 over ``[start, end]``, easing to 0 over
    :data:`BLEND_SECONDS` either side (smoothstep, so its rate is 0 at both ends)."""
    before = np.clip((times - (start - BLEND_SECONDS)) / BLEND_SECONDS, 0.0, 1.0)
    after = np.clip(((end + BLEND_SECONDS) - times) / BLEND_SECONDS, 0.0, 1.0)
    x = np.minimum(before, after)
    weights: FloatArray = x * x * (3.0 - 2.0 * x)
    weights[(times >= start - TIME_TOLERANCE) & (times <= end + TIME_TOLERANCE)] = 1.0
    return weights


def _unit(v: FloatArray) -> FloatArray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    unit: FloatArray = v / np.where(norm > 0.0, norm, 1.0)
    return unit


def _any_perpendicular(u: FloatArray) -> FloatArray:
    """A unit vector perpendicular to each unit row of ``u``."""
    axis = np.eye(3)[np.argmin(np.abs(u), axis=-1)]
    return _unit(np.cross(u, axis))


def _arc(a: FloatArray, b: FloatArray) -> FloatArray:
    """The shortest rotations (matrices) turning the directions ``a`` onto ``b``, row-wise."""
    a, b = _unit(a), _unit(b)
    cross = np.cross(a, b)
    sin = np.linalg.norm(cross, axis=-1)
    cos = np.sum(a * b, axis=-1)
    axis = np.where(sin[:, None] > 1e-12, _unit(cross), _any_perpendicular(a))
    matrices: FloatArray = Rotation.from_rotvec(axis * np.arctan2(sin, cos)[:, None]).as_matrix()
    return matrices


def _orthonormal(linear: FloatArray) -> FloatArray:
    """The rotation nearest each matrix (its polar factor), row-wise."""
    u, _, vt = np.linalg.svd(linear)
    rotation: FloatArray = u @ vt
    return rotation


def two_bone_ik(
    hip: FloatArray, knee: FloatArray, foot: FloatArray, target: FloatArray, hint: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Closed-form two-bone IK over frames: the world rotations of the upper and the lower
    bone that put the end on ``target`` (or as near as the limb reaches).

    Parameters
    ----------
    hip, knee, foot : (N, 3) world positions of the limb's three joints now
    target : (N, 3) where the end joint should be
    hint : (N, 3) a tie-breaking bend direction for a straight limb (may be zero)

    Returns
    -------
    upper : (N, 3, 3) the rotation applied about the hip (to the thigh and all below it)
    lower : (N, 3, 3) the rotation then applied about the new knee (to the shin and below)
    miss : (N,) metres the end stays from the target (the limb cannot reach)
    """
    l1 = np.linalg.norm(knee - hip, axis=-1)
    l2 = np.linalg.norm(foot - knee, axis=-1)
    reach = target - hip
    wanted = np.linalg.norm(reach, axis=-1)
    d = np.clip(wanted, np.abs(l1 - l2) * (1 + REACH_SLACK), (l1 + l2) * (1 - REACH_SLACK))
    u = np.where(wanted[:, None] > 0.0, _unit(reach), _unit(foot - hip))
    # The bend direction: the knee's own offset from the hip-foot line, perpendicular to the
    # new hip-target axis (the pose's knee direction), nudged by the hint.
    pole = knee - 0.5 * (hip + foot) + STRAIGHT_HINT * l1[:, None] * hint
    pole = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    small = np.linalg.norm(pole, axis=-1) <= 1e-9 * np.maximum(l1, 1e-300)
    v = np.where(small[:, None], _any_perpendicular(u), _unit(pole))
    cos_a = np.clip((l1**2 + d**2 - l2**2) / (2.0 * l1 * d), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a**2)
    new_knee = hip + l1[:, None] * (cos_a[:, None] * u + sin_a[:, None] * v)
    new_foot = hip + d[:, None] * u
    upper = _arc(knee - hip, new_knee - hip)
    turned_shin = np.einsum("nij,nj->ni", upper, foot - knee)
    lower = _arc(turned_shin, new_foot - new_knee)
    miss: FloatArray = np.abs(wanted - d)
    return upper, lower, miss


def pin_contacts(
    skeleton: Skeleton, clip: Clip, contacts: Sequence[Contact], warnings: list[str]
) -> Clip:
    """``clip`` with each contact's joint held in the world over its interval (module
    docstring); a warning in ``warnings`` for a contact the limb cannot reach."""
    resolved = resolve_contacts(skeleton, contacts, clip.duration)
    parents = skeleton.parents
    times = clip.times
    quats = np.array(clip.rotations)
    rot = quaternions_to_matrices(quats)
    scales = clip.scales
    for contact, end in resolved:
        knee = int(parents[end])
        hip = int(parents[knee])
        above = int(parents[hip])
        weights = contact_weights(times, contact.start, contact.end)
        frames = np.flatnonzero(weights > 0.0)
        if not len(frames):
            continue
        linear, positions = forward_kinematics(
            parents, rot * scales[..., None, :], clip.translations
        )
        anchor = int(np.searchsorted(times, contact.start - TIME_TOLERANCE))
        anchor = min(anchor, len(times) - 1)
        w = weights[frames]
        now = positions[frames]
        target = now[:, end] + w[:, None] * (positions[anchor, end] - now[:, end])
        # The end's world rotation now and held, blended along the shortest arc (a slerp
        # from now to held by the same weight).
        held_rot = _orthonormal(linear[anchor, end][None])[0]
        now_rot = _orthonormal(linear[frames, end])
        turn = Rotation.from_matrix(held_rot @ np.swapaxes(now_rot, 1, 2)).as_rotvec()
        goal_rot = Rotation.from_rotvec(turn * w[:, None]).as_matrix() @ now_rot
        children = skeleton.children(end)
        if children:
            toe = np.einsum("nij,j->ni", goal_rot, skeleton.translations[children[0]])
            hint = _unit(toe)
        else:
            hint = np.zeros_like(target)
        # Under ``--stretch scale`` a rotated bone's world length follows its parent's
        # non-uniform scale, so one closed-form solve lands near the pin, not on it; a few
        # passes move the IK's target by the remaining error (one pass suffices otherwise).
        aim = target.copy()
        for _ in range(IK_PASSES):
            upper, lower, _miss = two_bone_ik(now[:, hip], now[:, knee], now[:, end], aim, hint)
            parent_linear = (
                linear[frames, above] if above >= 0 else np.broadcast_to(np.eye(3), upper.shape)
            )
            new_hip = upper @ linear[frames, hip]
            new_knee = lower @ upper @ linear[frames, knee]
            # The end's new world linear part: the held rotation times its current stretch.
            new_end = goal_rot @ np.swapaxes(now_rot, 1, 2) @ linear[frames, end]
            world = parent_linear
            for joint, wanted in ((hip, new_hip), (knee, new_knee), (end, new_end)):
                local = np.linalg.solve(world, wanted) / scales[frames, joint][:, None, :]
                rot[frames, joint] = _orthonormal(local)
                world = world @ rot[frames, joint] * scales[frames, joint][:, None, :]
            _, placed = forward_kinematics(
                parents, rot[frames] * scales[frames][..., None, :], clip.translations[frames]
            )
            error = target - placed[:, end]
            if np.abs(error).max() <= SOLVED_M:
                break
            aim = aim + error
        quats[frames, hip] = Rotation.from_matrix(rot[frames, hip]).as_quat()
        quats[frames, knee] = Rotation.from_matrix(rot[frames, knee]).as_quat()
        quats[frames, end] = Rotation.from_matrix(rot[frames, end]).as_quat()
        # Blending in and out, the target is part way to the pin and may be out of reach
        # without harm; inside the interval a miss is a foot that slides.
        miss = np.linalg.norm(target - placed[:, end], axis=-1)
        missed = (miss > MISS_WARNING) & (w == 1.0)
        if np.any(missed):
            warnings.append(
                f"{contact.where} ({contact.joint}) is out of its limb's reach on "
                f"{int(np.sum(missed))} frames of its interval, by up to "
                f"{float(miss[missed].max()):.3g} m; the foot slides there"
            )
    for joint in {j for _, e in resolved for j in (e, int(parents[e]), int(parents[parents[e]]))}:
        quats[:, joint] = make_hemisphere_continuous(quats[:, joint])
    return Clip(
        fps=clip.fps,
        times=times,
        rotations=quats,
        translations=clip.translations,
        scales=scales,
        joint_names=clip.joint_names,
    )
