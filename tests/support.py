"""Helpers the tests share: drawing strokes over a character, and measuring a result."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sketchanim.engine.body_line import BodyLine, plan_body_line
from sketchanim.engine.clip import Clip
from sketchanim.engine.polar import decompose_polar, reconstruct_polar
from sketchanim.engine.skeleton import Skeleton, world_matrices
from sketchanim.engine.sketch import BodyLineRef, Sketch, Stroke
from sketchanim.engine.strokes import arc_length_parameter, sample_polyline
from sketchanim.engine.view import View


def rest_line_pixels(
    skeleton: Skeleton, path: list[int], view: View
) -> tuple[BodyLine, np.ndarray]:
    """The planned body line and its rest projection through its joint groups."""
    rest = skeleton.rest_positions()
    line = plan_body_line(skeleton, path, view, rest)
    return line, view.project(rest[[g[0] for g in line.groups]])


def bend_polyline(
    polyline: np.ndarray,
    *,
    curl: float = 0.0,
    wave: float = 0.0,
    tilt: float = 0.0,
    stretch: float = 1.0,
    shift: tuple[float, float] = (0.0, 0.0),
    samples: int = 64,
) -> np.ndarray:
    """A bent, stretched copy of a polyline, evenly resampled (``samples`` points)."""
    u = np.linspace(0.0, 1.0, samples)
    dense = sample_polyline(polyline, arc_length_parameter(polyline), u)
    angles, lengths, origin = decompose_polar(dense)
    mid = (u[:-1] + u[1:]) / 2.0
    angles = angles + tilt + curl * mid + wave * np.sin(2 * np.pi * mid)
    return reconstruct_polar(angles, lengths * stretch, origin + np.asarray(shift))


def key_stroke(
    stroke_id: str,
    points: np.ndarray,
    key_time: float,
    *,
    start: str,
    end: str,
    view: str | None = None,
    smooth: int = 0,
    orient: str = "auto",
) -> Stroke:
    return Stroke(
        id=stroke_id,
        kind="key",
        points=points,
        times=np.linspace(0.0, 0.5, len(points)),
        view=view,
        body_line=BodyLineRef(from_joint=start, to_joint=end),
        key_time=key_time,
        smooth=smooth,
        orient=orient,
    )


def curve_stroke(points, times, first, last, *, kind="space-time", view=None, **extra) -> Stroke:
    """A space-time stroke (id ``c``) on the body line ``first`` to ``last``."""
    return Stroke(
        id="c",
        kind=kind,
        points=points,
        times=times,
        view=view,
        body_line=BodyLineRef(from_joint=first, to_joint=last),
        **extra,
    )


def fit_box(points: np.ndarray, centre, width: float) -> np.ndarray:
    """Points moved and scaled uniformly so their bounding box is ``width`` wide around
    ``centre``."""
    low, high = points.min(axis=0), points.max(axis=0)
    return (points - (low + high) / 2) * (width / (high[0] - low[0])) + np.asarray(centre)


def winding(n: int = 400) -> np.ndarray:
    """A winding path across the canvas: one sine period, 800 px wide, 360 px high."""
    u = np.linspace(0, 1, n)
    return np.stack([100 + 800 * u, 500 + 180 * np.sin(2 * np.pi * u)], axis=1)


def timed(curve: np.ndarray, speed) -> tuple[np.ndarray, np.ndarray]:
    """Samples at 120 Hz of a pen drawing `curve` at `speed(arc fraction)` px/s."""
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    arc = np.concatenate([[0], np.cumsum(seg)])
    v = speed(arc / arc[-1])
    clock = np.concatenate([[0], np.cumsum(seg / (0.5 * (v[1:] + v[:-1])))])
    times = np.append(np.arange(0, clock[-1], 1 / 120), clock[-1])
    return np.stack(
        [np.interp(times, clock, curve[:, 0]), np.interp(times, clock, curve[:, 1])], 1
    ), times


def joint_positions(skeleton: Skeleton, clip: Clip) -> np.ndarray:
    """World joint positions ``(T, J, 3)`` of a clip."""
    return world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[..., :3, 3]


@dataclass(frozen=True)
class SegmentError:
    """The worst angle (degrees) and relative length error of matched segments."""

    angle_deg: float
    length_rel: float
    root_px: float


def matched_segment_errors(
    line: BodyLine,
    pixels: np.ndarray,
    targets: np.ndarray,
    *,
    primary: bool = True,
    rotated: set[int] | None = None,
) -> SegmentError:
    """Compare a line's projected joints ``pixels (G, 2)`` (group top joints) with its
    targets ``(G, 2)`` (the stroke at the groups' parameters) on every matched segment
    (``rotated``: the joints this line rotated, when other lines claimed some of its own)."""
    worst_angle = 0.0
    worst_length = 0.0
    for seg in line.segments:
        if seg.offset or seg.degenerate:
            continue
        if rotated is not None and seg.joint not in rotated:
            continue
        got = pixels[seg.child_group] - pixels[seg.parent_group]
        want = targets[seg.child_group] - targets[seg.parent_group]
        n_want = np.linalg.norm(want)
        if n_want < 1e-6:
            continue
        angle = np.arctan2(abs(got[0] * want[1] - got[1] * want[0]), got @ want)
        worst_angle = max(worst_angle, float(np.degrees(angle)))
        worst_length = max(worst_length, abs(np.linalg.norm(got) / n_want - 1.0))
    root = (
        float(np.linalg.norm(pixels[line.root_group] - targets[line.root_group]))
        if primary
        else 0.0
    )
    return SegmentError(worst_angle, worst_length, root)


def sketch_of(
    *strokes: Stroke, views: dict[str, View] | None = None, fps: float | None = None
) -> Sketch:
    return Sketch(strokes=tuple(strokes), views=views or {}, fps=fps)


def skeleton_from_positions(
    names: list[str],
    parents: list[int],
    positions: np.ndarray,
    *,
    seed: int | None = 0,
    scale: float = 1.0,
) -> Skeleton:
    """A skeleton whose rest world joint positions are ``positions`` and whose rest local
    rotations are random (seeded), so tests never rely on identity frames."""
    from scipy.spatial.transform import Rotation

    n = len(names)
    rots = (
        Rotation.random(n, random_state=seed).as_quat()
        if seed is not None
        else np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    )
    world_rot = [None] * n
    trans = np.zeros((n, 3))
    for j, p in enumerate(parents):
        r = Rotation.from_quat(rots[j])
        if p < 0:
            world_rot[j] = r
            trans[j] = positions[j]
        else:
            world_rot[j] = world_rot[p] * r
            trans[j] = world_rot[p].inv().apply(positions[j] - positions[p]) / scale
    return Skeleton(tuple(names), np.array(parents), trans, rots, np.full((n, 3), scale))
