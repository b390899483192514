"""C- and S-shaped line smoothing by a cubic Hermite fit (§3.1).

The stroke, reparameterised at constant arc length, is fitted with a cubic Hermite curve
whose end positions are the stroke's ends: with one segment (two nodes) only the two
tangents are free, which confines the line to the C and S shapes drawing guides recommend;
with more segments, nodes are inserted at equal arc length and their positions are free too.
The curve is linear in its free positions and tangents, so the best fit is one linear
least-squares solve.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .keyframes import hermite_basis
from .strokes import arc_length_parameter, sample_polyline

FloatArray = NDArray[np.float64]

#: Samples of the constant-length curve the fit is made against, and of the fitted curve.
FIT_SAMPLES = 256


def fit_hermite_curve(points: FloatArray, n_segments: int = 1) -> FloatArray:
    """A smoothed copy ``(FIT_SAMPLES, 2)`` of the polyline ``points (N, 2)``.

    The result keeps the stroke's two end points exactly and is sampled at constant arc
    length along the fitted curve.
    """
    if n_segments < 1:
        raise ValueError("n_segments must be at least 1")
    u = np.linspace(0.0, 1.0, FIT_SAMPLES)
    x_cl = sample_polyline(points, arc_length_parameter(points), u)  # constant-length curve

    n = n_segments
    k = np.minimum((u * n).astype(np.int64), n - 1)
    local = u * n - k
    h00, h10, h01, h11 = hermite_basis(local)
    # Unknowns: node positions 1..n-1 (the ends are fixed) and tangents 0..n.
    n_pos = n - 1
    design = np.zeros((FIT_SAMPLES, n_pos + n + 1))
    rhs = x_cl.copy()
    rows = np.arange(FIT_SAMPLES)
    for weight, node in ((h00, k), (h01, k + 1)):
        fixed_start = node == 0
        fixed_end = node == n
        free = ~(fixed_start | fixed_end)
        rhs -= (weight * fixed_start)[:, None] * x_cl[0]
        rhs -= (weight * fixed_end)[:, None] * x_cl[-1]
        np.add.at(design, (rows[free], node[free] - 1), weight[free])
    # Tangents are per unit of the global parameter u; a segment spans 1/n of it.
    np.add.at(design, (rows, n_pos + k), h10 / n)
    np.add.at(design, (rows, n_pos + k + 1), h11 / n)
    solution, *_ = np.linalg.lstsq(design, rhs, rcond=None)

    positions = np.vstack([x_cl[:1], solution[:n_pos], x_cl[-1:]])
    tangents = solution[n_pos:]
    fitted = (
        h00[:, None] * positions[k]
        + (h10 / n)[:, None] * tangents[k]
        + h01[:, None] * positions[k + 1]
        + (h11 / n)[:, None] * tangents[k + 1]
    )
    return sample_polyline(fitted, arc_length_parameter(fitted), u)
