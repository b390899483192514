"""Issue 9's motion-quality properties, asserted on the output of ``convert``: on the
fixtures' space-time strokes and on seeded hand-timed strokes (tests/hand_timed.py) on the
lamp, the worm, the humanoid and the dragon.

Properties (tests/motion_metrics.py, the issue's default limits):

- ``turns``: no body-line bone turns more than 90° between two output frames;
- ``fast``: at most 2 % of frame steps turn one more than 60°;
- ``length``: the projected body length stays within [0.5, 2.0] of rest;
- ``rolls``: every loop of a roll hop turns the body once (360° ± 90° per loop) the way
  the loop was drawn, with no backwards turn or unwinding over 90°;
- ``hops``: a generated stroke's hops are classified as drawn (shallow hops with pauses
  are bounces, loops of any size are loops);
- ``timing``: drawn 2× faster or 2× slower, the poses at corresponding times are within
  1 % of the body length;
- ``scale``: drawn ×0.25 or ×4 about the canvas centre (views zoomed to match), the same
  classification and poses within 1 % of the body length.

Where today's engine breaks a property the case is a strict xfail whose reason holds the
number measured when it was marked: a fix turns it into an XPASS, which fails the suite
until the mark is removed. The full experiment is ``python tests/measure_motion.py``.
"""

from __future__ import annotations

from functools import cache

import hand_timed
import motion_metrics as mm
import pytest
from conftest import FIXTURES, shared_or_skip

from sketchanim.engine.pipeline import ConvertResult, convert_sketch
from sketchanim.engine.skeleton import Skeleton
from sketchanim.engine.sketch import Sketch
from sketchanim.formats.strokes_json import read_sketch_json

FIXTURE_CASES = {
    "lamp_hops": "lamp.glb",
    "worm_roll": "worm.glb",
    "worm_bounce_roll_bounce": "worm.glb",
    "dragon_path": "dragon.glb",
    "dragon_flight": "dragon.glb",
}
WITH_LOOPS = ("worm_roll", "worm_bounce_roll_bounce")
FIXTURE_RIGS = ("lamp", "worm", "humanoid", "dragon")
RIGS = (*FIXTURE_RIGS, *hand_timed.SHARED_RIGS)
#: Generated strokes per rig: four bounces (one shallow) and four rolls (one, two and
#: three loops in a hop among them), about 0.1 s of conversions each with its transforms.
PER_RIG = 8
SEED = 90


@cache
def generated(rig: str) -> tuple[hand_timed.HandTimed, ...]:
    return tuple(hand_timed.sample(PER_RIG, seed=SEED + RIGS.index(rig), rigs=(rig,)))


def check_result(
    skeleton: Skeleton, sketch: Sketch, result: ConvertResult, loops=None
) -> dict[str, str]:
    """What breaks each property on one drawing ("" when it holds)."""
    summary = mm.summarise(skeleton, result, loops_per_hop=loops)
    low, high = summary.length_range
    failed = [r for r in summary.rolls if not r.rolls_once_per_loop]
    timing = max(
        mm.pose_difference(skeleton, result, convert_sketch(hand_timed.time_scaled(sketch, k),
                                                            skeleton), k)
        for k in (0.5, 2.0)
    )  # fmt: skip
    scaled = [
        convert_sketch(hand_timed.space_scaled(sketch, k, skeleton), skeleton) for k in (0.25, 4)
    ]
    moved = max(mm.pose_difference(skeleton, result, r) for r in scaled)
    reclassified = [mm.behaviours(r) for r in scaled if mm.behaviours(r) != summary.behaviours]
    return {
        "turns": f"turns {summary.max_turn_deg:.0f}°" * (summary.max_turn_deg > mm.MAX_TURN_DEG),
        "fast": f"{100 * summary.fast_fraction:.1f} % > 60°"
        * (summary.fast_fraction > mm.MAX_FAST_FRACTION),
        "length": f"length {low:.2f}–{high:.2f}"
        * (low < mm.STRETCH_LIMITS[0] or high > mm.STRETCH_LIMITS[1]),
        "rolls": ", ".join(
            f"{r.revolution_deg:+.0f}°/{r.loops} loop (back {r.backwards_deg:.0f}°, "
            f"unwinds {r.unwinding_deg:.0f}°)"
            for r in failed
        ),
        "timing": f"{timing:.3f} body lengths" * (timing > mm.INVARIANCE),
        "scale": (f"reclassified {reclassified[0]} " if reclassified else "")
        + f"{moved:.3f} body lengths" * (moved > mm.INVARIANCE),
    }


@cache
def fixture_problems(name: str) -> dict[str, str]:
    skeleton = hand_timed.character(FIXTURE_CASES[name]).skeleton
    sketch = read_sketch_json(FIXTURES / "strokes" / f"{name}.json")
    return check_result(skeleton, sketch, convert_sketch(sketch, skeleton))


@cache
def rig_problems(rig: str) -> dict[str, str]:
    """Per property, the generated strokes of ``rig`` that break it (count and worst)."""
    if rig in hand_timed.SHARED_RIGS:
        shared_or_skip()
    skeleton = hand_timed.character(hand_timed.RIGS[rig].file).skeleton
    found: dict[str, list[str]] = {}
    strokes = generated(rig)
    for stroke in strokes:
        sketch = stroke.sketch()
        result = convert_sketch(sketch, skeleton)
        hops = result.lines[0].curve.behaviours
        classified = hops == stroke.label
        problems = check_result(
            skeleton, sketch, result, loops=stroke.loops if classified else None
        )
        problems["hops"] = "" if classified else f"{'+'.join(hops)} for {'+'.join(stroke.label)}"
        if not classified and "roll" in stroke.label:
            problems["rolls"] = problems["rolls"] or "rolls not found"
        for key, why in problems.items():
            if why:
                found.setdefault(key, []).append(f"{stroke.name}: {why}")
    return {key: f"{len(v)}/{len(strokes)}, e.g. {v[0]}" for key, v in found.items()}


PROPERTIES = ("turns", "fast", "length", "rolls", "timing", "scale")

#: Cases that fail today, each with its measured number (none: every property holds on the
#: fixtures and the generated sample).
FIXTURE_XFAIL: dict[tuple[str, str], str] = {}
RIG_XFAIL: dict[tuple[str, str], str] = {}


def cases(names, properties, known) -> list:
    out = []
    for name in names:
        for prop in properties:
            if prop == "rolls" and name not in WITH_LOOPS and name in FIXTURE_CASES:
                continue
            why = known.get((name, prop))
            marks = [pytest.mark.xfail(strict=True, reason=f"issue 9: {why}")] if why else []
            out.append(pytest.param(name, prop, marks=marks, id=f"{name}-{prop}"))
    return out


@pytest.mark.parametrize("name, prop", cases(FIXTURE_CASES, PROPERTIES, FIXTURE_XFAIL))
def test_fixture_motion_quality(name, prop):
    assert not fixture_problems(name)[prop], fixture_problems(name)[prop]


@pytest.mark.parametrize("name, prop", cases(RIGS, (*PROPERTIES, "hops"), RIG_XFAIL))
def test_hand_timed_motion_quality(name, prop):
    problem = rig_problems(name).get(prop, "")
    assert not problem, problem


def test_the_sample_covers_what_the_issue_asks_for():
    """Bounces and rolls on every rig; hops 1.2–3 bodies long, unequal within a stroke;
    take-offs down to 30°; several loops in a hop; dwells of 0–0.15 s; 60–240 Hz."""
    strokes = [s for rig in FIXTURE_RIGS for s in generated(rig)]
    assert {s.rig for s in strokes} == set(FIXTURE_RIGS)
    spans = [x for s in strokes for x in s.spans]
    assert 1.2 <= min(spans) and max(spans) <= 3.0
    assert all(len(set(s.spans)) == len(s.spans) for s in strokes)
    assert min(x for s in strokes for x in s.takeoffs_deg) < 40.0
    assert max(n for s in strokes for n in s.loops) >= 3
    dwells = [d for s in strokes for d in s.dwells]
    assert dwells and 0.0 <= min(dwells) and max(dwells) <= 0.15
    rates = {s.rate_hz for s in strokes}
    assert min(rates) >= 60.0 and max(rates) <= 240.0 and len(rates) > 2
    for s in strokes:
        span = s.times[-1] - s.times[0]
        assert s.constant_times[-1] - s.constant_times[0] == pytest.approx(span)


def test_pose_difference_compares_corresponding_times():
    """The dragon's path drawn 2× slower is the same motion at twice the times: zero at the
    right correspondence, and far from zero when the times are not mapped."""
    skeleton = hand_timed.character("dragon.glb").skeleton
    sketch = read_sketch_json(FIXTURES / "strokes" / "dragon_path.json")
    original = convert_sketch(sketch, skeleton)
    slower = convert_sketch(hand_timed.time_scaled(sketch, 2.0), skeleton)
    assert slower.clip.duration == pytest.approx(2.0 * original.clip.duration)
    assert mm.pose_difference(skeleton, original, slower, 2.0) < 1e-9
    assert mm.pose_difference(skeleton, original, slower, 1.0) > 0.5
