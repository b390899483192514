"""Issue 9's "Measured" experiment: hand-timed bounces and rolls on the lamp, the worm and
the humanoid, converted and measured as an animator would look at them.

    python tests/measure_motion.py [--n 90] [--seed 9]

Prints how many strokes turn a joint more than 90° between two frames, how many collapse
below half the body's length (and the median smallest length ratio), how many roll hops
turn once per loop in the loop's direction — for the hand-timed strokes (every fifth drawn
2× faster or 2× slower) and for the same drawings at constant pen speed — and the largest
pose differences under a uniform change of drawing speed (×0.5, ×2) and of drawing size
(×0.25, ×4, views zoomed to match), in body lengths.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hand_timed  # noqa: E402
import motion_metrics as mm  # noqa: E402

from sketchanim.engine.errors import InputError  # noqa: E402
from sketchanim.engine.pipeline import ConvertResult, convert_sketch  # noqa: E402
from sketchanim.engine.sketch import Sketch  # noqa: E402

#: Strokes drawn at another speed: every fifth, alternately twice as fast and twice as slow.
SPEEDS = (1.0, 1.0, 0.5, 1.0, 1.0, 1.0, 1.0, 2.0, 1.0, 1.0)


@dataclass(frozen=True)
class Measured:
    """One stroke's conversion, measured.

    ``classified`` says whether the engine found the drawn hops (a stroke classified
    otherwise has its roll hops counted as not rolling); ``rolls_once`` and ``roll_hops``
    count the drawn roll hops and those turning once per loop. ``error`` holds the
    message of a conversion that refused the stroke ("" otherwise).
    """

    name: str
    summary: mm.MotionSummary | None
    classified: bool
    roll_hops: int
    rolls_once: int
    error: str = ""
    in_band: int = 0

    @property
    def whips(self) -> bool:
        return self.summary is None or self.summary.max_turn_deg > mm.MAX_TURN_DEG

    @property
    def min_length(self) -> float:
        return 0.0 if self.summary is None else self.summary.length_range[0]

    @property
    def clean(self) -> bool:
        return self.summary is not None and self.classified and not self.summary.problems()


def convert(stroke: hand_timed.HandTimed, sketch: Sketch) -> ConvertResult:
    return convert_sketch(sketch, hand_timed.character(hand_timed.RIGS[stroke.rig].file).skeleton)


def measure(stroke: hand_timed.HandTimed, sketch: Sketch) -> Measured:
    """Convert ``sketch`` (a drawing of ``stroke``) and measure it."""
    skeleton = hand_timed.character(hand_timed.RIGS[stroke.rig].file).skeleton
    roll_hops = stroke.label.count("roll")
    try:
        result = convert_sketch(sketch, skeleton)
    except InputError as err:
        return Measured(stroke.name, None, False, roll_hops, 0, err.message)
    hops = result.lines[0].curve.behaviours if result.lines[0].curve else ()
    classified = hops == stroke.label
    summary = mm.summarise(skeleton, result, loops_per_hop=stroke.loops if classified else None)
    once = sum(r.rolls_once_per_loop for r in summary.rolls) if classified else 0
    band = sum(r.within_band and r.rolls_once_per_loop for r in summary.rolls) if classified else 0
    return Measured(stroke.name, summary, classified, roll_hops, once, in_band=band)


def invariance(stroke: hand_timed.HandTimed, sketch: Sketch) -> tuple[float, float, bool]:
    """The largest pose difference (body lengths) under ×0.5 and ×2 drawing speed, the
    same under ×0.25 and ×4 drawing size, and whether the size changes kept the
    classification."""
    skeleton = hand_timed.character(hand_timed.RIGS[stroke.rig].file).skeleton
    original = convert_sketch(sketch, skeleton)
    timing = max(
        mm.pose_difference(
            skeleton, original, convert_sketch(hand_timed.time_scaled(sketch, k), skeleton), k
        )
        for k in (0.5, 2.0)
    )
    scaled = [
        convert_sketch(hand_timed.space_scaled(sketch, k, skeleton), skeleton) for k in (0.25, 4.0)
    ]
    size = max(mm.pose_difference(skeleton, original, r) for r in scaled)
    same = all(mm.behaviours(r) == mm.behaviours(original) for r in scaled)
    return timing, size, same


def report(title: str, rows: list[Measured]) -> None:
    n = len(rows)
    lengths = np.array([r.min_length for r in rows])
    roll_hops = sum(r.roll_hops for r in rows)
    print(f"{title} ({n} strokes)")
    print(f"  moving cleanly (every limit met, hops as drawn): {sum(r.clean for r in rows)}/{n}")
    print(f"  a joint turning > 90° between two frames:     {sum(r.whips for r in rows)}/{n}")
    print(
        f"  collapsing below half the body's length:       {int(np.sum(lengths < 0.5))}/{n} "
        f"(median smallest length {np.median(lengths):.2f} of rest)"
    )
    print(f"  hops classified as drawn:                      {sum(r.classified for r in rows)}/{n}")
    print(
        f"  roll hops turning once per loop, loop's way:   "
        f"{sum(r.rolls_once for r in rows)}/{roll_hops} "
        f"(of them, heading change itself within 360°·loops ± 90°, i.e. the hop's own "
        f"change of pose under 90°: {sum(r.in_band for r in rows)}/{roll_hops})"
    )
    refused = [r for r in rows if r.error]
    if refused:
        print(f"  refused by convert: {len(refused)} ({refused[0].error})")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=90, help="strokes (default 90)")
    parser.add_argument("--seed", type=int, default=9, help="generator seed (default 9)")
    args = parser.parse_args(argv)
    strokes = hand_timed.sample(args.n, seed=args.seed)
    timed, constant, timing, size, same = [], [], [], [], []
    for i, stroke in enumerate(strokes):
        speed = SPEEDS[i % len(SPEEDS)]
        timed.append(measure(stroke, hand_timed.time_scaled(stroke.sketch(), speed)))
        constant.append(measure(stroke, stroke.sketch(constant_speed=True)))
        try:
            t, s, kept = invariance(stroke, stroke.sketch())
        except InputError:
            continue
        timing.append(t)
        size.append(s)
        same.append(kept)
    report("hand-timed", timed)
    report("the same drawings at constant pen speed", constant)
    print(f"timing invariance (×0.5, ×2), over {len(timing)} strokes:")
    print(
        f"  largest pose difference {max(timing):.3f} body lengths "
        f"(median {np.median(timing):.3f}); "
        f"within {mm.INVARIANCE:.0%}: {sum(t <= mm.INVARIANCE for t in timing)}/{len(timing)}"
    )
    print(f"scale invariance (×0.25, ×4 about the canvas centre, views zoomed), {len(size)}:")
    print(
        f"  classification kept: {sum(same)}/{len(same)}; largest pose difference "
        f"{max(size):.3f} body lengths (median {np.median(size):.3f}); "
        f"within {mm.INVARIANCE:.0%}: {sum(s <= mm.INVARIANCE for s in size)}/{len(size)}"
    )


if __name__ == "__main__":
    main()
