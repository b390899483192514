"""Bounces and rolls on real pen timing (engine/hop_motion.py) and the squash-and-stretch
limits: contacts squash more than flight, key windows span the body where the pen is slow,
a fast drawing gets samples between frames instead of a flip, the limits are smooth."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES
from hand_timed import character, hand_timed
from motion_metrics import clip_positions, line_joints

from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import (
    REFINE_TURN_DEG,
    build_dynamic_lines,
    convert_sketch,
    line_curve,
)
from sketchanim.engine.stretch_limits import limit_stretch, soft_limit
from sketchanim.formats.registry import read_sketch


def projected_ratio(skeleton, result, times=None):
    """The primary body line's projected length over its rest length, per time."""
    planned = result.lines[0]
    world = clip_positions(skeleton, result.clip, times)
    flat = planned.view.project(world[:, line_joints(planned)])
    return np.linalg.norm(np.diff(flat, axis=1), axis=-1).sum(axis=1) / (
        planned.line.projected_length
    )


def contact_and_flight_ratios(skeleton, result):
    """The body's length ratio at each contact's middle, and the median in each flight's
    middle half."""
    planned = result.lines[0]
    analysis = planned.curve.analysis
    curve = line_curve(planned)
    clip_time = lambda t: float(curve.clip_time(analysis.u_of_time(t)))  # noqa: E731
    contacts = [0.5 * (clip_time(c.t_in) + clip_time(c.t_out)) for c in analysis.cusps]
    ups = [0.0] + [clip_time(c.t_out) for c in analysis.cusps]
    downs = [clip_time(c.t_in) for c in analysis.cusps] + [curve.end]
    at_contacts = projected_ratio(skeleton, result, np.array(contacts))
    flights = []
    for up, down in zip(ups, downs, strict=True):
        mid = np.linspace(up + 0.25 * (down - up), down - 0.25 * (down - up), 21)
        flights.append(float(np.median(projected_ratio(skeleton, result, mid))))
    return at_contacts, np.array(flights)


def test_the_lamp_squashes_at_its_contacts_more_than_in_flight():
    lamp = character("lamp.glb").skeleton
    result = convert_sketch(read_sketch(FIXTURES / "strokes" / "lamp_hops.json"), lamp)
    at_contacts, flights = contact_and_flight_ratios(lamp, result)
    assert len(at_contacts) == 2
    assert np.all(at_contacts < 0.9)  # measured 0.70 and 0.70
    assert np.all(at_contacts < flights.min() - 0.1)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_hand_timed_bounces_squash_at_contacts_and_keep_their_length_in_flight(seed):
    """Slow into each contact, dwelling there: the key windows still span the body (no
    collapse), and each contact squashes more than the flights beside it."""
    stroke = hand_timed(np.random.default_rng(seed), "worm", ("bounce", "bounce", "bounce"))
    worm = character("worm.glb").skeleton
    result = convert_sketch(stroke.sketch(), worm)
    assert result.lines[0].curve.behaviours == ("bounce",) * 3
    ratio = projected_ratio(worm, result)
    assert ratio.min() > 0.6 and ratio.max() < 2.0
    at_contacts, flights = contact_and_flight_ratios(worm, result)
    for k, squash in enumerate(at_contacts):
        assert squash < min(flights[k], flights[k + 1]) - 0.05


def test_a_roll_dashed_off_fast_gets_samples_between_frames_not_a_flip():
    """Two loops drawn in a few tenths of a second at 30 fps: no body-line segment turns
    more than REFINE_TURN_DEG between two samples of the clip, which holds added samples
    between its frames (the grid frames all stay)."""
    stroke = hand_timed(np.random.default_rng(5), "lamp", ("roll",), loops=(2,))
    sketch = stroke.sketch(fps=30.0)
    fast = sketch.strokes[0]
    import dataclasses

    fast = dataclasses.replace(fast, times=fast.times * 0.4)
    sketch = dataclasses.replace(sketch, strokes=(fast,))
    lamp = character("lamp.glb").skeleton
    result = convert_sketch(sketch, lamp)
    times = result.clip.times
    grid = np.arange(int(np.floor(times[-1] * 30 + 1e-9)) + 1) / 30
    assert np.all(np.min(np.abs(times[:, None] - grid[None, :]), axis=0) < 1e-9)
    assert len(times) > len(grid) + 2  # samples were added
    (dynamic,) = build_dynamic_lines(
        result.lines, times, line_samples=129, stretch_limits=ConvertOptions().stretch_limits
    )
    points = dynamic.at(result.lines[0].line.s)
    seg = np.diff(points, axis=1)
    angle = np.arctan2(seg[..., 1], seg[..., 0])
    turn = np.degrees(np.abs((np.diff(angle, axis=0) + np.pi) % (2 * np.pi) - np.pi))
    assert turn.max() <= REFINE_TURN_DEG + 1e-6


def test_the_stretch_limits_are_smooth_and_hold():
    r = np.exp(np.linspace(np.log(0.05), np.log(20.0), 20001))
    limited = soft_limit(r, 0.5, 2.0)
    assert np.all(limited >= 0.5) and np.all(limited <= 2.0)
    assert np.all(np.diff(limited) >= 0)  # monotone
    inside = (r > 0.6) & (r < 1.7)
    assert np.array_equal(limited[inside], r[inside])  # untouched between the knees
    # C1 in log ratio: the slope changes gradually, never by a jump
    x, y = np.log(r), np.log(limited)
    slope = np.diff(y) / np.diff(x)
    assert np.abs(np.diff(slope)).max() < 1e-2


def test_the_stretch_limits_measure_the_bones_not_the_arc():
    """A one-bone body drawn along a half circle of 0.8 of its length has a chord of
    0.51 of it: the bone, not the arc, is what the matcher poses, so that is what the
    limits hold (measured along the arc the line would pass untouched)."""
    phi = np.linspace(0.0, np.pi, 129)
    radius = 0.8 * 100.0 / np.pi
    line = np.stack([radius * np.cos(phi), radius * np.sin(phi)], axis=1)[None]
    ends = np.array([0, 128])
    chord = float(np.linalg.norm(line[0, -1] - line[0, 0]))
    assert chord / 100.0 == pytest.approx(1.6 / np.pi)
    along_arc, low, _ = limit_stretch(line, 100.0, (0.5, 2.0), 0)
    assert np.array_equal(along_arc, line) and low == pytest.approx(0.8, rel=1e-4)
    limited, low, _ = limit_stretch(line, 100.0, (0.5, 2.0), 0, ends)
    assert low == pytest.approx(1.6 / np.pi)
    bone = float(np.linalg.norm(limited[0, -1] - limited[0, 0]))
    assert 0.5 * 100.0 < bone < 0.6 * 100.0 and bone > chord
    assert np.allclose(limited[0, 0], line[0, 0])  # scaled about the anchor, shape kept


def test_a_hop_whose_apex_is_drawn_at_its_take_off_flies_without_a_singular_fit():
    import warnings

    from sketchanim.engine.hop_motion import _ballistic

    t1, t2 = 0.5384898824430423, 0.5414999158878584  # a random scribble's: apex 1 ulp late
    p1, p_air, p2 = np.array([70.95, 74.44]), np.array([69.09, 89.92]), np.array([834.0, 517.8])
    times = np.linspace(t1, t2, 7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's RankWarning was printed
        path = _ballistic(times, t1, np.nextafter(t1, 1.0), t2, p1, p_air, p2)
        # A hop drawn in no time moves straight (and jumps at its one instant).
        still = _ballistic(np.array([t1 - 1, t1, t1 + 1]), t1, t1, t1, p1, p_air, p2)
    np.testing.assert_allclose(path[[0, -1]], [p1, p2], atol=1e-9)
    assert np.all(np.isfinite(path))
    np.testing.assert_array_equal(still, [p1, p2, p2])
