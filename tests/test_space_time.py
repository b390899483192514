"""Space-time curves (§5.2.2): analysis, classification, and the path, bounce and roll
dynamic lines on the fixture characters and the shared rigs."""

from __future__ import annotations

import collections
import json
import sys

import numpy as np
import pytest
from conftest import FIXTURES, SHARED_GLTF, shared_or_skip
from support import curve_stroke, fit_box, joint_positions, timed, winding

from sketchanim.engine.analysis import analyse_stroke, split_hops
from sketchanim.engine.classification import classify_stroke
from sketchanim.engine.errors import InputError
from sketchanim.engine.hop_motion import _ballistic
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import build_dynamic_lines, convert_sketch, line_curve
from sketchanim.engine.polar import decompose_polar
from sketchanim.engine.sketch import BodyLineRef, Sketch, Stroke
from sketchanim.engine.space_time import space_time_curve
from sketchanim.engine.strokes import polyline_length
from sketchanim.engine.tolerances import MIN_CONTACT
from sketchanim.engine.view import View, framing_view
from sketchanim.formats.gltf import read_character_gltf

sys.path.insert(0, str(FIXTURES))
from synthetic_strokes import labelled_strokes, make_stroke  # noqa: E402

CHARACTERS = FIXTURES / "characters"


def distance_to_polyline(points, polyline):
    a, d = polyline[:-1][None], np.diff(polyline, axis=0)[None]
    rel = points[:, None] - a
    t = np.clip(np.sum(rel * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-300), 0, 1)
    return np.min(np.linalg.norm(points[:, None] - (a + t[..., None] * d), axis=-1), axis=1)


def winding_number(ring, point):
    """How many times the closed polyline ``ring (K, 2)`` winds around ``point``, counted
    positive the way canvas angles grow (clockwise on the y-down canvas)."""
    d = ring - np.asarray(point)
    angles = np.arctan2(d[:, 1], d[:, 0])
    steps = (np.diff(angles) + np.pi) % (2 * np.pi) - np.pi
    return int(round(steps.sum() / (2 * np.pi)))


# classification --------------------------------------------------------------------------


def test_classification_accuracy_on_labelled_strokes():
    """>= 98 % of 240 generated strokes (8 hop sequences; noise 0-3 px; 60-240 Hz; dropped,
    duplicated samples; dwell; hooks) get exactly their hop sequence."""
    strokes = labelled_strokes(240, seed=11)
    confusion = collections.Counter()
    for s in strokes:
        got = tuple(h.behaviour for h in split_hops(analyse_stroke(s.points, s.times)))
        confusion[("+".join(s.label), "+".join(got))] += 1
    correct = sum(n for (want, got), n in confusion.items() if want == got)
    print("\nconfusion (label -> found: count):")
    for (want, got), n in sorted(confusion.items()):
        print(f"  {want:28s} -> {got:28s} {n}")
    assert correct / len(strokes) >= 0.98, confusion


@pytest.mark.parametrize("seed", range(6))
def test_cusps_loops_and_dwell_are_where_they_were_drawn(seed):
    rng = np.random.default_rng(seed)
    s = make_stroke(rng, ("bounce", "roll", "bounce"), rate_hz=120.0, jitter_px=1.0)
    a = analyse_stroke(s.points, s.times)
    assert len(a.cusps) == 2 and len(a.loops) == 1
    for cusp, drawn in zip(a.cusps, s.cusps, strict=True):
        assert np.linalg.norm(cusp.point - drawn) < 15.0  # measured 11 px at most
        assert cusp.t_in <= cusp.time <= cusp.t_out and cusp.dwell >= 0.0
    loop = a.loops[0]
    assert a.cusps[0].u < loop.u1 < loop.u2 < a.cusps[1].u
    assert a.t_start < loop.t1 < loop.t2 < a.t_end
    # The crossing point is where the stroke passes at both u1 and u2. It is found on the
    # stroke smoothed at the pen's jitter scale, and the samples are 8-15 px apart (and more
    # where the pen dropped one), so the drawn polyline passes up to 2.1 px from it (measured
    # over 40 seeds, with and without jitter): within that smoothing scale, not one pixel.
    curve = space_time_curve(s.points, s.times, a)
    smoothing_px = a.smoothing_px
    for u in (loop.u1, loop.u2):
        assert np.linalg.norm(curve.at(u) - loop.point) < smoothing_px
    # The ring of samples between the two passes is the loop: the same area (within 0.5 %,
    # measured 0.33 %), the same turn (negative shoelace on the y-down canvas is
    # counter-clockwise) and the drawn loop's centre inside it.
    inside = (s.times > loop.t1) & (s.times < loop.t2)
    ring = np.vstack([loop.point, s.points[inside], loop.point])
    shoelace = 0.5 * np.sum(ring[:-1, 0] * ring[1:, 1] - ring[1:, 0] * ring[:-1, 1])
    assert abs(shoelace) == pytest.approx(loop.area_px2, rel=5e-3)
    assert loop.turn == (1 if shoelace < 0 else -1)
    assert winding_number(ring, s.loops[0]) == -loop.turn
    # No cusp falls inside the loop.
    assert not any(loop.u1 <= c.u <= loop.u2 for c in a.cusps)


def test_dwell_is_read_from_the_timestamps():
    """The pen rests 0.3 s on the contact: the dwell says so."""
    t = np.linspace(0, 1, 200)
    x = np.concatenate([np.linspace(0, 200, 100), np.linspace(200, 400, 100)])
    y = 600 - 300 * np.sin(np.pi * np.concatenate([np.linspace(0, 1, 100), np.linspace(0, 1, 100)]))
    times = np.concatenate([t[:100] * 0.5, 0.8 + t[100:] * 0.5 - 0.25])
    # Hold the contact: repeat the cusp sample over 0.3 s at 120 Hz.
    hold = np.arange(1, 37) / 120.0
    points = np.vstack(
        [
            np.stack([x[:100], y[:100]], 1),
            np.tile([x[99], y[99]], (36, 1)),
            np.stack([x[100:], y[100:]], 1),
        ]
    )
    times = np.concatenate(
        [times[:100], times[99] + hold, times[99] + 0.3 + (times[100:] - times[100]) + 0.01]
    )
    a = analyse_stroke(points, times)
    assert len(a.cusps) == 1
    assert a.cusps[0].dwell == pytest.approx(0.3, abs=0.05)


def test_a_hook_at_either_end_is_trimmed():
    """Small hooks (the generator's 4-12 px flicks) vanish in the smoothing; a longer one
    (30 px, turning back sharply) is found as a cusp near the end and cut off."""
    rng = np.random.default_rng(5)
    for _ in range(6):
        s = make_stroke(rng, ("path",), rate_hz=120.0, jitter_px=1.0, hooks=True)
        a = analyse_stroke(s.points, s.times)
        assert split_hops(a)[0].behaviour == "path" and not a.cusps
    pts, times = timed(winding(), lambda x: 900 + 0 * x)
    end = pts[-1]
    hook = end + np.linspace(0, 1, 12)[1:, None] * np.array([-24.0, -18.0])
    pts2 = np.vstack([pts, hook])
    times2 = np.concatenate([times, times[-1] + np.arange(1, 12) / 120.0])
    a = analyse_stroke(pts2, times2)
    assert a.trimmed_end and not a.trimmed_start and not a.cusps
    assert a.t_end == pytest.approx(times[-1], abs=0.03)
    assert split_hops(a)[0].behaviour == "path"


def test_behaviour_overrides_the_classification():
    rng = np.random.default_rng(2)
    s = make_stroke(rng, ("bounce", "roll", "bounce"), jitter_px=0.5)
    base = dict(points=s.points, times=s.times, first="a", last="b")
    assert classify_stroke(curve_stroke(**base)).behaviours == ("bounce", "roll", "bounce")
    assert classify_stroke(curve_stroke(**base, behaviour="path")).behaviours == ("path",)
    assert classify_stroke(curve_stroke(**base, behaviour="bounce")).behaviours == ("bounce",) * 3
    hops = make_stroke(rng, ("bounce", "bounce"), jitter_px=0.5)
    c = classify_stroke(curve_stroke(hops.points, hops.times, "a", "b", behaviour="roll"))
    assert c.behaviours == ("bounce", "bounce") and "closes no loop" in c.warnings[0]


def test_auto_tells_key_lines_from_curves():
    pts = np.stack([np.linspace(0, 300, 30), 500 + 20 * np.sin(np.linspace(0, 3, 30))], 1)
    times = np.linspace(0, 0.3, 30)
    short = curve_stroke(pts, times, "a", "b", kind="auto", key_time=0.0)
    assert classify_stroke(short, body_length_px=250.0).kind == "key"
    assert classify_stroke(short, body_length_px=100.0).kind == "space-time"
    assert classify_stroke(curve_stroke(pts, times, "a", "b", kind="auto")).kind == "space-time"
    assert classify_stroke(short).kind == "key"  # no character: key_time decides


def quickdraw_strokes(name, drawing):
    """The strokes of one Quick, Draw! drawing: canvas pixels and seconds (the file's times
    are milliseconds), repeated timestamps dropped."""
    drawings = json.loads((shared_or_skip() / "strokes" / "quickdraw" / name).read_text())
    strokes = []
    for xs, ys, ts in drawings[drawing]["drawing"]:
        pts, t = np.stack([xs, ys], 1).astype(float), np.asarray(ts, float) / 1000.0
        keep = np.concatenate([[True], np.diff(t) > 0])
        strokes.append((pts[keep], t[keep]))
    return strokes


def svc_strokes(name, seconds_per_unit):
    """The pen-down runs of an SVC tablet log (``x y time pen ...``), y flipped onto the
    y-down canvas (the tablet's y points up), repeated timestamps dropped."""
    rows = np.loadtxt(shared_or_skip() / "strokes" / "tablet" / name, skiprows=1)
    down = np.concatenate([[False], rows[:, 3] > 0, [False]])
    starts, ends = np.flatnonzero(~down[:-1] & down[1:]), np.flatnonzero(down[:-1] & ~down[1:])
    strokes = []
    for a, b in zip(starts, ends, strict=True):
        pts, t = rows[a:b, :2] * [1.0, -1.0], rows[a:b, 2] * seconds_per_unit
        keep = np.concatenate([[True], np.diff(t) > 0])
        strokes.append((pts[keep], t[keep]))
    return strokes


def hop_sequence(points, times):
    return tuple(h.behaviour for h in split_hops(analyse_stroke(points, times)))


def assert_stable(points, times, hops, seed, *, noise=True):
    """The classification does not depend on the clock's origin and speed or on where the
    stroke is on the canvas, and (``noise``) survives half a pixel of noise."""
    assert hop_sequence(points, 2.5 * times + 7.0) == hops
    assert hop_sequence(points + [123.25, -40.5], times) == hops
    rng = np.random.default_rng(seed)
    for _ in range(3 if noise else 0):
        assert hop_sequence(points + rng.uniform(-0.5, 0.5, points.shape), times) == hops


def sharpest_corners(points, count):
    """Sample indices of a polyline's ``count`` sharpest turns."""
    v = np.diff(points, axis=0)
    turn = np.abs(
        np.arctan2(v[:-1, 0] * v[1:, 1] - v[:-1, 1] * v[1:, 0], np.sum(v[:-1] * v[1:], 1))
    )
    return sorted(int(i) + 1 for i in np.argsort(-turn)[:count])


def test_a_quickdraw_airplane_outline_bounces_at_its_two_sharp_corners():
    """Airplane 0, stroke 0, is the outline of fuselage and wing in one stroke: the pen
    turns back sharply at the wing's tip (130 degrees between samples) and where the wing
    meets the fuselage (101 degrees); the nose and the tail are rounded (74 degrees at the
    most). Two cusps, exactly there, so three bounces; no loop."""
    points, times = quickdraw_strokes("small_raw_airplane.json", 0)[0]
    a = analyse_stroke(points, times)
    assert len(a.cusps) == 2 and not a.loops
    nearest = [int(np.argmin(np.linalg.norm(points - c.point, axis=1))) for c in a.cusps]
    corners = sharpest_corners(points, 2)
    assert np.abs(np.array(nearest) - corners).max() <= 1
    # Found on the stroke smoothed and looked at over δ (at least 8 px), a cusp sits inside
    # the drawn corner: 4.1 and 5.5 px from the corner samples here.
    delta_px = a.scale_px
    for cusp, corner in zip(a.cusps, corners, strict=True):
        assert np.linalg.norm(cusp.point - points[corner]) < delta_px
    hops = hop_sequence(points, times)
    assert hops == ("bounce",) * 3
    assert_stable(points, times, hops, seed=0)


def test_a_quickdraw_airplane_fuselage_closed_over_its_start_is_a_loop():
    """Airplane 5: the fuselage is an ellipse whose end runs on over its start (a loop, so a
    roll), and the two wings are smooth arches (paths)."""
    (body, body_t), *wings = quickdraw_strokes("small_raw_airplane.json", 5)
    a = analyse_stroke(body, body_t)
    assert not a.cusps and len(a.loops) == 1
    loop = a.loops[0]
    assert loop.u1 < 0.1 and loop.u2 > 0.9  # the whole outline is the loop
    assert np.linalg.norm(loop.point - body[0]) < 25.0  # it closes near where it began
    assert hop_sequence(body, body_t) == ("roll",)
    assert_stable(body, body_t, ("roll",), seed=1)
    assert len(wings) == 2
    for k, (points, times) in enumerate(wings):
        assert hop_sequence(points, times) == ("path",)
        assert_stable(points, times, ("path",), seed=2 + k)


def test_a_quickdraw_bee_draws_both_wings_in_one_stroke_with_a_contact_between():
    """Bee 4: stroke 1 goes up round one wing, back down to where the wings meet and round
    the other: one cusp at the junction, halfway through, two bounces. The body (an oval
    left open) and the four stripes are paths."""
    strokes = quickdraw_strokes("small_raw_bee.json", 4)
    wings, wings_t = strokes[1]
    a = analyse_stroke(wings, wings_t)
    assert len(a.cusps) == 1 and not a.loops
    junction = int(np.argmin(np.linalg.norm(wings - a.cusps[0].point, axis=1)))
    assert abs(junction - len(wings) // 2) <= 2
    assert 0.4 < a.cusps[0].u < 0.6
    assert hop_sequence(wings, wings_t) == ("bounce", "bounce")
    assert_stable(wings, wings_t, ("bounce", "bounce"), seed=4, noise=False)
    for k in (0, 2, 3, 4, 5):
        assert hop_sequence(*strokes[k]) == ("path",)
        assert_stable(*strokes[k], ("path",), seed=10 + k)


@pytest.mark.parametrize("seed", range(40))
def test_half_a_pixel_of_noise_keeps_a_hairpin_a_cusp(seed):
    """Half a pixel of noise makes the two passes of the bee's sharp hairpin cross round a
    sliver (46-71 px2, 33 of 200 noise seeds with the old pixel thresholds); a crossing round
    a reversal needs an area of its own scale (``HAIRPIN_LOOP_AREA`` of ``δ²``) to be a loop,
    so the cusp stays and the wings bounce."""
    wings, wings_t = quickdraw_strokes("small_raw_bee.json", 4)[1]
    noisy = wings + np.random.default_rng(seed).uniform(-0.5, 0.5, wings.shape)
    assert hop_sequence(noisy, wings_t) == ("bounce", "bounce")


def test_a_tablets_straight_strokes_are_paths():
    """signal.svc (times in seconds): five straight pen-down strokes, an X drawn twice, 4 to
    25 units long. Each ends with the pen resting, then flicking back 0.1-0.7 units as it
    lifts: looked at on the stroke's own scale that flick is a hook, and it is trimmed (the kept
    part is most of the stroke's drawn length)."""
    strokes = svc_strokes("signal.svc", 1.0)
    assert len(strokes) == 5
    for k, (points, times) in enumerate(strokes):
        a = analyse_stroke(points, times)
        assert not a.cusps and not a.loops and not a.trimmed_start and a.trimmed_end
        assert a.length_px > 0.9 * polyline_length(points)  # measured 0.94 at the least
        # Half a unit of noise on a 4-unit stroke is an eighth of it: noise is scaled to the
        # stroke, as half a pixel is to a 500 px one.
        assert_stable(points, times, ("path",), seed=20 + k, noise=False)
        size = float(np.hypot(*np.ptp(points, axis=0)))
        rng = np.random.default_rng(20 + k)
        for _ in range(3):
            noisy = points + rng.uniform(-1e-3, 1e-3, points.shape) * size
            assert hop_sequence(noisy, times) == ("path",)


def test_cursive_ls_on_a_tablet_are_five_loops_in_writing_order():
    """The first pen-down run of the jack SVC log (times in milliseconds) is "lllll" in
    cursive: five loops, each written counter-clockwise, left to right, and no cusp. One
    hop holding loops is a roll."""
    points, times = svc_strokes("jack_18-07-2014_M_0006_Doe_12-10-2020.svc", 1e-3)[0]
    a = analyse_stroke(points, times)
    assert not a.cusps and len(a.loops) == 5
    assert all(lp.turn == 1 for lp in a.loops)
    assert np.all(np.diff([lp.point[0] for lp in a.loops]) > 0)
    bounds = np.array([(lp.u1, lp.u2) for lp in a.loops]).ravel()
    assert np.all(np.diff(bounds) > 0)  # one after the other, none inside another
    curve = space_time_curve(points, times, a)
    for lp in a.loops:
        for u in (lp.u1, lp.u2):
            assert np.linalg.norm(curve.at(u) - lp.point) < a.smoothing_px
    assert hop_sequence(points, times) == ("roll",)
    assert_stable(points, times, ("roll",), seed=30)


def test_real_pen_recordings_analyse_within_their_bounds():
    """Every stroke of 20 Quick, Draw! bees (sparse, ms timestamps) analyses to events
    inside the stroke, and classifies the same whatever the clock or canvas offset."""
    count = 0
    for drawing in range(20):
        for pts, t in quickdraw_strokes("small_raw_bee.json", drawing):
            if len(t) < 2 or np.ptp(pts, axis=0).max() == 0:
                continue
            a = analyse_stroke(pts, t)
            assert t[0] <= a.t_start < a.t_end <= t[-1] and 0 < a.length_px
            assert all(0 <= c.u <= 1 and a.t_start <= c.time <= a.t_end for c in a.cusps)
            assert all(0 <= lp.u1 < lp.u2 <= 1 for lp in a.loops)
            hops = tuple(h.behaviour for h in split_hops(a))
            assert len(hops) == len(a.cusps) + 1
            assert (hops == ("path",)) == (not a.cusps and not a.loops)
            assert hop_sequence(pts, 2.5 * t + 7.0) == hops
            assert hop_sequence(pts + [123.25, -40.5], t) == hops
            count += 1
    assert count > 150


# path following --------------------------------------------------------------------------


def far_view(character, name="far", ortho=None):
    rest = character.skeleton.rest_positions()
    v = framing_view("front", rest, 1000, 1000)
    return View(
        name, v.eye, v.target, v.up, "orthographic", ortho or 4 * v.ortho_height, None, 1000, 1000
    )


PATH_CASES = [
    ("worm.glb", "Worm0", "Worm9"),
    ("dragon.glb", "HeadTip", "Tail7"),
    ("humanoid.glb", "Head", "LeftFoot"),
    ("lamp.glb", "Base", "HeadTip"),
]


@pytest.mark.parametrize("rig, a, b", PATH_CASES, ids=[c[0] for c in PATH_CASES])
def test_path_following_keeps_the_body_on_the_stroke(rig, a, b):
    character = read_character_gltf(CHARACTERS / rig)
    view = far_view(character)
    pts, times = timed(winding(), lambda x: 900 + 0 * x)
    stroke = curve_stroke(pts, times, a, b, view="far")
    result = convert_sketch(Sketch(strokes=(stroke,), views={"far": view}), character.skeleton)
    assert result.lines[0].curve.summary == "path"
    positions = joint_positions(character.skeleton, result.clip)
    line = result.lines[0].line
    body_px = line.projected_length
    joints = [g[0] for g in line.groups]
    dist = np.concatenate(
        [
            distance_to_polyline(view.project(positions[f][joints]), pts)
            for f in range(result.clip.n_frames)
        ]
    )
    assert dist.mean() < 0.02 * body_px, dist.mean() / body_px
    assert result.clip.duration == pytest.approx(times[-1], abs=1 / 30)


def test_drawing_faster_stretches_the_body():
    """Drawn at 600 px/s over the first half and 1200 px/s over the second: the body is
    twice as long where the pen went twice as fast."""
    character = read_character_gltf(CHARACTERS / "worm.glb")
    view = far_view(character, ortho=6 * 1.35)
    straight = np.stack([np.linspace(100, 900, 400), np.full(400, 500.0)], 1)
    pts, times = timed(straight, lambda x: np.where(x < 0.5, 600.0, 1200.0))
    stroke = curve_stroke(pts, times, "Worm0", "Worm9", view="far")
    sketch = Sketch(strokes=(stroke,), views={"far": view}, fps=120)
    result = convert_sketch(sketch, character.skeleton)
    positions = joint_positions(character.skeleton, result.clip)
    px = view.project(positions[:, [0, 9]])
    length = np.linalg.norm(px[:, 1] - px[:, 0], axis=1)
    head_x = np.maximum(px[:, 0, 0], px[:, 1, 0])
    tail_x = np.minimum(px[:, 0, 0], px[:, 1, 0])
    slow = length[head_x < 480]  # the whole body in the slow half
    fast = length[tail_x > 520]  # the whole body in the fast half
    assert len(slow) > 5 and len(fast) > 5
    assert np.median(fast) / np.median(slow) == pytest.approx(2.0, rel=0.05)


def test_a_curve_shorter_than_the_body_is_an_error():
    character = read_character_gltf(CHARACTERS / "worm.glb")
    pts = np.stack([np.linspace(480, 520, 20), np.full(20, 500.0)], 1)
    stroke = curve_stroke(pts, np.linspace(0, 0.5, 20), "Worm0", "Worm9")
    with pytest.raises(InputError, match="shorter than its body line"):
        convert_sketch(Sketch(strokes=(stroke,)), character.skeleton)


@pytest.mark.parametrize(
    "times, message",
    [(np.zeros(20), "times do not increase"), (np.linspace(1, 0, 20), "times decrease")],
)
def test_a_curve_without_increasing_times_is_an_error(times, message):
    character = read_character_gltf(CHARACTERS / "worm.glb")
    pts = np.stack([np.linspace(0, 900, 20), np.full(20, 500.0)], 1)
    with pytest.raises(InputError, match=message):
        convert_sketch(
            Sketch(strokes=(curve_stroke(pts, times, "Worm0", "Worm9"),)), character.skeleton
        )


# bounce ----------------------------------------------------------------------------------


def lamp_side():
    return View(
        "side", (4.0, 0.5, 0.08), (0.0, 0.5, 0.08), (0, 1, 0), "orthographic", 3.0, None, 1000, 1000
    )


def test_bounce_contacts_hold_the_lower_tip_on_the_cusp():
    character = read_character_gltf(CHARACTERS / "lamp.glb")
    view = lamp_side()
    s = make_stroke(np.random.default_rng(4), ("bounce", "bounce", "bounce"), jitter_px=0.8)
    pts = fit_box(s.points, (500, 600), 850)
    stroke = curve_stroke(pts, s.times, "Base", "HeadTip", view="side")
    sketch = Sketch(strokes=(stroke,), views={"side": view}, fps=120)
    result = convert_sketch(sketch, character.skeleton)
    classified = result.lines[0].curve
    assert classified.behaviours == ("bounce",) * 3
    positions = joint_positions(character.skeleton, result.clip)
    base = view.project(positions[:, character.skeleton.index("Base")])
    times = result.clip.times
    for cusp in classified.analysis.cusps:
        during = (times >= cusp.t_in) & (times <= cusp.t_out)
        assert during.sum() >= 3
        # The lower tip rests on the pen, which rests within the contact radius of the cusp.
        assert np.linalg.norm(base[during] - cusp.point, axis=1).max() < 20.0
    assert np.all(np.isfinite(positions))


def test_a_shallow_bounce_flies_through_the_arcs_apex():
    """One arc with behaviour bounce: take-off and landing are shallow, so the lower tip
    follows the ballistic trajectory through take-off, apex c(u_air) and landing."""
    character = read_character_gltf(CHARACTERS / "lamp.glb")
    view = lamp_side()
    u = np.linspace(0, 1, 300)
    arc = np.stack([100 + 800 * u, 700 - 4 * 120 * u * (1 - u)], 1)  # 120 px high, 800 wide
    pts, times = timed(arc, lambda x: 1000 + 0 * x)
    stroke = curve_stroke(pts, times, "Base", "HeadTip", view="side", behaviour="bounce")
    sketch = Sketch(strokes=(stroke,), views={"side": view}, fps=240)
    result = convert_sketch(sketch, character.skeleton)
    positions = joint_positions(character.skeleton, result.clip)
    base = view.project(positions[:, character.skeleton.index("Base")])
    t_air = 0.5 * times[-1]
    frame = int(np.argmin(np.abs(result.clip.times - t_air)))
    apex = np.array([np.interp(t_air, times, pts[:, 0]), np.interp(t_air, times, pts[:, 1])])
    assert np.linalg.norm(base[frame] - apex) < 3.0
    assert base[:, 1].min() == pytest.approx(pts[:, 1].min(), abs=3.0)  # the flight's top
    assert np.linalg.norm(base[0] - pts[0]) < 1e-6 and np.linalg.norm(base[-1] - pts[-1]) < 1e-6


def test_ballistic_trajectories_pass_their_points_and_never_go_back():
    t = np.linspace(0, 1, 101)
    p = _ballistic(
        t, 0.0, 0.5, 1.0, np.array([0.0, 0.0]), np.array([5.0, -40.0]), np.array([10.0, 0.0])
    )
    assert np.allclose(p[[0, 50, 100]], [[0, 0], [5, -40], [10, 0]])
    # An apex behind the take-off would make a parabola run back: the motion along stays uniform.
    q = _ballistic(
        t, 0.0, 0.5, 1.0, np.array([0.0, 0.0]), np.array([-30.0, -40.0]), np.array([10.0, 0.0])
    )
    assert np.all(np.diff(q[:, 0]) >= 0) and q[50, 1] == pytest.approx(-40.0)


# roll ------------------------------------------------------------------------------------


def roll_case(seed=7, label=("roll",), *, ortho_height=3.6, width=800):
    character = read_character_gltf(CHARACTERS / "worm.glb")
    wide = View(
        "wide", (0, 0.5, 5), (0, 0.5, 0), (0, 1, 0), "orthographic", ortho_height, None, 1000, 1000
    )
    s = make_stroke(np.random.default_rng(seed), label, rate_hz=144.0, jitter_px=0.8)
    pts = fit_box(s.points, (500, 550), width)
    stroke = curve_stroke(pts, s.times, "Worm0", "Worm9", view="wide")
    sketch = Sketch(strokes=(stroke,), views={"wide": wide}, fps=240)
    return character, wide, sketch


def turns(heading_rad):
    """Whole revolutions in an unwrapped heading's change, once the change of pose between
    its ends (less than half a turn either way) is taken off."""
    change = heading_rad[-1] - heading_rad[0]
    pose = (change + np.pi) % (2 * np.pi) - np.pi
    return int(round((change - pose) / (2 * np.pi)))


@pytest.mark.parametrize("seed", [7, 8, 9, 13, 15])
def test_a_roll_turns_once_around_and_its_centre_of_mass_only_goes_forward(seed):
    character, view, sketch = roll_case(seed)
    result = convert_sketch(sketch, character.skeleton)
    planned = result.lines[0]
    assert planned.curve.behaviours == ("roll",)
    loop = planned.curve.hops[0].loop
    times = result.clip.times
    dyn = build_dynamic_lines(result.lines, times, line_samples=129)[0]
    # The line's overall direction (its chord, tip to top; never shorter than 14 px here)
    # from take-off to landing: one revolution the way the loop was drawn (counter-clockwise
    # on the y-down canvas turns canvas angles negatively), plus the turn from the take-off
    # pose, rising along the stroke, to the landing pose, coming down: measured 22.5 to 65.1
    # degrees over 16 seeds.
    d = dyn.points[:, -1] - dyn.points[:, 0]
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    # 240 fps: a continuous turn (seed 13 draws its loop in 95 ms, and the body turns with it)
    assert np.abs(np.diff(heading)).max() < np.radians(30)
    assert turns(heading) == -loop.turn
    turned_deg = np.degrees(heading[-1] - heading[0]) * -loop.turn
    assert 360.0 + 15.0 < turned_deg < 360.0 + 75.0
    # Through the middle of the hop, where the loop's turn is played (spread over at least
    # hop_motion.ROLL_SPREAD + ROLL_SPREAD_PER_LOOP of it), the body turns most of a
    # revolution.
    t0, t1 = times[0], times[-1]
    inside = (times >= t0 + 0.2 * (t1 - t0)) & (times <= t1 - 0.2 * (t1 - t0))
    assert np.degrees(heading[inside][-1] - heading[inside][0]) * -loop.turn > 140.0
    # The centre of mass moves monotonically from take-off to landing.
    mid = 0.5 * (dyn.points[:, 1:] + dyn.points[:, :-1])
    w = np.linalg.norm(np.diff(dyn.points, axis=1), axis=-1)
    com = (mid * w[..., None]).sum(axis=1) / w.sum(axis=1)[:, None]
    travel = com[-1] - com[0]
    along = com @ (travel / np.linalg.norm(travel))
    assert np.all(np.diff(along) >= -1e-6)
    positions = joint_positions(character.skeleton, result.clip)
    assert np.all(np.isfinite(positions))


@pytest.mark.parametrize(
    "label, seed, ortho_height",
    [
        (("roll", "roll"), 0, 8.0),
        (("roll", "roll"), 1, 8.0),
        (("bounce", "roll", "bounce"), 2, 8.0),
        (("bounce", "roll", "roll", "bounce"), 3, 8.0),
        (("bounce", "roll", "roll", "bounce"), 4, 8.0),
        # the body's window longer than the loop (b over the loop's span 1.10 and 1.24)
        (("bounce", "roll", "bounce"), 8, 3.6),
        (("roll", "roll"), 4, 3.6),
    ],
)
def test_every_loop_of_a_stroke_turns_the_body_once(label, seed, ortho_height):
    """Per loop, from its hop's take-off key to its landing key, one revolution the way the
    loop was drawn. The heading here is the line's mean direction (the mean of its segment
    angles), which stays defined when the line curls round a loop; in this far view (the
    worm 112 px long) every one of 80 loops over 16 seeds turns once."""
    character, view, sketch = roll_case(seed, label, ortho_height=ortho_height, width=900)
    result = convert_sketch(sketch, character.skeleton)
    planned = result.lines[0]
    assert planned.curve.behaviours == label
    analysis = planned.curve.analysis
    curve = line_curve(planned)
    span = analysis.t_end - analysis.t_start
    take_offs = [0.0] + [float(analysis.u_of_time(c.t_out)) for c in analysis.cusps]
    landings = [float(analysis.u_of_time(c.t_in)) for c in analysis.cusps] + [1.0]
    take_offs[1:] = [
        max(u, d + MIN_CONTACT / span) for u, d in zip(take_offs[1:], landings[:-1], strict=True)
    ]
    rolls = 0
    for hop, u_up, u_down in zip(planned.curve.hops, take_offs, landings, strict=True):
        if hop.behaviour != "roll":
            continue
        rolls += 1
        times = np.linspace(float(curve.clip_time(u_up)), float(curve.clip_time(u_down)), 2000)
        (dyn,) = build_dynamic_lines(result.lines, times, line_samples=129)
        heading = np.unwrap(decompose_polar(dyn.points)[0].mean(axis=-1))
        assert np.abs(np.diff(heading)).max() < np.radians(5)
        assert turns(heading) == -hop.loop.turn
    assert rolls == label.count("roll")


def test_a_degenerate_loop_falls_back_to_a_bounce_never_nan():
    """A "loop" that is a line drawn over itself (zero area) is no loop: the stroke, with
    behaviour roll, bounces (with a warning) and gives a finite clip."""
    character = read_character_gltf(CHARACTERS / "worm.glb")
    view = far_view(character)
    x = np.concatenate(
        [np.linspace(100, 600, 100), np.linspace(600, 400, 40), np.linspace(400, 900, 100)]
    )
    y = 500 + 0.0 * x
    stroke = curve_stroke(
        np.stack([x, y], 1),
        np.linspace(0, 1.2, len(x)),
        "Worm0",
        "Worm9",
        view="far",
        behaviour="roll",
    )
    result = convert_sketch(Sketch(strokes=(stroke,), views={"far": view}), character.skeleton)
    assert all(h.behaviour == "bounce" for h in result.lines[0].curve.hops)
    assert any("closes no loop" in w for w in result.warnings)
    assert np.all(np.isfinite(result.clip.rotations)) and np.all(
        np.isfinite(result.clip.translations)
    )


# layers ----------------------------------------------------------------------------------


def test_key_lines_and_a_curve_on_different_lines_and_the_timeline():
    """The dragon flies a path (placed at start 0.5 s, played 2x slower) while its wing is
    keyed from the front; the clip covers both layers."""
    character = read_character_gltf(CHARACTERS / "dragon.glb")
    skeleton = character.skeleton
    side = View("side", (12, 1, 0), (0, 1, 0), (0, 1, 0), "orthographic", 9.0, None, 1000, 1000)
    pts, times = timed(winding()[::-1], lambda x: 900 + 0 * x)
    curve = curve_stroke(pts, times, "HeadTip", "Tail7", view="side", start=0.5, time_scale=2.0)
    front = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    wing_px = front.project(
        skeleton.rest_positions()[
            [
                skeleton.index(n)
                for n in ("Spine3", "LeftWing1", "LeftWing2", "LeftWing3", "LeftWingTip")
            ]
        ]
    )
    wing_keys = [
        Stroke(
            id=f"w{i}",
            kind="key",
            points=wing_px + [[0, 0], [0, d], [0, 2 * d], [0, 3 * d], [0, 4 * d]],
            times=np.linspace(0, 0.2, 5),
            key_time=t,
            body_line=BodyLineRef(from_joint="Spine3", to_joint="LeftWingTip"),
        )
        for i, (t, d) in enumerate([(0.0, -20.0), (1.0, 20.0), (1.5, -20.0)])
    ]
    sketch = Sketch(strokes=(curve, *wing_keys), views={"side": side}, fps=24)
    result = convert_sketch(sketch, skeleton)
    assert [p.curve is not None for p in result.lines] == [True, False]
    assert result.clip.duration == pytest.approx(0.5 + 2 * times[-1], abs=1e-6)
    positions = joint_positions(skeleton, result.clip)
    assert np.all(np.isfinite(positions))
    # Before it starts, the body holds the first window of the curve.
    first = result.clip.times < 0.5
    assert np.allclose(positions[first][:, 0], positions[0, 0])


@pytest.mark.parametrize("rig", SHARED_GLTF, ids=[p.name for p in SHARED_GLTF])
def test_every_behaviour_runs_on_the_shared_rigs(rig):
    from support import rest_line_pixels

    from sketchanim.engine.skeleton import maximal_chains

    character = read_character_gltf(rig)
    skeleton = character.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    chain = max(
        maximal_chains(skeleton),
        key=lambda c: (rest_line_pixels(skeleton, c, view)[0].projected_length, -c[0]),
    )
    line, _ = rest_line_pixels(skeleton, chain, view)
    a, b = skeleton.names[chain[0]], skeleton.names[chain[-1]]
    body = line.projected_length
    rng = np.random.default_rng(3)
    for label in (("path",), ("bounce", "bounce"), ("bounce", "roll", "bounce")):
        s = make_stroke(rng, label, jitter_px=0.5)
        width = {1: 6.0, 2: 4.0, 3: 6.0}[len(label)] * body
        far = View(
            "far",
            view.eye,
            view.target,
            view.up,
            "orthographic",
            view.ortho_height * width / 800,
            None,
            1000,
            1000,
        )
        far_line, _ = rest_line_pixels(skeleton, chain, far)
        pts = fit_box(s.points, (500, 500), 800)
        stroke = curve_stroke(pts, s.times, a, b, view="far")
        result = convert_sketch(
            Sketch(strokes=(stroke,), views={"far": far}), skeleton, ConvertOptions(fps=30)
        )
        assert result.lines[0].curve.behaviours == label
        positions = joint_positions(skeleton, result.clip)
        assert np.all(np.isfinite(positions))
        # The primary line's root sits on the dynamic line at every frame.
        dyn = build_dynamic_lines(result.lines, result.clip.times, line_samples=129)[0]
        root_px = far.project(positions[:, far_line.root])
        target = dyn.at(far_line.s)[:, far_line.root_group]
        assert np.abs(root_px - target).max() < 1e-6
