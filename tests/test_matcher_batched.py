"""The matcher is vectorised over frames: T frames solved at once equal each frame solved
alone, on key lines, a space-time path and a bounce, in orthographic and perspective views,
with and without stretch."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from conftest import FIXTURES
from support import (
    bend_polyline,
    curve_stroke,
    fit_box,
    key_stroke,
    rest_line_pixels,
    sketch_of,
    timed,
    winding,
)

from sketchanim.engine.matcher import LineTargets, match_skeleton
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import build_dynamic_lines, convert_sketch
from sketchanim.engine.skeleton import tree_path
from sketchanim.engine.sketch import Sketch
from sketchanim.engine.view import ORTHOGRAPHIC, View, framing_view
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import read_sketch_json

sys.path.insert(0, str(FIXTURES))
from synthetic_strokes import make_stroke  # noqa: E402

CHARACTERS = FIXTURES / "characters"


def skeleton_of(name):
    return read_character_gltf(CHARACTERS / f"{name}.glb").skeleton


def side_view(projection):
    """The lamp seen from its side, 3 m of it across the canvas at the target."""
    eye, target = (4.0, 0.5, 0.08), (0.0, 0.5, 0.08)
    if projection == ORTHOGRAPHIC:
        return View("side", eye, target, (0, 1, 0), projection, 3.0, None, 1000, 1000)
    return View(
        "side", eye, target, (0, 1, 0), projection, None, 2 * math.atan(1.5 / 4.0), 1000, 1000
    )


def far_view(projection):
    """The worm from 8 m away, 6 m across the canvas at the target."""
    if projection == ORTHOGRAPHIC:
        return View("far", (0, 0.5, 8), (0, 0.5, 0), (0, 1, 0), projection, 6.0, None, 1000, 1000)
    fov = 2 * math.atan(3.0 / 8.0)
    return View("far", (0.5, 1.0, 8), (0, 0.5, 0), (0, 1, 0), projection, None, fov, 1000, 1000)


def humanoid_keys(projection):
    """Two lines (body primary, arms secondary), three keys each, on the humanoid."""
    skeleton = skeleton_of("humanoid")
    rest = skeleton.rest_positions()
    front = framing_view("front", rest, 1000, 1000)
    view = front
    if projection != ORTHOGRAPHIC:
        eye = front.target + np.array([0.6, 0.4, 3.0])
        view = View("cam", eye, front.target, (0, 1, 0), projection, None, 0.7, 1000, 1000)
    strokes = []
    for start, end, bend in (("Head", "LeftFoot", 0.8), ("LeftHand", "RightHand", -0.6)):
        path, _ = tree_path(
            skeleton, skeleton.index(f"mixamorig:{start}"), skeleton.index(f"mixamorig:{end}")
        )
        _, px = rest_line_pixels(skeleton, path, view)
        for k, t in enumerate((0.0, 0.4, 1.0)):
            drawn = bend_polyline(px, curl=bend * (1 - k), wave=0.3 * k, stretch=1 + 0.2 * k)
            strokes.append(
                key_stroke(f"{start}{k}", drawn, t, start=start, end=end, view=view.name)
            )
    views = {} if view is front else {view.name: view}
    return skeleton, sketch_of(*strokes, views=views, fps=10)


def worm_perspective_file(_):
    """The perspective fixture's three keys on the worm."""
    return skeleton_of("worm"), read_sketch_json(FIXTURES / "strokes" / "worm_perspective.json")


def worm_close_up(_):
    """A close perspective view from above with strokes four times the worm's length: some
    target rays miss the reach of their bones (counted frames in the result)."""
    skeleton = skeleton_of("worm")
    rest = skeleton.rest_positions()
    centre = (rest.min(axis=0) + rest.max(axis=0)) / 2
    size = float(np.ptp(rest, axis=0).max())
    view = View(
        "cam", centre + np.array([0.1, 2.0, 0.5]) * size, centre, (0, 1, 0), "perspective",
        None, math.radians(38.0), 1000, 1000,
    )  # fmt: skip
    path, _ = tree_path(skeleton, skeleton.index("Worm0"), skeleton.index("Worm9"))
    _, px = rest_line_pixels(skeleton, path, view)
    keys = [
        key_stroke(
            f"k{i}",
            bend_polyline(px, curl=2.0 * (1 - 2 * i), stretch=4.0, tilt=float(i)),
            float(i),
            start="Worm0",
            end="Worm9",
            view="cam",
        )  # fmt: skip
        for i in range(2)
    ]
    return skeleton, sketch_of(*keys, views={"cam": view}, fps=10)


def worm_path(projection):
    pts, times = timed(winding(), lambda x: 900 + 0 * x)
    stroke = curve_stroke(pts, times, "Worm0", "Worm9", view="far")
    return skeleton_of("worm"), Sketch(strokes=(stroke,), views={"far": far_view(projection)})


def lamp_bounce(projection):
    s = make_stroke(np.random.default_rng(4), ("bounce", "bounce", "bounce"), jitter_px=0.8)
    stroke = curve_stroke(
        fit_box(s.points, (500, 600), 850), s.times, "Base", "HeadTip", view="side"
    )
    return skeleton_of("lamp"), Sketch(strokes=(stroke,), views={"side": side_view(projection)})


CASES = [
    ("keys", humanoid_keys, "orthographic", "key"),
    ("keys", humanoid_keys, "perspective", "key"),
    ("keys-file", worm_perspective_file, "perspective", "key"),
    ("keys-cone-miss", worm_close_up, "perspective", "key"),
    ("path", worm_path, "orthographic", "path"),
    ("path", worm_path, "perspective", "path"),
    ("bounce", lamp_bounce, "orthographic", "bounce"),
    ("bounce", lamp_bounce, "perspective", "bounce"),
]


@pytest.mark.parametrize("stretch", [True, False], ids=["stretch", "rigid"])
@pytest.mark.parametrize(
    "make, projection, kind",
    [c[1:] for c in CASES],
    ids=[f"{c[0]}-{c[2]}" for c in CASES],
)
def test_all_frames_at_once_equal_each_frame_alone(make, projection, kind, stretch):
    skeleton, sketch = make(projection)
    options = ConvertOptions(stretch="translate" if stretch else "off")
    result = convert_sketch(sketch, skeleton, options)
    assert {p.view.projection for p in result.lines} == {projection}
    assert {p.curve.summary if p.curve else "key" for p in result.lines} == {kind}
    times = result.clip.times
    dynamic = build_dynamic_lines(
        result.lines,
        times,
        line_samples=options.line_samples,
        stretch_limits=options.stretch_limits if stretch else None,
    )
    targets = [
        LineTargets(line=p.line, view=p.view, points=d.at(p.line.s))
        for p, d in zip(result.lines, dynamic, strict=True)
    ]
    n_frames = len(times)
    assert n_frames > 10
    batched = match_skeleton(skeleton, targets, stretch=stretch)
    singles = [
        match_skeleton(
            skeleton,
            [LineTargets(t.line, t.view, t.points[frame : frame + 1]) for t in targets],
            stretch=stretch,
        )
        for frame in range(n_frames)
    ]
    rotations = np.concatenate([p.rotations for p in singles])
    translations = np.concatenate([p.translations for p in singles])
    # Orthographic frames come out bit-identical here. In perspective the per-frame inputs
    # differ by an ulp or two (numpy's matrix products round a 1-row and a T-row operand
    # differently) and the closed-form cone solve amplifies that where a far camera's ray
    # meets a nearly flat cone (the path from 8 m: 3.3e-12 measured, 1e-11 allowed).
    tolerance = 1e-12 if projection == ORTHOGRAPHIC else 1e-11
    assert np.abs(batched.rotations - rotations).max() <= tolerance
    assert np.abs(batched.translations - translations).max() <= tolerance
    assert batched.inexact_frames == sum(p.inexact_frames for p in singles)
    for single in singles:
        assert single.stretched == batched.stretched
        assert single.claimed == batched.claimed
        assert single.idle_lines == batched.idle_lines
    # The batched solve is the one the pipeline ran.
    assert np.array_equal(batched.rotations, result.pose.rotations)
    assert np.array_equal(batched.translations, result.pose.translations)
