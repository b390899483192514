"""Compare two animations by their joints' world positions (``sketchanim diff``).

Glossary: A and B are the two animations, each a skeleton and a clip on it; T the compared
times, J the matched joints. Positions are in metres, differences in units of the
character's *height*: the largest side of the bounding box of A's rest-pose joint
positions (1 m when that box is a point), so one tolerance fits a mouse and a dragon.

- **Joints** are matched by name: exact names first, then by a canonical form that undoes
  what the BVH and USD writers do to names (every character outside ``[A-Za-z0-9]``
  becomes ``_``, leading ``_`` dropped, a USD path ``A/B/C`` taken by its leaf ``C``) —
  only where that form names one unmatched joint on each side. A root that one file adds
  over the other's several roots (the BVH writer's ``Root`` over a forest: every child of
  it matched to a root of the other file, itself at the origin) is reported as *added*,
  not as a joint only in one file.
- **Times**: the union of both clips' times (times within ``TIME_TOLERANCE`` of one before
  are one), each clip sampled with :func:`sample_clip` (held at its ends). Two exceptions
  for a file that holds whole frames only (BVH: one frame time, no times off its grid):
  it is compared at its frames alone (the other's key times and added samples between
  frames are what it cannot hold), and where it ends (or starts) less than one of its
  frames from the other it is not compared over that sub-frame tail (a conversion's last
  key time is often off the grid, and the BVH writer drops it); the tail shows as a
  duration mismatch instead. Any other difference of span is compared with the shorter
  clip held at its end.
- **Equal** means every matched joint within the tolerance at every compared time and no
  joint only in one file. Duration and fps mismatches are reported; they make two files
  different only through the positions they change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .clip import Clip, sample_clip
from .joint_names import JointMatch, match_joints
from .skeleton import Skeleton, world_matrices
from .tolerances import TIME_TOLERANCE

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: ``sketchanim diff``'s default tolerance, in units of the character's height.
DEFAULT_TOLERANCE = 1e-4
#: Two frame rates this close (relative) are one.
FPS_TOLERANCE = 1e-6
#: Joints a root added over a forest may stray from the origin, in units of the height.
ADDED_ROOT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class JointDifference:
    """One matched joint's difference over the compared times (units of the height)."""

    name: str
    name_b: str
    max: float
    mean: float
    time_of_max: float


@dataclass(frozen=True)
class Comparison:
    """What ``diff`` reports.

    Attributes
    ----------
    tolerance, height : float
        The tolerance (units of the height) and the height (metres).
    times : (T,) float, seconds
        The compared times.
    per_time_max : (T,) float
        The largest joint difference at each compared time (units of the height).
    joints : tuple of JointDifference
        Every matched joint, in A's joint order.
    match : JointMatch
    duration_a, duration_b, fps_a, fps_b : float
    frames_a, frames_b : int
    span : (float, float)
        The compared span of time (seconds).
    """

    tolerance: float
    height: float
    times: FloatArray
    per_time_max: FloatArray
    joints: tuple[JointDifference, ...]
    match: JointMatch
    duration_a: float
    duration_b: float
    fps_a: float
    fps_b: float
    frames_a: int
    frames_b: int
    span: tuple[float, float]

    @property
    def max(self) -> float:
        """The largest difference of any joint at any time (0 with nothing to compare)."""
        return float(self.per_time_max.max()) if len(self.per_time_max) and self.joints else 0.0

    @property
    def worst(self) -> JointDifference | None:
        """The joint of the largest difference (the first in A's order on a tie)."""
        return self.ranked()[0] if self.joints else None

    def ranked(self) -> list[JointDifference]:
        """Matched joints, largest difference first (A's order on ties)."""
        return sorted(self.joints, key=lambda d: -d.max)

    @property
    def first_over(self) -> float | None:
        """The first compared time at which some joint is over the tolerance."""
        over = np.flatnonzero(self.per_time_max > self.tolerance)
        return float(self.times[over[0]]) if len(over) and self.joints else None

    @property
    def duration_mismatch(self) -> bool:
        return abs(self.duration_a - self.duration_b) > TIME_TOLERANCE

    @property
    def fps_mismatch(self) -> bool:
        return abs(self.fps_a - self.fps_b) > FPS_TOLERANCE * max(self.fps_a, self.fps_b)

    @property
    def equal(self) -> bool:
        """Within the tolerance everywhere, and no joint only in one file."""
        return self.first_over is None and not self.match.only_a and not self.match.only_b


def character_height(skeleton: Skeleton) -> float:
    """The largest side of the rest joints' bounding box, metres (1 for a single point)."""
    size = float(np.ptp(skeleton.rest_positions(), axis=0).max())
    return size if size > 0 else 1.0


def rest_clip(skeleton: Skeleton, fps: float = 30.0) -> Clip:
    """One frame at time 0 in the rest pose: what a file without animation shows."""
    return Clip(
        fps=fps,
        times=np.zeros(1),
        rotations=np.asarray(skeleton.rotations)[None],
        translations=np.asarray(skeleton.translations)[None],
        scales=np.asarray(skeleton.scales)[None],
        joint_names=skeleton.names,
    )


def compare_animations(
    skeleton_a: Skeleton,
    clip_a: Clip | None,
    skeleton_b: Skeleton,
    clip_b: Clip | None,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    whole_frames: tuple[bool, bool] = (False, False),
) -> Comparison:
    """Compare A and B as the module docstring says (a missing clip is the rest pose).

    ``whole_frames`` says which of A and B come from a file that holds whole frames only
    (BVH), whose sub-frame tail is not compared.
    """
    clip_a = clip_a if clip_a is not None else rest_clip(skeleton_a)
    clip_b = clip_b if clip_b is not None else rest_clip(skeleton_b)
    height = character_height(skeleton_a)
    match = match_joints(skeleton_a.names, skeleton_b.names)
    times, span = compared_times(clip_a, clip_b, whole_frames=whole_frames)
    world_a = joint_world_positions(skeleton_a, clip_a, times)
    world_b = joint_world_positions(skeleton_b, clip_b, times)
    match = _with_added_roots(match, skeleton_a, skeleton_b, world_a, world_b, height)
    distance = np.linalg.norm(world_a[:, match.a] - world_b[:, match.b], axis=-1) / height
    per_time = distance.max(axis=1) if distance.shape[1] else np.zeros(len(times))
    worst_time = np.argmax(distance, axis=0) if distance.shape[1] else np.zeros(0, np.int64)
    joints = tuple(
        JointDifference(
            name=skeleton_a.names[int(i)],
            name_b=skeleton_b.names[int(j)],
            max=float(distance[worst_time[k], k]),
            mean=float(distance[:, k].mean()),
            time_of_max=float(times[worst_time[k]]),
        )
        for k, (i, j) in enumerate(zip(match.a, match.b, strict=True))
    )
    return Comparison(
        tolerance=float(tolerance),
        height=height,
        times=times,
        per_time_max=per_time,
        joints=joints,
        match=match,
        duration_a=float(clip_a.times[-1] - clip_a.times[0]),
        duration_b=float(clip_b.times[-1] - clip_b.times[0]),
        fps_a=float(clip_a.fps),
        fps_b=float(clip_b.fps),
        frames_a=clip_a.n_frames,
        frames_b=clip_b.n_frames,
        span=span,
    )


def compared_times(
    clip_a: Clip, clip_b: Clip, *, whole_frames: tuple[bool, bool] = (False, False)
) -> tuple[FloatArray, tuple[float, float]]:
    """The union of both clips' times within the compared span, and that span: the union
    of both clips' spans, less a start or end where a clip of whole frames stops short of
    the other by under one of its frames (``1 / fps``). A clip of whole frames also cannot
    hold the other's times between its frames (key times off its grid, the samples a
    conversion adds where the motion turns fast): those are left out, and the two are
    compared at its frames."""
    start = min(clip_a.times[0], clip_b.times[0])
    end = max(clip_a.times[-1], clip_b.times[-1])
    for clip, whole in zip((clip_a, clip_b), whole_frames, strict=True):
        if not whole or not clip.fps > 0:
            continue
        frame = 1.0 / clip.fps
        if clip.times[0] - start < frame:
            start = max(start, float(clip.times[0]))
        if end - clip.times[-1] < frame:
            end = min(end, float(clip.times[-1]))
    if start > end:  # spans that barely meet: nothing to excuse, compare them whole
        start = min(clip_a.times[0], clip_b.times[0])
        end = max(clip_a.times[-1], clip_b.times[-1])
    times = np.unique(np.concatenate([clip_a.times, clip_b.times]))
    times = times[(times >= start - TIME_TOLERANCE) & (times <= end + TIME_TOLERANCE)]
    for clip, whole in zip((clip_a, clip_b), whole_frames, strict=True):
        if whole and clip.fps > 0:
            k = np.rint(times * clip.fps)
            times = times[np.abs(times - k / clip.fps) <= TIME_TOLERANCE]
    keep = np.concatenate([[True], np.diff(times) > TIME_TOLERANCE])
    return times[keep], (float(start), float(end))


def joint_world_positions(skeleton: Skeleton, clip: Clip, times: FloatArray) -> FloatArray:
    """World joint positions ``(T, J, 3)`` of ``clip`` at ``times`` (held at its ends).

    A time within ``TIME_TOLERANCE`` of one of the clip's frames is that frame (a float32
    glTF time and a BVH frame time are one instant); others are sampled with
    :func:`sample_clip`. Both files sampled at their own frames then interpolate nothing.
    """
    at = np.asarray(times, dtype=np.float64)
    frame = np.clip(np.searchsorted(clip.times, at), 1, max(clip.n_frames - 1, 1))
    if clip.n_frames > 1:
        before = np.abs(at - clip.times[frame - 1]) <= np.abs(clip.times[frame] - at)
        frame = np.where(before, frame - 1, frame)
    else:
        frame = np.zeros(len(at), dtype=np.int64)
    on_frame = np.abs(clip.times[frame] - at) <= TIME_TOLERANCE
    on_frame |= (at <= clip.times[0]) & (frame == 0)
    on_frame |= (at >= clip.times[-1]) & (frame == clip.n_frames - 1)
    rotations = np.array(clip.rotations[frame])
    translations = np.array(clip.translations[frame])
    scales = np.array(clip.scales[frame])
    between = ~on_frame
    if np.any(between):
        sample = sample_clip(clip, at[between])
        rotations[between] = sample.rotations
        translations[between] = sample.translations
        scales[between] = sample.scales
    world = world_matrices(skeleton, rotations, translations, scales)
    return world[..., :3, 3]


def _with_added_roots(
    match: JointMatch,
    skeleton_a: Skeleton,
    skeleton_b: Skeleton,
    world_a: FloatArray,
    world_b: FloatArray,
    height: float,
) -> JointMatch:
    """Move a root one file adds over the other's roots from ``only_*`` to ``added_*``."""
    partner_of_a = dict(zip(match.a.tolist(), match.b.tolist(), strict=True))
    partner_of_b = {b: a for a, b in partner_of_a.items()}

    def added(
        only: tuple[str, ...],
        mine: Skeleton,
        other: Skeleton,
        partner: dict[int, int],
        world: FloatArray,
    ) -> tuple[str, ...]:
        out = []
        for name in only:
            j = mine.index(name)
            children = mine.children(j)
            if mine.parents[j] >= 0 or not children:
                continue
            if not all(c in partner and other.parents[partner[c]] < 0 for c in children):
                continue
            if np.abs(world[:, j]).max() <= ADDED_ROOT_TOLERANCE * height:
                out.append(name)
        return tuple(out)

    added_a = added(match.only_a, skeleton_a, skeleton_b, partner_of_a, world_a)
    added_b = added(match.only_b, skeleton_b, skeleton_a, partner_of_b, world_b)
    return JointMatch(
        a=match.a,
        b=match.b,
        only_a=tuple(n for n in match.only_a if n not in added_a),
        only_b=tuple(n for n in match.only_b if n not in added_b),
        added_a=added_a,
        added_b=added_b,
    )
