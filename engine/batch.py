"""Batch work planned as data: jobs, their results, shards, the key that says whether an
output is up to date, and the batch's exit status.

A *job* is one ``convert``: a stroke file (one drawing of it, for Quick, Draw! data), a
character, an output and the options. The CLI reads a manifest or expands globs into jobs
(:mod:`sketchanim.formats.manifest`), runs them in worker processes or on a Dask cluster
and reports their results; everything here is pure (no file is opened).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

from .limits import DEFAULT_LIMITS, Limits
from .tolerances import DEFAULT_STRETCH_LIMITS

T = TypeVar("T")

# A job's status, and the exit status ``convert`` would have had for it.
OK = "ok"
INPUT_ERROR = "input-error"
OUTPUT_ERROR = "output-error"
INTERNAL_ERROR = "internal-error"
SKIPPED = "skipped-up-to-date"
EXIT_STATUS = {OK: 0, SKIPPED: 0, INPUT_ERROR: 3, OUTPUT_ERROR: 4, INTERNAL_ERROR: 1}
#: Exit statuses from best to worst: a batch exits with the worst of its jobs'.
SEVERITY = (0, 3, 4, 1)
FAILED = (INPUT_ERROR, OUTPUT_ERROR, INTERNAL_ERROR)


@dataclass(frozen=True)
class JobOptions:
    """The options of one conversion, as ``convert`` takes them (None: ``convert``'s
    default); a manifest row overrides the batch's options field by field.

    Attributes
    ----------
    fps : float or None
        Output frame rate (None: the stroke file's, else 30).
    stretch : str
        ``translate``, ``scale`` or ``off``.
    stretch_limits : (lo, hi) or None
        Body length limits (None: none).
    preserve_volume : bool
        With ``stretch="scale"``.
    view, body_line : str or None
        Of strokes that name none.
    drawing : int or None
        The drawing of a Quick, Draw! file (None: the first; must be None for others).
    output_format : str or None
        Overrides the output's suffix.
    bvh_order : str
        BVH rotation channel order.
    keep_animations : bool
        Keep the character's own animations after the new one.
    interpolation, mapping : str or None
        Of key strokes whose file says none (``convert --interpolation``, ``--mapping``).
    solver : str
        ``exact`` or ``optimize`` (``convert --solver``).
    """

    fps: float | None = None
    stretch: str = "translate"
    stretch_limits: tuple[float, float] | None = DEFAULT_STRETCH_LIMITS
    preserve_volume: bool = False
    view: str | None = None
    body_line: str | None = None
    drawing: int | None = None
    output_format: str | None = None
    bvh_order: str = "ZXY"
    keep_animations: bool = False
    interpolation: str | None = None
    mapping: str | None = None
    solver: str = "exact"


OPTION_NAMES = tuple(f.name for f in dataclasses.fields(JobOptions))


@dataclass(frozen=True)
class Job:
    """One conversion of a batch.

    Attributes
    ----------
    strokes, character, output : str
        Paths as the job list gives them (a manifest's relative paths already joined to its
        folder).
    options : JobOptions
    origin : str
        Where the job came from, for messages: ``jobs.csv: row 3`` or the stroke file.
    limits : Limits
        What the job's inputs may ask for (the batch's ``--max-*`` options). They decide
        whether a job runs, not what it writes, so they are not part of :func:`job_key`.
    """

    strokes: str
    character: str
    output: str
    options: JobOptions = field(default_factory=JobOptions)
    origin: str = ""
    limits: Limits = DEFAULT_LIMITS


@dataclass(frozen=True)
class JobResult:
    """What became of a job.

    Attributes
    ----------
    status : str
        :data:`OK`, :data:`INPUT_ERROR`, :data:`OUTPUT_ERROR`, :data:`INTERNAL_ERROR` or
        :data:`SKIPPED`.
    message : str or None
        The one-line error (None when the job succeeded or was skipped).
    warnings : tuple of str
        What ``convert`` would have warned about.
    timings : tuple of (phase, seconds)
        ``read``, ``engine``, ``write`` (those that ran) and ``total``.
    character_cached : bool
        Whether the worker had read the character already.
    traceback : str or None
        An internal error's traceback, kept only when ``SKETCHANIM_DEBUG`` is set.
    attempts : int or None
        How many workers started the job (a worker lost mid-job retries it); None where the
        scheduler does not say (Dask).
    """

    status: str
    message: str | None = None
    warnings: tuple[str, ...] = ()
    timings: tuple[tuple[str, float], ...] = ()
    character_cached: bool = False
    traceback: str | None = None
    attempts: int | None = 1

    @property
    def exit_status(self) -> int:
        """The exit status ``convert`` would have had (skipped jobs: 0)."""
        return EXIT_STATUS[self.status]


def worst_exit_status(statuses: Iterable[int]) -> int:
    """The batch's exit status: the worst of its jobs' (0 < 3 input < 4 output < 1 internal).

    Examples
    --------
    >>> worst_exit_status([0, 3, 4, 3])
    4
    """
    return max(statuses, key=SEVERITY.index, default=0)


def parse_stretch_limits(text: str) -> tuple[float, float] | None:
    """``LO,HI`` (``0 < LO < 1 < HI``) or ``none`` (no limits); ValueError otherwise, its
    message saying which."""
    if text.strip().lower() == "none":
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{text!r} is not LO,HI or none") from None
    if not 0 < lo < 1 < hi < float("inf"):
        raise ValueError(f"{text!r}: the limits must be 0 < LO < 1 < HI")
    return lo, hi


def parse_shard(text: str) -> tuple[int, int]:
    """``I/N`` (``1 <= I <= N``) as ``(I, N)``; ValueError otherwise."""
    match = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text)
    if match is None:
        raise ValueError(f"{text!r} is not I/N")
    index, count = int(match[1]), int(match[2])
    if not 1 <= index <= count:
        raise ValueError(f"{text!r}: I must be 1 to N")
    return index, count


def shard_jobs(jobs: Sequence[T], index: int, count: int) -> list[T]:
    """Shard ``index`` (1-based) of ``count``: every ``count``-th job from the ``index``-th.

    Dealt like cards, so shards differ in length by at most one and jobs of one kind (a
    manifest's rows on one character) spread over every shard; the shards of one job list
    are disjoint and together are the whole list, in its order.

    Examples
    --------
    Jobs 0..6 in 3 shards: ``[0, 3, 6]``, ``[1, 4]``, ``[2, 5]``.
    """
    if not 1 <= index <= count:
        raise ValueError("the shard index must be 1 to count")
    return list(jobs[index - 1 :: count])


def parse_drawings(text: str) -> tuple[int, int | None]:
    """``--drawings``: ``all``, ``N`` or ``A-B`` (0-based, inclusive) as ``(first, last)``,
    ``last`` None for ``all``; ValueError otherwise."""
    text = text.strip().lower()
    if text == "all":
        return 0, None
    match = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", text)
    if match is None:
        raise ValueError(f"{text!r} is not all, N or A-B")
    first = int(match[1])
    last = int(match[2]) if match[2] is not None else first
    if last < first:
        raise ValueError(f"{text!r}: B must not be less than A")
    return first, last


def drawing_numbers(drawings: tuple[int, int | None], count: int) -> range:
    """The drawings ``(first, last)`` picks of a file holding ``count``: those that exist.

    Examples
    --------
    ``(0, None)`` (all) of 3 is ``range(0, 3)``; ``(2, 9)`` of 5 is ``range(2, 5)``.
    """
    first, last = drawings
    stop = count if last is None else min(last + 1, count)
    return range(first, max(first, stop))


def job_key(job: Job, version: str) -> str:
    """A SHA-256 (hex) of everything but the input files' contents that decides a job's
    output bytes: the paths (the animation is named after the stroke file), the options
    and the sketchanim version. A sidecar stores it with the inputs' digests."""
    record = {
        "sketchanim": version,
        "strokes": job.strokes,
        "character": job.character,
        "output": job.output,
        "options": dataclasses.asdict(job.options),
    }
    text = json.dumps(record, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class BatchSummary:
    """The counts of a batch's results.

    Attributes
    ----------
    converted, skipped : int
    failed : dict of status to count
        Only the failure statuses that occurred.
    not_run : int
        Jobs left out by ``--fail-fast`` or an interruption.
    seconds : float
        Wall time of the batch.
    """

    converted: int
    skipped: int
    failed: dict[str, int]
    not_run: int
    seconds: float

    @classmethod
    def of(cls, results: Iterable[JobResult], *, n_jobs: int, seconds: float) -> BatchSummary:
        """Count ``results`` of a batch of ``n_jobs`` jobs."""
        counts: dict[str, int] = {}
        for result in results:
            counts[result.status] = counts.get(result.status, 0) + 1
        done = sum(counts.values())
        return cls(
            converted=counts.get(OK, 0),
            skipped=counts.get(SKIPPED, 0),
            failed={s: counts[s] for s in FAILED if s in counts},
            not_run=n_jobs - done,
            seconds=seconds,
        )

    @property
    def exit_status(self) -> int:
        """The worst exit status of the jobs that ran."""
        return worst_exit_status(EXIT_STATUS[s] for s in self.failed)

    def line(self) -> str:
        """``1998 converted, 2 failed (input), 0 skipped in 41.2 s``.

        Several kinds of failure are counted each (``3 failed (2 input, 1 output)``), and
        jobs not run are said at the end (``, 37 not run``).
        """
        n_failed = sum(self.failed.values())
        kinds = [(s.removesuffix("-error"), n) for s, n in self.failed.items()]
        if len(kinds) == 1:
            failed = f"{n_failed} failed ({kinds[0][0]})"
        elif kinds:
            failed = f"{n_failed} failed ({', '.join(f'{n} {k}' for k, n in kinds)})"
        else:
            failed = "0 failed"
        text = f"{self.converted} converted, {failed}, {self.skipped} skipped"
        if self.not_run:
            text += f", {self.not_run} not run"
        return f"{text} in {self.seconds:.1f} s"
