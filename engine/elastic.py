"""Elastic key lines: the line of action as a simulated polar chain (§4.2, eqs 4.1–4.2).

The line is a chain of ``N`` rigid links (10 by default) rooted at its centre, its shape
held in the links' angles. The drawn keys define a target shape over time, their polar
interpolation (eq 5.3); the chain's angles are pulled toward it by a spring and slowed by
a damper, one unit of inertia a link,

    θ̈ = k (θ_target(t) − θ) − c θ̇,

so the line lags a turning target, carries its momentum past a key (follow-through) and
swings back into the next, landing on it late and fast. The spring acts on
local angles (each link's angle against its parent's, outward from the centre); the
dynamics are linear with the same ``k`` and ``c`` on every link, so they are the same on
the links' absolute angles, which is what is integrated.

Eq 4.2 keeps the keys: from key ``k`` the chain is simulated at a fixed step for a
horizon past the next key; the simulated frame closest to key ``k+1`` (eq 4.2) is made
to land on it by retiming the frames up to it onto ``[t_k, t_{k+1}]`` and adding the
correction ``Δθ_i = w_i (θ(t_{k+1}) − θ(t_i*))``, ``w_i`` falling linearly from 1 at the
matched frame to 0 at the interval's start (DESIGN.md, Errata). The next interval starts
from the key with the matched frame's velocity. The root (the line's centre) and the
segment lengths are interpolated as in eq 5.3, not simulated (as in the thesis).

Each link's simulated offset from the target is added to the angles of the line's
segments it covers, so the keys' drawn detail is kept and every key is met exactly.
Fixed steps and no randomness: the same keys give the same lines, bit for bit.
"""

from __future__ import annotations

import cmath
import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .keyframes import interpolate_hermite, interpolate_polar
from .polar import reconstruct_polar
from .sketch import INTERPOLATION_ELASTIC, Sketch, Stroke

FloatArray = NDArray[np.float64]

#: Links of the simulated chain (§4.2: "10 in this experiment").
DEFAULT_SEGMENTS = 10
#: Spring stiffness ``k`` (1/s²): a natural frequency of √k ≈ 9.5 rad/s, 1.5 Hz, a swing
#: about as quick as a character's between keys half a second apart.
DEFAULT_STIFFNESS = 90.0
#: Damper ``c`` (1/s): a damping ratio c / (2√k) ≈ 0.26 at the default stiffness, so the
#: line overshoots a key once, visibly, and settles (to 2 %) in about 4 / (ζ√k) ≈ 1.6 s.
DEFAULT_DAMPING = 5.0
#: Simulated frames between two keys (§4.2: "M = 40 frames").
FRAMES_PER_INTERVAL = 40
#: The simulation looks this many intervals past a key for the frame closest to the next:
#: a lagging line reaches it late, and its late frames are retimed onto the interval.
HORIZON = 2.0


def elastic_settings(keys: Sequence[Stroke]) -> tuple[float, float] | None:
    """``(stiffness, damping)`` of a body line whose keys ask for elastic interpolation, or
    None when none does (polar interpolation, eq 5.3).

    One key saying ``elastic`` makes the line elastic; the keys giving ``stiffness`` or
    ``damping`` must agree (one chain, one spring), the rest take what they give.

    Raises
    ------
    InputError
        Located at the first key whose ``stiffness`` or ``damping`` differs from an
        earlier key's.
    """
    if not any(k.interpolation == INTERPOLATION_ELASTIC for k in keys):
        return None
    chosen: dict[str, tuple[float, Stroke]] = {}
    for key in keys:
        for name in ("stiffness", "damping"):
            value = getattr(key, name)
            if value is None:
                continue
            if name in chosen and chosen[name][0] != value:
                first = chosen[name][1]
                raise InputError(
                    f"{name} {value:g} differs from {chosen[name][0]:g} given on key "
                    f"{first.id!r} of the same body line (one elastic line, one {name})",
                    where=key.where,
                )
            chosen.setdefault(name, (value, key))
    stiffness = chosen["stiffness"][0] if "stiffness" in chosen else DEFAULT_STIFFNESS
    damping = chosen["damping"][0] if "damping" in chosen else DEFAULT_DAMPING
    return stiffness, damping


def with_default_interpolation(sketch: Sketch, interpolation: str) -> Sketch:
    """``sketch`` with ``interpolation`` on every stroke that names none (``convert
    --interpolation``); a stroke's own field wins. Keys on a track (§4.3) keep the polar
    interpolation, an elastic chain being one body line: the sketch then warns once."""
    strokes = tuple(
        s
        if s.interpolation is not None or s.track is not None
        else dataclasses.replace(s, interpolation=interpolation)
        for s in sketch.strokes
    )
    warnings = sketch.warnings
    tracks = dict.fromkeys(s.track for s in sketch.strokes if s.track is not None)
    if interpolation == INTERPOLATION_ELASTIC and tracks:
        names = ", ".join(repr(t) for t in tracks)
        warnings += (
            f"--interpolation elastic: the keys of track {names} keep the polar interpolation "
            "(an elastic chain simulates one body line; a track's body lines change)",
        )
    return dataclasses.replace(sketch, strokes=strokes, warnings=warnings)


def chain_groups(n_segments: int, links: int) -> NDArray[np.intp]:
    """The link ``(n_segments,)`` each of a line's segments belongs to: ``links`` runs of
    consecutive segments, as equal as they divide (fewer links when there are fewer
    segments)."""
    links = max(1, min(links, n_segments))
    return np.minimum((np.arange(n_segments) * links) // n_segments, links - 1).astype(np.intp)


def _link_matrix(groups: NDArray[np.intp], links: int) -> FloatArray:
    """``(S−1, links)``: segment angles times it are each link's angle, the mean angle of
    the segments it covers."""
    counts = np.bincount(groups, minlength=links).astype(np.float64)
    return (groups[:, None] == np.arange(links)[None, :]).astype(np.float64) / counts


def simulate_chain(
    key_times: FloatArray,
    key_angles: FloatArray,
    target: Callable[[FloatArray], FloatArray],
    times: FloatArray,
    stiffness: float,
    damping: float,
) -> FloatArray:
    """The chain's angles ``(T, L)`` at ``times``, driven from key to key (eq 4.2).

    Parameters
    ----------
    key_times : (M,) strictly increasing seconds, M ≥ 2
    key_angles : (M, L) the chain's angles at the keys
    target : callable
        The target angles ``(F, L)`` at times ``(F,)`` (the keys' polar interpolation).
    times : (T,) seconds; before the first key the first key is held, after the last the
        last.
    stiffness, damping : the spring ``k`` (1/s²) and damper ``c`` (1/s)
    """
    t_out = np.asarray(times, dtype=np.float64)
    out = np.empty((len(t_out), key_angles.shape[1]))
    out[t_out <= key_times[0]] = key_angles[0]
    out[t_out >= key_times[-1]] = key_angles[-1]
    for k in range(1, len(key_times) - 1):
        out[t_out == key_times[k]] = key_angles[k]
    velocity = np.zeros(key_angles.shape[1])
    n_frames = int(round((FRAMES_PER_INTERVAL - 1) * HORIZON)) + 1
    for k in range(len(key_times) - 1):
        t0, t1 = float(key_times[k]), float(key_times[k + 1])
        span = t1 - t0
        dt = span / (FRAMES_PER_INTERVAL - 1)
        pull = target(t0 + dt * np.arange(n_frames, dtype=np.float64))
        frames, speeds = _spring_frames(key_angles[k], velocity, pull, dt, stiffness, damping)
        gap = np.sum((frames - key_angles[k + 1]) ** 2, axis=1)
        best = closest_frame(gap, last=k == len(key_times) - 2)
        weight = np.arange(best + 1) / best  # the erratum's linear correction, 0 → 1
        landed = frames[: best + 1] + weight[:, None] * (key_angles[k + 1] - frames[best])
        landed[best] = key_angles[k + 1]  # exactly, whatever the rounding of the sum
        # the matched frame's velocity, in the retimed clock
        velocity = speeds[best] * (best / (FRAMES_PER_INTERVAL - 1))
        inside = (t_out > t0) & (t_out < t1)
        out[inside] = _interp_rows(t_out[inside], t0 + span * np.arange(best + 1) / best, landed)
    return out


def step_matrix(stiffness: float, damping: float, dt: float) -> FloatArray:
    """``exp(A dt)`` for the free damped spring ``A = [[0, 1], [−k, −c]]``, in closed form
    (scipy's ``expm`` costs 15 ms on a 2×2 here; this, microseconds).

    With ``μ = −c/2`` and ``s = √(c²/4 − k)`` (imaginary when underdamped),
    ``(A − μI)² = s² I``, so ``exp(A dt) = e^{μ dt} (cosh(s dt) I + sinh(s dt)/s (A − μI))``,
    written with ``e^{(μ ± s) dt}`` (never above 1: ``|s| < |μ|`` when real) so a long step
    of a heavily damped spring does not overflow.
    """
    mu = -0.5 * damping
    root = cmath.sqrt(0.25 * damping * damping - stiffness)
    fast, slow = cmath.exp((mu + root) * dt), cmath.exp((mu - root) * dt)
    even = 0.5 * (fast + slow)
    if abs(root * dt) < 1e-6:  # critically damped, to rounding: sinh(s dt)/s → dt
        odd = dt * cmath.exp(mu * dt)
    else:
        odd = (fast - slow) / (2 * root)
    c, o = even.real, odd.real
    return np.array([[c - mu * o, o], [-stiffness * o, c + (-damping - mu) * o]])


def _spring_frames(
    theta: FloatArray,
    omega: FloatArray,
    pull: FloatArray,
    dt: float,
    stiffness: float,
    damping: float,
) -> tuple[FloatArray, FloatArray]:
    """Angles and velocities ``(F, L)`` of the sprung chain at the frames of ``pull`` (the
    target ``(F, L)`` every ``dt`` seconds), from ``theta`` and ``omega`` at the first.

    Each step is the exact solution of ``θ̈ = k (p(τ) − θ) − c θ̇`` for a target moving
    linearly between frames: ``y = θ − p + c ṗ / k`` obeys the free oscillator
    ``ÿ = −k y − c ẏ``, stepped by its matrix exponential. Exact, so stable at any
    stiffness and step; the same numbers every run (a fixed step, no clock).
    """
    phi = step_matrix(stiffness, damping, dt)
    rate = np.diff(pull, axis=0) / dt  # the target's velocity over each step
    lead = damping * rate / stiffness
    frames = np.empty_like(pull)
    speeds = np.empty_like(pull)
    frames[0], speeds[0] = theta, omega
    for step in range(1, len(pull)):
        y = theta - pull[step - 1] + lead[step - 1]
        v = omega - rate[step - 1]
        y, v = phi[0, 0] * y + phi[0, 1] * v, phi[1, 0] * y + phi[1, 1] * v
        theta = y + pull[step] - lead[step - 1]
        omega = v + rate[step - 1]
        frames[step], speeds[step] = theta, omega
    return frames, speeds


def closest_frame(gap: FloatArray, last: bool) -> int:
    """Eq 4.2's frame: where the squared angle distance ``gap (F,)`` to the next key is
    least, never the start itself.

    After the last key the target holds still and a settling line comes ever closer to
    it, so for the last interval only the interval's own frames are searched; between
    keys the target moves on toward the key after, and the least distance is the line's
    arrival.
    """
    end = FRAMES_PER_INTERVAL if last else len(gap)
    return 1 + int(np.argmin(gap[1:end]))


def _interp_rows(query: FloatArray, at: FloatArray, rows: FloatArray) -> FloatArray:
    """Rows ``(Q, L)`` linearly interpolated from ``rows (F, L)`` given at ``at (F,)``,
    all columns at once (clamped at the ends)."""
    if len(at) == 1:
        return np.broadcast_to(rows[0], (len(query), rows.shape[1])).copy()
    q = np.clip(query, at[0], at[-1])
    i = np.clip(np.searchsorted(at, q, side="right") - 1, 0, len(at) - 2)
    u = ((q - at[i]) / (at[i + 1] - at[i]))[:, None]
    return np.asarray(rows[i] * (1.0 - u) + rows[i + 1] * u, dtype=np.float64)


def interpolate_elastic_key_lines(
    key_times: FloatArray,
    key_points: FloatArray,
    times: FloatArray,
    *,
    stiffness: float = DEFAULT_STIFFNESS,
    damping: float = DEFAULT_DAMPING,
    segments: int = DEFAULT_SEGMENTS,
) -> FloatArray:
    """Dynamic line points ``(T, S, 2)`` through key lines ``(M, S, 2)``, elastically (§4.2).

    Parameters
    ----------
    key_times, key_points, times
        As :func:`~sketchanim.engine.keyframes.interpolate_key_lines`'s.
    stiffness : float
        The spring ``k`` (1/s², > 0): low swings wide past the keys, high follows the
        polar interpolation (:func:`~sketchanim.engine.keyframes.interpolate_key_lines`).
    damping : float
        The damper ``c`` (1/s, ≥ 0).
    segments : int
        Links of the simulated chain.

    At every key time the line is the key's, to rounding.
    """
    key_t = np.asarray(key_times, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    centre = key_points.shape[1] // 2  # the chain's root: the middle sample, s ≈ 0.5
    theta, length, root, angles = interpolate_polar(key_t, key_points, t, root=centre)
    n_seg = angles.shape[1]
    if len(key_t) > 1:
        groups = chain_groups(n_seg, segments)
        links = int(groups[-1]) + 1
        one_hot = _link_matrix(groups, links)

        def target(at: FloatArray) -> FloatArray:
            return np.asarray(interpolate_hermite(key_t, angles, at) @ one_hot)

        chain = simulate_chain(key_t, angles @ one_hot, target, t, stiffness, damping)
        offset = chain - theta @ one_hot
        theta = theta + offset[:, groups]
    line = reconstruct_polar(theta, length, np.zeros((len(t), 2)))
    return np.asarray(line + (root - line[:, centre, :])[:, None, :], dtype=np.float64)
