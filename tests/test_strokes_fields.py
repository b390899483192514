"""The stroke fields JSON and SVG share are checked once (formats/stroke_fields.py): the same
value is refused with the same message in both, each located in its own file's terms."""

from __future__ import annotations

import json

import pytest

from sketchanim.engine.errors import InputError
from sketchanim.engine.sketch import BodyLineRef
from sketchanim.formats.strokes_json import decode_sketch_json
from sketchanim.formats.strokes_svg import decode_sketch_svg

#: field, a bad JSON value, the same mistake as SVG attribute text, the message both give.
BAD = [
    ("kind", "squiggle", "squiggle", "unknown kind 'squiggle'; kinds: key, space-time, wave, "
     "twist, reference, auto"),
    ("key_time", -1, "-1", "key_time must not be negative"),
    ("key_time", "soon", "soon", "must be a finite number"),
    ("start", -2, "-2", "start must not be negative"),
    ("time_scale", 0, "0", "must be positive"),
    ("orient", "backwards", "backwards", "orient must be 'auto' or 'as-drawn'"),
    ("smooth", 0, "0", "smooth is true, false or a number of Hermite segments (≥ 1)"),
    ("smooth", "²", "²", "smooth is true, false or a number of Hermite segments (≥ 1)"),
    ("behaviour", "hover", "hover", "behaviour must be one of path, bounce, roll (got 'hover')"),
    ("view", "", " ", "'view' must be a view name"),
    ("body_line", "", " ", "'body_line' must not be empty"),
]  # fmt: skip


def json_stroke(**fields):
    stroke = {"id": "p", "points": [[0, 0, 0], [10, 0, 0.5], [20, 5, 1]], **fields}
    return json.dumps({"format": "sketchanim.strokes", "version": 1, "strokes": [stroke]})


def svg_stroke(**attributes):
    text = " ".join(f'data-{k.replace("_", "-")}="{v}"' for k, v in attributes.items())
    return (
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">'
        f"<polyline id='p' points='0,0 10,0 20,5' data-times='0 0.5 1' {text}/></svg>"
    )


@pytest.mark.parametrize("field, value, text, message", BAD, ids=[f"{b[0]}={b[1]!r}" for b in BAD])
def test_json_and_svg_refuse_a_field_alike(field, value, text, message):
    with pytest.raises(InputError) as from_json:
        decode_sketch_json(json_stroke(**{field: value}))
    with pytest.raises(InputError) as from_svg:
        decode_sketch_svg(svg_stroke(**{field: text}))
    attribute = "data-" + field.replace("_", "-")
    assert str(from_json.value) == f"stroke 'p' (strokes[0].{field}): {message}"
    assert str(from_svg.value) == f"stroke 'p' (<polyline id='p'> {attribute}): {message}"


def test_json_and_svg_read_the_same_fields_alike():
    written = {
        "kind": "space-time",
        "body_line": "mixamorig:Head:mixamorig:LeftFoot",
        "view": "side",
        "key_time": 0.25,
        "orient": "as-drawn",
        "smooth": 3,
        "behaviour": "bounce",
        "start": 1.5,
        "time_scale": 2,
    }
    (from_json,) = decode_sketch_json(json_stroke(**written)).strokes
    (from_svg,) = decode_sketch_svg(svg_stroke(**written)).strokes
    for stroke in (from_json, from_svg):
        assert stroke.body_line == BodyLineRef(spec="mixamorig:Head:mixamorig:LeftFoot")
        got = {key: getattr(stroke, key) for key in written if key != "body_line"}
        assert got == {key: v for key, v in written.items() if key != "body_line"}
    svg_true = decode_sketch_svg(svg_stroke(smooth="TRUE")).strokes[0]
    assert svg_true.smooth == decode_sketch_json(json_stroke(smooth=True)).strokes[0].smooth == 1
