"""``sketchanim batch``: many conversions in one command — from a manifest or from globs of
stroke files — in worker processes or on a Dask cluster, with a progress bar, a report and
the worst job's exit status.

This module parses and reports; the jobs are planned by :mod:`sketchanim.formats.manifest`
and :mod:`sketchanim.engine.batch`, and run by :mod:`.batch_runner` (imported when the
command runs, so ``sketchanim --help`` stays instant). :mod:`.main` imports this module
when the command is named (it uses the options :mod:`.main` defines).
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import click

from .main import (
    FORMAT_CHOICES,
    INTERPOLATION_CHOICES,
    MAPPING_CHOICES,
    ROTATION_ORDERS,
    SOLVER_CHOICES,
    STRETCH_CHOICES,
    _limits,
    limit_options,
    reports_errors,
)
from .termination import Terminated

if TYPE_CHECKING:
    from sketchanim.engine.batch import BatchSummary, Job, JobOptions, JobResult
    from sketchanim.engine.limits import Limits


def _parsed_by(parser: str) -> Any:
    """A click callback parsing an option's text with ``sketchanim.engine.batch.<parser>``
    (imported when the option is given), its ValueError a usage error."""

    def callback(ctx: click.Context, param: click.Parameter, value: str | None) -> Any:
        if value is None:
            return None
        from sketchanim.engine import batch as plans

        try:
            return getattr(plans, parser)(value)
        except ValueError as err:
            raise click.BadParameter(str(err)) from None

    return callback


@click.command()
@click.argument("inputs", nargs=-1, metavar="[STROKES]...")
@click.option(
    "--manifest",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="The jobs: a .json, .jsonl or .csv manifest, one row per conversion (strokes, "
    "character, output and options; see sketchanim schema --manifest).",
)
@click.option(
    "-c",
    "--character",
    "characters",
    multiple=True,
    metavar="CHARACTER",
    help="Without --manifest: the character to convert every STROKES file on (repeat it "
    "for several: each file on each, in OUT_DIR/<character>/).",
)
@click.option(
    "--out-dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Without --manifest: the folder of the outputs, named after the stroke files.",
)
@click.option(
    "--format",
    "output_format",
    type=click.Choice(FORMAT_CHOICES),
    default=None,
    help="The outputs' format (without --manifest: their suffix too, default glb; with "
    "one: overriding the outputs' suffixes where a row says no format).",
)
@click.option(
    "--drawings",
    callback=_parsed_by("parse_drawings"),
    default=None,
    metavar="all|N|A-B",
    help="Without --manifest: one job per drawing of each Quick, Draw! file (0-based, "
    "A-B inclusive, those the file has), written as <stem>.d<N>.<format>.",
)
@click.option(
    "-j",
    "--jobs",
    "n_jobs",
    type=click.IntRange(min=1, max=1024),
    default=None,
    help="Worker processes (or Dask workers with --dask); default: the machine's cores.",
)
@click.option(
    "--report",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write a report of every job: .json (one document) or .jsonl (a line per job).",
)
@click.option("--fail-fast", is_flag=True, help="Start no job after the first that fails.")
@click.option(
    "--skip-up-to-date",
    is_flag=True,
    help="Skip jobs whose output was written from the same inputs (by content), options "
    "and sketchanim version, as recorded in its sidecar .<output>.sketchanim.json.",
)
@click.option(
    "--shard",
    callback=_parsed_by("parse_shard"),
    default=None,
    metavar="I/N",
    help="Run only the I-th of N slices of the job list (every N-th job from the I-th): "
    "N CI runners or make targets with I = 1..N run every job exactly once.",
)
@click.option(
    "--dask",
    "use_dask",
    is_flag=True,
    help="Run the jobs on a Dask LocalCluster of --jobs worker processes (the dask extra).",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="tcp://HOST:PORT",
    help="Run the jobs on the Dask cluster of this scheduler; its workers need sketchanim "
    "and must see the files at the same absolute paths.",
)
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True, max=10000),
    default=None,
    help="Output frame rate (default: each stroke file's fps, else 30).",
)
@click.option("--stretch", type=click.Choice(STRETCH_CHOICES), default=None, help="As for convert.")
@click.option(
    "--stretch-limits",
    "stretch_limits",
    default=None,
    metavar="LO,HI|none",
    help="As for convert (default 0.5,2).",
)
@click.option("--preserve-volume", is_flag=True, default=None, help="As for convert.")
@click.option("--view", default=None, help="View of strokes that name none (default front).")
@click.option("--body-line", default=None, metavar="FROM:TO|A,B,C|NAME", help="As for convert.")
@click.option(
    "--bvh-order", type=click.Choice(ROTATION_ORDERS), default=None, help="As for convert."
)
@click.option("--keep-animations", is_flag=True, default=None, help="As for convert.")
@click.option(
    "--interpolation",
    type=click.Choice(INTERPOLATION_CHOICES),
    default=None,
    help="As for convert.",
)
@click.option("--mapping", type=click.Choice(MAPPING_CHOICES), default=None, help="As for convert.")
@click.option("--solver", type=click.Choice(SOLVER_CHOICES), default=None, help="As for convert.")
@click.option("-q", "--quiet", is_flag=True, help="Print the summary line and nothing else.")
@limit_options
@reports_errors
def batch(
    inputs: tuple[str, ...],
    manifest: Path | None,
    characters: tuple[str, ...],
    out_dir: str | None,
    output_format: str | None,
    drawings: tuple[int, int | None] | None,
    n_jobs: int | None,
    report: Path | None,
    fail_fast: bool,
    skip_up_to_date: bool,
    shard: tuple[int, int] | None,
    use_dask: bool,
    scheduler: str | None,
    quiet: bool,
    limits: Limits,
    **options: Any,
) -> None:
    """Convert many stroke files: the rows of a --manifest, or the STROKES files (globs
    are expanded, '**' across folders) on each --character into --out-dir.

    Every job is exactly what convert does with the same arguments (the same bytes), run in
    worker processes that read each character once. A job that fails is reported and the
    others go on. Prints a progress bar on a terminal, then one summary line.

    \b
    Exit statuses: 0 every job succeeded or was up to date; else the worst of the
    jobs': 3 an input error, 4 an output error, 1 an internal error (1 is the
    worst, then 4, then 3); 3 also for a manifest or a job list that is wrong
    itself (before any job runs), 2 usage, 130/143 interrupted.
    """
    from sketchanim.engine.batch import BatchSummary, shard_jobs
    from sketchanim.formats.batch_files import prepare_report_path, refuse_report_over_inputs

    if use_dask and scheduler is not None:
        raise click.UsageError("--dask starts a cluster, --scheduler uses one: not both")
    if report is not None:
        prepare_report_path(report)
    all_jobs = _plan(
        inputs, manifest, characters, out_dir, output_format, drawings, options, limits
    )
    if report is not None:
        refuse_report_over_inputs(report, all_jobs, manifest)
    indices = list(range(len(all_jobs)))
    if shard is not None:
        indices = shard_jobs(indices, *shard)
    jobs = [all_jobs[i] for i in indices]

    from .batch_runner import default_jobs, run_dask, run_local

    n_workers = n_jobs or default_jobs()
    progress = Progress(len(jobs), sys.stderr, enabled=not quiet and sys.stderr.isatty())
    results: dict[int, JobResult] = {}

    def on_result(index: int, result: JobResult) -> None:
        results[index] = result
        progress.update(result)
        if result.message is not None and not quiet:
            progress.echo(f"sketchanim: error: {result.message}")
        if result.traceback is not None:
            progress.echo(result.traceback.rstrip())

    started = time.perf_counter()
    interrupted: BaseException | None = None
    try:
        if use_dask or scheduler is not None:
            run_dask(
                jobs,
                scheduler=scheduler,
                n_workers=n_workers,
                skip_up_to_date=skip_up_to_date,
                on_result=on_result,
                fail_fast=fail_fast,
            )
        else:
            run_local(
                jobs,
                n_workers=n_workers,
                skip_up_to_date=skip_up_to_date,
                on_result=on_result,
                fail_fast=fail_fast,
            )
    except (KeyboardInterrupt, Terminated) as err:
        interrupted = err
    finally:
        progress.close()
    summary = BatchSummary.of(
        results.values(), n_jobs=len(jobs), seconds=time.perf_counter() - started
    )
    if report is not None:
        from sketchanim.formats.batch_files import write_report

        records = [_record(indices[k], jobs[k], results[k]) for k in sorted(results)]
        write_report(report, records, _summary_record(summary, interrupted is not None))
    click.echo(summary.line(), err=True)
    if interrupted is not None:
        raise interrupted
    if summary.exit_status:
        sys.exit(summary.exit_status)


def _plan(
    inputs: tuple[str, ...],
    manifest: Path | None,
    characters: tuple[str, ...],
    out_dir: str | None,
    output_format: str | None,
    drawings: tuple[int, int | None] | None,
    options: dict[str, Any],
    limits: Limits,
) -> list[Job]:
    """The whole job list, from the manifest or from the globs (usage errors for options
    that do not go together), every job's inputs within ``limits``."""
    from sketchanim.formats.manifest import jobs_from_globs, read_manifest

    if manifest is not None:
        extra = [
            name
            for name, given in (
                ("STROKES", inputs),
                ("--character", characters),
                ("--out-dir", out_dir),
                ("--drawings", drawings),
            )
            if given
        ]
        if extra:
            raise click.UsageError(f"{', '.join(extra)}: the manifest says (use one or the other)")
        return read_manifest(manifest, _defaults(options, output_format), limits=limits)
    if not inputs:
        raise click.UsageError("give a --manifest, or STROKES files with --character and --out-dir")
    if not characters or out_dir is None:
        raise click.UsageError("STROKES files need --character and --out-dir")
    defaults = _defaults(options, None)
    if defaults.preserve_volume and defaults.stretch != "scale":
        raise click.UsageError("--preserve-volume needs --stretch scale")
    return jobs_from_globs(
        inputs, characters, out_dir, output_format or "glb", defaults, drawings, limits=limits
    )


def _defaults(options: dict[str, Any], output_format: str | None) -> JobOptions:
    """The batch's options (those given), over convert's defaults."""
    from sketchanim.engine.batch import JobOptions

    given = {name: value for name, value in options.items() if value is not None}
    if "stretch_limits" in given:
        given["stretch_limits"] = _limits(given["stretch_limits"])
    if output_format is not None:
        given["output_format"] = output_format
    return JobOptions(**given)


def _record(index: int, job: Job, result: JobResult) -> dict[str, Any]:
    """A job's entry in the report."""
    import dataclasses

    options = dataclasses.asdict(job.options)
    options["format"] = options.pop("output_format")
    drawing = options.pop("drawing")
    return {
        "index": index,
        "origin": job.origin,
        "strokes": job.strokes,
        "drawing": drawing,
        "character": job.character,
        "output": job.output,
        "options": options,
        "status": result.status,
        "exit_status": result.exit_status,
        "message": result.message,
        "warnings": list(result.warnings),
        "timings": {phase: round(seconds, 6) for phase, seconds in result.timings},
        "character_cached": result.character_cached,
        "attempts": result.attempts,
    }


def _summary_record(summary: BatchSummary, interrupted: bool) -> dict[str, Any]:
    return {
        "converted": summary.converted,
        "skipped": summary.skipped,
        "failed": summary.failed,
        "not_run": summary.not_run,
        "seconds": round(summary.seconds, 3),
        "exit_status": summary.exit_status,
        "interrupted": interrupted,
        "line": summary.line(),
    }


class Progress:
    """A one-line progress bar on a terminal — files done of the total, failures, rate and
    time left — redrawn at most ten times a second; does nothing when not ``enabled``."""

    def __init__(self, total: int, stream: IO[str], *, enabled: bool):
        self.total = total
        self.stream = stream
        self.enabled = enabled
        self.done = 0
        self.failed = 0
        self.started = time.monotonic()
        self._drawn = 0.0
        self._width = 0
        if enabled:
            self._draw()

    def update(self, result: JobResult) -> None:
        self.done += 1
        self.failed += result.exit_status != 0
        if self.enabled and (time.monotonic() - self._drawn > 0.1 or self.done == self.total):
            self._draw()

    def echo(self, line: str) -> None:
        """Print ``line`` above the bar."""
        self._clear()
        click.echo(line, file=self.stream)
        if self.enabled:
            self._draw()

    def close(self) -> None:
        self._clear()

    def text(self, columns: int) -> str:
        """The bar's text for a terminal ``columns`` wide."""
        elapsed = time.monotonic() - self.started
        rate = self.done / elapsed if elapsed > 0 else 0.0
        if self.done and self.done < self.total:
            eta = _clock((self.total - self.done) / rate)
        else:
            eta = "--:--" if self.done < self.total else "0:00"
        tail = f" {self.done}/{self.total}, {self.failed} failed, {rate:.1f} files/s, ETA {eta}"
        room = max(10, min(40, columns - len(tail) - 3))
        filled = room * self.done // self.total if self.total else room
        return f"[{'#' * filled}{'.' * (room - filled)}]{tail}"[: max(columns - 1, 1)]

    def _draw(self) -> None:
        line = self.text(shutil.get_terminal_size().columns)
        self.stream.write("\r" + line.ljust(self._width))
        self.stream.flush()
        self._width = len(line)
        self._drawn = time.monotonic()

    def _clear(self) -> None:
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"
