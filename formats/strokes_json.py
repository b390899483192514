"""The stroke file, JSON version 1 (DESIGN.md "Stroke file"), read into a :class:`Sketch`.

The JSON Schema in ``stroke_schema.json`` (printed by ``sketchanim schema``) is the
published contract; this reader checks the same rules by hand so every message can say
where the problem is (``stroke 'k1' (strokes[0].points[3])``) and, for joints, what the
closest existing names are.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.sketch import BodyLineRef, Sketch, Stroke
from sketchanim.engine.view import ORTHOGRAPHIC, PERSPECTIVE, View

from .files import read_input
from .json_text import parse_json
from .stroke_fields import (
    MAX_COORDINATE_PX,
    MAX_FPS,
    MAX_WORLD_M,
    SampleCount,
    check_samples,
    check_stroke_count,
    contacts_field,
    finite_number,
    ground_field,
    is_number,
    joint_path,
    positive,
    stroke_fields,
)

FORMAT = "sketchanim.strokes"
VERSION = 1

TOP_KEYS = {
    "format", "version", "canvas", "fps", "views", "body_lines", "strokes", "contacts", "ground",
    "extras",
}  # fmt: skip
VIEW_KEYS = {"eye", "target", "up", "projection", "ortho_height", "fov_y_deg"}
STROKE_KEYS = {
    "id", "kind", "points", "body_line", "view", "key_time", "orient", "smooth", "influence",
    "start", "time_scale", "behaviour", "period", "target", "s", "time", "u", "angle_deg",
    "extras",
    # wave curves and the space-time parameterisation (§5.3.2, §5.2.2)
    "gain", "speed",
    "loop",  # §5.3.1
    "twist",  # twist cans, a list (stroke_fields.twist_cans)
    "interpolation", "stiffness", "damping",  # elastic key lines (§4.2)
    "mapping",  # ICP re-mapping of key lines (§3.5.1)
    "track",  # keys whose body lines change over time (§4.3)
}  # fmt: skip


def stroke_schema() -> dict[str, Any]:
    """The JSON Schema of stroke files, version 1."""
    text = resources.files("sketchanim.formats").joinpath("stroke_schema.json").read_text("utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


def read_sketch_json(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> Sketch:
    """Read a stroke file (InputError naming the file and the place in it), within
    ``limits``."""
    path = Path(path)
    return read_input(path, lambda data: decode_sketch_json(data, limits=limits), limits=limits)


def decode_sketch_json(data: bytes | str, *, limits: Limits = DEFAULT_LIMITS) -> Sketch:
    """A :class:`Sketch` from the text of a stroke file; the strokes and their samples are
    counted against ``limits`` before they are made."""
    try:
        text = data.decode("utf-8-sig") if isinstance(data, bytes) else data
        document = parse_json(text)
    except UnicodeDecodeError as err:
        raise InputError(f"is not UTF-8 text ({err.reason} at byte {err.start})") from None
    except json.JSONDecodeError as err:
        raise InputError(
            f"is not valid JSON: {err.msg} at line {err.lineno} column {err.colno}"
        ) from None
    return _sketch(document, limits)


def _sketch(doc: Any, limits: Limits) -> Sketch:
    if not isinstance(doc, dict):
        raise InputError("the top level must be a JSON object")
    if doc.get("format") != FORMAT:
        raise InputError(f"'format' must be {FORMAT!r} (got {doc.get('format')!r})")
    version = doc.get("version")
    if version != VERSION or isinstance(version, bool):
        raise InputError(
            f"version {version!r} is not supported; this sketchanim reads version {VERSION}"
        )
    _no_unknown_keys(doc, TOP_KEYS, "the top level")

    width, height = 1000.0, 1000.0
    if "canvas" in doc:
        canvas = doc["canvas"]
        if not isinstance(canvas, dict):
            raise InputError("'canvas' must be an object {width, height}", where="canvas")
        _no_unknown_keys(canvas, {"width", "height"}, "canvas")
        width = positive(canvas.get("width"), "canvas.width", at_most=MAX_COORDINATE_PX)
        height = positive(canvas.get("height"), "canvas.height", at_most=MAX_COORDINATE_PX)

    fps = positive(doc["fps"], "fps", at_most=MAX_FPS) if "fps" in doc else None

    views: dict[str, View] = {}
    raw_views = doc.get("views", {})
    if not isinstance(raw_views, dict):
        raise InputError("'views' must be an object of named views", where="views")
    for name, spec in raw_views.items():
        views[name] = _view(name, spec, width, height)

    body_lines: dict[str, BodyLineRef] = {}
    raw_lines = doc.get("body_lines", {})
    if not isinstance(raw_lines, dict):
        raise InputError("'body_lines' must be an object of named body lines", where="body_lines")
    for name, spec in raw_lines.items():
        ref = joint_path(spec, f"body_lines.{name}")
        if ref is None:
            raise InputError(
                "a named body line is {from, to} or a joint list", where=f"body_lines.{name}"
            )
        body_lines[name] = ref

    raw_strokes = doc.get("strokes")
    if not isinstance(raw_strokes, list):
        raise InputError("'strokes' must be a list", where="strokes")
    if not raw_strokes:
        raise InputError("the file has no strokes", where="strokes")
    check_stroke_count(limits, len(raw_strokes), where="strokes")
    strokes = []
    seen: dict[str, int] = {}
    count = SampleCount(limits)
    for index, raw in enumerate(raw_strokes):
        stroke = _stroke(raw, index, count)
        if stroke.id in seen:
            raise InputError(
                f"id {stroke.id!r} is also the id of strokes[{seen[stroke.id]}]",
                where=stroke.where,
            )
        seen[stroke.id] = index
        strokes.append(stroke)
    return Sketch(
        canvas=(width, height),
        fps=fps,
        views=views,
        body_lines=body_lines,
        strokes=tuple(strokes),
        contacts=contacts_field(doc.get("contacts", [])),
        ground=ground_field(doc["ground"]) if "ground" in doc else None,
    )


def _view(name: str, spec: Any, width: float, height: float) -> View:
    where = f"views.{name}"
    if not isinstance(spec, dict):
        raise InputError("a view must be an object", where=where)
    _no_unknown_keys(spec, VIEW_KEYS, where)
    for key in ("eye", "target"):
        if key not in spec:
            raise InputError(f"a view needs {key!r}", where=where)
    eye = _vec3(spec["eye"], f"{where}.eye")
    target = _vec3(spec["target"], f"{where}.target")
    up = _vec3(spec.get("up", [0.0, 1.0, 0.0]), f"{where}.up")
    has_ortho, has_fov = "ortho_height" in spec, "fov_y_deg" in spec
    projection = spec.get("projection")
    if projection is None:
        if has_ortho == has_fov:
            raise InputError(
                "give either 'ortho_height' (orthographic) or 'fov_y_deg' (perspective), "
                "not both or neither",
                where=where,
            )
        projection = ORTHOGRAPHIC if has_ortho else PERSPECTIVE
    if projection not in (ORTHOGRAPHIC, PERSPECTIVE):
        raise InputError(
            f"projection must be 'orthographic' or 'perspective' (got {projection!r})",
            where=f"{where}.projection",
        )
    ortho_height = fov_y = None
    if projection == ORTHOGRAPHIC:
        if not has_ortho:
            raise InputError("an orthographic view needs 'ortho_height'", where=where)
        if has_fov:
            raise InputError("an orthographic view takes no 'fov_y_deg'", where=where)
        ortho_height = positive(spec["ortho_height"], f"{where}.ortho_height", at_most=MAX_WORLD_M)
    else:
        if not has_fov:
            raise InputError("a perspective view needs 'fov_y_deg'", where=where)
        if has_ortho:
            raise InputError("a perspective view takes no 'ortho_height'", where=where)
        fov = finite_number(spec["fov_y_deg"], f"{where}.fov_y_deg")
        if not 0.0 < fov < 180.0:
            raise InputError("fov_y_deg must be in (0, 180)", where=f"{where}.fov_y_deg")
        fov_y = math.radians(fov)
    try:
        return View(name, eye, target, up, projection, ortho_height, fov_y, width, height)
    except InputError as err:
        raise InputError(err.message.split(": ", 1)[-1], where=where) from None


def _stroke(raw: Any, index: int, count: SampleCount) -> Stroke:
    path = f"strokes[{index}]"
    if not isinstance(raw, dict):
        raise InputError("a stroke must be an object", where=path)
    stroke_id = raw.get("id", f"stroke{index}")
    if not isinstance(stroke_id, str) or not stroke_id:
        raise InputError("'id' must be a non-empty string", where=f"{path}.id")

    def where(sub: str = "") -> str:
        return f"stroke {stroke_id!r} ({path}{sub})"

    unknown = sorted(set(raw) - STROKE_KEYS)
    if unknown:
        raise InputError(f"unknown field {unknown[0]!r}", where=where())
    fields = stroke_fields(raw, lambda key: where(f".{key}"))

    if "points" not in raw:
        raise InputError("the stroke has no 'points'", where=where())
    rows = raw["points"]
    if not isinstance(rows, list):
        raise InputError("'points' must be a list of [x, y, t] rows", where=where(".points"))
    if not rows:
        raise InputError("the stroke has no samples", where=where(".points"))
    count.add(len(rows), where(".points"))
    widths = set()
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) not in (3, 4) or not all(map(is_number, row)):
            raise InputError(
                "a point is [x, y, t] or [x, y, t, pressure] (numbers)",
                where=where(f".points[{i}]"),
            )
        widths.add(len(row))
    if len(widths) > 1:
        raise InputError(
            "points mix [x, y, t] and [x, y, t, pressure] rows", where=where(".points")
        )
    table = np.array(rows, dtype=np.float64)

    def sample_where(i: int) -> str:
        return where(f".points[{i}]")

    pressure = table[:, 3] if table.shape[1] == 4 else None
    check_samples(table[:, :2], table[:, 2], sample_where, pressure)
    return Stroke(
        id=stroke_id,
        points=table[:, :2],
        times=table[:, 2],
        pressure=pressure,
        where=where(),
        sample_where=sample_where,
        **fields,
    )


def _no_unknown_keys(obj: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(obj) - allowed)
    if unknown:
        raise InputError(f"unknown field {unknown[0]!r}", where=where)


def _vec3(value: Any, where: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise InputError("must be three numbers [x, y, z]", where=where)
    x, y, z = (finite_number(v, where) for v in value)
    if max(abs(x), abs(y), abs(z)) > MAX_WORLD_M:
        raise InputError(
            f"must be within {MAX_WORLD_M:g} m of the origin (got [{x:.6g}, {y:.6g}, {z:.6g}])",
            where=where,
        )
    return (x, y, z)
