"""Whole-process costs (issue targets: a 5 s humanoid conversion at 30 fps <= 1.5x a bare
`python -c "import numpy, scipy.spatial.transform, pygltflib"` measured in the same run;
`sketchanim --help` under 0.3 s). Run: python -m pytest tests/benchmarks --benchmark-only"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import FIXTURES

SKETCHANIM = [sys.executable, "-m", "sketchanim.cli.main"]


def run(args):
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_process_bare_imports(benchmark):
    """The baseline: a Python process that imports what a conversion cannot do without."""
    benchmark.pedantic(
        run,
        args=([sys.executable, "-c", "import numpy, scipy.spatial.transform, pygltflib"],),
        rounds=10,
        warmup_rounds=1,
    )


def test_process_convert_humanoid_5s(benchmark, tmp_path):
    out = tmp_path / "out.glb"
    args = [
        *SKETCHANIM,
        "convert",
        str(FIXTURES / "strokes" / "humanoid_5s.json"),
        "-c",
        str(FIXTURES / "characters" / "humanoid.glb"),
        "-o",
        str(out),
        "-q",
    ]
    benchmark.pedantic(run, args=(args,), rounds=10, warmup_rounds=1)
    assert out.stat().st_size > 0


def test_process_help(benchmark):
    benchmark.pedantic(run, args=([*SKETCHANIM, "--help"],), rounds=10, warmup_rounds=1)


@pytest.fixture(scope="module")
def in_process_inputs():
    from sketchanim.formats.registry import read_character, read_sketch

    return (
        read_sketch(FIXTURES / "strokes" / "humanoid_5s.json"),
        read_character(FIXTURES / "characters" / "humanoid.glb"),
    )


def test_in_process_pipeline_humanoid_5s(benchmark, in_process_inputs):
    """The engine alone (no file IO): clean, plan, interpolate, match, clip."""
    from sketchanim.engine.pipeline import convert_sketch

    sketch, character = in_process_inputs
    result = benchmark(convert_sketch, sketch, character.skeleton)
    assert result.clip.n_frames == 151


def test_in_process_write_glb_humanoid_5s(benchmark, in_process_inputs):
    from sketchanim.engine.pipeline import convert_sketch
    from sketchanim.formats.gltf import encode_clip_gltf

    sketch, character = in_process_inputs
    clip = convert_sketch(sketch, character.skeleton).clip
    data = benchmark(encode_clip_gltf, character, clip, binary=True)
    assert data[:4] == b"glTF"


def test_in_process_read_character(benchmark):
    from sketchanim.formats.gltf import read_character_gltf

    benchmark(read_character_gltf, Path(FIXTURES / "characters" / "humanoid.glb"))
