"""``sketchanim batch`` on Dask: a ``LocalCluster`` (``--dask``) gives the outputs and the
report the local workers give; a scheduler on the loopback (``--scheduler``) reruns the
job of a worker killed mid-job, and nothing partial is left. Skipped where Dask is not
installed (the ``dask`` extra, part of ``dev``); required under ``CI``."""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import types

import pytest
from batch_support import (
    SKETCHANIM,
    blocked_opening,
    feed_fifo,
    fifo_rows,
    gltf_errors,
    loopback_cluster,
    run_batch,
    wait_until_gone,
    write_manifest,
)
from click.testing import CliRunner
from conftest import FIXTURES

from sketchanim.cli import dask_worker
from sketchanim.cli.batch_runner import (
    WORKER_PRELOAD,
    _start_method_in_environment,
    _task_failure,
    configured_start_method,
    local_cluster_config,
    run_jobs,
    sketchanim_version,
)
from sketchanim.cli.dask_worker import WARM_UP, wait_until_warm
from sketchanim.cli.main import cli
from sketchanim.cli.termination import raise_terminated
from sketchanim.engine.batch import Job
from sketchanim.engine.errors import UsageError

try:
    import distributed  # noqa: F401
except ImportError:  # pragma: no cover - the dask extra is part of dev
    if os.environ.get("CI"):
        pytest.fail("Dask is not installed (pip install -e '.[dev]')", pytrace=False)
    pytest.skip("Dask is not installed (the dask extra)", allow_module_level=True)

CHARACTERS = FIXTURES / "characters"
STROKES = FIXTURES / "strokes"
HUMANOID = CHARACTERS / "humanoid.glb"
#: Fields of a report's job that depend on where and when it ran.
RUN_FIELDS = ("timings", "character_cached", "attempts")


def comparable(report):
    jobs = [{k: v for k, v in job.items() if k not in RUN_FIELDS} for job in report["jobs"]]
    summary = {k: v for k, v in report["summary"].items() if k not in ("seconds", "line")}
    return jobs, summary


def test_a_local_cluster_gives_the_outputs_and_report_of_local_workers(tmp_path, gltf_validator):
    rows = [
        (STROKES / "humanoid_keys.json", HUMANOID, "out/keys.glb"),
        (STROKES / "lamp_hops.json", CHARACTERS / "lamp.glb", "out/hops.usda"),
        (STROKES / "lamp_hops.json", HUMANOID, "out/wrong_rig.glb"),  # an input error
        (STROKES / "worm_roll.json", CHARACTERS / "worm.glb", "out/roll.glb"),
        (STROKES / "humanoid_pose.json", HUMANOID, "out/pose.bvh"),
    ]
    reports = {}
    for mode in ("local", "dask"):
        folder = tmp_path / mode
        folder.mkdir()
        jobs = write_manifest(folder / "jobs.csv", rows)
        report = folder / "report.json"
        if mode == "local":
            done = CliRunner().invoke(
                cli, ["batch", "--manifest", str(jobs), "-j", "2", "--report", str(report)]
            )
            status, stderr = done.exit_code, done.stderr
        else:
            done = run_batch("--manifest", jobs, "--dask", "-j", "2", "--report", report)
            status, stderr = done.returncode, done.stderr
        assert status == 3, stderr
        assert stderr.splitlines()[-1].startswith("4 converted, 1 failed (input), 0 skipped in ")
        # nothing but the failed job's line and the summary (python -m sketchanim.cli.main,
        # which a Dask worker re-runs as __mp_main__, warned twice when the fork server
        # had it imported)
        assert len(stderr.splitlines()) == 2, stderr
        assert stderr.startswith("sketchanim: error: "), stderr
        reports[mode] = json.loads(report.read_text())
    local, dask = (comparable(reports[m]) for m in ("local", "dask"))
    moved = [{k: v.replace("/local/", "/dask/") if k in ("output", "origin") else v
              for k, v in j.items()} for j in local[0]]  # fmt: skip
    assert moved == dask[0]
    assert local[1] == dask[1]
    assert all(j["attempts"] is None for j in reports["dask"]["jobs"])
    for _, _, output in rows[:2] + rows[3:]:
        assert (tmp_path / "dask" / output).read_bytes() == (
            tmp_path / "local" / output
        ).read_bytes()
    written = [tmp_path / "dask" / o for _, _, o in rows if "wrong" not in o]
    errors = gltf_errors(gltf_validator, written)
    assert errors == {tmp_path / "dask/out/keys.glb": {}, tmp_path / "dask/out/roll.glb": {}}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds the worker by /proc")
def test_a_scheduler_reruns_the_job_of_a_worker_killed_mid_job(tmp_path, gltf_validator):
    rows, fifo = fifo_rows(tmp_path)
    jobs = write_manifest(tmp_path / "jobs.csv", rows)
    with loopback_cluster(tmp_path) as (address, worker):
        batch = subprocess.Popen(
            [*SKETCHANIM, "batch", "--manifest", str(jobs), "--scheduler", address,
             "--report", "report.json"],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True,
        )  # fmt: skip
        try:
            reader = blocked_opening(worker.pid, timeout=120)
            os.kill(reader, signal.SIGKILL)
            wait_until_gone(reader)
            assert blocked_opening(worker.pid, timeout=120) != reader  # the nanny's new one
            feed_fifo(fifo, (STROKES / "inkscape_walk.svg").read_bytes())
            _, stderr = batch.communicate(timeout=180)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(batch.pid, signal.SIGKILL)
            batch.communicate()
    assert batch.returncode == 0, stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert [j["status"] for j in report["jobs"]] == ["ok"] * 3
    outputs = [tmp_path / o for _, _, o in rows]
    assert gltf_errors(gltf_validator, outputs) == {p: {} for p in outputs}
    same = tmp_path / "same" / "walk.svg"
    same.parent.mkdir()
    same.write_bytes((STROKES / "inkscape_walk.svg").read_bytes())
    reference = tmp_path / "same" / "walk.glb"
    done = CliRunner().invoke(
        cli, ["convert", str(same), "-c", str(HUMANOID), "-o", str(reference)]
    )
    assert done.exit_code == 0, done.output
    assert (tmp_path / "out" / "walk.glb").read_bytes() == reference.read_bytes()
    hidden = sorted(p.name for p in (tmp_path / "out").iterdir() if p.name.startswith("."))
    assert hidden == [".a.glb.sketchanim.json", ".b.glb.sketchanim.json"]  # no temporary file


def test_a_local_cluster_s_workers_import_the_conversion_code_as_they_start():
    import dask
    from distributed import Client, LocalCluster

    with (
        dask.config.set(local_cluster_config(None)),
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        warm = client.run(wait_until_warm)  # no task has run: only the preload imported
        extensions = set(cluster.scheduler.extensions)
        ticks = client.run(lambda: dask.config.get("distributed.admin.tick.interval"))
    assert list(warm.values()) == [WARM_UP]
    assert "stealing" not in extensions  # (and the workers have the cluster's settings:)
    assert list(ticks.values()) == ["500ms"]


def test_workers_started_with_the_preload_docs_batch_gives_are_warm(tmp_path):
    from distributed import Client

    preload = ("--preload", WORKER_PRELOAD)
    with (
        loopback_cluster(tmp_path, worker_options=preload) as (address, _),
        Client(address, timeout="60s") as client,
    ):
        client.wait_for_workers(1, timeout=60)
        warm = client.run(wait_until_warm)
    assert list(warm.values()) == [WARM_UP]


def test_a_local_cluster_keeps_the_user_s_worker_preloads():
    import dask

    for preloads, expected in [
        (None, [WORKER_PRELOAD]),
        ("mine", ["mine", WORKER_PRELOAD]),
        (["mine", "theirs"], ["mine", "theirs", WORKER_PRELOAD]),
        ([WORKER_PRELOAD, "mine"], [WORKER_PRELOAD, "mine"]),
    ]:
        with dask.config.set({"distributed.worker.preload": preloads}):
            config = local_cluster_config("forkserver")
        assert config["distributed.worker.preload"] == expected
        assert config["distributed.worker.multiprocessing-method"] == "forkserver"
    assert "distributed.worker.multiprocessing-method" not in local_cluster_config(None)


def test_a_warm_up_that_cannot_import_ends_and_leaves_it_to_the_job(monkeypatch):
    monkeypatch.setattr(dask_worker, "WARM_UP", ("sketchanim.no_such_module",))
    monkeypatch.setattr(dask_worker, "_warm_up", None)
    dask_worker.dask_setup(None)
    assert dask_worker._warm_up is not None
    assert dask_worker.wait_until_warm() == ()
    assert not dask_worker._warm_up.is_alive()


def closed_port() -> int:
    """A loopback port nothing listens on (bound, then let go)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_a_scheduler_that_cannot_be_reached_is_a_usage_error(tmp_path):
    address = f"tcp://127.0.0.1:{closed_port()}"
    jobs = write_manifest(tmp_path / "jobs.csv", [(STROKES / "humanoid_keys.json", HUMANOID,
                                                   "out/keys.glb")])  # fmt: skip
    done = run_batch(
        "--manifest", jobs, "--scheduler", address, "--report", tmp_path / "report.json",
        cwd=tmp_path, env={**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"},
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith(f"sketchanim: error: cannot reach the Dask scheduler {address}: ")
    assert len(done.stderr.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["jobs.csv"]  # no output, no report


WORKER_DEFECTS = {
    # a preload of the workers -> what the batch says of them
    "other_version": (
        "import sketchanim.cli.batch_runner as runner\n"
        "runner.sketchanim_version = lambda: '0.0.1+elsewhere'\n",
        "has sketchanim 0.0.1+elsewhere, this batch {mine}: every worker needs the batch's version",
    ),
    "no_sketchanim": (
        "import sys\nsys.modules['sketchanim.cli.batch_runner'] = None\n",
        "cannot run sketchanim's jobs: ModuleNotFoundError('import of "
        "sketchanim.cli.batch_runner halted; None in sys.modules') (it needs sketchanim "
        "{mine} installed)",
    ),
}


@pytest.mark.parametrize("defect", list(WORKER_DEFECTS))
def test_a_cluster_whose_workers_cannot_run_the_batch_is_refused_before_any_job(tmp_path, defect):
    preload, says = WORKER_DEFECTS[defect]
    (tmp_path / f"{defect}.py").write_text(preload)
    jobs = write_manifest(tmp_path / "jobs.csv", [(STROKES / "humanoid_keys.json", HUMANOID,
                                                   "out/keys.glb")])  # fmt: skip
    options = ("--preload", str(tmp_path / f"{defect}.py"))
    with (
        loopback_cluster(tmp_path, worker_options=options) as (address, _),
        distributed.Client(address, timeout="60s") as client,
    ):
        client.wait_for_workers(1, timeout=60)
        (worker,) = client.scheduler_info()["workers"]
        done = run_batch("--manifest", jobs, "--scheduler", address, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    mine = sketchanim_version()
    assert done.stderr == (
        f"sketchanim: error: the Dask worker {worker} of {address} {says.format(mine=mine)}\n"
    )
    assert not (tmp_path / "out").exists()


def test_a_worker_with_another_version_runs_none_of_its_task_s_jobs(tmp_path):
    jobs = [
        Job(strokes=str(STROKES / "humanoid_keys.json"), character=str(HUMANOID),
            output=str(tmp_path / name))
        for name in ("a.glb", "b.glb")
    ]  # fmt: skip
    results = run_jobs(jobs, version="0.0.1+elsewhere")
    message = f"the Dask worker running it has sketchanim {sketchanim_version()}, this batch "
    assert [(r.status, r.message) for r in results] == [
        ("internal-error", message + "0.0.1+elsewhere")
    ] * 2
    assert list(tmp_path.iterdir()) == []
    assert [r.status for r in run_jobs(jobs, version=sketchanim_version())] == ["ok"] * 2


def test_a_task_the_workers_died_running_or_could_not_run_says_which():
    from distributed.scheduler import KilledWorker

    last = types.SimpleNamespace(address="tcp://10.0.0.7:40123")
    assert _task_failure(KilledWorker("sketchanim-jobs-0-x", last, 3)) == (
        "the Dask workers running it died, 4 times (the last: tcp://10.0.0.7:40123; its log "
        "may say why)"
    )
    assert _task_failure(ModuleNotFoundError("No module named 'sketchanim'\n")) == (
        "a Dask worker could not run it: ModuleNotFoundError: No module named 'sketchanim'"
    )


START_METHOD_VARIABLE = "DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_METHOD"
#: A worker preload that notes, as the worker starts, what started it: the process it is a
#: child of, and whether it came with the batch's modules (a fork) or without (a spawn).
START_PROBE = """
import os, sys

def dask_setup(worker):  # (Dask runs a preload file's body twice, its setup once)
    parent = open(f"/proc/{os.getppid()}/cmdline", "rb").read().split(b"\\0")
    forkserver = any(b"multiprocessing.forkserver" in part for part in parent)
    inherited = "sketchanim.cli.batch_runner" in sys.modules
    with open(NOTES, "a") as notes:
        notes.write(f"{'fork server' if forkserver else 'batch'} {inherited}\\n")
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; forks")
@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
@pytest.mark.parametrize(
    ("named", "started_by"),
    [
        (None, "fork server True"),  # sketchanim's own choice
        ("forkserver", "fork server True"),
        ("spawn", "batch False"),  # a fresh interpreter, a child of the batch
        ("fork", "batch True"),  # a copy of the batch process
    ],
)
def test_a_local_cluster_starts_its_workers_as_the_user_s_dask_configuration_says(
    tmp_path, named, started_by
):
    notes = tmp_path / "started.txt"
    probe = tmp_path / "probe.py"
    probe.write_text(f"NOTES = {str(notes)!r}\n" + START_PROBE)
    rows = [(STROKES / "humanoid_keys.json", HUMANOID, "out/keys.glb"),
            (STROKES / "lamp_hops.json", CHARACTERS / "lamp.glb", "out/hops.glb")]  # fmt: skip
    jobs = write_manifest(tmp_path / "jobs.csv", rows)
    env = {k: v for k, v in os.environ.items() if k != START_METHOD_VARIABLE}
    env["DASK_DISTRIBUTED__WORKER__PRELOAD"] = repr([str(probe)])
    if named is not None:
        env[START_METHOD_VARIABLE] = named
    done = run_batch("--manifest", jobs, "--dask", "-j", "2", cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stderr.startswith("2 converted, 0 failed, 0 skipped in ")
    assert len(done.stderr.splitlines()) == 1, done.stderr
    assert notes.read_text().splitlines() == [started_by] * 2
    for strokes, character, output in rows:
        reference = tmp_path / "reference.glb"
        made = CliRunner().invoke(cli, ["convert", str(strokes), "-c", str(character),
                                        "-o", str(reference)])  # fmt: skip
        assert made.exit_code == 0, made.output
        assert (tmp_path / output).read_bytes() == reference.read_bytes()


def test_the_start_method_is_read_from_the_user_s_dask_configuration(monkeypatch):
    monkeypatch.delenv(START_METHOD_VARIABLE, raising=False)
    assert configured_start_method() is None
    assert _start_method_in_environment() is None
    monkeypatch.setenv(START_METHOD_VARIABLE, "spawn")
    assert configured_start_method() == "spawn"
    assert _start_method_in_environment() == "spawn"
    monkeypatch.delenv(START_METHOD_VARIABLE)
    monkeypatch.setenv(START_METHOD_VARIABLE.lower(), "fork")  # (Dask reads either case)
    assert _start_method_in_environment() == "fork"


def test_a_start_method_this_platform_lacks_is_a_usage_error(tmp_path, monkeypatch):
    monkeypatch.setenv(START_METHOD_VARIABLE, "vfork")
    with pytest.raises(UsageError) as error:
        configured_start_method()
    methods = ", ".join(sorted(multiprocessing.get_all_start_methods()))
    assert str(error.value) == (
        "Dask's configuration names 'vfork' as distributed.worker.multiprocessing-method: "
        f"it must be one of {methods}"
    )
    jobs = write_manifest(tmp_path / "jobs.csv", [(STROKES / "humanoid_keys.json", HUMANOID,
                                                   "out/keys.glb")])  # fmt: skip
    done = run_batch("--manifest", jobs, "--dask", cwd=tmp_path,
                     env={**os.environ, START_METHOD_VARIABLE: "vfork"})  # fmt: skip
    assert done.returncode == 2
    assert done.stderr == f"sketchanim: error: {error.value}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["jobs.csv"]


def test_a_worker_forked_from_the_batch_drops_its_sigterm_handler():
    before = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, raise_terminated)  # the batch's, as a fork has it
        dask_worker.drop_the_batch_s_handlers()
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL

        def theirs(signum, frame):  # a `dask worker`'s own handler
            pass

        signal.signal(signal.SIGTERM, theirs)
        dask_worker.drop_the_batch_s_handlers()
        assert signal.getsignal(signal.SIGTERM) is theirs
    finally:
        signal.signal(signal.SIGTERM, before)
