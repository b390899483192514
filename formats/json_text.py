"""JSON text from anywhere, parsed: :func:`parse_json`, which the stroke readers and the
format sniffing share. numpy-free, so that ``batch`` can look into a file while it plans
its jobs."""

from __future__ import annotations

import json
import math
import re
from typing import Any

from sketchanim.engine.errors import InputError

#: How deep the message about JSON nested too deeply for the parser looks (a stroke file
#: nests four levels; Python's JSON parser stops near a thousand).
MAX_JSON_DEPTH = 500


def parse_json(text: str) -> Any:
    """``json.loads`` for files from anywhere: an integer too large for a float reads as an
    infinite float (refused later as not a finite number, where it is), and nesting too
    deep for the parser is an InputError at the place it gets too deep. A
    :class:`json.JSONDecodeError` is left for the caller to word."""
    try:
        return json.loads(text, parse_int=_json_int)
    except RecursionError:
        raise InputError(_too_deep(text)) from None


def _json_int(digits: str) -> int | float:
    """A JSON integer: a Python int where a float can hold it (so counts stay integers),
    else infinity (``float`` takes any length of digits; ``int`` refuses long ones)."""
    value = float(digits)
    return value if math.isinf(value) else int(digits)


_JSON_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|[\[\]{}]')


def _too_deep(text: str) -> str:
    """Where arrays and objects first nest more than :data:`MAX_JSON_DEPTH` deep; the scan
    stops there, so it costs no more than the parser's own reading did."""
    depth = 0
    for match in _JSON_TOKEN.finditer(text):
        token = match.group()
        if token in "[{":
            depth += 1
            if depth > MAX_JSON_DEPTH:
                pos = match.start()
                line = text.count("\n", 0, pos) + 1
                column = pos - text.rfind("\n", 0, pos)
                return (
                    f"is not valid JSON: arrays and objects nest more than {MAX_JSON_DEPTH} "
                    f"deep (at line {line} column {column}), deeper than the JSON reader follows"
                )
        elif token in "]}":
            depth -= 1
    return "is not valid JSON: arrays and objects nest deeper than the JSON reader follows"
