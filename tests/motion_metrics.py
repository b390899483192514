"""Motion-quality properties of a conversion, measured on its output (issue 9).

Everything here reads a :class:`~sketchanim.engine.pipeline.ConvertResult` as a client
would: the clip's world joint positions (forward kinematics of its local transforms, at its
frames or interpolated between them as glTF's LINEAR sampler does), projected through each
body line's view. A body line is measured through its joint groups' top joints (coincident
joints count once), so a bone is the segment between two consecutive groups.

- :func:`frame_turns`: per step between consecutive output frames, the largest turn of any
  body-line bone, in 3D and in the view plane (degrees);
- :func:`length_ratios`: per frame the body line's length over its rest length, projected
  (over its projected rest length) and in 3D;
- :func:`roll_turns`: per roll hop the signed revolution of the line's heading from take-off
  to landing, in the loop's direction, with the largest backwards turn up to the end of the
  loops and the unwinding after it;
- :func:`pose_difference`: the largest distance between two results' body-line joints at
  corresponding times, in body lengths (timing and scale invariance);
- :func:`summarise`: all of it for one result, with :meth:`MotionSummary.problems` naming
  what breaks the issue's limits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sketchanim.engine.clip import Clip, sample_clip
from sketchanim.engine.pipeline import ConvertResult, PlannedLine, line_curve
from sketchanim.engine.skeleton import Skeleton, world_matrices

#: The issue's limits: no bone turns more than this between two frames (degrees) ...
MAX_TURN_DEG = 90.0
#: ... at most this fraction of frame steps turns one more than :data:`FAST_TURN_DEG`.
FAST_TURN_DEG = 60.0
MAX_FAST_FRACTION = 0.02
#: Body length within these ratios of rest (the default stretch limits).
STRETCH_LIMITS = (0.5, 2.0)
#: One revolution per loop (whole turns, the pose change taken off), and also reported: within
#: this many degrees of 360° per loop; no backwards turn beyond the next.
REVOLUTION_SLACK_DEG = 90.0
MAX_BACKWARDS_DEG = 90.0
#: Timing and scale invariance: poses within this fraction of the body length.
INVARIANCE = 0.01

#: A bone shorter than this fraction of the projected body length has no reliable heading
#: on the canvas (it points at the camera); its in-plane turn is not counted.
SHORT_BONE_FRACTION = 0.02
#: Samples per frame step when a heading is followed through a roll (a bone may turn up
#: to 180° in one step; 24 samples keep each sub-step well under the unwrap's half turn).
ROLL_SAMPLES_PER_FRAME = 24


def _positions(skeleton: Skeleton, rotations, translations, scales) -> np.ndarray:
    return world_matrices(skeleton, rotations, translations, scales)[..., :3, 3]


def clip_positions(skeleton: Skeleton, clip: Clip, times: np.ndarray | None = None) -> np.ndarray:
    """World joint positions ``(T, J, 3)`` at the clip's frames, or at ``times`` (seconds)
    interpolated as a client plays it (:func:`sample_clip`)."""
    if times is None:
        return _positions(skeleton, clip.rotations, clip.translations, clip.scales)
    sample = sample_clip(clip, np.asarray(times, dtype=np.float64))
    return _positions(skeleton, sample.rotations, sample.translations, sample.scales)


def line_joints(planned: PlannedLine) -> list[int]:
    """The body line's group top joints, ``from`` to ``to``."""
    return [group[0] for group in planned.line.groups]


def rest_length_3d(skeleton: Skeleton, planned: PlannedLine) -> float:
    rest = skeleton.rest_positions()[line_joints(planned)]
    return float(np.linalg.norm(np.diff(rest, axis=0), axis=-1).sum())


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned angle (radians) between vectors ``(..., D)``, NaN where either is zero."""
    na, nb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(a * b, axis=-1) / (na * nb)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def frame_turns(
    skeleton: Skeleton, result: ConvertResult, positions: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The largest turn (degrees) of any body-line bone, over every line of the result,
    between each pair of consecutive output frames: ``(T − 1,)`` in 3D and ``(T − 1,)`` in
    the line's view plane (bones nearly end-on in either frame left out there)."""
    world = clip_positions(skeleton, result.clip) if positions is None else positions
    turn_3d = np.zeros(result.clip.n_frames - 1)
    turn_2d = np.zeros(result.clip.n_frames - 1)
    for planned in result.lines:
        joints = line_joints(planned)
        bones = np.diff(world[:, joints], axis=1)  # (T, B, 3)
        turn_3d = np.fmax(turn_3d, np.nanmax(_angle_between(bones[:-1], bones[1:]), axis=1))
        flat = np.diff(planned.view.project(world[:, joints]), axis=1)  # (T, B, 2)
        seen = np.linalg.norm(flat, axis=-1) > SHORT_BONE_FRACTION * planned.line.projected_length
        steps = _angle_between(flat[:-1], flat[1:])
        steps[~(seen[:-1] & seen[1:])] = 0.0
        turn_2d = np.fmax(turn_2d, steps.max(axis=1))
    return np.degrees(turn_3d), np.degrees(turn_2d)


def length_ratios(
    skeleton: Skeleton,
    result: ConvertResult,
    planned: PlannedLine,
    positions: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame ``(T,)`` the line's projected length over its projected rest length, and
    its 3D length over its 3D rest length."""
    world = clip_positions(skeleton, result.clip) if positions is None else positions
    joints = line_joints(planned)
    length_3d = np.linalg.norm(np.diff(world[:, joints], axis=1), axis=-1).sum(axis=1)
    flat = planned.view.project(world[:, joints])
    length_2d = np.linalg.norm(np.diff(flat, axis=1), axis=-1).sum(axis=1)
    return (
        length_2d / planned.line.projected_length,
        length_3d / rest_length_3d(skeleton, planned),
    )


def line_heading(planned: PlannedLine, world: np.ndarray) -> np.ndarray:
    """The body line's heading on the canvas (radians, from 0 at the first sample) through
    densely sampled poses ``world (T, J, 3)``: each bone's angle followed over time, the
    steps averaged over the bones weighted by their projected length (the shorter of the
    two samples'), and summed. Unlike the chord, or a mean of angles along the line, it
    stays defined when the line curls round a loop or crumples."""
    flat = np.diff(planned.view.project(world[:, line_joints(planned)]), axis=1)  # (T, B, 2)
    angles = np.unwrap(np.arctan2(flat[..., 1], flat[..., 0]), axis=0)
    length = np.linalg.norm(flat, axis=-1)
    weight = np.minimum(length[:-1], length[1:]) + 1e-12
    steps = (np.diff(angles, axis=0) * weight).sum(axis=1) / weight.sum(axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


@dataclass(frozen=True)
class RollTurn:
    """How the body turned over one roll hop, in degrees, positive the way its loops were
    drawn.

    Attributes
    ----------
    hop : int
        Index of the hop in the stroke.
    loops : int
        Loops drawn in the hop (one revolution is expected per loop).
    revolution_deg : float
        Heading change from the take-off key to the landing key.
    backwards_deg : float
        The largest turn against the loop's direction from take-off to the end of the
        hop's last loop (how far the heading falls below its running maximum).
    unwinding_deg : float
        The same after the last loop, to landing: turning back what the loop turned.
    """

    hop: int
    loops: int
    revolution_deg: float
    backwards_deg: float
    unwinding_deg: float

    @property
    def expected_deg(self) -> float:
        return 360.0 * self.loops

    @property
    def whole_turns(self) -> int:
        """Whole revolutions in the heading's change, once the change of pose between
        take-off and landing (less than half a turn either way) is taken off: a roll's
        landing pose differs from its take-off pose by the hop's own turn (a body leaning
        forward at take-off, back at landing), which adds to a backward roll's revolution
        and takes from a forward one's."""
        change = self.revolution_deg
        pose = (change + 180.0) % 360.0 - 180.0
        return int(round((change - pose) / 360.0))

    @property
    def within_band(self) -> bool:
        """Within ``360° × loops ± 90°`` (the pose change included)."""
        return abs(self.revolution_deg - self.expected_deg) <= REVOLUTION_SLACK_DEG

    @property
    def rolls_once_per_loop(self) -> bool:
        """One whole revolution per loop (:attr:`whole_turns`) the loop's way, and no
        backwards turn or unwinding over 90°."""
        return (
            self.whole_turns == self.loops
            and self.backwards_deg <= MAX_BACKWARDS_DEG
            and self.unwinding_deg <= MAX_BACKWARDS_DEG
        )


def _drawdown(values: np.ndarray, running: np.ndarray) -> float:
    return float(np.max(running - values, initial=0.0))


def roll_turns(
    skeleton: Skeleton,
    result: ConvertResult,
    *,
    loops_per_hop: Sequence[int] | None = None,
) -> list[RollTurn]:
    """Per roll hop of every space-time line, how its body turned (:class:`RollTurn`).

    Take-off is the previous contact's end (or the curve's start), landing the next
    contact's start (or the curve's end). ``loops_per_hop`` gives the loops drawn in each
    hop when they are known (a generated stroke); otherwise they are the analysis's loops
    lying in the hop. The heading is followed on the clip as a client interpolates it,
    :data:`ROLL_SAMPLES_PER_FRAME` samples per frame step.
    """
    out = []
    fps = max(result.clip.n_frames - 1, 1) / max(result.clip.duration, 1e-9)
    for planned in result.lines:
        classified = planned.curve
        if classified is None or classified.analysis is None:
            continue
        analysis = classified.analysis
        curve = line_curve(planned)
        ups = [analysis.t_start] + [c.t_out for c in analysis.cusps]
        downs = [c.t_in for c in analysis.cusps] + [analysis.t_end]
        for k, hop in enumerate(classified.hops):
            if hop.behaviour != "roll" or hop.loop is None:
                continue
            inside = [
                loop for loop in analysis.loops if hop.u_start <= loop.u1 and loop.u2 <= hop.u_end
            ]
            n_loops = loops_per_hop[k] if loops_per_hop is not None else max(len(inside), 1)
            t_up, t_down, t_loops = (
                float(curve.clip_time(analysis.u_of_time(t)))
                for t in (ups[k], downs[k], max(loop.t2 for loop in inside or [hop.loop]))
            )
            n = max(int((t_down - t_up) * fps * ROLL_SAMPLES_PER_FRAME), 32)
            times = np.linspace(t_up, t_down, n)
            heading = line_heading(planned, clip_positions(skeleton, result.clip, times))
            along = np.degrees(heading - heading[0]) * -hop.loop.turn  # canvas y is down
            running = np.maximum.accumulate(along)
            before = times <= t_loops
            out.append(
                RollTurn(
                    k,
                    int(n_loops),
                    float(along[-1]),
                    _drawdown(along[before], running[before]),
                    _drawdown(along[~before], running[~before]),
                )
            )
    return out


def grid_times(clip: Clip) -> np.ndarray:
    """The clip's frames on its fps grid (``k / fps``): the samples the pipeline adds where
    the motion turns fast lie between them and in one clip only, and comparing a clip's
    sample with the other's interpolation there would blame the interpolation."""
    k = np.rint(clip.times * clip.fps)
    return clip.times[np.abs(clip.times - k / clip.fps) <= 1e-9]


def pose_difference(
    skeleton: Skeleton,
    original: ConvertResult,
    other: ConvertResult,
    factor: float = 1.0,
) -> float:
    """The largest distance, in body lengths, between the body-line joints of ``original``
    at time ``t`` and those of ``other`` at ``factor · t``, on the canvas of the original's
    views (``other`` is the same drawing played ``factor`` times slower, or drawn at another
    size with its views zoomed to match: the same world either way).

    Compared at the grid frames of the coarser clip (the other's interpolated there when
    they are not its frames), so a clip with fewer frames is not blamed for interpolation
    between them. Lines are paired in order; different line counts give ``inf``.
    """
    if len(original.lines) != len(other.lines):
        return float("inf")
    if factor >= 1.0:
        at_original = grid_times(original.clip)
        at_other = factor * at_original
    else:
        at_other = grid_times(other.clip)
        at_original = at_other / factor
    world_a = clip_positions(skeleton, original.clip, at_original)
    world_b = clip_positions(skeleton, other.clip, at_other)
    worst = 0.0
    for planned in original.lines:
        joints = line_joints(planned)
        gap = planned.view.project(world_a[:, joints]) - planned.view.project(world_b[:, joints])
        worst = max(
            worst, float(np.linalg.norm(gap, axis=-1).max()) / planned.line.projected_length
        )
    return worst


def behaviours(result: ConvertResult) -> tuple[str, ...]:
    """Each line's classification summary (``key`` for a key line)."""
    return tuple(p.curve.summary if p.curve is not None else "key" for p in result.lines)


@dataclass(frozen=True)
class MotionSummary:
    """The motion-quality properties of one conversion.

    Attributes
    ----------
    behaviours : tuple of str
        Each line's classification (:func:`behaviours`).
    frames : int
    max_turn_deg, max_turn_view_deg : float
        The largest bone turn between two frames, in 3D and on the canvas.
    fast_fraction : float
        Fraction of frame steps turning a bone more than :data:`FAST_TURN_DEG` (3D).
    length_range, length_range_3d : (float, float)
        Smallest and largest body length over rest, projected and 3D, over all lines.
    rolls : tuple of RollTurn
    """

    behaviours: tuple[str, ...]
    frames: int
    max_turn_deg: float
    max_turn_view_deg: float
    fast_fraction: float
    length_range: tuple[float, float]
    length_range_3d: tuple[float, float]
    rolls: tuple[RollTurn, ...]

    def problems(self) -> list[str]:
        """What breaks the issue's limits, one phrase each (empty: none)."""
        out = []
        if self.max_turn_deg > MAX_TURN_DEG:
            out.append(f"a bone turns {self.max_turn_deg:.0f}° between two frames")
        if self.fast_fraction > MAX_FAST_FRACTION:
            out.append(f"{100 * self.fast_fraction:.1f} % of frames turn > {FAST_TURN_DEG:.0f}°")
        low, high = self.length_range
        if low < STRETCH_LIMITS[0] or high > STRETCH_LIMITS[1]:
            out.append(f"body length {low:.2f}–{high:.2f} of rest")
        for roll in self.rolls:
            if not roll.rolls_once_per_loop:
                out.append(
                    f"hop {roll.hop} ({roll.loops} loops) turns {roll.revolution_deg:+.0f}° "
                    f"(back {roll.backwards_deg:.0f}°, unwinds {roll.unwinding_deg:.0f}°)"
                )
        return out

    def describe(self) -> str:
        rolls = " ".join(f"{r.revolution_deg:+.0f}°/{r.loops}" for r in self.rolls)
        return (
            f"{'/'.join(self.behaviours)}: turn {self.max_turn_deg:.0f}° "
            f"(view {self.max_turn_view_deg:.0f}°), >60° {100 * self.fast_fraction:.1f} %, "
            f"length {self.length_range[0]:.2f}–{self.length_range[1]:.2f}"
            + (f", rolls {rolls}" if rolls else "")
        )


def summarise(
    skeleton: Skeleton,
    result: ConvertResult,
    *,
    loops_per_hop: Sequence[int] | None = None,
) -> MotionSummary:
    """Every per-result property of ``result`` (:class:`MotionSummary`)."""
    world = clip_positions(skeleton, result.clip)
    turn_3d, turn_2d = frame_turns(skeleton, result, world)
    ratios = [length_ratios(skeleton, result, p, world) for p in result.lines]
    flat = np.concatenate([r[0] for r in ratios])
    full = np.concatenate([r[1] for r in ratios])
    return MotionSummary(
        behaviours(result),
        result.clip.n_frames,
        float(turn_3d.max(initial=0.0)),
        float(turn_2d.max(initial=0.0)),
        float(np.mean(turn_3d > FAST_TURN_DEG)) if len(turn_3d) else 0.0,
        (float(flat.min()), float(flat.max())),
        (float(full.min()), float(full.max())),
        tuple(roll_turns(skeleton, result, loops_per_hop=loops_per_hop)),
    )
