"""Forward kinematics of the optimiser's unknowns, and the derivatives its Jacobian needs.

Two parameterisations, one per step of §4.3.1 ("Putting it all together"):

- *planar* (chapter 3 §3, the viewing-plane constraint): each solved joint ``j`` turns by an
  angle ``θ_j`` about its line's action-plane normal ``n`` (the view direction ``f``), as a
  world turn composed after its parent's, exactly as the exact matcher turns it
  (``q'_j = q_j exp(θ_j n)`` with ``n`` expressed in the joint's frame); the root translates
  in the primary view's plane, ``x'_root = x_root + w_u u + w_v v``;
- *full 3D*: each solved joint's local rotation is the planar solution's times
  ``exp(φ_j)``, ``φ_j`` a rotation vector in the joint's own frame; the root as before.

A change ``dθ`` of a joint turns everything below it about the joint: a point ``x_k`` below
``j`` moves by ``(n × (x_k − x_j)) dθ`` and every frame below ``j`` (its own included) turns
by ``n dθ``. A change ``dφ`` does the same about the world axis ``Q_j J_r(φ_j) dφ`` (``Q_j``
the joint's world rotation, ``J_r`` the right Jacobian of SO(3)). The solver's analytic
Jacobian is built from these *axes* (:class:`Motion`).

Bones keep the lengths the exact solve gave them (the local translations per frame, eq 5.10
with ``--stretch``); parents' world frames are taken to be rotations times a uniform scale,
as the exact matcher takes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .skeleton import Skeleton
from .view import ORTHOGRAPHIC, View

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

SMALL_ANGLE = 1e-4
"""Radians below which the SO(3) Jacobians take their series (the closed forms divide by
powers of the angle)."""


@dataclass(frozen=True)
class Motion:
    """How one per-frame unknown moves the skeleton: a turn about ``axis`` through joint
    ``pivot`` (everything below it turns), or, with ``pivot`` −1, a translation of the
    whole tree along ``axis``.

    Attributes
    ----------
    pivot : int
    axis : (T, 3) float, world, per unit of the unknown
    """

    pivot: int
    axis: FloatArray


@dataclass(frozen=True)
class Chain:
    """What the kinematics need of the skeleton and the exact solve, fixed for a solve.

    Attributes
    ----------
    parents : (J,) int
    joints : tuple of int
        The joints whose positions and frames are computed (ascending: parents first).
    offsets : (T, J, 3) float
        Each joint's translation from its parent in the parent's *rest* world frame
        (``rest_linear_p @ t_j(t)``, ``t_j`` the exact solve's local translations).
    translations : (T, J, 3) float
        The exact solve's local translations.
    rest_frame : (J, 3, 3) float
        The rotation of each rest world frame.
    rotations : (J, 3, 3) float
        Rest local rotations.
    scales : (J, 3) float
    tree_root : int
        The joint whose translation the root unknowns move.
    root_rest : (3,) float
        Its rest translation.
    plane : (2, 3) float
        The primary view's ``u`` (right) and ``v`` (up) directions.
    below : dict joint -> frozenset of joints
        The joints at or below each joint (its subtree), among ``joints``.
    """

    parents: IntArray
    joints: tuple[int, ...]
    offsets: FloatArray
    translations: FloatArray
    rest_frame: FloatArray
    rotations: FloatArray
    scales: FloatArray
    tree_root: int
    root_rest: FloatArray
    plane: FloatArray
    below: dict[int, frozenset[int]]

    def moves(self, motion: Motion, joint: int) -> bool:
        """Whether ``motion`` moves ``joint``'s position."""
        if motion.pivot < 0:
            return joint in self.below[self.tree_root]
        return joint != motion.pivot and joint in self.below[motion.pivot]

    def turns(self, motion: Motion, joint: int) -> bool:
        """Whether ``motion`` turns ``joint``'s world frame."""
        return motion.pivot >= 0 and joint in self.below[motion.pivot]


def make_chain(
    skeleton: Skeleton,
    translations: FloatArray,
    wanted: Sequence[int],
    tree_root: int,
    plane: FloatArray,
) -> Chain:
    """The :class:`Chain` of ``wanted`` joints and their ancestors, bone lengths from the
    exact solve's local ``translations (T, J, 3)``."""
    joints = sorted({a for j in wanted for a in skeleton.ancestors(j)})
    rest_world = skeleton.rest_world_matrices()
    rest_linear = rest_world[:, :3, :3]
    rest_frame = rest_linear / np.linalg.norm(rest_linear, axis=1, keepdims=True)
    parents = skeleton.parents
    offsets = np.zeros_like(translations)
    for j in joints:
        p = int(parents[j])
        if p >= 0:
            offsets[:, j] = translations[:, j] @ rest_linear[p].T
    below: dict[int, set[int]] = {j: set() for j in joints}
    for k in joints:
        for a in skeleton.ancestors(k):
            below[a].add(k)
    return Chain(
        parents=parents,
        joints=tuple(joints),
        offsets=offsets,
        translations=np.asarray(translations, dtype=np.float64),
        rest_frame=rest_frame,
        rotations=skeleton.rest_rotation_matrices(),
        scales=np.asarray(skeleton.scales, dtype=np.float64),
        tree_root=tree_root,
        root_rest=np.asarray(skeleton.translations[tree_root], dtype=np.float64),
        plane=np.asarray(plane, dtype=np.float64),
        below={j: frozenset(v) for j, v in below.items()},
    )


@dataclass(frozen=True)
class Posed:
    """The skeleton posed by the unknowns, over frames.

    Attributes
    ----------
    positions : (T, J, 3) world positions (rows of joints outside the chain are zero)
    frames : (T, J, 3, 3) world rotations
    local : (T, J, 3, 3) local rotations
    """

    positions: FloatArray
    frames: FloatArray
    local: FloatArray


def rotation_about(axis: FloatArray, angles: FloatArray) -> FloatArray:
    """Rotations ``(T, 3, 3)`` by ``angles (T,)`` about one unit ``axis (3,)`` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s = np.sin(angles)[:, None, None]
    c = (1.0 - np.cos(angles))[:, None, None]
    out: FloatArray = np.eye(3) + s * k + c * (k @ k)
    return out


def pose_planar(
    chain: Chain,
    free: dict[int, FloatArray],
    theta: dict[int, FloatArray],
    root: FloatArray,
) -> Posed:
    """Pose the chain by planar turns: ``theta[j] (T,)`` about ``free[j]`` (a world axis) for
    each solved joint, the root moved by ``root (T, 2)`` in the plane."""
    n_frames, n_joints = chain.offsets.shape[:2]
    positions = np.zeros((n_frames, n_joints, 3))
    frames = np.zeros((n_frames, n_joints, 3, 3))
    local = np.zeros((n_frames, n_joints, 3, 3))
    turns: dict[int, FloatArray | None] = {}
    for j in chain.joints:
        p = int(chain.parents[j])
        parent_turn = turns.get(p) if p >= 0 else None
        if p < 0:
            if j == chain.tree_root:
                positions[:, j] = chain.root_rest + root @ chain.plane
            else:
                positions[:, j] = chain.translations[:, j]
        elif parent_turn is None:
            positions[:, j] = positions[:, p] + chain.offsets[:, j]
        else:
            positions[:, j] = positions[:, p] + np.einsum(
                "tij,tj->ti", parent_turn, chain.offsets[:, j]
            )
        if j in free:
            turn = rotation_about(free[j], theta[j])
            # the local rotation: the turn seen in the parent's turned rest frame
            relative = turn if parent_turn is None else turn @ parent_turn
            if p >= 0:
                base = chain.rest_frame[p]
                seen = turn if parent_turn is None else _conjugate(parent_turn, turn)
                local[:, j] = base.T @ seen @ base @ chain.rotations[j]
            else:
                local[:, j] = turn @ chain.rotations[j]
            turns[j] = relative
        else:
            turns[j] = parent_turn
            local[:, j] = chain.rotations[j]
        frames[:, j] = chain.rest_frame[j] if turns[j] is None else turns[j] @ chain.rest_frame[j]
    return Posed(positions, frames, local)


def _conjugate(outer: FloatArray, inner: FloatArray) -> FloatArray:
    """``outer^T inner outer`` over frames: a world turn seen in a turned frame."""
    out: FloatArray = np.swapaxes(outer, -1, -2) @ inner @ outer
    return out


def pose_local(chain: Chain, local: FloatArray, root: FloatArray) -> Posed:
    """Pose the chain by local rotations ``(T, J, 3, 3)`` (forward kinematics), the root
    moved by ``root (T, 2)`` in the plane."""
    n_frames, n_joints = chain.offsets.shape[:2]
    positions = np.zeros((n_frames, n_joints, 3))
    frames = np.zeros((n_frames, n_joints, 3, 3))
    linear = np.zeros((n_frames, n_joints, 3, 3))
    for j in chain.joints:
        p = int(chain.parents[j])
        own = local[:, j] * chain.scales[j][None, None, :]
        if p < 0:
            linear[:, j] = own
            if j == chain.tree_root:
                positions[:, j] = chain.root_rest + root @ chain.plane
            else:
                positions[:, j] = chain.translations[:, j]
        else:
            linear[:, j] = linear[:, p] @ own
            positions[:, j] = positions[:, p] + np.einsum(
                "tij,tj->ti", linear[:, p], chain.translations[:, j]
            )
        frames[:, j] = linear[:, j] / np.linalg.norm(linear[:, j], axis=1, keepdims=True)
    return Posed(positions, frames, np.array(local))


def skew(v: FloatArray) -> FloatArray:
    """The cross-product matrices ``(…, 3, 3)`` of vectors ``(…, 3)``."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def right_jacobian(phi: FloatArray) -> FloatArray:
    """``J_r(φ)`` ``(T, 3, 3)``: ``exp(φ + δ) ≈ exp(φ) exp(J_r(φ) δ)``."""
    angle = np.linalg.norm(phi, axis=-1)
    big = angle > SMALL_ANGLE
    safe = np.where(big, angle, 1.0)
    a = np.where(big, (1.0 - np.cos(safe)) / safe**2, 0.5 - angle**2 / 24.0)
    b = np.where(big, (safe - np.sin(safe)) / safe**3, 1.0 / 6.0 - angle**2 / 120.0)
    k = skew(phi)
    out: FloatArray = np.eye(3) - a[:, None, None] * k + b[:, None, None] * (k @ k)
    return out


def inverse_jacobians(r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``J_r^{-1}(r)`` and ``J_l^{-1}(r)`` ``(T, 3, 3)``: ``log(exp(r) exp(ε)) ≈ r + J_r^{-1} ε``
    and ``log(exp(ε) exp(r)) ≈ r + J_l^{-1} ε``."""
    angle = np.linalg.norm(r, axis=-1)
    big = angle > SMALL_ANGLE
    safe = np.where(big, angle, 1.0)
    c = np.where(
        big,
        1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)),
        1.0 / 12.0 + angle**2 / 720.0,
    )
    k = skew(r)
    k2 = c[:, None, None] * (k @ k)
    eye = np.eye(3)
    right: FloatArray = eye + 0.5 * k + k2
    left: FloatArray = eye - 0.5 * k + k2
    return right, left


def log_rotations(matrices: FloatArray) -> FloatArray:
    """Rotation vectors ``(…, 3)`` of rotation matrices ``(…, 3, 3)``."""
    shape = matrices.shape[:-2]
    out: FloatArray = Rotation.from_matrix(matrices.reshape(-1, 3, 3)).as_rotvec()
    return out.reshape(*shape, 3)


def exp_rotations(vectors: FloatArray) -> FloatArray:
    """Rotation matrices ``(…, 3, 3)`` of rotation vectors ``(…, 3)``."""
    shape = vectors.shape[:-1]
    out: FloatArray = Rotation.from_rotvec(vectors.reshape(-1, 3)).as_matrix()
    return out.reshape(*shape, 3, 3)


def projection_jacobian(view: View, points: FloatArray) -> FloatArray:
    """``∂ pixel / ∂ world point`` ``(T, 2, 3)`` of ``view`` at world ``points (T, 3)``."""
    basis = view.basis
    focal = view.focal
    rows = np.stack([basis[0], -basis[1]])  # (2, 3): +x right, +y down
    if view.projection == ORTHOGRAPHIC:
        return np.broadcast_to(focal * rows, (len(points), 2, 3))
    c = view.camera_coordinates(points)
    z = c[:, 2]
    d_xy = focal / z
    # px = W/2 + F x/z, py = H/2 − F y/z
    jx = d_xy[:, None] * basis[0] - (focal * c[:, 0] / (z * z))[:, None] * basis[2]
    jy = -d_xy[:, None] * basis[1] + (focal * c[:, 1] / (z * z))[:, None] * basis[2]
    out: FloatArray = np.stack([jx, jy], axis=1)
    return out
