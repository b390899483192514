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

A track (§4.3, :mod:`~sketchanim.engine.tracks`) is handed over as one solver line per
state, all owned by the track's planned line and on its keys' ``2N − 1`` nodes: each key's
own body line, holding (:attr:`~sketchanim.engine.optimize.SolverLine.frames`) in the
frames at that key (and before the first key, after the last), and each shared line
``C_k = Ω(t_k) ∩ Ω(t_{k+1})``, its constrained bones on the interpolated line of
:func:`~sketchanim.engine.tracks.span_points`, holding strictly between the two keys. A
joint that joins or leaves the line has no shape term between keys: the smoothness term
(eq 4.4) carries it from one key's pose to the next.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from .body_line import BodyLine, joint_samples
from .dynamic_line import DynamicLine
from .hermite_reduction import (
    CURVE_NODE_SPACING,
    WAVE_NODES_PER_PERIOD,
    curve_nodes,
    key_line_nodes,
)
from .looping import loop_period
from .objective_terms import trapezoid_weights
from .optimize import SolverLine
from .pipeline import PlannedLine, line_curve
from .tracks import TrackMotion, span_points, track_states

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
    tracks: Mapping[int, TrackMotion] | None = None,
) -> list[SolverLine]:
    """The optimiser's view of the pipeline's planned lines: ``dynamic`` holds the dynamic
    lines of those that are not tracks, in order; ``tracks`` each track's motion by its
    place among ``lines`` (its solver lines: :func:`track_solver_lines`). Each solver line
    is owned by its planned line's place."""
    tracks = tracks or {}
    own = iter(dynamic)
    out = []
    for index, planned in enumerate(lines):
        if index in tracks:
            out.extend(track_solver_lines(planned, tracks[index], times, index))
            continue
        line = next(own)
        twist = line.twist[:, joint_samples(planned.line, line.s)] if np.any(line.twist) else None
        out.append(
            SolverLine(
                line=planned.line,
                view=planned.view,
                s=np.asarray(line.s),
                points=np.asarray(line.points),
                nodes=line_nodes(planned, times, curve_spacing=curve_spacing),
                twist=twist,
                owner=index,
            )
        )
    return out


def track_solver_lines(
    planned: PlannedLine, motion: TrackMotion, times: FloatArray, owner: int
) -> list[SolverLine]:
    """A track's solver lines (module notes): its keys' lines, then its shared lines, each
    sampled at its groups (``s`` its group parameters) and weighted by the frames where it
    is the track's ``Ω(t)``; ``owner`` is the track's place among the planned lines."""
    t = np.asarray(times, dtype=np.float64)
    nodes = line_nodes(planned, t)
    states = track_states(motion.track.times, t)
    weights = trapezoid_weights(t)
    key_times = motion.track.times
    out = []
    for k, key in enumerate(motion.track.keys):
        points = np.broadcast_to(motion.points[k], (len(t), *motion.points[k].shape))
        at_key = states == 2 * k
        # the key's line weighs as if held over the time nearer to it than to its
        # neighbours: its bones no neighbour shares are held by it alone
        near = 0.5 * (key_times[min(k + 1, len(key_times) - 1)] - key_times[max(k - 1, 0)])
        own = float(weights[at_key].sum())
        factor = max(1.0, (own + near) / own) if own > 0 else 1.0
        out.append(_state_line(key.line, motion, points, nodes, at_key * factor, owner))
    for k, span in enumerate(motion.spans):
        held = np.clip(t, motion.track.keys[k].time, motion.track.keys[k + 1].time)
        points = span_points(motion, k, held)
        out.append(_state_line(span.line, motion, points, nodes, states == 2 * k + 1, owner))
    return out


def _state_line(
    line: BodyLine,
    motion: TrackMotion,
    points: FloatArray,
    nodes: FloatArray,
    frames: FloatArray,
    owner: int,
) -> SolverLine:
    return SolverLine(
        line=line,
        view=motion.view,
        s=np.asarray(line.s, dtype=np.float64),
        points=np.array(points, dtype=np.float64),
        nodes=nodes,
        remap=False,
        frames=np.asarray(frames, dtype=np.float64),
        owner=owner,
    )
