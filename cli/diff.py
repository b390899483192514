"""``sketchanim diff``: read two animation files, compare their joints' world positions,
report as text or JSON (see :mod:`sketchanim.engine.comparison` for what is compared)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sketchanim.engine.comparison import Comparison, compare_animations
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.formats.registry import CHARACTER_SUFFIXES, read_animation

#: How many of the worst joints the text report lists.
WORST_SHOWN = 5
#: How many names of joints only in one file the text report lists (--json has them all).
NAMES_SHOWN = 10


def run_diff(
    path_a: Path, path_b: Path, *, tolerance: float, limits: Limits = DEFAULT_LIMITS
) -> Comparison:
    """Read A and B (any format ``convert`` writes), within ``limits``, and compare them.

    Raises :class:`InputError` (exit status 3) naming the file when one cannot be read or
    holds no animation.
    """
    animations = []
    for path in (path_a, path_b):
        character, clip = read_animation(path, limits=limits)
        if clip is None:
            raise InputError(
                "has no animation to diff (it is a character without motion)", file=str(path)
            )
        animations.append((character.skeleton, clip))
    (skeleton_a, clip_a), (skeleton_b, clip_b) = animations
    return compare_animations(
        skeleton_a,
        clip_a,
        skeleton_b,
        clip_b,
        tolerance=tolerance,
        whole_frames=(_whole_frames(path_a), _whole_frames(path_b)),
    )


def _whole_frames(path: Path) -> bool:
    """Whether the file's format holds one frame every 1/fps s and nothing between (BVH)."""
    return CHARACTER_SUFFIXES.get(path.suffix.lower()) == "bvh"


def short(value: float) -> str:
    """A tolerance as people write it: ``1e-4``, ``0.5``, ``2e-3``."""
    if value == 0 or 1e-2 <= abs(value) < 1e4:
        return f"{value:g}"
    mantissa, exponent = f"{value:.6e}".split("e")
    mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}e{int(exponent)}"


def format_comparison(comparison: Comparison) -> str:
    """The text report: one summary line, then the worst joints, the joints only in one
    file and any duration or fps mismatch."""
    tol = short(comparison.tolerance)
    worst = comparison.worst
    at = f" at {worst.name}, t={worst.time_of_max:.3f} s" if worst is not None else ""
    if not comparison.joints:
        lines = ["different: no joint of A matches a joint of B"]
    elif comparison.equal:
        lines = [f"equal within {tol} of the height (max {comparison.max:.1e}{at})"]
    else:
        first = comparison.first_over
        if first is not None:
            why = f"; first over {tol} at t={first:.3f} s"
        else:
            why = f" (within {tol}); the files' joints differ"
        lines = [f"different: max {comparison.max:.1e} of the height{at}{why}"]
    match = comparison.match
    shown = [d for d in comparison.ranked()[:WORST_SHOWN] if d.max > 0]
    if shown:
        lines.append("worst joints (of the height):")
        for d in shown:
            label = d.name if d.name == d.name_b else f"{d.name} (B: {d.name_b})"
            lines.append(
                f"  {label}: max {d.max:.1e} at t={d.time_of_max:.3f} s, mean {d.mean:.1e}"
            )
    for side, names in (("A", match.only_a), ("B", match.only_b)):
        if names:
            listed = ", ".join(names[:NAMES_SHOWN])
            more = f" and {len(names) - NAMES_SHOWN} more" if len(names) > NAMES_SHOWN else ""
            lines.append(f"only in {side} ({len(names)}): {listed}{more}")
    for side, names in (("A", match.added_a), ("B", match.added_b)):
        for name in names:
            lines.append(f"{side} adds the root {name} over the other's roots (not compared)")
    if comparison.duration_mismatch:
        lines.append(
            f"duration: A {comparison.duration_a:.3f} s ({comparison.frames_a} frames), "
            f"B {comparison.duration_b:.3f} s ({comparison.frames_b} frames); compared "
            f"{comparison.span[0]:.3f} to {comparison.span[1]:.3f} s"
        )
    if comparison.fps_mismatch:
        lines.append(f"fps: A {comparison.fps_a:g}, B {comparison.fps_b:g}")
    return "\n".join(lines)


def _round(value: float, digits: int = 4) -> float:
    """``digits`` significant digits, so reports are stable across platforms' last bits."""
    return float(f"{value:.{digits}g}")


def comparison_report(comparison: Comparison, path_a: Path, path_b: Path) -> dict[str, Any]:
    """The whole report as JSON-ready data: keys in a fixed order, differences (units of
    the height) to 4 significant digits, times and lengths to 6."""
    match = comparison.match
    worst = comparison.worst
    first = comparison.first_over
    return {
        "a": str(path_a),
        "b": str(path_b),
        "equal": comparison.equal,
        "tolerance": comparison.tolerance,
        "height_m": _round(comparison.height, 6),
        "max": _round(comparison.max),
        "max_joint": worst.name if worst is not None else None,
        "max_time": _round(worst.time_of_max, 6) if worst is not None else None,
        "first_over_time": _round(first, 6) if first is not None else None,
        "worst_joints": [d.name for d in comparison.ranked()[:WORST_SHOWN]],
        "joints": [
            {
                "name": d.name,
                "name_b": d.name_b,
                "max": _round(d.max),
                "mean": _round(d.mean),
                "max_time": _round(d.time_of_max, 6),
            }
            for d in comparison.joints
        ],
        "times": [
            {"time": _round(float(t), 6), "max": _round(float(m))}
            for t, m in zip(comparison.times, comparison.per_time_max, strict=True)
        ],
        "only_a": list(match.only_a),
        "only_b": list(match.only_b),
        "added_roots_a": list(match.added_a),
        "added_roots_b": list(match.added_b),
        "duration_a": _round(comparison.duration_a, 6),
        "duration_b": _round(comparison.duration_b, 6),
        "duration_mismatch": comparison.duration_mismatch,
        "fps_a": _round(comparison.fps_a, 6),
        "fps_b": _round(comparison.fps_b, 6),
        "fps_mismatch": comparison.fps_mismatch,
        "frames_a": comparison.frames_a,
        "frames_b": comparison.frames_b,
        "compared_span": [_round(comparison.span[0], 6), _round(comparison.span[1], 6)],
    }
