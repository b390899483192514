"""Reference strokes: the bone-to-line mapping by closest points (§3.5.2, eq 3.4).

By default joint group ``g`` of a body line maps to its cumulative projected rest length,
normalised (DESIGN.md "Mapping"). A ``reference`` stroke drawn over the rest pose replaces
that: the stroke, oriented like a key line (``s = 0`` at the body line's ``from`` end unless
``"orient": "as-drawn"``) and parameterised by arc length, gives each group the parameter
of its closest point (eq 3.4)

    s_g = argmin_s ‖x_ref(s) − P x_g‖,

computed once, for every stroke of the line. Key lines and space-time windows are then read
at those parameters, so a line drawn with another rhythm than the body (a long neck, a
short tail) puts each joint where the animator meant: the reference's shape is carried to
the line of action as a deformation transfer (§3.5.2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .body_line import BodyLine
from .errors import InputError
from .sketch import ORIENT_AS_DRAWN, Stroke
from .strokes import arc_length_parameter
from .tolerances import DISTINCT_PARAMETER, TINY
from .view import View

FloatArray = NDArray[np.float64]


def closest_parameters(polyline: FloatArray, params: FloatArray, points: FloatArray) -> FloatArray:
    """The parameter ``(Q,)`` of the point of a polyline ``(N, 2)`` (placed at increasing
    ``params (N,)``, linear between) closest to each of ``points (Q, 2)`` — eq 3.4. Of
    several closest points, the one of least parameter.

    Examples
    --------
    On the polyline (0, 0) → (10, 0) at params 0 → 1, the point (3, 5) maps to 0.3.
    """
    a = polyline[:-1]
    d = np.diff(polyline, axis=0)
    length2 = np.sum(d * d, axis=1)
    out = np.empty(len(points))
    for i, p in enumerate(points):  # one pass over the samples per joint: O(N) memory
        rel = p - a
        t = np.clip(np.sum(rel * d, axis=1) / np.maximum(length2, TINY), 0.0, 1.0)
        dist2 = np.sum((rel - t[:, None] * d) ** 2, axis=1)
        k = int(np.argmin(dist2))  # first of equals: the least parameter
        out[i] = params[k] + t[k] * (params[k + 1] - params[k])
    return out


def reference_mapping(
    line: BodyLine,
    stroke: Stroke,
    view: View,
    rest_positions: FloatArray,
    names: Sequence[str],
) -> BodyLine:
    """``line`` with its group parameters ``s`` taken from a reference stroke (eq 3.4).

    Parameters
    ----------
    line : BodyLine
        Planned on the rest pose in ``view``.
    stroke : Stroke
        The ``reference`` stroke, cleaned (at least two distinct samples).
    view : View
        The view it is drawn in (the line's).
    rest_positions : (J, 3) metres
    names : sequence of str
        The skeleton's joint names, for messages.

    Raises
    ------
    InputError
        At the stroke, when two consecutive groups do not map to increasing parameters (a
        reference that doubles back, or one drawn away from the body line).
    """
    points = stroke.points
    if stroke.orient != ORIENT_AS_DRAWN and float((points[-1] - points[0]) @ line.rest_chord) < 0:
        points = points[::-1]  # the orientation rule of key lines
    projected = view.project(rest_positions[[group[0] for group in line.groups]])
    s = closest_parameters(points, arc_length_parameter(points), projected)
    bad = np.flatnonzero(np.diff(s) <= DISTINCT_PARAMETER)
    if bad.size:
        g = int(bad[0])
        first, second = (names[line.groups[k][0]] for k in (g, g + 1))
        raise InputError(
            f"reference for body line {line.label}: joints {first} and {second} map to "
            f"s {s[g]:.4g} and {s[g + 1]:.4g} on it, not increasing from its 'from' end; "
            "draw the reference along the body line, over its rest pose",
            where=stroke.where,
        )
    return dataclasses.replace(line, s=s)
