"""Space-time curve costs (issue targets: classify of a 10,000-sample stroke <= 50 ms
in-process, analysis no worse than n log n; a 10 s space-time conversion at 60 fps on the
dragon <= 1.5x a key-line conversion of the same duration, measured in the same run).
Run: python -m pytest tests/benchmarks --benchmark-only"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import FIXTURES

from sketchanim.engine.analysis import analyse_stroke
from sketchanim.engine.classification import classify_stroke
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.engine.sketch import BodyLineRef, Sketch, Stroke
from sketchanim.engine.view import View
from sketchanim.formats.gltf import read_character_gltf

sys.path.insert(0, str(FIXTURES))
from synthetic_strokes import make_stroke  # noqa: E402

LABEL = ("bounce", "roll", "bounce", "bounce", "roll", "bounce")


def long_stroke(n_samples, seed=0):
    """A six-hop stroke (bounces and rolls) sampled to about `n_samples` samples."""
    rng = np.random.default_rng(seed)
    probe = make_stroke(np.random.default_rng(seed), LABEL, rate_hz=240.0, jitter_px=1.0)
    rate = 240.0 * n_samples / len(probe.times)
    s = make_stroke(rng, LABEL, rate_hz=rate, jitter_px=1.0)
    return Stroke(
        id="s",
        kind="auto",
        points=s.points,
        times=s.times,
        body_line=BodyLineRef(from_joint="a", to_joint="b"),
    )


@pytest.mark.parametrize("n_samples", [1_000, 10_000, 100_000])
def test_analysis_samples(benchmark, n_samples):
    stroke = long_stroke(n_samples)
    benchmark.extra_info["samples"] = len(stroke.times)
    analysis = benchmark(analyse_stroke, stroke.points, stroke.times)
    assert len(analysis.cusps) == 5


def test_classify_10k_samples(benchmark):
    stroke = long_stroke(10_000)
    benchmark.extra_info["samples"] = len(stroke.times)
    result = benchmark(classify_stroke, stroke, body_length_px=200.0)
    assert result.behaviours == LABEL


@pytest.fixture(scope="module")
def dragon():
    return read_character_gltf(FIXTURES / "characters" / "dragon.glb").skeleton


def side_view():
    return View("side", (12, 1, 0), (0, 1, 0), (0, 1, 0), "orthographic", 9.0, None, 1000, 1000)


def test_convert_space_time_10s_60fps_dragon(benchmark, dragon):
    """A winding path drawn over 10 s at 120 Hz, converted at 60 fps."""
    u = np.linspace(0, 1, 1201)
    t = u * 10.0
    pts = np.stack([900 - 800 * u, 500 + 150 * np.sin(4 * np.pi * u)], axis=1)
    stroke = Stroke(
        id="p",
        kind="space-time",
        points=pts,
        times=t,
        view="side",
        body_line=BodyLineRef(from_joint="HeadTip", to_joint="Tail7"),
    )
    sketch = Sketch(strokes=(stroke,), views={"side": side_view()})
    result = benchmark(convert_sketch, sketch, dragon, ConvertOptions(fps=60))
    assert result.clip.n_frames == 601
    assert result.lines[0].curve.summary == "path"


def test_convert_key_lines_10s_60fps_dragon(benchmark, dragon):
    """The same duration from key lines: 21 keys, one every half second."""
    view = side_view()
    rest = dragon.rest_positions()
    from sketchanim.engine.body_line import plan_body_line
    from sketchanim.engine.skeleton import tree_path

    path, _ = tree_path(dragon, dragon.index("HeadTip"), dragon.index("Tail7"))
    line = plan_body_line(dragon, path, view, rest)
    px = view.project(rest[[g[0] for g in line.groups]])
    keys = []
    for i in range(21):
        wobble = np.stack([np.zeros(len(px)), 30 * np.sin(np.linspace(0, np.pi, len(px)) + i)], 1)
        keys.append(
            Stroke(
                id=f"k{i}",
                kind="key",
                points=px + wobble,
                times=np.linspace(0, 0.2, len(px)),
                view="side",
                key_time=0.5 * i,
                body_line=BodyLineRef(from_joint="HeadTip", to_joint="Tail7"),
            )
        )
    sketch = Sketch(strokes=tuple(keys), views={"side": view})
    result = benchmark(convert_sketch, sketch, dragon, ConvertOptions(fps=60))
    assert result.clip.n_frames == 601


def test_convert_space_time_bounces_10s_60fps_dragon(benchmark, dragon):
    """A 10 s curve of five parabolic hops at 60 fps: the bounce machinery."""
    u = np.linspace(0, 1, 1201)
    t = u * 10.0
    hop = (u * 5) % 1.0
    pts = np.stack([900 - 800 * u, 700 - 4 * 80 * hop * (1 - hop)], axis=1)
    stroke = Stroke(
        id="b",
        kind="space-time",
        points=pts,
        times=t,
        view="side",
        body_line=BodyLineRef(from_joint="HeadTip", to_joint="Tail7"),
    )
    sketch = Sketch(strokes=(stroke,), views={"side": side_view()})
    result = benchmark(convert_sketch, sketch, dragon, ConvertOptions(fps=60))
    assert result.lines[0].curve.summary == "bounce" and len(result.lines[0].curve.hops) == 5
