"""The drawings of a Quick, Draw! raw file: how many it holds (:func:`count_drawings`)
and the one asked for (:func:`pick_drawing`), parsed but not yet read into strokes
(:mod:`~sketchanim.formats.strokes_quickdraw` does that). numpy-free: ``batch --drawings``
counts a dataset's drawings while it plans its jobs, before any worker starts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits

from .files import read_input
from .json_text import parse_json


def count_drawings_quickdraw(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> int:
    """How many drawings a Quick, Draw! file holds (InputError naming the file when it
    cannot be read or parsed, or is larger than ``limits`` allow)."""
    return read_input(Path(path), count_drawings, limits=limits)


def count_drawings(data: bytes | str) -> int:
    """How many drawings a Quick, Draw! raw file holds: the length of its JSON array (one
    object: 1), or its non-blank lines (ndjson, which is not parsed line by line)."""
    text = decode_text(data)
    document = drawings_in(text)
    if document is None:
        return sum(1 for line in text.splitlines() if line.strip())
    return len(document)


def decode_text(data: bytes | str) -> str:
    """A Quick, Draw! file's text (UTF-8, a byte order mark allowed)."""
    try:
        return data.decode("utf-8-sig") if isinstance(data, bytes) else data
    except UnicodeDecodeError as err:
        raise InputError(f"is not UTF-8 text ({err.reason} at byte {err.start})") from None


def drawings_in(text: str) -> list[Any] | None:
    """The drawings of a JSON file (one drawing: a list of one), or None for ndjson."""
    try:
        document = parse_json(text)
    except json.JSONDecodeError as err:
        if text.lstrip().startswith("["):
            raise InputError(
                f"is not valid JSON: {err.msg} at line {err.lineno} column {err.colno}"
            ) from None
        return None
    if isinstance(document, dict):
        document = [document]
    if not isinstance(document, list):
        raise InputError("the top level must be a JSON array of drawings or one drawing")
    return document


def pick_drawing(text: str, drawing: int) -> tuple[Any, int]:
    """Drawing ``drawing`` of the file and how many drawings it holds."""
    document = drawings_in(text)
    if document is None:
        return _pick_line(text, drawing)
    _check_range(drawing, len(document))
    return document[drawing], len(document)


def _pick_line(text: str, drawing: int) -> tuple[Any, int]:
    """Drawing ``drawing`` of an ndjson file: only that line is parsed, so a large file
    reads quickly."""
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
    _check_range(drawing, len(lines))
    number, line = lines[drawing]
    try:
        return parse_json(line), len(lines)
    except InputError as err:
        raise InputError(f"line {number} {err.message}") from None
    except json.JSONDecodeError as err:
        raise InputError(
            f"line {number} is not valid JSON: {err.msg} at column {err.colno}"
        ) from None


def _check_range(drawing: int, count: int) -> None:
    if count == 0:
        raise InputError("the file has no drawings")
    if not 0 <= drawing < count:
        held = "1 drawing (0)" if count == 1 else f"{count} drawings (0 to {count - 1})"
        raise InputError(f"there is no drawing {drawing}: the file has {held}")
