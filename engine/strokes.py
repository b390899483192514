"""Stroke cleaning and arc-length parameterisation (pipeline step 1)."""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .sketch import Stroke
from .tolerances import DUPLICATE_TOLERANCE_PX

FloatArray = NDArray[np.float64]

#: Samples further than this many duplicate tolerances from the one before them cannot
#: repeat the sample kept before them (they are checked without a loop).
NEAR_REPEAT = 4.0


def clean_stroke(stroke: Stroke) -> Stroke:
    """Reject what no stroke can hold and drop repeated samples.

    Raises :class:`InputError` (located at the stroke, or at the sample) for an empty or
    one-sample stroke, a non-finite coordinate or time, and a stroke with fewer than two
    distinct points (times that decrease cannot reach here: :class:`Stroke` refuses them).
    A sample at the same position as the sample kept before it is dropped (the first of a
    run is kept, with its time). Cleaning is idempotent.
    """
    points, times = stroke.points, stroke.times
    n = stroke.n_samples
    if n == 0:
        raise InputError("the stroke has no samples", where=stroke.where)
    if times.shape[0] != n:
        raise InputError(
            f"the stroke has {n} points but {times.shape[0]} times", where=stroke.where
        )
    bad = ~np.isfinite(points).all(axis=1) | ~np.isfinite(times)
    if stroke.pressure is not None:
        bad |= ~np.isfinite(stroke.pressure)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError("not a finite number (NaN or infinity)", where=stroke.where_of(i))
    if n == 1:
        raise InputError(
            "the stroke has a single sample; a line needs at least two points", where=stroke.where
        )
    keep = np.ones(n, dtype=bool)
    # A run of repeats must compare with the sample kept, not with its predecessor.
    step_len = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.any(step_len <= DUPLICATE_TOLERANCE_PX):
        # Only a sample near the one before it can repeat the sample kept: one further
        # from its predecessor than NEAR_REPEAT tolerances is further than the tolerance
        # from whatever was kept (its predecessor, or one within a tolerance of that), so
        # the others are kept without a look.
        last = 0  # the last sample kept
        for i in (np.flatnonzero(step_len <= NEAR_REPEAT * DUPLICATE_TOLERANCE_PX) + 1).tolist():
            if keep[i - 1]:
                last = i - 1
            if np.linalg.norm(points[i] - points[last]) <= DUPLICATE_TOLERANCE_PX:
                keep[i] = False
    if keep.sum() < 2:
        raise InputError(
            "the stroke has no length (all its samples are at one point)", where=stroke.where
        )
    return _kept(stroke, keep)


def is_a_tap(stroke: Stroke) -> bool:
    """A pen tap: finite samples, all at one point (:func:`clean_stroke` refuses it as a
    single sample or a stroke with no length; recordings hold many)."""
    points, n = stroke.points, stroke.n_samples
    samples = [points, stroke.times] + ([] if stroke.pressure is None else [stroke.pressure])
    if n == 0 or stroke.times.shape[0] != n or not all(np.isfinite(a).all() for a in samples):
        return False
    return bool(np.all(np.linalg.norm(points - points[0], axis=1) <= DUPLICATE_TOLERANCE_PX))


def _kept(stroke: Stroke, keep: NDArray[np.bool_]) -> Stroke:
    """The stroke with the samples ``keep`` marks, still located by their index as read."""
    if keep.all():
        return stroke
    where_of = stroke.where_of
    index = np.flatnonzero(keep)
    return dataclasses.replace(
        stroke,
        points=stroke.points[keep],
        times=stroke.times[keep],
        pressure=None if stroke.pressure is None else stroke.pressure[keep],
        sample_where=lambda i: where_of(int(index[i])),
    )


def clean_timed_stroke(stroke: Stroke) -> Stroke:
    """Clean a stroke whose timing matters (a space-time curve).

    The checks of :func:`clean_stroke` apply, but repeated positions are kept (a pen
    resting in place is a pause, and pauses are timing); a sample reported at the same time
    as the sample before it is dropped. Raises :class:`InputError` when the times span no
    duration.
    """
    checked = clean_stroke(stroke)  # the validation; its result drops pauses, so not used
    del checked
    times = stroke.times
    keep = np.concatenate([[True], np.diff(times) > 0.0])
    if keep.sum() < 2 or not times[-1] > times[0]:
        raise InputError(
            "its times do not increase (a space-time curve needs its drawing timing)",
            where=stroke.where,
        )
    return _kept(stroke, keep)


def arc_length_parameter(points: FloatArray) -> FloatArray:
    """Normalised cumulative arc length ``(N,)`` in [0, 1] of a polyline ``(N, 2)``."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    return cum / cum[-1]


def polyline_length(points: FloatArray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def sample_polyline(points: FloatArray, params: FloatArray, query: FloatArray) -> FloatArray:
    """Points ``(Q, 2)`` of the piecewise-linear curve through ``points (N, 2)`` placed at
    increasing ``params (N,)``, evaluated at ``query (Q,)`` (clamped to the ends)."""
    q = np.asarray(query, dtype=np.float64)
    return np.stack(
        [np.interp(q, params, points[:, 0]), np.interp(q, params, points[:, 1])], axis=-1
    )
