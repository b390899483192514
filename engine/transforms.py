"""Rigid-transform helpers on numpy arrays: TRS <-> 4x4 matrices, axis rotations.

Quaternion conversions go through ``scipy.spatial.transform.Rotation``; the hot paths of the
matcher compose plain ``(T, 3, 3)`` matrices (a numpy product of 600 matrices costs about
25 µs, a ``Rotation`` product about 0.3 ms with scipy 1.17).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .tolerances import TINY

FloatArray = NDArray[np.float64]


def quaternions_to_matrices(quaternions: FloatArray) -> FloatArray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` xyzw."""
    q = np.asarray(quaternions, dtype=np.float64)
    flat = q.reshape(-1, 4)
    if flat.shape[0] == 0:
        return np.zeros((*q.shape[:-1], 3, 3))
    return Rotation.from_quat(flat).as_matrix().reshape(*q.shape[:-1], 3, 3)


def matrices_to_quaternions(matrices: FloatArray) -> FloatArray:
    """Unit quaternions ``(..., 4)`` xyzw of rotation matrices ``(..., 3, 3)``.

    The sign is chosen with ``w >= 0``; callers that need continuity over time apply
    :func:`make_hemisphere_continuous` afterwards.
    """
    m = np.asarray(matrices, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros((*m.shape[:-2], 4))
    q = Rotation.from_matrix(flat).as_quat(canonical=True)
    return q.reshape(*m.shape[:-2], 4)


def make_hemisphere_continuous(quaternions: FloatArray, axis: int = 0) -> FloatArray:
    """Flip quaternion signs along ``axis`` so consecutive samples have a non-negative dot.

    ``q`` and ``-q`` are the same rotation; LINEAR glTF samplers and USD interpolate the
    components, so a sign flip between two samples would spin the joint the long way round.
    """
    q = np.moveaxis(np.asarray(quaternions, dtype=np.float64), axis, 0).copy()
    if q.shape[0] < 2:
        return np.moveaxis(q, 0, axis)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumsum(dots < 0.0, axis=0) % 2 == 1
    q[1:][flips] *= -1.0
    return np.moveaxis(q, 0, axis)


def trs_to_matrices(
    translations: FloatArray, rotations: FloatArray, scales: FloatArray
) -> FloatArray:
    """4x4 matrices ``T @ R @ S`` of translations ``(..., 3)``, xyzw rotations and scales."""
    t = np.asarray(translations, dtype=np.float64)
    linear = quaternions_to_matrices(rotations) * np.asarray(scales, dtype=np.float64)[..., None, :]
    out = np.zeros((*t.shape[:-1], 4, 4))
    out[..., :3, :3] = linear
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def decompose_matrices(
    matrices: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Translations, xyzw rotations and scales of affine matrices ``(..., 4, 4)`` = ``T R S``.

    Scales are the column norms; a negative determinant (a mirror) is carried by the x scale.
    A matrix with shear has no exact TRS form: the rotation is then the orthonormal factor
    nearest to the normalised columns.
    """
    m = np.asarray(matrices, dtype=np.float64)
    translations = m[..., :3, 3].copy()
    linear = m[..., :3, :3]
    scales = np.linalg.norm(linear, axis=-2)
    det = np.linalg.det(linear)
    scales[..., 0] = np.where(det < 0.0, -scales[..., 0], scales[..., 0])
    safe = np.where(np.abs(scales) > TINY, scales, 1.0)
    rotations = matrices_to_quaternions(linear / safe[..., None, :])
    return translations, rotations, scales


def axis_rotation_matrices(axis: FloatArray, angles: FloatArray) -> FloatArray:
    """Rotation matrices ``(..., 3, 3)`` by ``angles (...)`` radians about one unit ``axis (3,)``.

    Rodrigues' formula ``I + sin θ K + (1 − cos θ) K²``, vectorised over the angles.
    """
    a = np.asarray(axis, dtype=np.float64)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    k2 = k @ k
    theta = np.asarray(angles, dtype=np.float64)[..., None, None]
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * k2


def axis_angle_quaternions(axis: FloatArray, angles: FloatArray) -> FloatArray:
    """xyzw quaternions ``(T, 4)`` turning by ``angles (T,)`` about unit axes ``(3,)`` or
    ``(T, 3)``."""
    half = 0.5 * np.asarray(angles, dtype=np.float64)
    out = np.empty((half.shape[0], 4))
    out[:, :3] = np.asarray(axis, dtype=np.float64) * np.sin(half)[:, None]
    out[:, 3] = np.cos(half)
    return out


def multiply_quaternions(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton products ``a ⊗ b`` of xyzw quaternions ``(..., 4)``, broadcasting (rotation
    ``a`` after ``b``, as ``Rotation(a) * Rotation(b)``).

    The matcher's hot path turns a few thousand rotations per joint; scipy's ``Rotation``
    costs about 0.3 ms per product of 600 there, this closed form a few microseconds (for a
    single ``b`` it is one matrix product, ``a @ M(b)``).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if b.ndim == 1:
        bx, by, bz, bw = b
        right = np.array(
            [
                [bw, -bz, by, -bx],
                [bz, bw, -bx, -by],
                [-by, bx, bw, -bz],
                [bx, by, bz, bw],
            ]
        )
        out: FloatArray = a @ right
        return out
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )
