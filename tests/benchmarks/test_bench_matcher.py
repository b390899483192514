"""Matcher throughput (issue target: 600 frames x a 10-bone body line in <= 2 ms, linear in
frames and in bones). Run: python -m pytest tests/benchmarks --benchmark-only"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES
from support import bend_polyline, skeleton_from_positions

from sketchanim.engine.body_line import plan_body_line
from sketchanim.engine.matcher import LineTargets, match_skeleton
from sketchanim.engine.skeleton import tree_path
from sketchanim.engine.view import framing_view
from sketchanim.formats.gltf import read_character_gltf


def line_targets(skeleton, start, end, n_frames):
    rest = skeleton.rest_positions()
    view = framing_view("front", rest, 1000, 1000)
    path, _ = tree_path(skeleton, skeleton.index(start), skeleton.index(end))
    line = plan_body_line(skeleton, path, view, rest)
    px = view.project(rest[[g[0] for g in line.groups]])
    frames = np.stack(
        [
            bend_polyline(
                px, curl=np.sin(t / 40), stretch=1 + 0.2 * np.cos(t / 30), samples=len(px)
            )
            for t in range(min(n_frames, 200))
        ]
    )
    points = frames[np.arange(n_frames) % len(frames)]
    return [LineTargets(line, view, points)], line


@pytest.fixture(scope="module")
def humanoid():
    return read_character_gltf(FIXTURES / "characters" / "humanoid.glb").skeleton


@pytest.mark.parametrize("n_frames", [60, 600, 6000])
def test_matcher_humanoid_frames(benchmark, humanoid, n_frames):
    """The humanoid's head-top-to-left-toe line: 10 segments (9 matched, 1 offset)."""
    targets, line = line_targets(
        humanoid, "mixamorig:HeadTop_End", "mixamorig:LeftToeBase", n_frames
    )
    bones = sum(not s.offset for s in line.segments)
    benchmark.extra_info.update(frames=n_frames, bones=bones)
    pose = benchmark(match_skeleton, humanoid, targets)
    assert np.all(np.isfinite(pose.rotations))


def chain_skeleton(n_bones):
    """A zig-zag chain of `n_bones` bones, 1.6 m long, with random rest rotations."""
    y = np.linspace(0.0, 1.6, n_bones + 1)
    x = 0.05 * (-1) ** np.arange(n_bones + 1)
    pos = np.stack([x, y, np.zeros_like(y)], axis=1)
    names = [f"j{i}" for i in range(n_bones + 1)]
    return skeleton_from_positions(names, list(range(-1, n_bones)), pos, seed=n_bones)


@pytest.mark.parametrize("n_bones", [5, 10, 20, 40])
def test_matcher_chain_bones(benchmark, n_bones):
    skeleton = chain_skeleton(n_bones)
    targets, _ = line_targets(skeleton, "j0", f"j{n_bones}", 600)
    benchmark.extra_info.update(frames=600, bones=n_bones)
    pose = benchmark(match_skeleton, skeleton, targets)
    assert np.all(np.isfinite(pose.rotations))
