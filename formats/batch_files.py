"""The files ``sketchanim batch`` writes besides the outputs: the sidecar that says what an
output was made from (for ``--skip-up-to-date``), and the report.

The sidecar of ``out/walk.glb`` is ``out/.walk.glb.sketchanim.json``, a hidden file beside
it (the output's own bytes stay those ``convert`` writes)::

    {"format": "sketchanim.batch-state", "version": 1,
     "key": "<job_key: paths, options, sketchanim version>",
     "inputs": {"shots/walk.json": "<sha256>", "rigs/hero.glb": "<sha256>", ...},
     "output": "<sha256 of out/walk.glb>",
     "assets": {"walk_textures/skin.png": "<sha256>", ...}}

An output is up to date when its sidecar's key is the job's, every input it lists (the
stroke file, the character and the files the character was read from) still has the
digest it lists, and the output still has its digest, and so does every file written
beside it (``assets``, by their paths from the output's folder: a USD text or crate
file's textures; none for other formats): content, not modification times, so a touched
or re-checked-out file is not redone and an edited or missing one always is.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from sketchanim.engine.errors import OutputError, UsageError

from .files import same_file, write_atomically

STATE_FORMAT = "sketchanim.batch-state"
REPORT_FORMAT = "sketchanim.batch-report"
VERSION = 1
REPORT_SUFFIXES = (".json", ".jsonl")

#: A file's identity for a digest cache: (device, inode, size, modification time in ns).
StatKey = tuple[int, int, int, int]


def sidecar_path(output: str | os.PathLike[str]) -> Path:
    """``out/.walk.glb.sketchanim.json`` for ``out/walk.glb``."""
    path = Path(output)
    return path.with_name(f".{path.name}.sketchanim.json")


def regular_file_key(path: str | os.PathLike[str]) -> StatKey | None:
    """The identity of a regular file, None for anything else (or nothing): a FIFO or a
    device cannot be digested without consuming it."""
    try:
        info = os.stat(path)
    except OSError:
        return None
    if not stat.S_ISREG(info.st_mode):
        return None
    return (info.st_dev, info.st_ino, info.st_size, info.st_mtime_ns)


def file_digest(path: str | os.PathLike[str]) -> str | None:
    """The SHA-256 (hex) of a regular file's bytes; None when it is not one or cannot be
    read."""
    if regular_file_key(path) is None:
        return None
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


class DigestCache:
    """File digests kept while a file's identity (:func:`regular_file_key`) is unchanged,
    so a character a worker converts many files on is read for its digest once."""

    def __init__(self) -> None:
        self._digests: dict[str, tuple[StatKey, str]] = {}

    def __call__(self, path: str) -> str | None:
        key = regular_file_key(path)
        if key is None:
            return None
        known = self._digests.get(path)
        if known is not None and known[0] == key:
            return known[1]
        digest = file_digest(path)
        if digest is not None and regular_file_key(path) == key:  # unchanged while read
            self._digests[path] = (key, digest)
        return digest


def write_sidecar(
    output: str, key: str, inputs: Mapping[str, str], assets: Sequence[str] = ()
) -> None:
    """Record that ``output`` (a regular file just written) was made by the job ``key``
    from ``inputs`` (path -> digest), with ``assets`` beside it (paths from its folder).
    Nothing is written beside a device or FIFO, nor when an asset cannot be digested."""
    output_digest = file_digest(output)
    if output_digest is None:
        return
    written = {name: file_digest(Path(output).parent / name) for name in assets}
    if None in written.values():
        return
    state = {
        "format": STATE_FORMAT,
        "version": VERSION,
        "key": key,
        "inputs": dict(inputs),
        "output": output_digest,
        "assets": written,
    }
    write_atomically(sidecar_path(output), (json.dumps(state, indent=1) + "\n").encode())


def is_up_to_date(output: str, key: str, digest: Callable[[str], str | None]) -> bool:
    """Whether ``output`` exists and its sidecar says job ``key`` made it from inputs whose
    digests (``digest(path)``) are unchanged; a missing or unreadable sidecar says no."""
    try:
        state = json.loads(sidecar_path(output).read_bytes())
    except (OSError, ValueError):
        return False
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        return False
    inputs = state.get("inputs")
    if state.get("key") != key or not isinstance(inputs, dict) or not inputs:
        return False
    if any(digest(str(path)) != value for path, value in inputs.items()):
        return False
    assets = state.get("assets", {})
    if not isinstance(assets, dict):
        return False
    folder = Path(output).parent
    if any(file_digest(folder / str(name)) != value for name, value in assets.items()):
        return False
    return file_digest(output) == state.get("output")


def prepare_report_path(path: str | os.PathLike[str]) -> None:
    """Before any work: make the report's folder (as ``batch`` makes the outputs'), or
    raise OutputError (exit status 4) when it cannot be made or the suffix is not
    .json/.jsonl."""
    target = Path(path)
    if target.suffix.lower() not in REPORT_SUFFIXES:
        raise OutputError(
            f"a report is {' or '.join(REPORT_SUFFIXES)}, not {target.suffix or '(no suffix)'}",
            file=str(path),
        )
    folder = target.parent if str(target.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(
            f"cannot write output: cannot make folder {str(folder)!r}: {err.strerror or err}",
            file=str(path),
        ) from None


def refuse_report_over_inputs(
    report: str | os.PathLike[str],
    jobs: Sequence[Any],
    manifest: str | os.PathLike[str] | None = None,
) -> None:
    """A :class:`UsageError` (exit status 2) when the report would be written over the
    manifest, a job's stroke file or character (a symlink or a hard link to one included)
    or a job's sidecar: sketchanim never overwrites its inputs, nor what it writes besides.
    ``jobs`` are the whole job list (each with ``strokes``, ``character``, ``output`` and
    ``origin``), not only a shard's: every file is checked once, and only a report that
    exists already can be an input."""
    if os.path.exists(report):
        named: dict[str, str] = {}
        if manifest is not None:
            named[str(manifest)] = "the manifest"
        for job in jobs:
            named.setdefault(job.strokes, f"the stroke file of {job.origin}")
            named.setdefault(job.character, f"the character of {job.origin}")
        for path, what in named.items():
            if same_file(report, path):
                raise UsageError(
                    f"the report {report} is {what}; sketchanim never overwrites its inputs"
                )
    name, target = Path(report).name, None
    for job in jobs:
        sidecar = sidecar_path(job.output)
        if sidecar.name != name:  # (a name compared before any path is resolved)
            continue
        target = target or os.path.realpath(report)
        if os.path.realpath(sidecar) == target:
            raise UsageError(f"the report {report} is the sidecar of {job.output} ({job.origin})")


def write_report(
    path: str | os.PathLike[str], jobs: Sequence[Mapping[str, Any]], summary: Mapping[str, Any]
) -> None:
    """Write a batch report, atomically: ``.json`` one document ``{"format", "version",
    "summary", "jobs"}``, ``.jsonl`` one job per line and a last line ``{"summary": …}``."""
    if Path(path).suffix.lower() == ".jsonl":
        lines = [json.dumps(job, sort_keys=False) for job in jobs]
        lines.append(json.dumps({"summary": summary}))
        text = "\n".join(lines) + "\n"
    else:
        document = {
            "format": REPORT_FORMAT,
            "version": VERSION,
            "summary": summary,
            "jobs": list(jobs),
        }
        text = json.dumps(document, indent=2) + "\n"
    write_atomically(path, text.encode("utf-8"))
