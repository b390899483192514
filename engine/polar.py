"""Polar form of a polyline: absolute segment angles, lengths and an origin (eqs 5.1–5.2).

Interpolating lines in this form keeps segment lengths: where two key lines have a segment
of the same length, every in-between line has it too (§5.2.1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .tolerances import DEGENERATE_SEGMENT_FRACTION, TINY

FloatArray = NDArray[np.float64]


def decompose_polar(points: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Angles, lengths and origin of polylines ``(..., S, 2)`` (eq 5.2).

    Returns
    -------
    angles : (..., S−1) radians
        ``θ_j = ∠(x̄, x_{j+1} − x_j)`` against the x axis ``x̄ = (1, 0)``, unwrapped along the
        line so consecutive segments differ by less than π. A zero-length segment takes the
        angle of the segment before it (of the first non-degenerate one at the start).
    lengths : (..., S−1)
        ``l_j = ‖x_{j+1} − x_j‖``.
    origin : (..., 2)
        ``x_0``.
    """
    p = np.asarray(points, dtype=np.float64)
    d = np.diff(p, axis=-2)
    dx, dy = d[..., 0], d[..., 1]
    lengths = np.sqrt(dx * dx + dy * dy)  # np.linalg.norm's sum, without its slow reduce
    angles = np.arctan2(dy, dx)
    degenerate = lengths <= DEGENERATE_SEGMENT_FRACTION * np.maximum(
        np.max(lengths, axis=-1, keepdims=True), TINY
    )
    if np.any(degenerate):
        angles = _fill_degenerate(angles, degenerate)
    return _unwrap(angles), lengths, p[..., 0, :].copy()


def _unwrap(angles: FloatArray) -> FloatArray:
    """``np.unwrap(angles, axis=-1)``, the same numbers, with the wrapping worked out only
    where consecutive angles jump by π or more (a roll's window unwraps a hundred thousand
    angles, of which a handful jump)."""
    jump = np.diff(angles, axis=-1)
    big = ~(np.abs(jump) < np.pi)  # NaN too, as np.unwrap does
    correction = np.zeros_like(jump)
    if np.any(big):
        dd = jump[big]
        wrapped = np.mod(dd + np.pi, 2 * np.pi) - np.pi
        np.copyto(wrapped, np.pi, where=(wrapped == -np.pi) & (dd > 0))
        correction[big] = wrapped - dd
    out = angles.copy()
    out[..., 1:] = angles[..., 1:] + correction.cumsum(axis=-1)
    return out


def _fill_degenerate(angles: FloatArray, degenerate: NDArray[np.bool_]) -> FloatArray:
    """Carry the last defined angle forward over zero-length segments (backward at the start);
    a line with no defined angle gets 0. All lines at once: a roll's window is hundreds."""
    flat = angles.reshape(-1, angles.shape[-1])
    mask = degenerate.reshape(flat.shape)
    column = np.arange(flat.shape[1])
    idx = np.maximum.accumulate(np.where(mask, 0, column), axis=1)
    first = np.argmax(~mask, axis=1)[:, None]  # the first defined angle of each line
    out = np.take_along_axis(flat, np.where(column < first, first, idx), axis=1)
    out[mask.all(axis=1)] = 0.0
    return out.reshape(angles.shape)


def reconstruct_polar(angles: FloatArray, lengths: FloatArray, origin: FloatArray) -> FloatArray:
    """Polylines ``(..., S, 2)`` from their polar form (eq 5.1):
    ``x_j = Σ_{n<j} l_n R(θ_n) x̄ + x_0``."""
    theta = np.asarray(angles, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.float64)
    steps = np.stack([lengths * np.cos(theta), lengths * np.sin(theta)], axis=-1)
    out = np.empty((*theta.shape[:-1], theta.shape[-1] + 1, 2))
    out[..., 0, :] = origin
    out[..., 1:, :] = np.asarray(origin)[..., None, :] + np.cumsum(steps, axis=-2)
    return out
