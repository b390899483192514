"""Large strokes cost time and memory in proportion to their samples (issue 10, item 3):
each step that once read the whole stroke per cusp or per hop now reads its own samples,
and gives exactly what the plain formulation (kept here as the reference) gave.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES

from sketchanim.engine import analysis, polar
from sketchanim.engine.errors import InputError
from sketchanim.engine.hop_motion import _ArcLength
from sketchanim.engine.pipeline import build_dynamic_lines, convert_sketch
from sketchanim.engine.sketch import Stroke
from sketchanim.engine.space_time import SpaceTimeCurve
from sketchanim.engine.strokes import clean_stroke
from sketchanim.engine.tolerances import DUPLICATE_TOLERANCE_PX
from sketchanim.formats import strokes_svg_path
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.registry import read_sketch


def pen_with_rests(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A pen wandering over a small area and back (so samples near a point recur far
    apart in time), resting in place now and then, its clock repeating stamps."""
    steps = rng.normal(0.0, 3.0, (n, 2))
    steps[rng.random(n) < 0.2] = 0.0  # rests
    points = 50.0 + np.cumsum(steps, axis=0) % 100.0
    times = np.cumsum(rng.choice([0.0, 0.004, 0.008], n))
    return points, times


def plain_contact_interval(points, times, cusp, cusp_time, radius, rest=None):
    """The contact interval as it was found: every sample read."""
    near = np.linalg.norm(points - cusp, axis=1) <= radius
    if not near.any():
        return cusp_time, cusp_time
    centre = int(np.argmin(np.where(near, np.abs(times - cusp_time), np.inf)))
    lo = centre
    while lo > 0 and near[lo - 1]:
        lo -= 1
    hi = centre
    while hi < len(points) - 1 and near[hi + 1]:
        hi += 1
    if rest is None:
        return float(times[lo]), float(times[hi])
    return float(times[lo] - 0.5 * rest[lo]), float(times[hi] + 0.5 * rest[hi])


@pytest.mark.parametrize("seed", range(6))
def test_the_contact_search_round_a_cusp_finds_what_reading_every_sample_found(seed):
    rng = np.random.default_rng(seed)
    points, times = pen_with_rests(rng, 3000)
    rest = rng.choice([0.0, 0.01, 0.05], len(times))
    checked = 0
    for k in rng.integers(0, len(times), 60):
        # near its own sample, off the stroke (no sample near), and wide (runs longer than
        # the first window)
        for cusp, radius in (
            (points[k] + rng.normal(0, 1, 2), 2.0),
            (np.array([500.0, 500.0]), 5.0),
            (points[k], 40.0),
        ):
            cusp_time = float(times[k] + rng.normal(0, 0.05))
            plain = plain_contact_interval(points, times, cusp, cusp_time, radius, rest)
            for ordered in (True, False):
                found = analysis._contact_interval(
                    points, times, cusp, cusp_time, radius, rest, ordered=ordered
                )
                assert found == plain
            checked += 1
    assert checked == 180


def test_a_tie_in_time_goes_to_the_earlier_contact_however_far_back():
    """Two samples near the cusp, as far before its time as after it: the earlier wins,
    though it lies just outside the first samples read (the window round index 100)."""
    times = np.concatenate(
        [
            np.linspace(0.0, 0.5, 67),
            np.full(33, 0.75),  # 67 … 99, the first of them near
            [1.0],  # 100: the cusp's time
            1.0 + 0.25 * np.arange(1, 30) / 30,
            [1.25],  # 130, near
            np.linspace(1.3, 2.0, 69),
        ]
    )
    points = np.zeros((len(times), 2))
    points[[67, 130]] = [10.0, 10.0]
    cusp = np.array([10.0, 10.0])
    found = analysis._contact_interval(points, times, cusp, 1.0, 1.0, ordered=True)
    assert found == plain_contact_interval(points, times, cusp, 1.0, 1.0) == (0.75, 0.75)


def plain_arc(points, jitter_px):
    """The hops' arc length as it was walked: one numpy distance per sample."""
    radius = 2.0 * jitter_px
    arc = np.zeros(len(points))
    anchor, anchor_arc = points[0], 0.0
    for i in range(1, len(points)):
        gap = float(np.hypot(*(points[i] - anchor)))
        if gap >= radius:
            anchor, anchor_arc = points[i], anchor_arc + gap
        arc[i] = anchor_arc
    return arc


@pytest.mark.parametrize("jitter_px", [0.0, 0.5, 2.0, 10.0])
def test_the_hops_arc_length_leaves_out_the_same_jitter(jitter_px):
    points, _ = pen_with_rests(np.random.default_rng(2), 3000)
    curve = SpaceTimeCurve(points, np.linspace(0.0, 1.0, len(points)), 0.0, 1.0)
    arc = _ArcLength(curve, jitter_px)
    total = max(float(plain_arc(points, jitter_px)[-1]), 1e-12)
    slope = 1e-9 * total * np.arange(len(points)) / (len(points) - 1)
    assert arc.arc.tobytes() == (plain_arc(points, jitter_px) + slope).tobytes()


def test_unwrapping_gives_numpys_numbers():
    rng = np.random.default_rng(3)
    values = [0.0, np.pi, -np.pi, 2 * np.pi, np.nextafter(np.pi, 0.0), 3 * np.pi, 1.0]
    for k in range(400):
        angles = rng.choice(values, (4, 17)) if k % 2 else rng.uniform(-10.0, 10.0, (3, 5, 9))
        if k % 7 == 0:
            angles.flat[5] = np.nan
        assert polar._unwrap(angles).tobytes() == np.unwrap(angles, axis=-1).tobytes()


def test_degenerate_segments_take_the_angle_before_them_line_by_line():
    rng = np.random.default_rng(4)
    lines = rng.integers(0, 3, (50, 12, 2)).astype(float)  # many zero-length segments
    batch = polar.decompose_polar(lines)
    for k, line in enumerate(lines):
        for together, alone in zip(batch, polar.decompose_polar(line), strict=True):
            assert together[k].tobytes() == alone.tobytes()


def plain_kept(points):
    """Which samples cleaning keeps, as it decided: every sample against the last kept."""
    keep = np.ones(len(points), dtype=bool)
    last = points[0]
    for i in range(1, len(points)):
        if np.linalg.norm(points[i] - last) <= DUPLICATE_TOLERANCE_PX:
            keep[i] = False
        else:
            last = points[i]
    return keep


def test_cleaning_drops_the_same_repeats_near_the_tolerance():
    rng = np.random.default_rng(5)
    for trial in range(2000):
        n = int(rng.integers(2, 30))
        # steps of a fraction to a few tolerances, at coordinates from 1e-9 to 1e9 px
        steps = rng.choice([0.0, 0.5, 0.9, 1.0, 1.1, 3.0, 4.0, 5.0], (n, 1)) * rng.normal(
            0.0, DUPLICATE_TOLERANCE_PX, (n, 2)
        )
        points = rng.normal(size=2) * 10.0 ** rng.integers(-9, 10) + np.cumsum(steps, axis=0)
        stroke = Stroke(id="s", kind="auto", points=points, times=np.arange(n, dtype=float))
        keep = plain_kept(points)
        if keep.sum() < 2:
            with pytest.raises(InputError, match="no length"):
                clean_stroke(stroke)
            continue
        assert clean_stroke(stroke).points.tobytes() == points[keep].tobytes(), trial


def test_a_curve_longer_than_a_batch_samples_as_if_made_at_once(monkeypatch):
    outline = strokes_svg_path.parse_path_data("M 0 0 C 300 -900 700 900 5000 40")
    whole = strokes_svg_path.Placed(outline, (1, 0, 0, 1, 0, 0), 0.5).sample()
    monkeypatch.setattr(strokes_svg_path, "BATCH_POINTS", 997)  # a prime: ragged pieces
    pieces = strokes_svg_path.Placed(outline, (1, 0, 0, 1, 0, 0), 0.5).sample()
    assert len(whole.points) > 10_000  # its dense table: 16 points a sample, up to 4096
    for field in ("points", "node_at", "arc"):
        assert getattr(whole, field).tobytes() == getattr(pieces, field).tobytes(), field


@pytest.mark.parametrize(
    "d",
    [
        "M 0 0 C 3000 -9000 7000 9000 50000 400",
        "M 230 347 S 174 354 1000000 347",  # one curve's end moved to x = 10^6 (by the fuzz)
        "M 0 0 Q 100000 0 0 1",  # turning back at a near-cusp
        "M 0 0 A 50000 50000 0 0 1 100000 0",
    ],
)
def test_a_curve_past_the_dense_table_s_length_samples_as_with_a_table_of_its_own(monkeypatch, d):
    outline = strokes_svg_path.parse_path_data(d)
    placed = strokes_svg_path.Placed(outline, (1, 0, 0, 1, 0, 0), 2.0)
    capped = placed.sample()
    assert len(capped.points) > strokes_svg_path.DENSE_TABLE_SAMPLES
    monkeypatch.setattr(strokes_svg_path, "DENSE_TABLE_SAMPLES", 10**9)  # 16 a sample
    full = strokes_svg_path.Placed(outline, (1, 0, 0, 1, 0, 0), 2.0).sample()
    assert capped.points.shape == full.points.shape
    assert np.abs(capped.points - full.points).max() < 1e-2  # px
    assert np.abs(capped.arc - full.arc).max() < 1e-2


def test_hops_planned_once_give_the_lines_planned_at_every_pass():
    sketch = read_sketch(FIXTURES / "strokes" / "lamp_hops.json")
    skeleton = read_character_gltf(FIXTURES / "characters" / "lamp.glb").skeleton
    result = convert_sketch(sketch, skeleton)
    times = result.clip.times
    plans: dict = {}
    build_dynamic_lines(result.lines, times[::3], line_samples=129, hop_plans=plans)
    assert list(plans) == [0]  # the lamp's one line bounces
    kept = build_dynamic_lines(result.lines, times, line_samples=129, hop_plans=plans)
    fresh = build_dynamic_lines(result.lines, times, line_samples=129)
    assert kept[0].points.tobytes() == fresh[0].points.tobytes()
