"""The stroke fields every stroke format shares, checked once for all of them.

A JSON stroke writes them as typed values (``"key_time": 0.5``, ``"smooth": true``), an SVG
element as ``data-*`` attribute text (``data-key-time="0.5"``, ``data-smooth="true"``); the
rules and the messages are the same, so they live here. Each reader says where a field is
(``stroke 'k1' (strokes[0].key_time)``, ``stroke 'k1' (<path id='k1'> data-key-time)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from sketchanim.engine.analysis import BEHAVIOURS
from sketchanim.engine.errors import InputError
from sketchanim.engine.sketch import AUTO, KINDS, ORIENT_AS_DRAWN, ORIENT_AUTO, BodyLineRef

#: The fields :func:`stroke_fields` reads, by their JSON names (SVG: ``data-`` + the name
#: with ``-`` for ``_``).
FIELDS = (
    "kind", "body_line", "view", "key_time", "orient", "smooth", "behaviour", "start",
    "time_scale", "influence", "period",
)  # fmt: skip

#: Where a field is in the file, for messages: called with the field's JSON name.
Place = Callable[[str], str]


def stroke_fields(values: Mapping[str, Any], place: Place, *, text: bool = False) -> dict[str, Any]:
    """The :class:`~sketchanim.engine.sketch.Stroke` keyword arguments a stroke's fields give.

    Parameters
    ----------
    values : mapping of JSON field name -> value
        The fields as written; absent ones take their defaults (``kind`` ``auto``,
        ``orient`` ``auto``, ``smooth`` off, ``start`` 0, ``time_scale`` 1).
    place : callable
        Where a field is, for messages.
    text : bool
        The values are attribute text (SVG): numbers and ``smooth`` are parsed from it,
        and names are stripped of surrounding white space.

    Returns
    -------
    dict
        ``kind``, ``body_line``, ``view``, ``key_time``, ``orient``, ``smooth``,
        ``behaviour``, ``start``, ``time_scale`` (``influence`` and ``period``, fields of
        kinds not animated yet, are checked but not kept).

    Raises
    ------
    InputError
        Located at the first bad field.
    """
    kind = values.get("kind", AUTO)
    if kind not in KINDS:
        raise InputError(f"unknown kind {kind!r}; kinds: {', '.join(KINDS)}", where=place("kind"))
    fields: dict[str, Any] = {"kind": kind}
    if "body_line" in values:
        fields["body_line"] = body_line_ref(values["body_line"], place("body_line"), text=text)
    if "view" in values:
        view = values["view"].strip() if text else values["view"]
        if not isinstance(view, str) or not view:
            raise InputError("'view' must be a view name", where=place("view"))
        fields["view"] = view
    if "key_time" in values:
        fields["key_time"] = _not_negative(values["key_time"], "key_time", place, text)
    orient = values.get("orient", ORIENT_AUTO)
    if orient not in (ORIENT_AUTO, ORIENT_AS_DRAWN):
        raise InputError("orient must be 'auto' or 'as-drawn'", where=place("orient"))
    fields["orient"] = orient
    if "smooth" in values:
        fields["smooth"] = _smooth(values["smooth"], place("smooth"), text)
    behaviour = values.get("behaviour")
    if behaviour is not None and behaviour not in BEHAVIOURS:
        raise InputError(
            f"behaviour must be one of {', '.join(BEHAVIOURS)} (got {behaviour!r})",
            where=place("behaviour"),
        )
    fields["behaviour"] = behaviour
    if "start" in values:
        fields["start"] = _not_negative(values["start"], "start", place, text)
    if "time_scale" in values:
        fields["time_scale"] = positive(values["time_scale"], place("time_scale"), text=text)
    for key in ("influence", "period"):
        if key in values:
            positive(values[key], place(key), text=text)
    return fields


def body_line_ref(value: Any, where: str, *, text: bool = False) -> BodyLineRef:
    """A stroke's body line as written: text (a name, ``auto``, ``FROM:TO`` or ``A,B,C``,
    kept for the engine to read against the skeleton), ``{"from", "to"}`` or a joint list."""
    if isinstance(value, str):
        spec = value.strip() if text else value
        if not spec:
            raise InputError("'body_line' must not be empty", where=where)
        return BodyLineRef(spec=spec)
    ref = joint_path(value, where)
    if ref is None:
        raise InputError("'body_line' is a name, {from, to} or a joint list", where=where)
    return ref


def joint_path(value: Any, where: str) -> BodyLineRef | None:
    """``{"from": A, "to": B}`` or ``[A, B, …]`` as a reference; None for anything else."""
    if isinstance(value, dict):
        unknown = sorted(set(value) - {"from", "to"})
        if unknown:
            raise InputError(f"unknown field {unknown[0]!r}", where=where)
        for key in ("from", "to"):
            if not isinstance(value.get(key), str) or not value.get(key):
                raise InputError(f"{key!r} must be a joint name", where=where)
        return BodyLineRef(from_joint=value["from"], to_joint=value["to"])
    if isinstance(value, list):
        if len(value) < 2 or not all(isinstance(n, str) and n for n in value):
            raise InputError("a joint list needs at least two joint names", where=where)
        return BodyLineRef(joints=tuple(value))
    return None


def is_number(value: Any) -> bool:
    """A JSON number (a boolean is not one)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def finite_number(value: Any, where: str, *, text: bool = False) -> float:
    """A finite number: a JSON number, or with ``text`` the decimal text of one."""
    if text and isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            raise InputError("must be a finite number", where=where) from None
    elif not text and is_number(value):
        number = float(value)
    else:
        raise InputError("must be a finite number", where=where)
    if not math.isfinite(number):
        raise InputError("must be a finite number", where=where)
    return number


def positive(value: Any, where: str, *, text: bool = False) -> float:
    """A finite number greater than 0."""
    number = finite_number(value, where, text=text)
    if not number > 0:
        raise InputError("must be positive", where=where)
    return number


def _not_negative(value: Any, name: str, place: Place, text: bool) -> float:
    number = finite_number(value, place(name), text=text)
    if number < 0:
        raise InputError(f"{name} must not be negative", where=place(name))
    return number


def _smooth(value: Any, where: str, text: bool) -> int:
    """``true`` (one Hermite segment), ``false`` (0) or a number of segments ≥ 1."""
    if text and isinstance(value, str):
        word = value.strip().lower()
        value = {"true": True, "false": False}.get(word, int(word) if word.isdecimal() else None)
    if isinstance(value, bool):
        return 1 if value else 0
    if isinstance(value, int) and value >= 1:
        return value
    raise InputError("smooth is true, false or a number of Hermite segments (≥ 1)", where=where)
