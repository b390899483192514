"""Running the jobs of ``sketchanim batch``: one job in a worker (:func:`run_job`, exactly
``convert``'s :func:`~.convert.run_convert` with the character kept between jobs), a pool
of local worker processes (:func:`run_local`) and a Dask cluster (:func:`run_dask`).

Workers import sketchanim once and convert many files; each keeps the last characters it
read (:data:`CHARACTER_CACHE_SIZE`), checked against the files' identities so an edited
rig is read again. A job never raises: whatever goes wrong is its :class:`JobResult`.
A worker that dies mid-job (killed, out of memory) is replaced and its job run again, up
to :data:`MAX_ATTEMPTS` times; outputs are written atomically, so a lost attempt leaves
only a temporary file, which :func:`sweep_temporaries` removes once no worker runs.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import itertools
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from sketchanim.engine.batch import (
    FAILED,
    INPUT_ERROR,
    INTERNAL_ERROR,
    OK,
    OUTPUT_ERROR,
    SKIPPED,
    Job,
    JobResult,
    job_key,
)
from sketchanim.engine.errors import InputError, OutputError, SketchanimError, UsageError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.formats.batch_files import (
    DigestCache,
    StatKey,
    is_up_to_date,
    regular_file_key,
    write_sidecar,
)
from sketchanim.formats.files import remove_temporaries_in, remove_temporaries_of

from .termination import Terminated, raise_terminated

if TYPE_CHECKING:
    from sketchanim.engine.character import Character

#: Characters a worker keeps (a manifest over a dozen rigs reads each once per worker).
CHARACTER_CACHE_SIZE = 16
#: Workers that may die running one job before it is reported as an internal error.
MAX_ATTEMPTS = 3
#: How far down the job list a free worker looks for a job on a character it has read.
LOOK_AHEAD = 64
#: The most jobs one Dask task runs (see :func:`dask_chunks`).
MAX_CHUNK = 32
#: What the workers of a ``--dask`` cluster are forked from has these imported already;
#: the conversion code is imported by each worker as it starts (:data:`WORKER_PRELOAD`).
DASK_PRELOAD = ("distributed", "sketchanim.cli.batch_runner", "sketchanim.cli.dask_worker")
#: The Dask worker preload of a ``--dask`` cluster's workers (its warm-up).
WORKER_PRELOAD = "sketchanim.cli.dask_worker"
#: The thread pools of native libraries a worker limits to its share of the cores: BLAS
#: and OpenMP (numpy, scipy) and usd-core's. A user's own setting is kept.
THREAD_LIMITS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "PXR_WORK_THREAD_LIMIT",
)
#: How long stopped workers get to remove their temporary files before they are killed.
STOP_TIMEOUT = 10.0

OnResult = Callable[[int, JobResult], None]
#: What a worker runs for each job: :func:`run_job`, or a stand-in the tests pass.
Task = Callable[[Job, bool], JobResult]


# one job, in a worker -----------------------------------------------------------------------


class CharacterCache:
    """The last characters read, by path, each valid while its file and the files it was
    read from keep their identity (device, inode, size, modification time). Thread-safe:
    a Dask worker may run tasks in several threads."""

    def __init__(self, size: int = CHARACTER_CACHE_SIZE):
        self.size = size
        self._entries: collections.OrderedDict[
            tuple[str, Limits], tuple[tuple[StatKey | None, ...], Character]
        ]
        self._entries = collections.OrderedDict()
        self._lock = threading.Lock()

    def load(self, path: Path, limits: Limits = DEFAULT_LIMITS) -> tuple[Character, bool]:
        """The character at ``path``, read within ``limits``, and whether it came from the
        cache (a character read within other limits is read again: it might not pass)."""
        name = os.path.realpath(path)
        with self._lock:
            entry = self._entries.get((name, limits))
            if entry is not None and entry[0] == _identities(name, entry[1]):
                self._entries.move_to_end((name, limits))
                return entry[1], True
        from sketchanim.formats.registry import read_character

        main = regular_file_key(name)
        character = read_character(path, limits=limits)
        identities = (main, *(regular_file_key(p) for p in character.source_files))
        if main is not None and None not in identities:
            with self._lock:
                self._entries[(name, limits)] = (identities, character)
                self._entries.move_to_end((name, limits))
                while len(self._entries) > self.size:
                    self._entries.popitem(last=False)
        return character, False


def _identities(path: str, character: Character) -> tuple[StatKey | None, ...]:
    return (regular_file_key(path), *(regular_file_key(p) for p in character.source_files))


_CHARACTERS = CharacterCache()
_DIGESTS = DigestCache()


@functools.cache
def sketchanim_version() -> str:
    """The installed sketchanim's version (what an up-to-date output was written by)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("sketchanim")
    except PackageNotFoundError:
        return "unknown"


def run_job(job: Job, skip_up_to_date: bool = False) -> JobResult:
    """Run one job as ``convert`` would, returning what became of it; never raises but for
    KeyboardInterrupt and :class:`Terminated` (the worker is being stopped).

    With ``skip_up_to_date``, a job whose output's sidecar matches (see
    :mod:`sketchanim.formats.batch_files`) is not run. After a successful job, the sidecar
    records its key and inputs (regular files only).
    """
    started = time.perf_counter()
    loaded: list[tuple[Character, bool]] = []

    def load_character(path: Path, limits: Limits) -> Character:
        loaded.append(_CHARACTERS.load(path, limits))
        return loaded[-1][0]

    def result(status: str, **fields: Any) -> JobResult:
        total = (("total", time.perf_counter() - started),)
        fields["timings"] = fields.get("timings", ()) + total
        cached = bool(loaded) and loaded[-1][1]
        return JobResult(status=status, character_cached=cached, **fields)

    try:
        key = job_key(_absolute(job), sketchanim_version())
        if skip_up_to_date and is_up_to_date(job.output, key, _DIGESTS):
            return result(SKIPPED)
        from .convert import run_convert  # (not before: a worker that only skips is quick)

        inputs = {os.path.abspath(p): _DIGESTS(p) for p in (job.strokes, job.character)}
        with contextlib.suppress(OSError):  # (the writer says why it cannot write there)
            os.makedirs(os.path.dirname(job.output) or ".", exist_ok=True)
        options = job.options
        summary = run_convert(
            Path(job.strokes),
            Path(job.character),
            Path(job.output),
            fps=options.fps,
            stretch=options.stretch,
            stretch_limits=options.stretch_limits,
            preserve_volume=options.preserve_volume,
            view=options.view,
            body_line=options.body_line,
            drawing=options.drawing,
            bvh_order=options.bvh_order,
            output_format=options.output_format,
            keep_animations=options.keep_animations,
            interpolation=options.interpolation,
            mapping=options.mapping,
            solver=options.solver,
            limits=job.limits,
            load_character=load_character,
        )
        if loaded:
            inputs.update((os.path.abspath(p), _DIGESTS(p)) for p in loaded[-1][0].source_files)
        if None not in inputs.values():
            found = {p: d for p, d in inputs.items() if d is not None}
            write_sidecar(job.output, key, found, summary.assets)
        return result(OK, warnings=summary.warnings, timings=summary.timings)
    except InputError as err:
        return result(INPUT_ERROR, message=_one_line(err))
    except OutputError as err:
        return result(OUTPUT_ERROR, message=_one_line(err))
    except click.UsageError as err:  # the output is one of the inputs
        return result(OUTPUT_ERROR, message=_one_line(err.message))
    except SketchanimError as err:  # an option the stroke file does not allow
        return result(INPUT_ERROR, message=_one_line(err))
    except Exception as err:
        message = _one_line(f"{type(err).__name__}: {err}")
        trace = traceback.format_exc() if os.environ.get("SKETCHANIM_DEBUG") else None
        return result(INTERNAL_ERROR, message=message, traceback=trace)


def run_jobs(
    jobs: Sequence[Job],
    skip_up_to_date: bool = False,
    fail_fast: bool = False,
    version: str | None = None,
) -> list[JobResult]:
    """:func:`run_job` on each of ``jobs`` in turn (a Dask task); with ``fail_fast``, none
    after the first that fails (its results end there). Given the ``version`` of
    sketchanim the batch runs, a worker that has another runs none: each is an internal
    error (it would not write what ``convert`` writes, nor a sidecar the batch takes as
    up to date)."""
    if version is not None and sketchanim_version() != version:
        message = (
            f"the Dask worker running it has sketchanim {sketchanim_version()}, "
            f"this batch {version}"
        )
        return [JobResult(INTERNAL_ERROR, message=message)] * len(jobs)
    from .dask_worker import wait_until_warm

    wait_until_warm()
    results = []
    for job in jobs:
        results.append(run_job(job, skip_up_to_date))
        if fail_fast and results[-1].status in FAILED:
            break
    return results


def dask_chunks(jobs: Sequence[Job], n_workers: int) -> list[list[int]]:
    """The jobs' indices cut into Dask tasks by guided self-scheduling: each task takes
    1 / (2 ``n_workers``) of the jobs still left (at most :data:`MAX_CHUNK`, at least
    one). The first tasks are long (a task's round trip through the scheduler costs about
    2 ms, as much as a small conversion) and the last are single jobs (no worker waits on
    another's long last task). Jobs are taken by character (each character's jobs in list
    order, the characters in the order they first appear): a worker so reads few."""
    by_character: dict[str, list[int]] = {}
    for index, job in enumerate(jobs):
        by_character.setdefault(job.character, []).append(index)
    ordered = [index for indices in by_character.values() for index in indices]
    chunks, start = [], 0
    while start < len(ordered):
        size = max(1, min(MAX_CHUNK, -(-(len(ordered) - start) // (2 * n_workers))))
        chunks.append(ordered[start : start + size])
        start += size
    return chunks


def limit_native_threads(threads: int) -> None:
    """Have the native libraries this process loads from now on use ``threads`` threads
    (:data:`THREAD_LIMITS`, those not set already): two workers on two cores each running
    a BLAS pool of two threads took 6% longer over the batch benchmark's fixtures, as
    sketchanim's arrays are too small for a pool to gain anything. As joblib and Dask
    limit the workers they start. To be called before numpy is imported (later, it does
    nothing).

    usd-core announces each of its settings the environment overrides with a banner on
    stderr, once per process: for the limit set here (not the user's) the announcement is
    turned off too (``TF_ENV_SETTING_ALERTS_ENABLED=0``), as it is nothing the user did."""
    for name in THREAD_LIMITS:
        if name not in os.environ:
            os.environ[name] = str(threads)
            if name == "PXR_WORK_THREAD_LIMIT":
                os.environ.setdefault("TF_ENV_SETTING_ALERTS_ENABLED", "0")


def _absolute(job: Job) -> Job:
    """``job`` with absolute paths: what its key is made of wherever it runs, and what a
    remote worker is given."""
    return dataclasses.replace(
        job,
        strokes=os.path.abspath(job.strokes),
        character=os.path.abspath(job.character),
        output=os.path.abspath(job.output),
    )


def _one_line(error: object) -> str:
    return " ".join(str(error).split())


# local worker processes ---------------------------------------------------------------------


def _worker_main(
    conn: multiprocessing.connection.Connection, skip_up_to_date: bool, task: Task, threads: int
) -> None:
    """A worker process: run the jobs the parent sends until it sends None or goes away,
    its native libraries on ``threads`` threads (:func:`limit_native_threads`).

    Ctrl-C reaches every process of the terminal's group; the parent decides, and stops
    the workers with SIGTERM, which (as in ``convert``) unwinds the job under way so that
    its temporary file is removed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, raise_terminated)
    limit_native_threads(threads)
    try:
        _terminate_with_parent()
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                return
            if message is None:
                _exit_now()
            index, job = message
            try:
                result = task(job, skip_up_to_date)
            except Exception as err:  # run_job never raises; a stand-in might
                result = JobResult(
                    INTERNAL_ERROR, message=_one_line(f"{type(err).__name__}: {err}")
                )
            conn.send((index, result))
    except (Terminated, KeyboardInterrupt):
        sys.exit(128 + signal.SIGTERM)


def _exit_now() -> None:
    """End a worker that has finished its jobs, skipping the interpreter's teardown (the
    modules of numpy, scipy and usd-core freed one by one: 0.1 s, paid after the last job
    whatever the number of jobs). Nothing is left to tidy: its jobs' files are written and
    closed, and its results sent."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(0)


def _terminate_with_parent() -> None:
    """On Linux, have the kernel send this worker SIGTERM when the batch process dies,
    however it dies (a SIGKILL included): a worker waiting on a slow input would otherwise
    outlive it."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    parent = os.getppid()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # it died before the request was made
        raise Terminated


class _Worker:
    """A worker process, its end of the pipe and the job it is running."""

    def __init__(self, context: Any, skip_up_to_date: bool, task: Task, threads: int):
        parent, child = context.Pipe()
        self.process = context.Process(
            target=_worker_main, args=(child, skip_up_to_date, task, threads), daemon=True
        )
        self.process.start()
        child.close()
        self.conn = parent
        self.job: int | None = None
        #: The characters of the jobs it was sent (those its cache holds, or will).
        self.characters: set[str] = set()

    def send(self, index: int, job: Job) -> None:
        self.job = index
        self.characters.add(job.character)
        with contextlib.suppress(OSError):  # a dead worker: its sentinel says so next
            self.conn.send((index, job))


def default_jobs() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def worker_start_method() -> str:
    """How :func:`run_local` starts its workers: ``fork`` where that is safe (Linux, this
    process running one thread, as ``batch``'s is: it has imported neither numpy nor
    usd-core), else ``spawn``, a fresh interpreter.

    A forked worker starts at once with what this process has imported; a spawned one
    pays an interpreter's start and those imports again, and a resource-tracker process
    besides (0.1 s and more, before the first job, on each worker). A process that runs
    threads is never forked: one of them could hold a lock the child then waits on
    forever."""
    if sys.platform.startswith("linux") and _thread_count() == 1:
        return "fork"
    return "spawn"


def _thread_count() -> int:
    """The threads of this process, native ones included (a library's pool does not show
    in :mod:`threading`); 0 when it cannot be told."""
    if threading.active_count() != 1:
        return threading.active_count()
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Threads:"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def run_local(
    jobs: Sequence[Job],
    *,
    n_workers: int,
    skip_up_to_date: bool = False,
    on_result: OnResult = lambda index, result: None,
    fail_fast: bool = False,
    task: Task = run_job,
) -> dict[int, JobResult]:
    """Run ``jobs`` in ``n_workers`` worker processes; the results by job index.

    Jobs are handed out one at a time, in list order but for :func:`_next_job`'s look
    ahead (two workers do not both read a character one of them holds); ``on_result`` is
    called in this
    process as each finishes. ``fail_fast`` stops handing out jobs after the first failure
    (the jobs under way finish). A worker that dies is replaced and its job run again (see
    :data:`MAX_ATTEMPTS`). On KeyboardInterrupt or :class:`Terminated` the workers are
    stopped (their temporary files removed) before the exception goes on.
    """
    context = multiprocessing.get_context(worker_start_method())
    threads = max(1, default_jobs() // n_workers)
    pending = collections.deque(range(len(jobs)))
    attempts = [0] * len(jobs)
    results: dict[int, JobResult] = {}
    workers = [
        _Worker(context, skip_up_to_date, task, threads) for _ in range(min(n_workers, len(jobs)))
    ]
    stopping = False

    def finish(index: int, result: JobResult) -> None:
        nonlocal stopping
        results[index] = dataclasses.replace(result, attempts=attempts[index])
        on_result(index, results[index])
        stopping = stopping or (fail_fast and result.status in FAILED)

    try:
        while True:
            for slot, worker in enumerate(workers):
                if worker.job is None and pending and not stopping:
                    if not worker.process.is_alive():
                        workers[slot] = worker = _Worker(context, skip_up_to_date, task, threads)
                    index = _next_job(pending, jobs, worker, workers)
                    attempts[index] += 1
                    worker.send(index, jobs[index])
            busy = [w for w in workers if w.job is not None]
            if not busy:
                break
            ready = multiprocessing.connection.wait(
                [w.conn for w in busy] + [w.process.sentinel for w in busy]
            )
            for slot, worker in enumerate(workers):
                if worker.job is None:
                    continue
                if worker.conn in ready or worker.process.sentinel in ready:
                    message = _receive(worker)
                    if message is not None:
                        worker.job = None
                        finish(*message)
                    elif not worker.process.is_alive():
                        index, worker.job = worker.job, None
                        _sweep_job(jobs[index])
                        if attempts[index] < MAX_ATTEMPTS:
                            pending.appendleft(index)
                        else:
                            finish(index, _lost(attempts[index], worker.process.exitcode))
                        worker.conn.close()
                        if pending and not stopping:
                            workers[slot] = _Worker(context, skip_up_to_date, task, threads)
    except BaseException:
        _stop(workers, terminate=True)
        sweep_temporaries(jobs)
        raise
    _stop(workers, terminate=False)
    return results


def _next_job(
    pending: collections.deque[int], jobs: Sequence[Job], worker: _Worker, workers: list[_Worker]
) -> int:
    """The job ``worker`` runs next, taken out of ``pending``: the first of the next
    :data:`LOOK_AHEAD` jobs on a character it has read, else the first on a character no
    other worker has read, else the first. A worker so reads each character once where
    another would read it again (a real rig's read costs as much as several conversions);
    with one worker the order is the list's (``--fail-fast`` stops where the list fails)."""
    if len(workers) > 1:
        others = set().union(*(w.characters for w in workers if w is not worker))
        window = list(itertools.islice(pending, LOOK_AHEAD))
        for wanted in (
            lambda c: c in worker.characters,
            lambda c: c not in others,
        ):
            for index in window:
                if wanted(jobs[index].character):
                    pending.remove(index)
                    return index
    return pending.popleft()


def _receive(worker: _Worker) -> tuple[int, JobResult] | None:
    """The worker's result, or None when it has none to give (it died)."""
    try:
        if worker.conn.poll():
            index, result = worker.conn.recv()
            return int(index), result
    except (EOFError, OSError):
        pass
    return None


def _lost(attempts: int, exitcode: int | None) -> JobResult:
    how = (
        f"killed by signal {-exitcode}"
        if exitcode is not None and exitcode < 0
        else (f"exit status {exitcode}")
    )
    return JobResult(
        status=INTERNAL_ERROR,
        message=f"the worker process running it died ({how}), {attempts} times",
        attempts=attempts,
    )


def _stop(workers: Sequence[_Worker], *, terminate: bool) -> None:
    """Stop the workers: a None to each idle one; SIGTERM to those under way when
    ``terminate``; then wait, and kill any still there after :data:`STOP_TIMEOUT`."""
    for worker in workers:
        if not worker.process.is_alive():
            continue
        if terminate and worker.job is not None:
            worker.process.terminate()
        else:
            with contextlib.suppress(OSError):
                worker.conn.send(None)
    deadline = time.monotonic() + STOP_TIMEOUT
    for worker in workers:
        worker.process.join(max(0.0, deadline - time.monotonic()))
        if worker.process.is_alive():
            worker.process.kill()
            worker.process.join()
        worker.conn.close()


def _sweep_job(job: Job) -> None:
    sweep_temporaries([job])


def sweep_temporaries(jobs: Sequence[Job]) -> None:
    """Remove the temporary files that workers killed outright left beside the jobs'
    outputs and in their texture folders (only once none of these workers runs)."""
    from sketchanim.formats.usd_material import textures_folder

    remove_temporaries_of(job.output for job in jobs)
    for job in jobs:
        output = Path(job.output)
        remove_temporaries_in(output.parent / textures_folder(output))


# Dask -----------------------------------------------------------------------------------------


def run_dask(
    jobs: Sequence[Job],
    *,
    scheduler: str | None,
    n_workers: int,
    skip_up_to_date: bool = False,
    on_result: OnResult = lambda index, result: None,
    fail_fast: bool = False,
) -> dict[int, JobResult]:
    """Run ``jobs`` as tasks on a Dask cluster: the scheduler at ``scheduler``
    (``tcp://host:port``), or a ``LocalCluster`` of ``n_workers`` single-threaded worker
    processes started for the batch and closed after it.

    Each task is :func:`run_jobs` on a chunk of jobs (:func:`dask_chunks`: a task's round
    trip through the scheduler costs about 2 ms, as much as a small conversion); a worker
    lost mid-task has its task rerun by the scheduler (``distributed.scheduler.allowed-
    failures``; the jobs are idempotent). With a remote scheduler the jobs' paths are made
    absolute: the workers must see the files where this machine does.
    """
    import importlib.util

    missing = UsageError("--dask and --scheduler need Dask: pip install 'sketchanim[dask]'")
    if importlib.util.find_spec("distributed") is None:
        raise missing
    method = None
    if scheduler is None:
        limit_native_threads(max(1, default_jobs() // n_workers))
        if _start_method_in_environment() in (None, "forkserver"):
            # (before Dask's import: the server imports while this process does)
            method = _start_fork_server()
    try:
        import dask
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise missing from None
    import logging

    if scheduler is None:
        named = configured_start_method()
        if named in (None, "forkserver"):
            method = method or _start_fork_server()
        else:
            method = named

    tasks = list(jobs) if scheduler is None else [_absolute(job) for job in jobs]
    results: dict[int, JobResult] = {}
    with contextlib.ExitStack() as stack:
        if scheduler is None:
            stack.enter_context(dask.config.set(local_cluster_config(method)))
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=n_workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            try:  # (as long as distributed.comm.timeouts.connect says: 30 s by default)
                client = stack.enter_context(Client(scheduler))
            except (OSError, TimeoutError, ValueError) as err:
                raise UsageError(
                    f"cannot reach the Dask scheduler {scheduler}: {_one_line(err)}"
                ) from None
            try:
                check_workers(client, scheduler)
            except (OSError, TimeoutError) as err:
                raise UsageError(f"lost the Dask scheduler {scheduler}: {_one_line(err)}") from None
        token = uuid.uuid4().hex
        workers = n_workers if scheduler is None else len(client.scheduler_info()["workers"])
        chunks = dask_chunks(tasks, max(workers, 1))
        keys = [f"sketchanim-jobs-{chunk[0]}-{token}" for chunk in chunks]
        futures = client.map(
            run_jobs,
            [[tasks[i] for i in chunk] for chunk in chunks],
            skip_up_to_date=skip_up_to_date,
            fail_fast=fail_fast,
            version=None if scheduler is None else sketchanim_version(),
            key=keys,
        )
        chunk_of = {future.key: chunk for future, chunk in zip(futures, chunks, strict=True)}
        cancelled = False
        try:
            for future in as_completed(futures):
                chunk = chunk_of[future.key]
                try:
                    done = [dataclasses.replace(r, attempts=None) for r in future.result()]
                except Exception as err:
                    lost = JobResult(INTERNAL_ERROR, message=_task_failure(err), attempts=None)
                    done = [lost] * len(chunk)
                for index, result in zip(chunk, done, strict=False):
                    results[index] = result
                    on_result(index, result)
                if fail_fast and any(r.status in FAILED for r in done):
                    cancelled = True
                    client.cancel([f for f in futures if not f.done()])
                    break
        except BaseException:
            cancelled = True
            client.cancel(futures)
            raise
        finally:
            if scheduler is None:
                # A closed cluster kills its workers, whatever they were writing.
                stack.close()
                sweep_temporaries(jobs)
            elif not cancelled:
                # (a cancelled task may still run on a remote worker: leave its files be)
                sweep_temporaries(tasks)
    return results


def check_workers(client: Any, scheduler: str) -> None:
    """Refuse (:class:`UsageError`) a cluster with a worker that cannot run sketchanim's
    jobs or has another version of it than this process (see :func:`run_jobs` for the
    workers that join later)."""
    mine = sketchanim_version()
    found = client.run(sketchanim_version, on_error="return")
    for address, theirs in sorted(found.items()):
        if isinstance(theirs, BaseException):
            # (an error before the function ran comes back as Exception("<its repr>"))
            said = theirs if type(theirs) is Exception else f"{type(theirs).__name__}: {theirs}"
            raise UsageError(
                f"the Dask worker {address} of {scheduler} cannot run sketchanim's jobs: "
                f"{_one_line(said)} (it needs sketchanim {mine} installed)"
            )
        if theirs != mine:
            raise UsageError(
                f"the Dask worker {address} of {scheduler} has sketchanim {theirs}, this "
                f"batch {mine}: every worker needs the batch's version"
            )


def _task_failure(error: Exception) -> str:
    """What a job's report says of a Dask task that ended in ``error``, not in results."""
    from distributed.scheduler import KilledWorker

    if isinstance(error, KilledWorker):  # the scheduler gave up rerunning it
        return (
            f"the Dask workers running it died, {error.allowed_failures + 1} times (the "
            f"last: {error.last_worker.address}; its log may say why)"
        )
    return _one_line(f"a Dask worker could not run it: {type(error).__name__}: {error}")


def local_cluster_config(method: str | None) -> dict[str, Any]:
    """The Dask settings a ``--dask`` cluster starts with: its workers started by ``method``
    (see :func:`_start_fork_server`; None: Dask's own) and warmed up by
    :data:`WORKER_PRELOAD` after the user's own preloads, and the periodic work that is
    for a dashboard no one sees, or for tasks these are not, done less or not at all:

    - the workers' statistical profiler (a sample of every thread each 10 ms);
    - each server's event-loop tick (each 20 ms: it measures how late the loop runs, to
      warn of a loop blocked for 3 s) and system monitor (CPU and network figures, each
      0.5 s), now each 0.5 s and 5 s;
    - work stealing (moving queued tasks between workers each 0.1 s): the jobs' tasks are
      independent, so the scheduler queues them and hands each to the first free worker.

    On the benchmark's 200 small conversions they took 4-7% off the fastest ``--dask``
    batch of two runs of interleaved rounds (1% and 7% off the medians)."""
    import dask

    settings: dict[str, Any] = {
        "distributed.worker.profile.enabled": False,
        "distributed.admin.tick.interval": "500ms",
        "distributed.admin.system-monitor.interval": "5s",
        "distributed.scheduler.work-stealing": False,
        "distributed.worker.preload": _with_preload(
            dask.config.get("distributed.worker.preload", None), WORKER_PRELOAD
        ),
    }
    if method is not None:
        settings["distributed.worker.multiprocessing-method"] = method
    return settings


def _with_preload(preloads: str | Sequence[str] | None, module: str) -> list[str]:
    """A Dask ``preload`` setting (a name, names or none) with ``module`` added last."""
    names = [preloads] if isinstance(preloads, str) else list(preloads or ())
    return names if module in names else [*names, module]


#: Dask's setting of how a nanny starts its worker process.
START_METHOD = "distributed.worker.multiprocessing-method"


def configured_start_method() -> str | None:
    """The start method of Dask's worker processes that the user's own Dask configuration
    names (a YAML file of Dask's search path, or ``DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_
    METHOD``), or None; one this platform lacks is a :class:`UsageError`. A ``--dask``
    cluster uses it instead of its fork server: ``spawn`` (Dask's default) for workers that
    each start a fresh interpreter, or ``fork``, the soonest started, which forks a process
    running threads (the scheduler's and the nannies'; Python and Dask warn that a lock
    held by one of them can hang the child), so sketchanim never picks it itself."""
    import dask.config

    named = dask.config.get(START_METHOD, None, config=dask.config.collect())
    if named is None:
        return None
    methods = multiprocessing.get_all_start_methods()
    if named not in methods:
        raise UsageError(
            f"Dask's configuration names {named!r} as {START_METHOD}: it must be one of "
            f"{', '.join(sorted(methods))}"
        )
    return str(named)


def _start_method_in_environment() -> str | None:
    """The start method a ``DASK_…`` environment variable names, or None (told before
    Dask is imported; Dask reads ``__`` as a nesting, and ``_`` and ``-`` as one)."""
    wanted = "dask_" + START_METHOD.replace(".", "__").replace("-", "_")
    for name, value in os.environ.items():
        if name.lower().replace("-", "_") == wanted:
            return value
    return None


def _start_fork_server() -> str | None:
    """Start the process the workers of a ``--dask`` cluster are forked from, importing
    :data:`DASK_PRELOAD` while this process imports Dask and starts the scheduler, and
    return the start method that uses it (``forkserver``), or None where there is none
    (Windows: Dask's own ``spawn``).

    Dask's default, ``spawn``, has each worker import distributed and then sketchanim
    after the cluster is up (0.7 s, before the first job), and tear down its interpreter
    when the cluster closes (0.2 s). A fork server imports distributed once, alongside,
    and a forked worker exits at once; each worker imports the conversion code while it
    registers (:mod:`.dask_worker`, its preload), which a server importing it too would
    have done before any worker could start. Its native libraries get each worker's share
    of the cores (:func:`limit_native_threads`, called first): what it loads, its workers
    share."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return None
    from multiprocessing import forkserver

    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(DASK_PRELOAD))
    forkserver.ensure_running()
    return "forkserver"
