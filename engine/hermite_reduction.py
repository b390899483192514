"""The optimiser's motion reduction (§4.3, "Staging and solving for motion"): each unknown
trajectory is a cubic Hermite spline on a few nodes, and the optimiser solves for the
spline's value and slope at every node instead of one value per frame.

The thesis puts one node at each key stroke and one between consecutive keys, ``2N − 1``
nodes for ``N`` keys (:func:`key_line_nodes`). Both the value and the slope of the spline at
a node are unknowns (a Hermite spline is its values and derivatives at its nodes): between
two keys the polar key interpolation (eq 5.3) is itself a cubic in time, and a node midway
with its own value and slope holds any such cubic exactly, so the reduced motion can follow
the drawn motion where the smoothness term allows it. A space-time curve has no keys to
count; :func:`curve_nodes` documents its rule.

The spline is linear in its coefficients: ``y(t) = Σ_k w_k(t) c_k`` with at most four
non-zero weights per time (value and slope of the two nodes around it), held in
:class:`HermiteBasis` as ``(T, 4)`` column indices and weights.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .keyframes import hermite_basis
from .tolerances import TIME_TOLERANCE

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

CURVE_NODE_SPACING = 1.0 / 12.0
"""Seconds: the most a space-time curve's nodes are apart — a pose every other frame at
24 fps, as animators key lively motion ("on twos"). A curve's own events (its start and
end, the contacts between its hops, keys drawn over it) are always nodes; the intervals
between them are split evenly down to this. (On the fixtures' paths and rolls a spacing of
1/8 s leaves the reduced motion about 1.7° off the lines on average, 1/12 s about 1.3°,
1/16 s about 1.1°; the largest errors are where the exact solve itself turns fastest.)"""

WAVE_NODES_PER_PERIOD = 6
"""A line carrying a wave (§5.3.2) has nodes at least this many times per wave period, so
the reduced motion can still wave (a sine is held to about 1 % by a Hermite spline on six
nodes a period)."""


@dataclass(frozen=True)
class HermiteBasis:
    """A cubic Hermite spline's weights at the frames of a clip.

    Attributes
    ----------
    nodes : (K,) float, seconds, strictly increasing
    columns : (T, 4) int
        Coefficient indices of each frame's four weights: the value of node ``k`` is
        coefficient ``2k``, its slope (per second) ``2k + 1``; a spline on one node has the
        value alone (one coefficient, a constant motion).
    weights : (T, 4) float
    """

    nodes: FloatArray
    columns: IntArray
    weights: FloatArray

    @property
    def n_coefficients(self) -> int:
        return 1 if len(self.nodes) == 1 else 2 * len(self.nodes)

    @property
    def n_frames(self) -> int:
        return int(self.columns.shape[0])

    def evaluate(self, coefficients: FloatArray) -> FloatArray:
        """The spline ``(T, D)`` at the frames, from coefficients ``(n_coefficients, D)``."""
        c = np.asarray(coefficients, dtype=np.float64)
        out: FloatArray = np.einsum("tk,tkd->td", self.weights, c[self.columns])
        return out

    def matrix(self) -> FloatArray:
        """The dense ``(T, n_coefficients)`` matrix of the weights."""
        out = np.zeros((self.n_frames, self.n_coefficients))
        rows = np.repeat(np.arange(self.n_frames), 4)
        np.add.at(out, (rows, self.columns.ravel()), self.weights.ravel())
        return out

    def fit(self, values: FloatArray) -> FloatArray:
        """The coefficients ``(n_coefficients, D)`` whose spline is nearest ``values (T, D)``
        in least squares over the frames (how the optimiser starts from the exact solution)."""
        v = np.asarray(values, dtype=np.float64)
        coefficients, *_ = np.linalg.lstsq(self.matrix(), v, rcond=None)
        return np.asarray(coefficients, dtype=np.float64)


def hermite_weights(nodes: FloatArray, times: FloatArray) -> HermiteBasis:
    """The basis of the Hermite spline on ``nodes (K,)`` at ``times (T,)``; times outside the
    nodes take the nearest end's value (and its slope over no time: none)."""
    k_nodes = np.asarray(nodes, dtype=np.float64)
    query = np.asarray(times, dtype=np.float64)
    n = len(query)
    if len(k_nodes) == 1:
        columns = np.zeros((n, 4), dtype=np.intp)
        weights = np.zeros((n, 4))
        weights[:, 0] = 1.0
        return HermiteBasis(k_nodes, columns, weights)
    clipped = np.clip(query, k_nodes[0], k_nodes[-1])
    k = np.clip(np.searchsorted(k_nodes, clipped, side="right") - 1, 0, len(k_nodes) - 2)
    span = k_nodes[k + 1] - k_nodes[k]
    basis = hermite_basis((clipped - k_nodes[k]) / span)  # (4, T): h00, h10, h01, h11
    columns = np.stack([2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3], axis=1).astype(np.intp)
    weights = np.stack([basis[0], basis[1] * span, basis[2], basis[3] * span], axis=1)
    return HermiteBasis(k_nodes, columns, weights)


def key_line_nodes(key_times: Iterable[float], start: float, end: float) -> FloatArray:
    """The ``2N − 1`` nodes of ``N`` keys (§4.3): each key, and one midway between each two;
    plus the clip's ``start`` and ``end`` where the keys do not reach them (a line holds its
    first and last key there, DESIGN.md "Several lines", and the spline holds with it).

    Examples
    --------
    Keys at 0, 0.6, 1.2 and 2 s give the seven nodes 0, 0.3, 0.6, 0.9, 1.2, 1.6 and 2.
    """
    keys = np.unique(np.asarray(list(key_times), dtype=np.float64))
    middles = 0.5 * (keys[1:] + keys[:-1])
    return _with_ends(np.concatenate([keys, middles]), start, end)


def curve_nodes(
    events: Iterable[float], start: float, end: float, spacing: float = CURVE_NODE_SPACING
) -> FloatArray:
    """Nodes of a line driven by a space-time curve (or carrying waves): its ``events``
    (the curve's start and end, the contacts between its hops, keys drawn over it) and
    the clip's ends, each interval between them split evenly so no two nodes are more than
    ``spacing`` seconds apart (:data:`CURVE_NODE_SPACING`)."""
    marks = _with_ends(np.asarray(list(events), dtype=np.float64), start, end)
    if spacing <= 0 or len(marks) < 2:
        return marks
    pieces = [marks[:1]]
    for a, b in zip(marks[:-1], marks[1:], strict=True):
        parts = max(1, int(np.ceil((b - a) / spacing - 1e-9)))
        pieces.append(a + (b - a) * np.arange(1, parts + 1) / parts)
    return np.concatenate(pieces)


def refined_nodes(nodes: FloatArray, start: float, end: float, spacing: float) -> FloatArray:
    """``nodes`` with nodes added inside ``[start, end]`` (clipped to the nodes' span) so no
    two are more than ``spacing`` seconds apart there (a pinned limb's, eq 4.6: holding a
    foot still while the hips move on a spline takes a finer spline than the hips')."""
    k_nodes = np.asarray(nodes, dtype=np.float64)
    lo, hi = max(start, float(k_nodes[0])), min(end, float(k_nodes[-1]))
    if not hi > lo or spacing <= 0:
        return k_nodes
    inside = k_nodes[(k_nodes > lo) & (k_nodes < hi)]
    marks = np.concatenate([[lo], inside, [hi]])
    extra = [
        a + (b - a) * np.arange(1, parts) / parts
        for a, b in zip(marks[:-1], marks[1:], strict=True)
        if (parts := int(np.ceil((b - a) / spacing - 1e-9))) > 1
    ]
    merged = np.unique(np.concatenate([k_nodes, [lo, hi], *extra]))
    keep = np.concatenate([[True], np.diff(merged) > TIME_TOLERANCE])
    return merged[keep]


def _with_ends(marks: FloatArray, start: float, end: float) -> FloatArray:
    """Sorted marks within ``[start, end]``, the two ends added, marks closer than
    :data:`TIME_TOLERANCE` merged (a node pair that close would make a slope of no span)."""
    inside = marks[(marks >= start - TIME_TOLERANCE) & (marks <= end + TIME_TOLERANCE)]
    points = np.unique(np.concatenate([[start], np.clip(inside, start, end), [end]]))
    keep = np.concatenate([[True], np.diff(points) > TIME_TOLERANCE])
    merged: FloatArray = points[keep]
    if len(merged) > 1 and merged[-1] < end:  # the last kept mark stands for the end
        merged[-1] = end
    return merged
