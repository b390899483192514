"""Whole-process costs (issue targets: a 5 s humanoid conversion at 30 fps <= 1.5x a bare
`python -c "import numpy, scipy.spatial.transform, pygltflib"` measured in the same run, and
the same on a Mixamo-sized character (1.7 MB, 656 accessors); `sketchanim --help` under
0.3 s). Run: python -m pytest tests/benchmarks --benchmark-only"""

from __future__ import annotations

import json
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import FIXTURES
from gltf_eval import glb_chunks

SKETCHANIM = [sys.executable, "-m", "sketchanim.cli.main"]


def run(args):
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_process_bare_imports(benchmark):
    """The baseline: a Python process that imports what a conversion cannot do without."""
    benchmark.pedantic(
        run,
        args=(FLOOR,),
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


FLOOR = [sys.executable, "-c", "import numpy, scipy.spatial.transform, pygltflib"]


@pytest.fixture(scope="module")
def mixamo_sized(tmp_path_factory):
    """The humanoid fixture carrying four baked animations the way Mixamo and Blender export
    them (every joint's translation, rotation and scale, an input accessor per sampler, 250
    frames): 656 accessors and about 1.7 MB, the size of a real Mixamo download."""
    document, blob = glb_chunks((FIXTURES / "characters" / "humanoid.glb").read_bytes())
    blob = bytearray(blob)
    joints = document["skins"][0]["joints"]
    n_frames = 250
    accessors, views = document["accessors"], document["bufferViews"]

    def add(values, kind, **extra):
        blob.extend(b"\x00" * (-len(blob) % 4))
        raw = values.astype("<f4").tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw)})
        blob.extend(raw)
        accessors.append(
            {
                "bufferView": len(views) - 1,
                "componentType": 5126,
                "count": len(values),
                "type": kind,
                **extra,
            }
        )
        return len(accessors) - 1

    import numpy as np

    times = np.arange(n_frames) / 30.0
    document["animations"] = []
    for a in range(4):
        channels, samplers = [], []
        for node in joints:
            for path, width in (("translation", 3), ("rotation", 4), ("scale", 3)):
                values = np.zeros((n_frames, width))
                values[:, -1] = 1.0 if path != "translation" else 0.01 * a
                t = add(times, "SCALAR", min=[0.0], max=[float(times[-1])])
                v = add(values, f"VEC{width}")
                samplers.append({"input": t, "output": v})
                channels.append(
                    {"sampler": len(samplers) - 1, "target": {"node": node, "path": path}}
                )
        document["animations"].append(
            {"name": f"take{a}", "channels": channels, "samplers": samplers}
        )
    extra = 656 - len(accessors)
    for _ in range(extra):  # unreferenced accessors, as exporters leave them
        add(np.zeros((1, 3)), "VEC3")
    document["buffers"] = [{"byteLength": len(blob)}]
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    blob.extend(b"\x00" * (-len(blob) % 4))
    chunks = struct.pack("<I4s", len(text), b"JSON") + text
    chunks += struct.pack("<I4s", len(blob), b"BIN\x00") + bytes(blob)
    path = tmp_path_factory.mktemp("mixamo") / "mixamo_sized.glb"
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks)
    assert len(document["accessors"]) == 656 and 1.5e6 < path.stat().st_size < 2e6
    return path


def median_seconds(args, rounds=10):
    spent = []
    for _ in range(rounds):
        start = time.perf_counter()
        run(args)
        spent.append(time.perf_counter() - start)
    return statistics.median(spent)


def test_process_convert_on_a_mixamo_sized_character(benchmark, mixamo_sized, tmp_path):
    """Reading a real-size rig costs what is needed (issue 7 item 12): the conversion's
    median over the bare-imports floor measured in the same run is in ``extra_info``."""
    out = tmp_path / "out.glb"
    args = [
        *SKETCHANIM,
        "convert",
        str(FIXTURES / "strokes" / "humanoid_5s.json"),
        "-c",
        str(mixamo_sized),
        "-o",
        str(out),
        "-q",
    ]
    floor = median_seconds(FLOOR)
    benchmark.pedantic(run, args=(args,), rounds=10, warmup_rounds=1)
    floor_after = median_seconds(FLOOR)
    ratio = benchmark.stats.stats.median / ((floor + floor_after) / 2)
    benchmark.extra_info["floor_median_s"] = round((floor + floor_after) / 2, 4)
    benchmark.extra_info["ratio_to_floor"] = round(ratio, 3)
    print(f"\nmixamo-sized convert / floor = {ratio:.2f}")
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
    data, _ = benchmark(encode_clip_gltf, character, clip, binary=True)
    assert data[:4] == b"glTF"


def test_in_process_read_character(benchmark):
    from sketchanim.formats.gltf import read_character_gltf

    benchmark(read_character_gltf, Path(FIXTURES / "characters" / "humanoid.glb"))
