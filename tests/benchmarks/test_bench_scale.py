"""Huge strokes, whole process (issue 10 item 3: within the limits, time and memory grow
linearly with the input; a 5 MB SVG path converts in seconds, under 1 GiB): one path of
400,000 random lines (5.5 MB), one of 150,000 small cubics (5.4 MB), an InkML trace of
990,000 samples (33 MB), and a 200-byte path with one curve 10^6 px long (500,000
samples), each converted onto the lamp. The child's peak resident memory
is recorded in ``extra_info`` (``peak_rss_mib``).
Run: python -m pytest tests/benchmarks/test_bench_scale.py --benchmark-only"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES

SKETCHANIM = [sys.executable, "-m", "sketchanim.cli.main"]
SVG = '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000"><path d="{d}"/></svg>\n'
INKML = """<?xml version="1.0" encoding="UTF-8"?>
<inkml:ink xmlns:inkml="http://www.w3.org/2003/InkML">
  <inkml:traceFormat>
    <inkml:channel name="X" type="decimal"/>
    <inkml:channel name="Y" type="decimal"/>
    <inkml:channel name="T" type="integer" units="us"/>
    <inkml:channel name="F" type="integer" max="1023"/>
  </inkml:traceFormat>
  <inkml:trace>{trace}</inkml:trace>
</inkml:ink>
"""


def random_lines(path: Path, n: int = 400_000) -> Path:
    """One path of ``n`` random lines across a 1000 × 1000 viewBox (a scribble of cusps)."""
    p = np.random.default_rng(0).uniform(0.0, 1000.0, (n, 2))
    path.write_text(SVG.format(d="M " + " L ".join(f"{x:.1f} {y:.1f}" for x, y in p)))
    return path


def small_cubics(path: Path, n: int = 150_000) -> Path:
    """One path of ``n`` cubics a few pixels long, end to end (a pen's random walk)."""
    rng = np.random.default_rng(0)
    ends = np.clip(500.0 + np.cumsum(rng.normal(0.0, 3.0, (n, 2)), axis=0), 0.0, 1000.0)
    starts = np.vstack([[500.0, 500.0], ends[:-1]])
    c1 = starts + rng.normal(0.0, 2.0, (n, 2))
    c2 = ends + rng.normal(0.0, 2.0, (n, 2))
    d = " ".join(
        f"C {a:.1f} {b:.1f} {c:.1f} {e:.1f} {f:.1f} {g:.1f}"
        for (a, b), (c, e), (f, g) in zip(c1, c2, ends, strict=True)
    )
    path.write_text(SVG.format(d=f"M 500 500 {d}"))
    return path


def pen_trace(path: Path, n: int = 990_000) -> Path:
    """An InkML trace of ``n`` samples at 10 kHz: a pen wandering with some momentum."""
    rng = np.random.default_rng(0)
    pos = np.cumsum(np.cumsum(rng.normal(0.0, 0.05, (n, 2)), axis=0) * 0.05, axis=0)
    pos = (pos - pos.min(axis=0)) / np.ptp(pos, axis=0) * 900.0 + 50.0
    pos += rng.normal(0.0, 0.3, (n, 2))
    force = rng.integers(100, 1000, n)
    rows = zip(pos[:, 0], pos[:, 1], 100 * np.arange(n), force, strict=True)
    trace = ", ".join(f"{x:.5f} {y:.5f} {t} {f}" for x, y, t, f in rows)
    path.write_text(INKML.format(trace=trace))
    return path


def one_long_curve(path: Path) -> Path:
    """A few hundred bytes drawing 2 million px: the shared ``delfem2_shape0.svg`` with one
    curve's end moved to x = 10^6, as the fuzz found it (500,000 samples at the reader's
    2 px; its arc-length table is bounded, see strokes_svg_path.DENSE_TABLE_SAMPLES)."""
    d = "M230.74,347.73 C353.5,332.28,442.93,238,442.93,238 L318.54,151.8,180.33,242.45 "
    path.write_text(SVG.format(d=d + "S174.08,354.86,1000000,347.73 Z"))
    return path


MAKERS = {"random_lines.svg": random_lines, "small_cubics.svg": small_cubics}
MAKERS["pen_trace.inkml"] = pen_trace
MAKERS["one_long_curve.svg"] = one_long_curve


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("huge")
    return {name: make(folder / name) for name, make in MAKERS.items()}


def convert(args: list[str], peaks: list[int]) -> None:
    """Run a conversion; append the child's own peak resident memory (bytes) to ``peaks``."""
    child = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    assert child.returncode == 0, f"exit {child.returncode}"
    peaks.append(usage.ru_maxrss * 1024)


@pytest.mark.parametrize("name", sorted(MAKERS))
def test_process_convert_huge_stroke(benchmark, inputs, name, tmp_path):
    out = tmp_path / "out.usda"
    source = inputs[name]
    args = [*SKETCHANIM, "convert", str(source), "-c", str(FIXTURES / "characters" / "lamp.glb")]
    benchmark.extra_info["input_mib"] = round(source.stat().st_size / 2**20, 1)
    peaks: list[int] = []
    benchmark.pedantic(convert, args=([*args, "-o", str(out), "-q"], peaks), rounds=2)
    benchmark.extra_info["peak_rss_mib"] = round(max(peaks) / 2**20)
    assert out.stat().st_size > 0
