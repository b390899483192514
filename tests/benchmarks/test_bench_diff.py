"""``sketchanim diff`` as a whole process (issue 8 target: two 600-frame, 65-joint files in
<= 0.5 s). Run: python -m pytest tests/benchmarks --benchmark-enable -k diff"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from test_bench_writers import character_and_clip  # noqa: F401 (a fixture)

from sketchanim.engine.clip import Clip
from sketchanim.formats.registry import write_clip

SKETCHANIM = [sys.executable, "-m", "sketchanim.cli.main"]


def run(args):
    return subprocess.run(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode


@pytest.mark.parametrize("suffix_b", ["glb", "bvh", "usdc"])
def test_process_diff_600_frames_65_joints(benchmark, character_and_clip, suffix_b, tmp_path):  # noqa: F811
    character, clip = character_and_clip
    # B: the same motion, one joint moved 1 mm from frame 300 on (a real difference to find).
    translations = np.array(clip.translations)
    translations[300:, 40, 0] += 1e-3
    moved = Clip(
        fps=clip.fps,
        times=clip.times,
        rotations=clip.rotations,
        translations=translations,
        scales=clip.scales,
        joint_names=clip.joint_names,
    )
    a, b = tmp_path / "a.glb", tmp_path / f"b.{suffix_b}"
    write_clip(a, character, clip, output="glb")
    write_clip(b, character, moved, output=suffix_b)
    status = benchmark.pedantic(
        run, args=([*SKETCHANIM, "diff", str(a), str(b)],), rounds=10, warmup_rounds=1
    )
    assert status == 1


def test_process_diff_floor(benchmark):
    """The floor under any diff: a process importing numpy, scipy's Rotation and click."""
    floor = [sys.executable, "-c", "import numpy, scipy.spatial.transform, click"]
    assert benchmark.pedantic(run, args=(floor,), rounds=10, warmup_rounds=1) == 0
