"""``sketchanim batch`` against one ``convert`` process per file (issue 11 targets, on this
2-core machine): on 200 small conversions of the fixtures, ``batch --jobs 1`` >= 5x faster
than 200 ``convert`` processes, ``--jobs 2`` >= 1.7x faster than ``--jobs 1``, a Dask
``LocalCluster`` of 2 workers within 1.3x of ``--jobs 2`` (``--dask``, which starts one for
the batch, and ``--scheduler`` of one already running); on 50 conversions over the real
rigs of ../shared/characters (5 s of key lines each), <= 50 ms per file on a cached
character. A round is a whole batch (three for each batch mode, the fastest kept); the
ratios and the per-file times are printed at the end and kept in the extra_info.

Run: python -m pytest tests/benchmarks/test_bench_batch.py --benchmark-only -s
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
from batch_support import SKETCHANIM, key_line_document, loopback_cluster, write_manifest
from conftest import FIXTURES, shared_or_skip

from sketchanim.cli.batch_runner import WORKER_PRELOAD

#: The fixture conversions cycled through for the 200 small jobs (strokes, character).
SMALL = [
    ("humanoid_keys.json", "humanoid.glb"),
    ("humanoid_pose.json", "humanoid.glb"),
    ("humanoid_5s.json", "humanoid.glb"),
    ("lamp_hops.json", "lamp.glb"),
    ("lamp_side_reversed.json", "lamp.glb"),
    ("worm_roll.json", "worm.glb"),
    ("worm_stretch.json", "worm.glb"),
    ("dragon_path.json", "dragon.glb"),
    ("dragon_side.json", "dragon.glb"),
    ("inkscape_walk.svg", "humanoid.glb"),
]
N_SMALL = 200
#: Real rigs for the 50 key-line conversions (10 files each).
RIGS = [
    "CesiumMan.glb",
    "Fox.glb",
    "RiggedFigure.glb",
    "RobotExpressive.glb",
    "cmu_walk_cgspeed.bvh",
]
N_REAL = 50
SECONDS: dict[tuple[str, str], float] = {}


@pytest.fixture(scope="module")
def small_rows():
    rows = []
    for k in range(N_SMALL):
        strokes, character = SMALL[k % len(SMALL)]
        rows.append(
            (
                FIXTURES / "strokes" / strokes,
                FIXTURES / "characters" / character,
                f"out/{k:03d}_{Path(strokes).stem}.glb",
            )
        )
    return rows


@pytest.fixture(scope="module")
def real_rows(tmp_path_factory):
    shared = shared_or_skip()
    folder = tmp_path_factory.mktemp("real_strokes")
    rows = []
    for rig in RIGS:
        document = key_line_document(shared / "characters" / rig)
        for k in range(N_REAL // len(RIGS)):
            strokes = folder / f"{Path(rig).stem}_{k:02d}.json"
            strokes.write_text(json.dumps(document))
            rows.append((strokes, shared / "characters" / rig, f"out/{strokes.stem}.glb"))
    return rows


def run_batch(folder: Path, rows, *options) -> dict:
    folder.mkdir(parents=True, exist_ok=True)
    manifest = write_manifest(folder / "jobs.csv", rows)
    report = folder / "report.json"
    subprocess.run(
        [*SKETCHANIM, "batch", "--manifest", str(manifest), "--report", str(report), "-q",
         *options],
        check=True, capture_output=True,
    )  # fmt: skip
    result = json.loads(report.read_text())
    assert result["summary"]["converted"] == len(rows), result["summary"]
    return result


def convert_processes(folder: Path, rows) -> None:
    for strokes, character, output in rows:
        (folder / output).parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(
            [*SKETCHANIM, "convert", str(strokes), "-c", str(character), "-o",
             str(folder / output), "-q"],
            check=True, capture_output=True,
        )  # fmt: skip


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


MODES = {
    "convert-processes": (),
    "batch-jobs-1": ("--jobs", "1"),
    "batch-jobs-2": ("--jobs", "2"),
    "batch-dask-2": ("--dask", "--jobs", "2"),
    "batch-dask-running-2": (),  # --scheduler of a cluster already running (module fixture)
}
DASK_MODES = ("batch-dask-2", "batch-dask-running-2")


@pytest.fixture(scope="module")
def running_cluster(tmp_path_factory):
    """A Dask scheduler and 2 single-threaded workers on the loopback, up before the first
    round (as a deployed cluster is): the address, started once for the module."""
    if not dask_available():
        pytest.skip("Dask is not installed (the dask extra)")
    from distributed import Client

    folder = tmp_path_factory.mktemp("cluster")
    preload = ("--preload", WORKER_PRELOAD)  # as docs/batch.md says to start them
    with loopback_cluster(folder, n_workers=2, worker_options=preload) as (address, _):
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address


def measure(benchmark, which, mode, rows, tmp_path, request):
    if mode in DASK_MODES and not dask_available():
        pytest.skip("Dask is not installed (the dask extra)")
    options = MODES[mode]
    if mode == "batch-dask-running-2":
        options = ("--scheduler", request.getfixturevalue("running_cluster"))
    counter = iter(range(100))

    def once():
        folder = tmp_path / f"round{next(counter)}"
        if mode == "convert-processes":
            return convert_processes(folder, rows)
        return run_batch(folder, rows, *options)

    # A whole batch a round; three of them (one for the 200 processes, ~2 minutes), and
    # the fastest kept: the machine is shared, and others' work only ever adds time.
    rounds = 1 if mode == "convert-processes" else 3
    report = benchmark.pedantic(once, rounds=rounds, iterations=1)
    SECONDS[which, mode] = benchmark.stats.stats.min
    benchmark.extra_info["seconds_per_file"] = round(benchmark.stats.stats.min / len(rows), 4)
    return report


@pytest.mark.benchmark(group="batch: 200 small conversions (fixtures)")
@pytest.mark.parametrize("mode", list(MODES))
def test_small_conversions(benchmark, mode, small_rows, tmp_path, request):
    measure(benchmark, "small", mode, small_rows, tmp_path, request)


@pytest.mark.benchmark(group="batch: 50 real-rig conversions (5 s of key lines)")
@pytest.mark.parametrize("mode", [m for m in MODES if m != "convert-processes"])
def test_real_rig_conversions(benchmark, mode, real_rows, tmp_path, request):
    report = measure(benchmark, "real", mode, real_rows, tmp_path, request)
    cached = [j["timings"]["total"] for j in report["jobs"] if j["character_cached"]]
    by_rig: dict[str, list[float]] = {}
    for job in report["jobs"]:
        if job["character_cached"]:
            by_rig.setdefault(Path(job["character"]).name, []).append(job["timings"]["total"])
    medians = {rig: round(statistics.median(t) * 1000, 1) for rig, t in by_rig.items()}
    benchmark.extra_info["cached_ms_median"] = round(statistics.median(cached) * 1000, 1)
    benchmark.extra_info["cached_ms_by_rig"] = medians
    print(f"\n{mode}: per file on a cached character, median ms: {medians}")


@pytest.mark.benchmark(group="batch: planning")
def test_reading_a_manifest_of_20000_rows(benchmark, tmp_path):
    """A shot list's worth of rows on a few characters: what ``batch`` does before its
    first job (each row's paths joined and checked, the outputs checked against each
    other and the inputs)."""
    from sketchanim.formats.manifest import read_manifest

    pairs = [(FIXTURES / "strokes" / s, FIXTURES / "characters" / c) for s, c in SMALL]
    rows = [(*pairs[k % len(pairs)], f"out/{k:05d}.glb") for k in range(20000)]
    manifest = write_manifest(tmp_path / "jobs.csv", rows)
    jobs = benchmark(read_manifest, manifest)
    assert len(jobs) == 20000


@pytest.fixture(scope="module", autouse=True)
def print_the_ratios():
    """After the module's benchmarks: the issue's ratios from their runs."""
    yield
    targets = [
        ("convert-processes", "batch-jobs-1", "convert processes / batch -j1", ">= 5"),
        ("batch-jobs-1", "batch-jobs-2", "batch -j1 / batch -j2", ">= 1.7"),
        ("batch-dask-2", "batch-jobs-2", "dask 2 / batch -j2", "<= 1.3"),
        ("batch-dask-running-2", "batch-jobs-2", "running dask 2 / batch -j2", "<= 1.3"),
    ]
    lines = []
    for which in ("small", "real"):
        for slow, fast, label, target in targets:
            a, b = SECONDS.get((which, slow)), SECONDS.get((which, fast))
            if a and b:
                lines.append(f"{which}: {label} = {a / b:.2f} (target {target})")
    if lines:
        print("\n" + "\n".join(lines))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "--benchmark-only", "-s"]))
