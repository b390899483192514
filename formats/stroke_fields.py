"""The stroke fields every stroke format shares, checked once for all of them.

A JSON stroke writes them as typed values (``"key_time": 0.5``, ``"smooth": true``), an SVG
element as ``data-*`` attribute text (``data-key-time="0.5"``, ``data-smooth="true"``); the
rules and the messages are the same, so they live here. Each reader says where a field is
(``stroke 'k1' (strokes[0].key_time)``, ``stroke 'k1' (<path id='k1'> data-key-time)``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sketchanim.engine.analysis import BEHAVIOURS
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits, check_limit
from sketchanim.engine.sketch import (
    AUTO,
    INTERPOLATIONS,
    KEY,
    KINDS,
    MAPPINGS,
    ORIENT_AS_DRAWN,
    ORIENT_AUTO,
    SPACE_TIME,
    SPEED_AS_DRAWN,
    SPEEDS,
    BodyLineRef,
    Contact,
    FloatArray,
)
from sketchanim.engine.smoothing import FIT_SAMPLES
from sketchanim.engine.twist import TwistCan

#: Canvas coordinates (pixels) a stroke file may hold, either way from the origin: a
#: billion pixels is beyond any drawing, and the engine's arithmetic on such numbers
#: (differences, squares, products with a view's scale) stays far from overflowing.
MAX_COORDINATE_PX = 1e9
#: Times (seconds) a stroke file may hold, either way from 0 (31,700 years); products of
#: two of them (a time by a time scale) stay far from overflowing too.
MAX_SECONDS = 1e12
#: Metres a view's eye, target or height may measure, either way from the origin.
MAX_WORLD_M = 1e9
#: The largest frame rate a stroke file may ask for (as ``--fps``).
MAX_FPS = 10_000.0
#: Hermite segments a smoothed stroke may ask for: the fit is made against the stroke
#: resampled at FIT_SAMPLES points, and each segment is fitted to four of them at least
#: (two unknowns a coordinate a segment; more would make the fit underdetermined).
MAX_SMOOTH_SEGMENTS = FIT_SAMPLES // 4

#: The fields :func:`stroke_fields` reads, by their JSON names (SVG: ``data-`` + the name
#: with ``-`` for ``_``).
FIELDS = (
    "kind", "body_line", "view", "key_time", "orient", "smooth", "behaviour", "start",
    "time_scale", "influence",
    # wave curves and the space-time parameterisation (§5.3.2, §5.2.2)
    "period", "gain", "speed",
    "loop",  # §5.3.1: looping key lines
    "twist",  # twist cans (§4.3.1, §5.3.3): a list in JSON, "s angle; s u angle" in SVG
    "interpolation", "stiffness", "damping",  # elastic key lines (§4.2)
    "mapping",  # ICP re-mapping of key lines (§3.5.1)
    "track",  # keys whose body lines change over time (§4.3)
)  # fmt: skip

#: The largest amplitude scale a wave may ask for (either sign): its angles are multiplied
#: by it, and a hundred times a drawn wave is already a line wound round many turns.
MAX_GAIN = 100.0

#: The stiffest spring (1/s²) an elastic line may ask for: a natural frequency of 1000
#: rad/s, which the fixed-step simulation integrates in sub-steps (a few hundred a frame
#: at most); far stiffer than any visible swing.
MAX_STIFFNESS = 1e6
#: The strongest damper (1/s): ten thousand times the line's velocity, a line that
#: creeps toward its keys; beyond it the simulation's steps gain nothing visible.
MAX_DAMPING = 1e4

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
        ``behaviour``, ``start``, ``time_scale``, ``period``, ``gain``, ``speed``,
        ``influence``, ``loop``, ``loop_period``, ``twist``, ``interpolation``,
        ``stiffness``, ``damping``, ``mapping`` and ``track``, where given.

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
    # §5.3.1: over-sketched keys and looping key lines
    if "influence" in values:
        fields["influence"] = positive(values["influence"], place("influence"), text=text)
    if "loop" in values:
        fields["loop"], fields["loop_period"] = loop_field(values["loop"], place, text)
    fields.update(_wave_fields(values, place, text))
    if "twist" in values:
        fields["twist"] = twist_cans(values["twist"], kind, place, text=text)
    fields.update(_elastic_fields(values, place, text))
    if "mapping" in values:
        fields["mapping"] = _choice(values["mapping"], "mapping", MAPPINGS, place, text)
    if "track" in values:
        fields["track"] = _track(values["track"], kind, place("track"), text)
    return fields


def _choice(value: Any, name: str, choices: tuple[str, ...], place: Place, text: bool) -> str:
    """A field that names one of ``choices`` (SVG text stripped of surrounding space)."""
    word = value.strip() if text and isinstance(value, str) else value
    if word not in choices:
        raise InputError(
            f"{name} must be one of {', '.join(choices)} (got {word!r})", where=place(name)
        )
    return str(word)


def _track(value: Any, kind: str, where: str, text: bool) -> str:
    """A key stroke's track name (§4.3): a non-empty name, on a stroke of kind ``key``."""
    name = value.strip() if text and isinstance(value, str) else value
    if not isinstance(name, str) or not name:
        raise InputError("'track' must be a track name (a non-empty string)", where=where)
    if kind != KEY:
        raise InputError(
            f'a track holds key strokes; this stroke is of kind {kind!r} (give it "kind": "key")',
            where=where,
        )
    return name


def _elastic_fields(values: Mapping[str, Any], place: Place, text: bool) -> dict[str, Any]:
    """``interpolation`` (``polar`` or ``elastic``), ``stiffness`` (1/s², > 0) and
    ``damping`` (1/s, ≥ 0) of a key's body line (§4.2), where given."""
    fields: dict[str, Any] = {}
    if "interpolation" in values:
        fields["interpolation"] = _choice(
            values["interpolation"], "interpolation", INTERPOLATIONS, place, text
        )
    if "stiffness" in values:
        fields["stiffness"] = positive(
            values["stiffness"], place("stiffness"), text=text, at_most=MAX_STIFFNESS
        )
    if "damping" in values:
        damping = finite_number(values["damping"], place("damping"), text=text)
        if not 0 <= damping <= MAX_DAMPING:
            raise InputError(
                f"damping must be within 0 to {MAX_DAMPING:g} (got {damping:.6g})",
                where=place("damping"),
            )
        fields["damping"] = damping
    return fields


def _wave_fields(values: Mapping[str, Any], place: Place, text: bool) -> dict[str, Any]:
    """``period`` (seconds, > 0), ``gain`` (a number within ±:data:`MAX_GAIN`) and
    ``speed`` (``as-drawn`` or ``uniform``), where given."""
    fields: dict[str, Any] = {}
    if "period" in values:
        fields["period"] = positive(values["period"], place("period"), text=text)
    if "gain" in values:
        gain = finite_number(values["gain"], place("gain"), text=text)
        if abs(gain) > MAX_GAIN:
            raise InputError(
                f"gain must be within ±{MAX_GAIN:g} (got {gain:.6g})", where=place("gain")
            )
        fields["gain"] = gain
    speed = values.get("speed", SPEED_AS_DRAWN)
    speed = speed.strip() if text and isinstance(speed, str) else speed
    if speed not in SPEEDS:
        raise InputError(
            f"speed must be one of {', '.join(SPEEDS)} (got {speed!r})", where=place("speed")
        )
    fields["speed"] = speed
    return fields


def loop_field(value: Any, place: Place, text: bool) -> tuple[bool, float | None]:
    """``loop``: ``true``/``false``, or ``{"period": seconds}`` (JSON); ``true``, ``false``
    or a period in seconds (SVG ``data-loop`` text). Returns (loops, period or None)."""
    where = place("loop")
    if text and isinstance(value, str):
        word = value.strip().lower()
        if word in ("true", "false"):
            return word == "true", None
        try:
            return True, positive(word, where, text=True)
        except InputError:
            raise InputError(
                "data-loop is true, false or a period in seconds (a positive number)", where=where
            ) from None
    if isinstance(value, bool):
        return value, None
    if isinstance(value, dict):
        unknown = sorted(set(value) - {"period"})
        if unknown:
            raise InputError(f"unknown field {unknown[0]!r} (loop takes 'period')", where=where)
        if "period" not in value:
            return True, None
        return True, positive(value["period"], place("loop.period"))
    raise InputError('loop is true, false or {"period": seconds}', where=where)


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


def positive(value: Any, where: str, *, text: bool = False, at_most: float = MAX_SECONDS) -> float:
    """A finite number greater than 0 and at most ``at_most`` (default
    :data:`MAX_SECONDS`, which also bounds the sizes and counts no time is: a frame rate)."""
    number = finite_number(value, where, text=text)
    if not number > 0:
        raise InputError("must be positive", where=where)
    if number > at_most:
        raise InputError(f"must be at most {at_most:g} (got {number:.6g})", where=where)
    return number


def _not_negative(value: Any, name: str, place: Place, text: bool) -> float:
    number = finite_number(value, place(name), text=text)
    if number < 0:
        raise InputError(f"{name} must not be negative", where=place(name))
    if number > MAX_SECONDS:
        raise InputError(
            f"{name} must be at most {MAX_SECONDS:g} s (got {number:.6g})", where=place(name)
        )
    return number


def _smooth(value: Any, where: str, text: bool) -> int:
    """``true`` (one Hermite segment), ``false`` (0) or a number of segments from 1 to
    :data:`MAX_SMOOTH_SEGMENTS`."""
    if text and isinstance(value, str):
        word = value.strip().lower()
        number: Any = None
        if word.isascii() and word.isdecimal():
            # Long digit strings are refused by size, not converted (int() refuses them).
            number = int(word) if len(word) <= 18 else math.inf
        value = {"true": True, "false": False}.get(word, number)
    if isinstance(value, bool):
        return 1 if value else 0
    if (isinstance(value, int) or value == math.inf) and value >= 1:
        if value > MAX_SMOOTH_SEGMENTS:
            shown = "an unbounded number of" if value == math.inf else str(value)
            raise InputError(
                f"smooth asks for {shown} Hermite segments; a smoothed stroke takes at most "
                f"{MAX_SMOOTH_SEGMENTS} (the fit is made against {FIT_SAMPLES} points along "
                "the stroke, at least four a segment)",
                where=where,
            )
        return int(value)
    raise InputError("smooth is true, false or a number of Hermite segments (≥ 1)", where=where)


# Twist cans (§4.3.1, §5.3.3) ------------------------------------------------------------

#: The kinds of stroke that carry twist cans.
TWIST_KINDS = (KEY, SPACE_TIME, AUTO)
#: Twist cans one stroke may hold (an animator places a handful).
MAX_TWIST_CANS = 10_000
#: The largest twist angle, either way (degrees): far beyond any twist, and still exact.
MAX_TWIST_DEG = 1e6
#: The fields of one can in JSON.
CAN_KEYS = ("s", "u", "angle")


def twist_cans(value: Any, kind: str, place: Place, *, text: bool = False) -> tuple[TwistCan, ...]:
    """A stroke's twist cans, the angles turned to radians.

    JSON: a list of ``{"s": …, "angle": degrees}`` (a key line) or ``{"s": …, "u": …,
    "angle": degrees}`` (a space-time curve), ``s`` and ``u`` in [0, 1]. SVG
    (``data-twist``, ``text``): ``;``-separated entries of ``s angle`` or ``s u angle``
    (numbers separated by spaces or commas). Each can is located as
    ``twist[i].s`` (JSON) or ``data-twist[i]`` (SVG) in messages.
    """
    if kind not in TWIST_KINDS:
        raise InputError(
            f"twist cans go on key, space-time or auto strokes, not on a {kind!r} stroke",
            where=place("twist"),
        )
    entries: list[dict[str, Any]] = []
    if text:
        if not isinstance(value, str):
            raise InputError("must be text", where=place("twist"))
        for i, entry in enumerate(part for part in value.split(";") if part.strip()):
            numbers = [n for n in re.split(r"[\s,]+", entry.strip()) if n]
            if len(numbers) not in (2, 3):
                raise InputError(
                    f"a twist can is 's angle' or 's u angle' (got {entry.strip()!r})",
                    where=place(f"twist[{i}]"),
                )
            keys = ("s", "angle") if len(numbers) == 2 else CAN_KEYS
            entries.append(dict(zip(keys, numbers, strict=True)))
    else:
        if not isinstance(value, list):
            raise InputError(
                "'twist' is a list of cans {s, angle} (or {s, u, angle} on a space-time curve)",
                where=place("twist"),
            )
        for i, entry in enumerate(value):
            if not isinstance(entry, dict):
                raise InputError(
                    "a twist can is an object {s, angle} or {s, u, angle}",
                    where=place(f"twist[{i}]"),
                )
            unknown = sorted(set(entry) - set(CAN_KEYS))
            if unknown:
                raise InputError(f"unknown field {unknown[0]!r}", where=place(f"twist[{i}]"))
            entries.append(entry)
    if len(entries) > MAX_TWIST_CANS:
        raise InputError(
            f"{len(entries)} twist cans; a stroke takes at most {MAX_TWIST_CANS}",
            where=place("twist"),
        )
    cans = []
    for i, entry in enumerate(entries):
        at = place(f"twist[{i}]") if text else None

        def where(key: str, i: int = i, at: str | None = at) -> str:
            return at or place(f"twist[{i}].{key}")

        for key in ("s", "angle"):
            if key not in entry:
                raise InputError(f"a twist can needs {key!r}", where=at or place(f"twist[{i}]"))
        s = _unit_interval(entry["s"], "s", where("s"), text)
        u = _unit_interval(entry["u"], "u", where("u"), text) if "u" in entry else None
        angle = finite_number(entry["angle"], where("angle"), text=text)
        if abs(angle) > MAX_TWIST_DEG:
            raise InputError(
                f"angle must be within {MAX_TWIST_DEG:g} degrees either way (got {angle:.6g})",
                where=where("angle"),
            )
        cans.append(TwistCan(s=s, angle=math.radians(angle), u=u))
    return tuple(cans)


def _unit_interval(value: Any, name: str, where: str, text: bool) -> float:
    number = finite_number(value, where, text=text)
    if not 0.0 <= number <= 1.0:
        raise InputError(f"{name} must be in [0, 1] (got {number:.6g})", where=where)
    return number


# Samples and their numbers ---------------------------------------------------------------


def check_samples(
    points: FloatArray,
    times: FloatArray,
    where_of: Callable[[int], str],
    pressure: FloatArray | None = None,
) -> None:
    """Refuse the first sample (located by ``where_of(i)``) with a coordinate, time or
    pressure that is not finite, a coordinate beyond :data:`MAX_COORDINATE_PX` or a time
    beyond :data:`MAX_SECONDS`."""
    columns = [points.reshape(len(times), -1), times.reshape(-1, 1)]
    if pressure is not None:
        columns.append(pressure.reshape(-1, 1))
    table = np.hstack(columns)
    bad = ~np.isfinite(table).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError("not a finite number (NaN or infinity)", where=where_of(i))
    for values, bound, unit in (
        (points, MAX_COORDINATE_PX, "px"),
        (times, MAX_SECONDS, "s"),
    ):
        outside = np.abs(values.reshape(len(times), -1)).max(axis=1, initial=0.0) > bound
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            value = values.reshape(len(times), -1)[i]
            worst = float(value.flat[np.argmax(np.abs(value))])
            what = "a coordinate" if unit == "px" else "the time"
            raise InputError(
                f"{what} is {worst:.6g} {unit}; sketchanim reads at most {bound:g} {unit} "
                "either way from 0",
                where=where_of(i),
            )


@dataclass
class SampleCount:
    """The samples a stroke file holds, counted as its strokes are read, so each stroke's
    and the file's total are checked against the limits before the samples are made."""

    limits: Limits = DEFAULT_LIMITS
    total: int = 0

    def room(self) -> int:
        """How many samples the file may still hold."""
        return self.limits.max_samples - self.total

    def check(self, n_samples: float, where: str) -> None:
        """InputError when a stroke of ``n_samples`` (located at ``where``) is past the
        limit, on its own or with the file's strokes so far."""
        check_limit(self.limits, "max_samples", n_samples, what="the stroke", where=where)
        check_limit(
            self.limits,
            "max_samples",
            self.total + n_samples,
            what="with the strokes before it, the file",
            where=where,
        )

    def add(self, n_samples: float, where: str) -> None:
        """:meth:`check` a stroke of ``n_samples``, then count it."""
        self.check(n_samples, where)
        self.total += int(n_samples)


def check_stroke_count(limits: Limits, n_strokes: float, where: str | None = None) -> None:
    """Refuse a file of more strokes than ``limits`` allow, before they are read."""
    check_limit(limits, "max_strokes", n_strokes, what="the file", where=where)


# JSON -------------------------------------------------------------------------------------


def ground_field(value: Any) -> float:
    """The top-level ``"ground"``: the canvas row (pixels, +y down) of the ground line, a
    finite number within :data:`MAX_COORDINATE_PX` of 0."""
    number = finite_number(value, "ground")
    if abs(number) > MAX_COORDINATE_PX:
        raise InputError(
            f"is {number:.6g} px; sketchanim reads at most {MAX_COORDINATE_PX:g} px either way "
            "from 0",
            where="ground",
        )
    return number


CONTACT_KEYS = ("joint", "from", "to")

MAX_CONTACTS = 10_000


def contacts_field(value: Any) -> tuple[Contact, ...]:
    """The top-level ``"contacts"``: a list of ``{"joint", "from", "to"}`` (seconds,
    ``0 <= from < to``); the joint and the clip's span are checked against the character
    when the clip is made (:func:`sketchanim.engine.contacts.resolve_contacts`)."""
    if not isinstance(value, list):
        raise InputError("'contacts' must be a list of {joint, from, to}", where="contacts")
    if len(value) > MAX_CONTACTS:
        raise InputError(f"at most {MAX_CONTACTS} contacts are allowed", where="contacts")
    contacts = []
    for index, raw in enumerate(value):
        where = f"contacts[{index}]"
        if not isinstance(raw, dict):
            raise InputError("a contact must be an object {joint, from, to}", where=where)
        unknown = sorted(set(raw) - set(CONTACT_KEYS))
        if unknown:
            raise InputError(f"unknown field {unknown[0]!r}", where=where)
        for key in CONTACT_KEYS:
            if key not in raw:
                raise InputError(f"a contact needs {key!r}", where=where)
        joint = raw["joint"]
        if not isinstance(joint, str) or not joint:
            raise InputError("must be a joint name", where=f"{where}.joint")
        start = finite_number(raw["from"], f"{where}.from")
        end = finite_number(raw["to"], f"{where}.to")
        if start < 0:
            raise InputError("must not be negative", where=f"{where}.from")
        if not end > start:
            raise InputError(f"must be after 'from' ({start:g} s)", where=f"{where}.to")
        contacts.append(Contact(joint=joint, start=start, end=end, where=where))
    return tuple(contacts)
