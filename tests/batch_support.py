"""Helpers of the batch tests and benchmarks: stroke files drawn over any rig, Quick, Draw!
data, and running ``sketchanim batch`` as a process."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import bend_polyline

from sketchanim.cli.inspect import describe_character

SKETCHANIM = [sys.executable, "-m", "sketchanim.cli.main"]
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def write_manifest(path: Path, rows, columns=("strokes", "character", "output")) -> Path:
    """A CSV manifest of ``rows`` (cells in the order of ``columns``)."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        writer.writerows(rows)
    return path


def fifo_rows(folder: Path) -> tuple[list[tuple], Path]:
    """Three jobs on the humanoid, the second reading its strokes from a FIFO made in
    ``folder`` (so that its worker waits until the test writes it), and that FIFO."""
    fifo = folder / "walk.svg"
    os.mkfifo(fifo)
    humanoid = FIXTURES / "characters" / "humanoid.glb"
    rows = [
        (FIXTURES / "strokes" / "humanoid_keys.json", humanoid, "out/a.glb"),
        (fifo, humanoid, "out/walk.glb"),
        (FIXTURES / "strokes" / "humanoid_pose.json", humanoid, "out/b.glb"),
    ]
    return rows, fifo


def gltf_errors(validator, paths) -> dict:
    """The Khronos validator's error codes of each glTF among ``paths`` (one run for all):
    ``{path: {}}`` for files without errors."""
    gltf = [Path(p) for p in paths if Path(p).suffix in (".glb", ".gltf")]
    reports = validator.reports(*gltf)
    return {
        p: {k: v for k, v in reports[str(p)]["codes"].items() if k.startswith("error:")}
        for p in gltf
    }


def key_line_document(character: Path, *, seconds: float = 5.0, n_keys: int = 6) -> dict:
    """A stroke file of ``n_keys`` key lines over ``seconds`` on the character's longest
    chain (on the canvas of its default view), each the rest line bent another way."""
    description = describe_character(Path(character))
    pixels = {joint["name"]: np.array(joint["pixel"]) for joint in description["joints"]}

    def length(chain):
        points = np.array([pixels[name] for name in chain["joints"]])
        return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())

    chain = max(description["chains"], key=length)
    rest = np.array([pixels[name] for name in chain["joints"]])
    strokes = []
    for k, key_time in enumerate(np.linspace(0.0, seconds, n_keys)):
        bent = bend_polyline(rest, curl=0.5 * np.sin(k), tilt=0.15 * np.cos(k), samples=40)
        drawn = k * 1.0 + np.linspace(0.0, 0.4, len(bent))
        strokes.append(
            {
                "id": f"k{k}",
                "kind": "key",
                "body_line": {"from": chain["from"], "to": chain["to"]},
                "key_time": round(float(key_time), 6),
                "points": [
                    [round(float(x), 2), round(float(y), 2), round(float(t), 4)]
                    for (x, y), t in zip(bent, drawn, strict=True)
                ],
            }
        )
    return {"format": "sketchanim.strokes", "version": 1, "fps": 30, "strokes": strokes}


def quickdraw_lines(n_drawings: int) -> str:
    """ndjson of ``n_drawings`` Quick, Draw! raw drawings: one pen stroke each, a gentle arc
    drawn in 0.3 s, bent a little more in each drawing."""
    lines = []
    for k in range(n_drawings):
        u = np.linspace(0.0, 1.0, 20)
        xs = 100 + 40 * np.sin(np.pi * u) * (1 + 0.3 * k)
        ys = 50 + 300 * u
        ts = 300 * u
        row = [[round(float(v), 1) for v in values] for values in (xs, ys, ts)]
        lines.append(json.dumps({"word": "line", "key_id": str(k), "drawing": [row]}))
    return "\n".join(lines) + "\n"


def run_batch(*args, cwd=None, env=None, timeout=300) -> subprocess.CompletedProcess:
    """``sketchanim batch ARGS`` as a process (text output)."""
    return subprocess.run(
        [*SKETCHANIM, "batch", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


# A job held mid-run: its stroke file is a FIFO, which a worker blocks opening until the test
# writes it. (Killing a worker blocked *reading* a FIFO can leave it half-exited on some
# kernels; blocked in open() it dies at once.)


def _session_processes(session: int) -> list[int]:
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == session:  # (state, ppid, pgrp, session, ...)
            found.append(int(pid))
    return found


def blocked_opening(session: int, timeout: float = 60.0) -> int:
    """The process of ``session`` (a batch started in its own session) blocked opening a
    FIFO: the worker running the job that reads it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid in _session_processes(session):
            try:  # any thread of it (a Dask worker runs its tasks in a thread)
                threads = os.listdir(f"/proc/{pid}/task")
                if any(_wchan(pid, thread) == "wait_for_partner" for thread in threads):
                    return pid
            except OSError:
                continue
        time.sleep(0.02)
    pytest.fail(f"no process of session {session} opened a FIFO in {timeout} s")


def _wchan(pid: int, thread: str) -> str:
    try:
        return Path(f"/proc/{pid}/task/{thread}/wchan").read_text()
    except OSError:
        return ""


def wait_until_gone(pid: int, timeout: float = 30.0) -> None:
    """Until ``pid`` has exited (reaped, or a zombie)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            return
        if state in ("Z", "X"):
            return
        time.sleep(0.02)
    pytest.fail(f"process {pid} did not exit in {timeout} s")


def feed_fifo(fifo: Path, data: bytes) -> None:
    """Write ``data`` to ``fifo`` for the process blocked opening it, then close it."""
    fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)  # a reader is waiting: no ENXIO
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
    finally:
        os.close(fd)


@contextlib.contextmanager
def loopback_cluster(folder, n_workers=1, worker_options=()):
    """A Dask scheduler on 127.0.0.1 and ``n_workers`` single-threaded workers (with their
    nannies, which restart them when they die; ``worker_options`` added to their command),
    each process in its own session, the workers started (not waited for); ends them
    afterwards. Yields the scheduler's address and the workers' process."""
    scheduler_file = folder / "scheduler.json"
    common = ["--no-dashboard"]
    processes = []

    def start(*args):
        process = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_" + args[0], *args[1:], *common],
            cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        processes.append(process)
        return process

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0",
              "--scheduler-file", str(scheduler_file))  # fmt: skip
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() or not scheduler_file.read_text().strip():
            if time.monotonic() > deadline:
                pytest.fail("the Dask scheduler did not start in 60 s")
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = start("worker", "--scheduler-file", str(scheduler_file), "--nthreads", "1",
                       "--nworkers", str(n_workers), "--host", "127.0.0.1",
                       *worker_options)  # fmt: skip
        yield address, worker
    finally:
        for process in processes:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
