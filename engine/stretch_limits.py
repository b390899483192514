"""Squash-and-stretch limits: a dynamic line's length held within ``[lo, hi]`` times the
body's projected rest length, smoothly.

A stroke can ask for any length — a pen dashing across the canvas stretches a
path-following body five times, an outline traced from SVG seven — and an animator wants
squash and stretch, not a body pulled into a string. The limit is soft: in log length
ratio ``x = log r`` it is the identity between the knees and saturates towards ``log lo``
and ``log hi`` with ``tanh`` beyond them (C1 everywhere: no kink where a limit starts to
bite). Each frame's line is scaled about one of its points (the anchor), its shape kept.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .tolerances import ZERO_LENGTH_PX

FloatArray = NDArray[np.float64]

#: The knees sit this fraction of the half-range (in log ratio) inside each limit.
KNEE_FRACTION = 0.2


def soft_limit(ratio: FloatArray, lo: float, hi: float) -> FloatArray:
    """``ratio`` (> 0) pulled smoothly into ``[lo, hi]``: unchanged between the knees,
    approaching the limits asymptotically beyond them, C1."""
    r = np.asarray(ratio, dtype=np.float64)
    x = np.log(np.maximum(r, 1e-12))
    a, b = math.log(lo), math.log(hi)
    knee = KNEE_FRACTION * (b - a) / 2.0
    top, bottom = b - knee, a + knee
    out = r.copy()  # unchanged, bit for bit, between the knees
    high, low = x > top, x < bottom
    out[high] = np.exp(top + knee * np.tanh((x[high] - top) / knee))
    out[low] = np.exp(bottom + knee * np.tanh((x[low] - bottom) / knee))
    return out


def limit_stretch(
    points: FloatArray,
    rest_px: float,
    limits: tuple[float, float],
    anchor: int,
    joints: NDArray[np.intp] | None = None,
) -> tuple[FloatArray, float, float]:
    """Lines ``(T, S, 2)`` scaled about their point ``anchor`` so that each frame's length
    over ``rest_px`` lies within ``limits`` (see :func:`soft_limit`). Returns the lines and
    the smallest and largest ratio asked for.

    The length is the polyline's through the samples ``joints`` (the body's bones: a
    one-bone body bent along a curve is as long as its chord), or through every sample."""
    at = points if joints is None else points[:, joints]
    lengths = np.linalg.norm(np.diff(at, axis=1), axis=-1).sum(axis=1)
    rest = max(rest_px, ZERO_LENGTH_PX)
    ratio = lengths / rest
    lo, hi = limits
    wanted = soft_limit(np.maximum(ratio, 1e-12), lo, hi)
    # exactly 1 between the knees, so a line inside them is left bit for bit as it was
    scale = np.where(
        (lengths > ZERO_LENGTH_PX) & (wanted != np.maximum(ratio, 1e-12)),
        wanted / np.maximum(ratio, 1e-12),
        1.0,
    )
    limited = points.copy()  # frames between the knees keep their points bit for bit
    bent = scale != 1.0
    pivot = points[bent, anchor : anchor + 1, :]
    limited[bent] = pivot + (points[bent] - pivot) * scale[bent, None, None]
    return limited, float(ratio.min()), float(ratio.max())
