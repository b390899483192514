"""The space-time analysis and classification on the stroke's own scale (issue 9, items 3 and
6): a stroke scaled about any point, or drawn uniformly faster or slower, classifies the
same; shallow hops with contact pauses are bounces; a loop of any size is a loop."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import FIXTURES, shared_or_skip
from support import curve_stroke

from sketchanim.engine.analysis import StrokeAnalysis, analyse_stroke, split_hops
from sketchanim.engine.classification import classify_stroke
from sketchanim.formats.strokes_inkml import read_sketch_inkml
from sketchanim.formats.strokes_json import read_sketch_json

sys.path.insert(0, str(FIXTURES))
from synthetic_strokes import LABELS, labelled_strokes, make_stroke  # noqa: E402

#: u positions of corresponding events agree within this (normalised drawing time).
U_TOLERANCE = 0.01


def events(a: StrokeAnalysis) -> tuple[tuple[str, ...], list[float], list[float]]:
    hops = tuple(h.behaviour for h in split_hops(a))
    return hops, [c.u for c in a.cusps], [u for lp in a.loops for u in (lp.u1, lp.u2)]


def assert_same_events(a: StrokeAnalysis, b: StrokeAnalysis) -> None:
    hops_a, cusps_a, loops_a = events(a)
    hops_b, cusps_b, loops_b = events(b)
    assert hops_b == hops_a
    assert len(cusps_b) == len(cusps_a) and len(loops_b) == len(loops_a)
    np.testing.assert_allclose(cusps_b, cusps_a, atol=U_TOLERANCE)
    np.testing.assert_allclose(loops_b, loops_a, atol=U_TOLERANCE)
    assert (b.trimmed_start, b.trimmed_end) == (a.trimmed_start, a.trimmed_end)


def scaled(points, factor, about):
    return np.asarray(about) + (points - np.asarray(about)) * factor


STROKES = labelled_strokes(48, seed=3)  # every label, every noise level, hooks


@pytest.mark.parametrize("factor", [0.25, 4.0])
@pytest.mark.parametrize("about", [(0.0, 0.0), (512.5, -300.25), (-4000.0, 9000.0)])
def test_a_stroke_scaled_about_any_point_analyses_the_same(factor, about):
    for s in STROKES:
        a = analyse_stroke(s.points, s.times)
        b = analyse_stroke(scaled(s.points, factor, about), s.times)
        assert_same_events(a, b)
        assert b.length_px == pytest.approx(factor * a.length_px, rel=1e-6)
        assert b.scale_px == pytest.approx(factor * a.scale_px, rel=1e-6)
        for ca, cb in zip(a.cusps, b.cusps, strict=True):
            assert cb.dwell == pytest.approx(ca.dwell, abs=1e-9)
        for la, lb in zip(a.loops, b.loops, strict=True):
            assert lb.area_px2 == pytest.approx(factor**2 * la.area_px2, rel=1e-6)
            assert lb.turn == la.turn


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_a_stroke_drawn_faster_or_slower_analyses_the_same_and_its_dwell_scales(factor):
    for s in STROKES:
        a = analyse_stroke(s.points, s.times)
        b = analyse_stroke(s.points, factor * s.times + 3.0)
        assert_same_events(a, b)
        for ca, cb in zip(a.cusps, b.cusps, strict=True):
            assert cb.dwell == pytest.approx(factor * ca.dwell, rel=1e-6, abs=1e-9)


def test_the_labelled_strokes_classify_right_at_a_quarter_and_four_times_their_size():
    """Every label at both sizes (the accuracy test covers the drawn size)."""
    strokes = labelled_strokes(len(LABELS) * 4, seed=21)
    for factor in (0.25, 4.0):
        right = sum(
            tuple(
                h.behaviour
                for h in split_hops(analyse_stroke(scaled(s.points, factor, (7, 9)), s.times))
            )
            == s.label
            for s in strokes
        )
        assert right >= len(strokes) - 1, factor


def classified(stroke, *, points=None, times=None, body_length_px=None):
    import dataclasses

    changed = dataclasses.replace(
        stroke,
        points=stroke.points if points is None else points,
        times=stroke.times if times is None else times,
    )
    c = classify_stroke(changed, body_length_px=body_length_px)
    return c.kind, c.summary, (None if c.analysis is None else events(c.analysis))


def assert_stroke_scale_free(stroke, body_length_px=None):
    """The classification (kind, hops, event u) of ``stroke`` at ×0.25, ×4 (about a point
    off the stroke, the body line scaled with it) and drawn ×0.5, ×2 as fast."""
    kind, summary, ev = classified(stroke, body_length_px=body_length_px)
    centre = stroke.points.mean(axis=0) + [31.0, -17.0]
    for factor in (0.25, 4.0):
        body = None if body_length_px is None else factor * body_length_px
        got = classified(stroke, points=scaled(stroke.points, factor, centre), body_length_px=body)
        assert got[:2] == (kind, summary), (stroke.where, factor)
        if ev is not None:
            assert got[2][0] == ev[0]
            np.testing.assert_allclose(got[2][1], ev[1], atol=U_TOLERANCE)
            np.testing.assert_allclose(got[2][2], ev[2], atol=U_TOLERANCE)
    for factor in (0.5, 2.0):
        got = classified(stroke, times=factor * stroke.times, body_length_px=body_length_px)
        assert got[:2] == (kind, summary), (stroke.where, factor)
    return summary


@pytest.mark.parametrize(
    "name, summary",
    [
        ("lamp_hops.json", "bounce"),
        ("worm_roll.json", "roll"),
        ("worm_bounce_roll_bounce.json", "bounce+roll+bounce"),
    ],
)
def test_the_fixture_curves_classify_the_same_at_any_size_and_speed(name, summary):
    (stroke,) = read_sketch_json(FIXTURES / "strokes" / name).strokes
    assert assert_stroke_scale_free(stroke) == summary


@pytest.mark.parametrize("name", ["tablet_xytf.inkml", "tablet_delta.inkml"])
def test_inkml_fixture_strokes_classify_as_their_four_times_larger_copies(name):
    for stroke in read_sketch_inkml(FIXTURES / "strokes" / name).strokes:
        assert_stroke_scale_free(stroke)


def test_a_wacom_recording_at_its_recorded_size_classifies_as_four_times_larger():
    """The shared Wacom reference (loops a dozen pixels across at its recorded size): each
    curve classifies as it does ×4, its loops stay loops (not bounces with a cusp at the
    loop's centre)."""
    path = shared_or_skip() / "strokes" / "inkml" / "wacom_reference.inkml"
    summaries = [
        assert_stroke_scale_free(s) for s in read_sketch_inkml(path).strokes if s.n_samples > 2
    ]
    assert any("roll" in s for s in summaries)


# shallow hops with contact pauses ----------------------------------------------------------


def shallow_hops(
    take_off_deg: float,
    *,
    pause_s: float,
    hops: int = 3,
    span_px: float = 240.0,
    seconds_per_hop: float = 0.45,
    rate_hz: float = 120.0,
    jitter_px: float = 0.5,
    seed: int = 0,
):
    """A hand-timed row of parabolic hops taking off at ``take_off_deg``: bell-shaped speed
    over each hop (minimum-jerk timing, slow into and out of each contact), the pen resting
    ``pause_s`` on every contact, sampled at ``rate_hz`` with ``jitter_px`` of noise."""
    rng = np.random.default_rng(seed)
    height = span_px * np.tan(np.radians(take_off_deg)) / 4.0
    points, times = [], []
    clock = 0.0
    dt = 1.0 / rate_hz
    for k in range(hops):
        r = np.arange(0.0, seconds_per_hop, dt) / seconds_per_hop
        tau = 10 * r**3 - 15 * r**4 + 6 * r**5
        x = k * span_px + span_px * tau
        y = 700.0 - 4.0 * height * tau * (1.0 - tau)
        points.append(np.stack([x, y], axis=1))
        times.append(clock + r * seconds_per_hop)
        clock += seconds_per_hop
        if k < hops - 1 and pause_s > 0:
            rest = np.arange(0.0, pause_s, dt)
            points.append(np.tile([(k + 1) * span_px, 700.0], (len(rest), 1)))
            times.append(clock + rest)
            clock += pause_s
    points.append(np.array([[hops * span_px, 700.0]]))
    times.append(np.array([clock]))
    pts = np.vstack(points) + rng.normal(0.0, jitter_px, (sum(len(p) for p in points), 2))
    return pts, np.concatenate(times)


@pytest.mark.parametrize("take_off_deg", [30.0, 35.0, 40.0, 47.0])
@pytest.mark.parametrize("seed", range(3))
def test_shallow_hops_with_a_pause_at_every_contact_are_bounces(take_off_deg, seed):
    pts, t = shallow_hops(take_off_deg, pause_s=0.1, seed=seed)
    a = analyse_stroke(pts, t)
    assert tuple(h.behaviour for h in split_hops(a)) == ("bounce",) * 3
    for cusp, x in zip(a.cusps, (240.0, 480.0), strict=True):
        assert abs(cusp.point[0] - x) < 0.05 * 240.0
        assert cusp.dwell >= 0.1
    # The same at a quarter of the size and drawn twice as fast.
    a4 = analyse_stroke(scaled(pts, 0.25, (0.0, 0.0)), 0.5 * t)
    assert_same_events(a, a4)


@pytest.mark.parametrize("take_off_deg", [30.0, 35.0])
def test_the_same_shallow_corners_drawn_without_pausing_are_a_path(take_off_deg):
    """What makes them contacts is the pause: without one, a 60-70° corner is a path's."""
    pts, t = shallow_hops(take_off_deg, pause_s=0.0, seconds_per_hop=0.3)
    # Constant speed through the corners: no slowing, no rest.
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    assert split_hops(analyse_stroke(pts, arc / arc[-1]))[0].behaviour == "path"


# loops of any size -----------------------------------------------------------------------


def path_with_a_loop(loop_fraction: float, length_px: float = 1200.0, n: int = 1500):
    """A straight-ish stroke with one round loop in its middle, of diameter ``loop_fraction``
    of the stroke's length, drawn at constant speed."""
    s = np.linspace(0.0, 1.0, n)
    radius = 0.5 * loop_fraction * length_px
    lo, hi = 0.45, 0.55
    # The way forward stands still while the pen goes round the loop.
    forward = (s - np.clip(s - lo, 0.0, hi - lo)) / (1.0 - (hi - lo))
    x = forward * length_px
    y = 600.0 + 20.0 * np.sin(2 * np.pi * forward)
    phi = np.clip((s - lo) / (hi - lo), 0.0, 1.0)
    x = x + radius * np.sin(2 * np.pi * phi)
    y = y - radius * (1.0 - np.cos(2 * np.pi * phi))
    pts = np.stack([x, y], axis=1)
    return pts, np.linspace(0.0, 2.0, n)


@pytest.mark.parametrize("loop_fraction", [0.03, 0.06, 0.15, 0.4])
def test_a_loop_of_any_size_against_the_stroke_is_a_loop(loop_fraction):
    pts, t = path_with_a_loop(loop_fraction)
    a = analyse_stroke(pts, t)
    assert not a.cusps and len(a.loops) == 1
    assert tuple(h.behaviour for h in split_hops(a)) == ("roll",)
    assert 0.4 < a.loops[0].u1 < a.loops[0].u2 < 0.6


def test_a_loop_smaller_than_the_body_makes_a_curve_that_rolls():
    """The body line is ten times the loop's size: the stroke is still a roll, and ``auto``
    still takes it for a curve (it holds a loop)."""
    pts, t = path_with_a_loop(0.03)
    stroke = curve_stroke(pts, t, "a", "b", kind="auto", key_time=0.0)
    c = classify_stroke(stroke, body_length_px=360.0)
    assert c.kind == "space-time" and c.summary == "roll"
    assert c.reason == "it holds cusps or loops"


def hops_with_a_small_loop(at_contact: bool) -> tuple[np.ndarray, np.ndarray]:
    """Three parabolic hops of 1000 px drawn at 60 Hz, with a loop of about 60 px (a
    twentieth of a hop, shorter than two chord scales δ) drawn in four samples, at the
    first hop's apex or (``at_contact``) round the first contact."""

    def hop(x0: float) -> np.ndarray:
        s = np.linspace(0.0, 1.0, 40)
        return np.stack([x0 + 1000.0 * s, 800.0 - 2000.0 * s * (1.0 - s)], axis=1)

    first, *rest = (hop(1000.0 * k) for k in range(3))
    if at_contact:  # down past the contact, round below it, back up across the way in
        ring = np.array([[35.0, 22.0], [22.0, 60.0], [-13.0, 52.0], [0.0, -25.0]])
        pts = np.vstack([first[:-1], first[-1] + ring, *(h[1:] for h in rest)])
    else:  # on over the apex, up and back over the top, down across the way in
        ring = np.array([[35.0, -22.0], [22.0, -60.0], [-13.0, -52.0], [0.0, 8.0]])
        pts = np.vstack([first[:20], first[19] + ring, first[21:], *(h[1:] for h in rest)])
    return pts, np.arange(len(pts)) / 60.0


@pytest.mark.parametrize("factor", [0.25, 1.0, 4.0])
def test_a_small_loop_drawn_in_a_few_samples_at_an_apex_is_a_roll(factor):
    """A loop shorter than two chord scales, drawn fast in four samples, turns like a cusp
    pointing up; the pen's own path loops round it: a roll, not one more hop (a humanoid's
    hand-timed roll+roll at 60 Hz read roll+bounce+bounce)."""
    pts, t = hops_with_a_small_loop(at_contact=False)
    a = analyse_stroke(pts * factor, t)
    assert len(a.cusps) == 2 and len(a.loops) == 1
    assert tuple(h.behaviour for h in split_hops(a)) == ("roll", "bounce", "bounce")
    assert a.loops[0].t1 < 21.5 / 60.0 < a.loops[0].t2


def test_a_small_loop_round_a_contact_stays_the_contact():
    """The same loop round a contact (its tip pointing down, onto the ground) is the pen
    fumbling the reversal: the contact stays, the hop is a bounce."""
    pts, t = hops_with_a_small_loop(at_contact=True)
    a = analyse_stroke(pts, t)
    assert len(a.cusps) == 2 and not a.loops
    assert tuple(h.behaviour for h in split_hops(a)) == ("bounce", "bounce", "bounce")


def test_the_humanoids_hand_timed_roll_and_roll_at_60_hz_reads_as_drawn():
    """The measured case: the first loop, drawn fast at 60 Hz, spans three samples."""
    import hand_timed

    stroke = hand_timed.sample(90, seed=9)[65]
    assert stroke.label == ("roll", "roll") and stroke.rate_hz == 60.0
    pts = np.asarray(stroke.sketch().strokes[0].points)
    a = analyse_stroke(pts, np.asarray(stroke.sketch().strokes[0].times))
    assert tuple(h.behaviour for h in split_hops(a)) == ("roll", "roll")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_six_hops_in_a_row_keep_every_contact(seed):
    """Two contacts a short hop apart are close on the canvas, not along the stroke: both
    stay (the benchmark's six-hop stroke lost one when close cusps were merged by their
    canvas distance alone)."""
    label = ("bounce", "roll", "bounce", "bounce", "roll", "bounce")
    s = make_stroke(np.random.default_rng(seed), label, rate_hz=240.0, jitter_px=1.0)
    for factor in (0.25, 1.0, 4.0):
        analysis = analyse_stroke(s.points * factor, s.times)
        assert len(analysis.cusps) == 5, factor
