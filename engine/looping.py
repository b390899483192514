"""Key lines played in a loop (§5.3.1, "Sketching secondary lines"; eq 5.3).

The keys of a body line whose strokes say ``loop`` repeat over the whole clip with period
``P``: key ``k`` sits at ``t_k + n·P`` for every whole ``n``, before the first key and
after the last alike. ``P`` is the stroke's ``loop.period``, else the keys' span plus one
mean key spacing, ``(t_{M−1} − t_0) · M / (M − 1)``, so the first key comes back one
spacing after the last (two keys 0.2 s apart flap with a 0.4 s period). It must be longer
than the keys' span.

The interpolation is eq 5.3's polar Hermite spline with Catmull-Rom tangents taken
cyclically — the last key's neighbour after it is the first key one period later, the
first key's before it the last one period earlier — so the motion is C1 everywhere,
across the loop's seam too, and passes exactly through every key. The angles of the first
key one period on take the winding nearest the last key's (the short way round the seam);
a loop whose keys wind a whole turn keeps turning, one turn a period.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .keyframes import align_windings, hermite_basis
from .polar import decompose_polar, reconstruct_polar
from .sketch import Stroke

FloatArray = NDArray[np.float64]


def loop_period(keys: Sequence[Stroke], key_times: FloatArray) -> float | None:
    """The period of a line's keys ``(M,)`` when one of its strokes says ``loop`` (None
    when none does): the one period the strokes give, else the default (module docstring).

    Raises
    ------
    InputError
        Located at a stroke: two strokes give different periods; a period not longer than
        the keys' span; a loop of one key (it would hold still).
    """
    looping = [k for k in keys if k.loop]
    if not looping:
        return None
    given = [k for k in looping if k.loop_period is not None]
    for other in given[1:]:
        if other.loop_period != given[0].loop_period:
            raise InputError(
                f"loop period {other.loop_period:g} s differs from the {given[0].loop_period:g} s "
                f"of {given[0].where} on the same body line",
                where=other.where,
            )
    t = np.asarray(key_times, dtype=np.float64)
    span = float(t[-1] - t[0])
    if len(t) < 2:
        raise InputError("a loop needs at least two keys on its body line", where=looping[0].where)
    if given:
        period = float(given[0].loop_period or 0.0)
        if not period > span:
            raise InputError(
                f"loop period {period:g} s is not longer than the keys' span, {span:g} s "
                "(the first key would come back before the last)",
                where=given[0].where,
            )
        return period
    return span * len(t) / (len(t) - 1)


def periodic_tangents(key_times: FloatArray, values: FloatArray, closing: FloatArray,
                      period: float) -> FloatArray:  # fmt: skip
    """Catmull-Rom tangents ``(M, D)`` at keys repeating with ``period``: the non-uniform
    average ``(v_{k+1} − v_{k−1}) / (t_{k+1} − t_{k−1})`` with the neighbours taken round the
    loop (``closing`` is the first key's value one period on, ``v_M``)."""
    t = np.asarray(key_times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    shift = closing - v[0]  # what one period adds (whole turns of the angles)
    after_v = np.vstack([v[1:], closing[None]])
    after_t = np.concatenate([t[1:], [t[0] + period]])
    before_v = np.vstack([(v[-1] - shift)[None], v[:-1]])
    before_t = np.concatenate([[t[-1] - period], t[:-1]])
    return np.asarray((after_v - before_v) / (after_t - before_t)[:, None], dtype=np.float64)


def interpolate_looped(
    key_times: FloatArray, values: FloatArray, closing: FloatArray, period: float,
    times: FloatArray,
) -> FloatArray:  # fmt: skip
    """The periodic Hermite spline ``(T, D)`` through ``values (M, D)`` at ``key_times``
    repeating every ``period`` (``closing``: the first value one period on), at ``times``."""
    t = np.asarray(key_times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    tangents = periodic_tangents(t, v, closing, period)
    knots = np.concatenate([t, [t[0] + period]])
    vals = np.vstack([v, closing[None]])
    tans = np.vstack([tangents, tangents[:1]])
    query = np.asarray(times, dtype=np.float64)
    cycles = np.floor((query - t[0]) / period)
    phase = query - cycles * period  # in [t_0, t_0 + P)
    k = np.clip(np.searchsorted(knots, phase, side="right") - 1, 0, len(t) - 1)
    span = knots[k + 1] - knots[k]
    basis = hermite_basis(np.clip((phase - knots[k]) / span, 0.0, 1.0))
    out = (
        basis[0][:, None] * vals[k]
        + (basis[1] * span)[:, None] * tans[k]
        + basis[2][:, None] * vals[k + 1]
        + (basis[3] * span)[:, None] * tans[k + 1]
    )
    return out + cycles[:, None] * (closing - v[0])[None, :]


def interpolate_looped_key_lines(
    key_times: FloatArray, key_points: FloatArray, times: FloatArray, period: float
) -> FloatArray:
    """Dynamic line points ``(T, S, 2)`` through key lines ``(M, S, 2)`` repeating every
    ``period`` seconds (see the module docstring; eq 5.3 in polar form)."""
    angles, lengths, origins = decompose_polar(key_points)
    angles = align_windings(angles)
    closing_angles = align_windings(np.stack([angles[-1], angles[0]]))[1]
    n_seg = angles.shape[1]
    stacked = np.concatenate([angles, lengths, origins], axis=1)
    closing = np.concatenate([closing_angles, lengths[0], origins[0]])
    values = interpolate_looped(key_times, stacked, closing, period, times)
    theta = values[:, :n_seg]
    length = np.maximum(values[:, n_seg : 2 * n_seg], 0.0)
    return reconstruct_polar(theta, length, values[:, 2 * n_seg :])
