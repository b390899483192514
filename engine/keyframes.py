"""Key lines of action interpolated over time in polar form (§5.2.1, eq 5.3).

Each key line is decomposed into segment angles, lengths and its origin (eq 5.2); these
are interpolated with cubic Hermite splines whose tangents are Catmull-Rom averages, and
the in-between lines are rebuilt by integrating the rotated segments (eq 5.1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .polar import decompose_polar, reconstruct_polar

FloatArray = NDArray[np.float64]


def hermite_basis(u: FloatArray) -> FloatArray:
    """The cubic Hermite basis ``B(u)`` of eq 5.3, ``(4, ...)`` for ``u`` in [0, 1]:
    ``h00 = 2u³ − 3u² + 1``, ``h10 = u³ − 2u² + u``, ``h01 = −2u³ + 3u²``, ``h11 = u³ − u²``
    (value at the start, tangent at the start, value at the end, tangent at the end)."""
    u = np.asarray(u, dtype=np.float64)
    u2 = u * u
    u3 = u2 * u
    return np.stack([2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2])


def catmull_rom_tangents(key_times: FloatArray, values: FloatArray) -> FloatArray:
    """Tangents ``(M, D)`` at the keys: Catmull-Rom averages for the inner keys,
    ``(v_{k+1} − v_{k−1}) / (t_{k+1} − t_{k−1})`` (the non-uniform form), and zero at the first
    and last key, so the motion is C1 where it meets the held poses before and after."""
    v = np.asarray(values, dtype=np.float64)
    t = np.asarray(key_times, dtype=np.float64)
    tangents = np.zeros_like(v)
    if len(t) > 2:
        tangents[1:-1] = (v[2:] - v[:-2]) / (t[2:] - t[:-2])[:, None]
    return tangents


def interpolate_hermite(key_times: FloatArray, values: FloatArray, times: FloatArray) -> FloatArray:
    """Evaluate the Catmull-Rom Hermite spline through ``values (M, D)`` at ``times (T,)``.

    Times before the first key hold the first value, times after the last hold the last.
    """
    t = np.asarray(key_times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    query = np.clip(np.asarray(times, dtype=np.float64), t[0], t[-1])
    if len(t) == 1:
        return np.broadcast_to(v[0], (len(query), v.shape[1])).copy()
    tangents = catmull_rom_tangents(t, v)
    k = np.clip(np.searchsorted(t, query, side="right") - 1, 0, len(t) - 2)
    span = t[k + 1] - t[k]
    basis = hermite_basis((query - t[k]) / span)
    return (
        basis[0][:, None] * v[k]
        + (basis[1] * span)[:, None] * tangents[k]
        + basis[2][:, None] * v[k + 1]
        + (basis[3] * span)[:, None] * tangents[k + 1]
    )


def align_windings(angles: FloatArray) -> FloatArray:
    """Shift each key's angles ``(M, S−1)`` by a whole number of turns so it is as close as
    possible (in mean angle) to the key before it: the line turns the short way between keys."""
    out = np.array(angles, dtype=np.float64)
    for k in range(1, out.shape[0]):
        turns = np.round(np.mean(out[k] - out[k - 1]) / (2 * np.pi))
        out[k] -= 2 * np.pi * turns
    return out


def interpolate_key_lines(
    key_times: FloatArray, key_points: FloatArray, times: FloatArray
) -> FloatArray:
    """Dynamic line points ``(T, S, 2)`` interpolating key lines ``(M, S, 2)`` (eq 5.3).

    Parameters
    ----------
    key_times : (M,) strictly increasing seconds
    key_points : (M, S, 2)
        Each key line sampled at the same S line parameters.
    times : (T,) seconds

    Lengths are interpolated too (and clipped at zero where a spline would overshoot), so a
    segment of equal length in two keys keeps that length in between.
    """
    theta, length, origin, _ = interpolate_polar(key_times, key_points, times, root=0)
    return reconstruct_polar(theta, length, origin)


def interpolate_polar(
    key_times: FloatArray, key_points: FloatArray, times: FloatArray, *, root: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The polar form of the interpolated lines (eq 5.3): segment angles ``(T, S−1)``,
    lengths ``(T, S−1)`` (clipped at zero) and the point ``root`` of the line ``(T, 2)``,
    each a Catmull-Rom Hermite spline through the keys'; and the keys' own angles
    ``(M, S−1)``, their windings aligned."""
    angles, lengths, _ = decompose_polar(key_points)
    angles = align_windings(angles)
    n_seg = angles.shape[1]
    stacked = np.concatenate([angles, lengths, key_points[:, root, :]], axis=1)
    values = interpolate_hermite(key_times, stacked, times)
    theta = values[:, :n_seg]
    length = np.maximum(values[:, n_seg : 2 * n_seg], 0.0)
    return theta, length, values[:, 2 * n_seg :], angles
