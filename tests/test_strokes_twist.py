"""Twist cans and reference strokes in the stroke files: JSON ``twist`` lists, SVG
``data-twist``, the ``reference`` kind; the reader and the schema agree."""

from __future__ import annotations

import copy
import json
import math

import jsonschema
import pytest

from sketchanim.engine.errors import InputError
from sketchanim.engine.twist import TwistCan
from sketchanim.formats.strokes_json import decode_sketch_json, stroke_schema
from sketchanim.formats.strokes_svg import decode_sketch_svg

DOC = {
    "format": "sketchanim.strokes",
    "version": 1,
    "strokes": [
        {
            "id": "k",
            "kind": "key",
            "key_time": 0,
            "twist": [{"s": 0.25, "angle": 40}, {"s": 1, "angle": -90.5}],
            "points": [[500, 800, 0.0], [505, 600, 0.1], [500, 400, 0.2]],
        },
        {
            "id": "c",
            "kind": "space-time",
            "twist": [{"s": 0.5, "u": 0.2, "angle": 30}],
            "points": [[100, 500, 1.0], [300, 450, 1.2], [600, 500, 1.5]],
        },
        {"id": "r", "kind": "reference", "points": [[500, 820, 2.0], [500, 380, 2.2]]},
    ],
}


def validator():
    return jsonschema.Draft202012Validator(stroke_schema())


def test_twist_lists_and_references_read_in_radians():
    validator().validate(DOC)
    key, curve, reference = decode_sketch_json(json.dumps(DOC)).strokes
    assert key.twist == (
        TwistCan(s=0.25, angle=math.radians(40)),
        TwistCan(s=1.0, angle=math.radians(-90.5)),
    )
    assert curve.twist == (TwistCan(s=0.5, angle=math.radians(30), u=0.2),)
    assert reference.kind == "reference" and reference.twist == ()


def test_files_without_twist_read_as_before():
    doc = copy.deepcopy(DOC)
    del doc["strokes"][0]["twist"]
    assert decode_sketch_json(json.dumps(doc)).strokes[0].twist == ()


def bad(stroke, value):
    doc = copy.deepcopy(DOC)
    doc["strokes"][stroke]["twist"] = value
    return doc


BAD = [
    (0, {"s": 0.2}, "stroke 'k' (strokes[0].twist): 'twist' is a list of cans {s, angle}"),
    (0, [{"s": 1.5, "angle": 3}], "stroke 'k' (strokes[0].twist[0].s): s must be in [0, 1]"),
    (0, [{"s": 0.5}], "stroke 'k' (strokes[0].twist[0]): a twist can needs 'angle'"),
    (0, [{"s": 0.5, "angle": "9"}], "stroke 'k' (strokes[0].twist[0].angle): must be a finite"),
    (0, [{"s": 0.5, "angle": 2e6}], "angle must be within 1e+06 degrees either way"),
    (0, [{"s": 0.5, "angle": 1, "v": 2}], "(strokes[0].twist[0]): unknown field 'v'"),
    (1, [{"s": 0.5, "u": -0.1, "angle": 1}], "(strokes[1].twist[0].u): u must be in [0, 1]"),
    (
        2,
        [{"s": 0.5, "angle": 1}],
        "stroke 'r' (strokes[2].twist): twist cans go on key, space-time or auto strokes, "
        "not on a 'reference' stroke",
    ),
]


@pytest.mark.parametrize("stroke, value, message", BAD, ids=[m[-30:] for *_, m in BAD])
def test_bad_cans_are_refused_by_reader_and_schema_alike(stroke, value, message):
    doc = bad(stroke, value)
    with pytest.raises(InputError) as err:
        decode_sketch_json(json.dumps(doc))
    assert message in str(err.value)
    if stroke != 2:  # which kinds take cans is the reader's rule
        assert not validator().is_valid(doc)


def svg(twist, kind="key"):
    return (
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000">'
        f'<path id="p" d="M 500 800 L 500 400" data-kind="{kind}" data-key-time="0" '
        f'data-twist="{twist}"/></svg>'
    )


def test_svg_data_twist():
    (stroke,) = decode_sketch_svg(svg(" 0.25 40; 1,-90.5 ;")).strokes
    assert stroke.twist == (
        TwistCan(s=0.25, angle=math.radians(40)),
        TwistCan(s=1.0, angle=math.radians(-90.5)),
    )
    (stroke,) = decode_sketch_svg(svg("0.5 0.2 30", kind="space-time")).strokes
    assert stroke.twist == (TwistCan(s=0.5, angle=math.radians(30), u=0.2),)


@pytest.mark.parametrize(
    "twist, message",
    [
        ("0.5", "stroke 'p' (<path id='p'> data-twist[0]): a twist can is 's angle' or "
         "'s u angle' (got '0.5')"),
        ("0.5 10; 2 10", "stroke 'p' (<path id='p'> data-twist[1]): s must be in [0, 1]"),
        ("0.5 ten", "stroke 'p' (<path id='p'> data-twist[0]): must be a finite number"),
    ],
)  # fmt: skip
def test_svg_bad_data_twist(twist, message):
    with pytest.raises(InputError) as err:
        decode_sketch_svg(svg(twist))
    assert message in str(err.value)
