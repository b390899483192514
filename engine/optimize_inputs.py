"""What the pipeline hands the optimiser: each planned line's dynamic line and its Hermite
nodes (:mod:`~sketchanim.engine.hermite_reduction`), chosen from what drives the line.

- key lines: the thesis' ``2N − 1`` nodes (each key and one between each two); a looping
  line's keys counted at every repeat within the clip;
- a line driven by a space-time curve: the curve's events (start, end, the contacts
  between its hops, keys drawn over it), split to at most
  :data:`~sketchanim.engine.hermite_reduction.CURVE_NODE_SPACING` apart;
- a line carrying waves: additionally at least
  :data:`~sketchanim.engine.hermite_reduction.WAVE_NODES_PER_PERIOD` nodes per wave period.

Every line's nodes span the whole clip (a line holds its first and last key beyond them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .body_line import joint_samples
from .dynamic_line import DynamicLine
from .hermite_reduction import (
    CURVE_NODE_SPACING,
    WAVE_NODES_PER_PERIOD,
    curve_nodes,
    key_line_nodes,
)
from .looping import loop_period
from .optimize import SolverLine
from .pipeline import PlannedLine, line_curve

FloatArray = NDArray[np.float64]


def line_nodes(
    planned: PlannedLine, times: FloatArray, *, curve_spacing: float = CURVE_NODE_SPACING
) -> FloatArray:
    """The Hermite nodes ``(K,)`` of one planned line over the clip ``times`` (module notes)."""
    start, end = float(times[0]), float(times[-1])
    key_times = np.array([float(k.key_time or 0.0) for k in planned.keys])
    spacing = np.inf
    if planned.curve is not None:
        curve = line_curve(planned)
        events = [curve.start, curve.end, *key_times]
        events += [float(curve.clip_time(h.u_start)) for h in planned.curve.hops[1:]]
        spacing = curve_spacing
    elif len(key_times):
        period = loop_period(planned.keys, key_times)
        if period is not None:  # every repeat of the keys within the clip
            cycle = np.append(key_times, key_times[0] + period)
            first = int(np.floor((start - key_times[0]) / period)) - 1
            last = int(np.ceil((end - key_times[0]) / period)) + 1
            key_times = np.concatenate([cycle + n * period for n in range(first, last + 1)])
        nodes = key_line_nodes(key_times, start, end)
        if not planned.waves:
            return nodes
        events = list(nodes)
    else:
        events = []
    if planned.waves:
        spacing = min(spacing, *(w.period / WAVE_NODES_PER_PERIOD for w in planned.waves))
    return curve_nodes(events, start, end, spacing if np.isfinite(spacing) else 0.0)


def solver_lines(
    lines: Sequence[PlannedLine],
    dynamic: Sequence[DynamicLine],
    times: FloatArray,
    *,
    curve_spacing: float = CURVE_NODE_SPACING,
) -> list[SolverLine]:
    """The optimiser's view of the pipeline's planned lines and their dynamic lines."""
    out = []
    for planned, line in zip(lines, dynamic, strict=True):
        twist = line.twist[:, joint_samples(planned.line, line.s)] if np.any(line.twist) else None
        out.append(
            SolverLine(
                line=planned.line,
                view=planned.view,
                s=np.asarray(line.s),
                points=np.asarray(line.points),
                nodes=line_nodes(planned, times, curve_spacing=curve_spacing),
                twist=twist,
            )
        )
    return out
