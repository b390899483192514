"""The job list of ``sketchanim batch``: a manifest (``.json``, ``.jsonl`` or ``.csv``) read
into :class:`~sketchanim.engine.batch.Job` rows, or stroke files found by globs.

``manifest_schema.json`` (printed by ``sketchanim schema --manifest``) is the published
contract; the reader checks the same rules by hand so that a message names the manifest,
the row and the field. Everything wrong with the manifest itself — an unknown field, a bad
value, a stroke file or character that does not exist, two rows writing one output — is an
:class:`InputError` (exit status 3) raised before any job runs; what is wrong *inside* a
stroke file or a character is that job's error, found when it runs.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import functools
import glob
import io
import json
import math
import os
from collections.abc import Iterable, Iterator, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from sketchanim.engine.batch import (
    OPTION_NAMES,
    Job,
    JobOptions,
    drawing_numbers,
    parse_stretch_limits,
)
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits

from .files import read_input
from .registry import OUTPUT_FORMATS, SKETCH_SUFFIXES, is_quickdraw_file

FORMAT = "sketchanim.batch"
VERSION = 1
MANIFEST_SUFFIXES = (".json", ".jsonl", ".csv")
PATH_FIELDS = ("strokes", "character", "output")
#: Row fields that differ from their JobOptions attribute's name.
RENAMED = {"format": "output_format"}
OPTION_FIELDS = tuple({v: k for k, v in RENAMED.items()}.get(n, n) for n in OPTION_NAMES)
FIELDS = (*PATH_FIELDS, *OPTION_FIELDS)
BOOLEAN_FIELDS = ("preserve_volume", "keep_animations")
ROTATION_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
MAX_FPS = 10000.0
DEFAULT_OPTIONS = JobOptions()
_TRUE = ("true", "yes", "1")
_FALSE = ("false", "no", "0")


def manifest_schema() -> dict[str, Any]:
    """The JSON Schema of batch manifests, version 1."""
    text = resources.files("sketchanim.formats").joinpath("manifest_schema.json")
    schema: dict[str, Any] = json.loads(text.read_text("utf-8"))
    return schema


def read_manifest(
    path: str | Path, defaults: JobOptions = DEFAULT_OPTIONS, *, limits: Limits = DEFAULT_LIMITS
) -> list[Job]:
    """The jobs of a manifest, in its order, each row's options over ``defaults``, each
    job's inputs within ``limits`` (the manifest too: its size).

    Relative paths in the manifest are relative to its folder. Raises InputError (exit
    status 3) naming the manifest and the row (``jobs.csv: row 3 (line 4): …``) for an
    unknown field, a bad value, a stroke file or character that does not exist, or an
    output another row writes.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MANIFEST_SUFFIXES:
        raise InputError(
            f"unknown manifest format {suffix or '(no suffix)'!r}; "
            f"a manifest is {', '.join(MANIFEST_SUFFIXES)}",
            file=str(path),
        )
    rows = read_input(path, lambda data: list(_rows(data, suffix)), limits=limits)
    paths = _Paths(path.parent)
    jobs = []
    for where, row in rows:
        try:
            jobs.append(_job(row, f"{path}: {where}", paths, defaults, limits))
        except InputError as err:
            raise err.located(file=str(path), where=where) from None
    check_outputs(jobs)  # (its message names the manifest and both rows)
    return jobs


def _rows(data: bytes, suffix: str) -> Iterator[tuple[str, dict[str, Any]]]:
    """``(where, row)`` pairs of a manifest's bytes; CSV cells are text."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(f"is not UTF-8 text ({err.reason} at byte {err.start})") from None
    if suffix == ".csv":
        yield from _csv_rows(text)
    elif suffix == ".jsonl":
        yield from _jsonl_rows(text)
    else:
        yield from _json_rows(text)


def _json_rows(text: str) -> Iterator[tuple[str, dict[str, Any]]]:
    try:
        document = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputError(
            f"is not valid JSON: {err.msg} at line {err.lineno} column {err.colno}"
        ) from None
    prefix = ""
    if isinstance(document, dict):
        _check_keys(document, ("format", "version", "jobs"), "field", where="the top level")
        if "format" in document and document["format"] != FORMAT:
            raise InputError(f"'format' is {document['format']!r}, not {FORMAT!r}")
        if "version" in document and document["version"] != VERSION:
            raise InputError(f"version {document['version']!r} is not supported (only 1)")
        if "jobs" not in document:
            raise InputError("a manifest object needs 'jobs', a list of rows")
        document, prefix = document["jobs"], "jobs"
    if not isinstance(document, list):
        raise InputError("a manifest is a list of rows, or an object with 'jobs'")
    for k, row in enumerate(document):
        yield _json_row(row, f"row {k + 1} ({prefix}[{k}])")


def _jsonl_rows(text: str) -> Iterator[tuple[str, dict[str, Any]]]:
    n_rows = 0
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        n_rows += 1
        where = f"row {n_rows} (line {number})"
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            raise InputError(
                f"is not valid JSON: {err.msg} at column {err.colno}", where=where
            ) from None
        yield _json_row(row, where)


def _json_row(row: Any, where: str) -> tuple[str, dict[str, Any]]:
    if not isinstance(row, dict):
        raise InputError("a row is an object of fields", where=where)
    _check_keys(row, FIELDS, "field", where=where)
    return where, row


def _csv_rows(text: str) -> Iterator[tuple[str, dict[str, Any]]]:
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise InputError("is empty; a CSV manifest starts with a header row") from None
    except csv.Error as err:
        raise InputError(f"is not valid CSV: {err}", where="line 1") from None
    header = [name.strip() for name in header]
    _check_separator(header)
    _check_keys(dict.fromkeys(header), FIELDS, "column", where="line 1")
    missing = [name for name in PATH_FIELDS if name not in header]
    if missing:
        raise InputError(
            f"no {' or '.join(repr(m) for m in missing)} column; a manifest's columns "
            f"include strokes, character and output",
            where="line 1",
        )
    n_rows = 0
    try:
        for cells in reader:
            if not any(cell.strip() for cell in cells):
                continue
            n_rows += 1
            where = f"row {n_rows} (line {reader.line_num})"
            if len(cells) > len(header):
                raise InputError(
                    f"{len(cells)} cells, but the header has {len(header)} columns", where=where
                )
            values = {name: cell.strip() for name, cell in zip(header, cells, strict=False)}
            yield where, {name: value for name, value in values.items() if value != ""}
    except csv.Error as err:
        raise InputError(f"is not valid CSV: {err}", where=f"line {reader.line_num}") from None


#: What a spreadsheet may separate its cells with instead of commas (a locale whose
#: decimal mark is the comma saves "CSV" with semicolons).
OTHER_SEPARATORS = {";": "semicolons", "\t": "tabs", "|": "bars"}


def _check_separator(header: list[str]) -> None:
    """InputError naming the separator when the header is one cell that another separator
    would have made into known columns (a CSV manifest is separated by commas)."""
    if len(header) != 1:
        return
    for separator, name in OTHER_SEPARATORS.items():
        cells = [cell.strip() for cell in header[0].split(separator)]
        if len(cells) > 1 and set(cells) <= set(FIELDS):
            raise InputError(
                f"the header is separated by {name}; a CSV manifest's cells are separated "
                f"by commas ({','.join(cells)})",
                where="line 1",
            )


def _check_keys(row: dict[str, Any], known: Sequence[str], what: str, *, where: str) -> None:
    for key in row:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; closest: {close[0]}" if close else f"; {what}s: {', '.join(known)}"
            raise InputError(f"unknown {what} {key!r}{hint}", where=where)


def _job(
    row: dict[str, Any], origin: str, paths: _Paths, defaults: JobOptions, limits: Limits
) -> Job:
    """One row as a job: values checked and typed (CSV text or JSON values)."""
    for name in PATH_FIELDS:
        if name not in row:
            raise InputError(f"no {name!r}; a row needs strokes, character and output")
    if row["output"] == "-":
        raise InputError("output '-' (standard output) is for convert; a batch writes files")
    files = {name: paths.joined(row[name], name) for name in PATH_FIELDS}
    for name in ("strokes", "character"):
        reason = paths.missing(files[name])
        if reason:
            raise InputError(f"{name} {files[name]!r}: {reason}")
    values = {
        RENAMED.get(name, name): _option(name, row[name]) for name in OPTION_FIELDS if name in row
    }
    options = dataclasses.replace(defaults, **values) if values else defaults
    if options.preserve_volume and options.stretch != "scale":
        raise InputError("preserve_volume needs stretch scale")
    return Job(origin=origin, options=options, limits=limits, **files)


class _Paths:
    """A manifest's paths joined to its folder, and whether its inputs exist, each path
    worked out once (a manifest names a few characters in thousands of rows)."""

    def __init__(self, folder: Path):
        self.folder = folder
        self._joined: dict[str, str] = {}
        self._missing: dict[str, str] = {}

    def joined(self, value: Any, name: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise InputError(f"{name!r} must be a path (a non-empty string)")
        if value not in self._joined:
            path = Path(value)
            self._joined[value] = str(path if path.is_absolute() else self.folder / path)
        return self._joined[value]

    def missing(self, path: str) -> str:
        if path not in self._missing:
            self._missing[path] = _missing(path)
        return self._missing[path]


def _missing(path: str) -> str:
    """Why ``path`` cannot be an input file ("" when it can be read as one)."""
    if os.path.isdir(path):
        return "is a folder, not a file"
    if not os.path.exists(path):
        return "no such file"
    return ""


def _check_input(path: str) -> None:
    reason = _missing(path)
    if reason:
        raise InputError(reason, file=path)


def _option(name: str, value: Any) -> Any:
    """The typed value of an option field, from JSON or from a CSV cell's text."""
    text = value if isinstance(value, str) else None
    if name == "fps":
        fps = _number(value, name)
        if not 0 < fps <= MAX_FPS:
            raise InputError(f"fps must be more than 0 and at most {MAX_FPS:g}, not {value!r}")
        return fps
    if name == "drawing":
        drawing = int(text) if text is not None and text.isdigit() else value
        if isinstance(drawing, bool) or not isinstance(drawing, int) or drawing < 0:
            raise InputError(f"drawing must be a whole number from 0, not {value!r}")
        return drawing
    if name in BOOLEAN_FIELDS:
        if text is not None and text.lower() in (*_TRUE, *_FALSE):
            return text.lower() in _TRUE
        if not isinstance(value, bool):
            raise InputError(f"{name} must be true or false, not {value!r}")
        return value
    if name == "stretch_limits":
        return _stretch_limits(value)
    if text is None:
        raise InputError(f"{name} must be a string, not {value!r}")
    from sketchanim.engine.clip import STRETCH_MODES
    from sketchanim.engine.options import SOLVERS
    from sketchanim.engine.sketch import INTERPOLATIONS, MAPPINGS

    choices = {
        "stretch": STRETCH_MODES,
        "format": tuple(dict.fromkeys(OUTPUT_FORMATS.values())),
        "bvh_order": ROTATION_ORDERS,
        "interpolation": INTERPOLATIONS,
        "mapping": MAPPINGS,
        "solver": SOLVERS,
    }.get(name)
    if choices is not None and text not in choices:
        raise InputError(f"{name} must be one of {', '.join(choices)}, not {value!r}")
    if not text.strip():
        raise InputError(f"{name} must not be empty")
    return text


def _number(value: Any, name: str) -> float:
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise InputError(f"{name} must be a number, not {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"{name} must be a number, not {value!r}")
    return float(value)


def _stretch_limits(value: Any) -> tuple[float, float] | None:
    if isinstance(value, list) and len(value) == 2:
        value = ",".join(str(_number(v, "stretch_limits")) for v in value)
    if not isinstance(value, str):
        raise InputError(f'stretch_limits must be "LO,HI", [LO, HI] or "none", not {value!r}')
    try:
        return parse_stretch_limits(value)
    except ValueError as err:
        raise InputError(f"stretch_limits {err}") from None


def check_outputs(jobs: Sequence[Job]) -> None:
    """InputError when two jobs write one output, or a job writes another's stroke file or
    character (paths compared once made absolute). Jobs run in no set order, so the other
    would read that file before or after it is written, as it happened: a job's output
    that another job reads is for a batch of its own, run first. (A job whose output is
    its own input fails alone, as ``convert`` refuses it.)"""
    absolute = functools.cache(_absolute)  # (a few characters in thousands of rows)
    seen: dict[str, Job] = {}
    for job in jobs:
        key = absolute(job.output)
        if key in seen:
            first = seen[key]
            raise InputError(
                f"output {job.output!r} is also the output of {first.origin}", where=job.origin
            )
        seen[key] = job
    read_by: dict[str, list[tuple[str, Job]]] = {}
    for job in jobs:
        for path, what in ((job.strokes, "stroke file"), (job.character, "character")):
            readers = read_by.setdefault(absolute(path), [])
            if len(readers) < 2:  # (enough to find one job that is not the writer)
                readers.append((what, job))
    for key, job in seen.items():
        other = next(((w, r) for w, r in read_by.get(key, ()) if r is not job), None)
        if other is not None:
            raise InputError(
                f"output {job.output!r} is the {other[0]} of {other[1].origin}: jobs run in no "
                "set order (convert it in a batch of its own, first)",
                where=job.origin,
            )


def _absolute(path: str) -> str:
    """``path`` made absolute and normal: two spellings of one path compare equal."""
    return os.path.normpath(os.path.abspath(path))


# globs --------------------------------------------------------------------------------------


def jobs_from_globs(
    patterns: Sequence[str],
    characters: Sequence[str],
    out_dir: str,
    output_format: str,
    defaults: JobOptions = DEFAULT_OPTIONS,
    drawings: tuple[int, int | None] | None = None,
    *,
    limits: Limits = DEFAULT_LIMITS,
) -> list[Job]:
    """Jobs converting every stroke file the patterns find on every character, their inputs
    within ``limits`` (a Quick, Draw! file's drawings are counted within them too).

    A pattern with ``*``, ``?`` or ``[`` is a glob (``**`` spans folders), its matches
    sorted and only stroke files kept (``.json``, ``.svg``, ``.inkml``, ``.ndjson``); any
    other is a file that must exist. The output of ``shots/walk.json`` is
    ``OUT_DIR/walk.<format>`` — ``OUT_DIR/<character stem>/walk.<format>`` with more than
    one character — and with ``drawings`` a Quick, Draw! file gives one job per drawing it
    holds in that range, ``walk.d<N>.<format>`` (other stroke files hold one drawing and
    give one job). A file a pattern finds again, or a character given again (however
    spelled: ``rigs/hero.glb``, ``./rigs/hero.glb``), counts once. InputError (exit 3)
    when a pattern finds nothing, a file or character does not exist, two characters have
    one stem (their outputs would share a folder), or two jobs would write one output.
    """
    files = _once(_expand(patterns))
    characters = _once(characters)
    for character in characters:
        _check_input(character)
    if len(characters) > 1:
        _check_distinct_stems(characters, out_dir)
    jobs = []
    for strokes in files:
        numbers: Sequence[int | None] = [None]
        if drawings is not None and is_quickdraw_file(strokes, limits=limits):
            numbers = _drawings_of(strokes, drawings, limits)
        for character in characters:
            folder = Path(out_dir)
            if len(characters) > 1:
                folder = folder / Path(character).stem
            for number in numbers:
                stem = Path(strokes).stem if number is None else f"{Path(strokes).stem}.d{number}"
                jobs.append(
                    Job(
                        strokes=strokes,
                        character=character,
                        output=str(folder / f"{stem}.{output_format}"),
                        options=dataclasses.replace(defaults, drawing=number),
                        origin=strokes if number is None else f"{strokes}: drawing {number}",
                        limits=limits,
                    )
                )
    check_outputs(jobs)
    return jobs


def _once(paths: Iterable[str]) -> list[str]:
    """``paths`` without those naming a file named before (as spelled first)."""
    first: dict[str, str] = {}
    for path in paths:
        first.setdefault(_absolute(path), path)
    return list(first.values())


def _check_distinct_stems(characters: Sequence[str], out_dir: str) -> None:
    """InputError when two characters have one stem: the outputs of several characters
    are in ``OUT_DIR/<character stem>/``, which would be theirs both."""
    seen: dict[str, str] = {}
    for character in characters:
        stem = Path(character).stem
        if stem in seen:
            raise InputError(
                f"has the stem of the character {seen[stem]}: the outputs of both would be "
                f"in {Path(out_dir) / stem} (rename one, or list the jobs in a manifest)",
                file=character,
            )
        seen[stem] = character


def _expand(patterns: Sequence[str]) -> Iterator[str]:
    for pattern in patterns:
        if not glob.has_magic(pattern):
            _check_input(pattern)
            yield pattern
            continue
        found = [
            p
            for p in sorted(glob.glob(pattern, recursive=True))
            if Path(p).suffix.lower() in SKETCH_SUFFIXES and not os.path.isdir(p)
        ]
        if not found:
            raise InputError(f"no stroke file matches {pattern!r}")
        yield from found


def _drawings_of(path: str, drawings: tuple[int, int | None], limits: Limits) -> list[int | None]:
    """The drawing numbers of a Quick, Draw! file in ``drawings``. A file that cannot be
    read, or holds no drawing in the range, gives one job (for the first drawing asked
    for) whose error the report shows ("there is no drawing 60: the file has 50 …"),
    rather than no job and no word of it."""
    from .quickdraw_drawings import count_drawings_quickdraw

    try:
        count = count_drawings_quickdraw(path, limits=limits)
    except InputError:
        return [drawings[0]]
    return list(drawing_numbers(drawings, count)) or [drawings[0]]
