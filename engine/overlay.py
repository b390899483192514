"""The drawing laid over a render: the strokes that drove the motion, in the canvas of the
view whose camera the render uses, and the joints they drove.

- a key stroke is drawn bold at its key time and faintly at other times;
- a space-time curve is drawn solid up to the pen's position at the frame time and faintly
  beyond it, with a dot at the pen;
- a wave is drawn in its own colour, with a dot at the part of it at the line's ``from``
  end at the frame time (§5.3.2: the wave travels from there the way it was drawn);
- the body line's joints, projected, are dots joined by a thin line, so that how well the
  body follows the stroke shows at a glance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .pipeline import PlannedLine, line_curve
from .scene import Dots2D, ImageCamera, Overlay, Stroke2D
from .space_time import SpaceTimeCurve
from .tolerances import TIME_TOLERANCE
from .wave import WaveLayer, periodic_points

FloatArray = NDArray[np.float64]

KEY_COLOR = (0.80, 0.16, 0.10)
CURVE_COLOR = (0.90, 0.45, 0.05)
PEN_COLOR = (0.75, 0.05, 0.05)
BODY_COLOR = (0.05, 0.60, 0.30)
WAVE_COLOR = (0.15, 0.35, 0.85)
CANVAS_COLOR = (0.55, 0.55, 0.55)
FAINT = 0.28


@dataclass(frozen=True)
class DrawnLine:
    """One body line's strokes as the overlay draws them.

    Attributes
    ----------
    keys : tuple of ((N, 2) canvas pixels, key time)
    curve : SpaceTimeCurve or None
    joints : tuple of int
        The body line's joints, in the rendered skeleton.
    waves : tuple of WaveLayer
    shown : (float, float) or None
        The times (from, until) its body is drawn: a track's key line is drawn while its key
        is the nearest (§4.3); None: always.
    """

    keys: tuple[tuple[FloatArray, float], ...]
    curve: SpaceTimeCurve | None
    joints: tuple[int, ...]
    waves: tuple[WaveLayer, ...] = ()
    shown: tuple[float, float] | None = None


def drawn_lines(lines: Sequence[PlannedLine], view: str) -> list[DrawnLine]:
    """The planned lines drawn in ``view`` (the camera's), as the overlay draws them."""
    out = []
    for planned in lines:
        if planned.view.name != view:
            continue
        if planned.track is not None:
            out.extend(_track_lines(planned))
            continue
        keys = tuple(
            (np.asarray(k.points, dtype=np.float64), float(k.key_time or 0.0)) for k in planned.keys
        )
        curve = line_curve(planned) if planned.curve is not None else None
        out.append(DrawnLine(keys, curve, tuple(planned.line.joints), planned.waves))
    return out


def _track_lines(planned: PlannedLine) -> list[DrawnLine]:
    """A track's keys, each with its own body line, drawn from half way to the key before
    until half way to the key after."""
    assert planned.track is not None
    keys = planned.track.keys
    times = [k.time for k in keys]
    bounds = [-np.inf, *((a + b) / 2.0 for a, b in zip(times[:-1], times[1:], strict=True)), np.inf]
    return [
        DrawnLine(
            ((np.asarray(k.stroke.points, dtype=np.float64), k.time),),
            None,
            tuple(k.line.joints),
            shown=(float(bounds[i]), float(bounds[i + 1])),
        )
        for i, k in enumerate(keys)
    ]


def key_times(lines: Sequence[PlannedLine]) -> list[float]:
    """The times a render's ``--frames keys`` shows: every key stroke's key time, and a
    space-time curve's start, end and the boundaries of its hops (its contacts)."""
    times: list[float] = []
    for planned in lines:
        times.extend(float(k.key_time or 0.0) for k in planned.keys)
        if planned.curve is not None:
            curve = line_curve(planned)
            u = [0.0, 1.0, *(h.u_start for h in planned.curve.hops)]
            times.extend(float(t) for t in curve.clip_time(np.array(u)))
    unique: list[float] = []
    for t in sorted(times):
        if not unique or t - unique[-1] > TIME_TOLERANCE:
            unique.append(t)
    return unique


def canvas_frame(camera: ImageCamera) -> Stroke2D:
    """The canvas's outline in the image."""
    w, h = camera.view.width, camera.view.height
    corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [0.0, 0.0]])
    return Stroke2D(camera.canvas_to_image(corners), CANVAS_COLOR, 1.0, 0.8)


def stroke_overlay(
    lines: Sequence[DrawnLine], camera: ImageCamera, time: float, joints: FloatArray
) -> Overlay:
    """What is drawn over the frame at ``time``, whose joint world positions are
    ``joints (J, 3)``."""
    strokes: list[Stroke2D] = [canvas_frame(camera)]
    dots: list[Dots2D] = []
    scale = max(camera.scale, 0.25)
    for line in lines:
        for points, key_time in line.keys:
            on_key = abs(time - key_time) <= TIME_TOLERANCE
            strokes.append(
                Stroke2D(
                    camera.canvas_to_image(points),
                    KEY_COLOR,
                    3.0 if on_key else 2.0,
                    1.0 if on_key else FAINT,
                )
            )
        if line.curve is not None:
            strokes.extend(_curve_strokes(line.curve, camera, time))
            pen = line.curve.at(line.curve.u_at(np.array([time])))
            dots.append(Dots2D(camera.canvas_to_image(pen), PEN_COLOR, 6.0 + 4.0 * scale))
        for wave in line.waves:
            strokes.append(Stroke2D(camera.canvas_to_image(wave.points), WAVE_COLOR, 2.0, 0.9))
            phase = wave.direction * (time - wave.start) / wave.period
            at_from = periodic_points(wave, np.array([-phase - np.floor(-phase)]))
            dots.append(Dots2D(camera.canvas_to_image(at_from), WAVE_COLOR, 5.0 + 3.0 * scale))
        if line.shown is not None and not line.shown[0] <= time < line.shown[1]:
            continue
        body = camera.project(joints[list(line.joints)])
        if np.all(np.isfinite(body)):
            strokes.append(Stroke2D(body, BODY_COLOR, 1.0, 0.7))
            dots.append(Dots2D(body, BODY_COLOR, 3.0 + 2.0 * scale))
    return Overlay(lines=tuple(strokes), dots=tuple(dots))


def _curve_strokes(curve: SpaceTimeCurve, camera: ImageCamera, time: float) -> list[Stroke2D]:
    """The curve solid up to the pen and faint beyond."""
    u_now = float(curve.u_at(np.array([time]))[0])
    done = curve.u <= u_now
    pen = curve.at(np.array([u_now]))
    drawn = np.vstack([curve.points[done], pen])
    rest = np.vstack([pen, curve.points[~done]])
    out = [Stroke2D(camera.canvas_to_image(rest), CURVE_COLOR, 2.0, FAINT)]
    if len(drawn) >= 2:
        out.append(Stroke2D(camera.canvas_to_image(drawn), CURVE_COLOR, 2.5, 0.95))
    return out
