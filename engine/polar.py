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
    lengths = np.linalg.norm(d, axis=-1)
    angles = np.arctan2(d[..., 1], d[..., 0])
    degenerate = lengths <= DEGENERATE_SEGMENT_FRACTION * np.maximum(
        np.max(lengths, axis=-1, keepdims=True), TINY
    )
    if np.any(degenerate):
        angles = _fill_degenerate(angles, degenerate)
    return np.unwrap(angles, axis=-1), lengths, p[..., 0, :].copy()


def _fill_degenerate(angles: FloatArray, degenerate: NDArray[np.bool_]) -> FloatArray:
    """Carry the last defined angle forward over zero-length segments (backward at the start)."""
    flat = angles.reshape(-1, angles.shape[-1]).copy()
    mask = degenerate.reshape(flat.shape)
    for row, bad in zip(flat, mask, strict=True):
        good = np.flatnonzero(~bad)
        if good.size == 0:
            row[:] = 0.0
            continue
        idx = np.maximum.accumulate(np.where(bad, 0, np.arange(row.size)))
        idx[: good[0]] = good[0]
        row[:] = row[idx]
    return flat.reshape(angles.shape)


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
