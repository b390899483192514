"""The stroke file reader (JSON v1) and its published JSON Schema agree, and every bad input
gets a message that says where."""

from __future__ import annotations

import copy
import json
import math

import jsonschema
import numpy as np
import pytest
from conftest import FIXTURES

from sketchanim.engine.errors import InputError
from sketchanim.formats.strokes_json import decode_sketch_json, read_sketch_json, stroke_schema

FIXTURE_STROKES = sorted((FIXTURES / "strokes").glob("*.json"))

GOOD = {
    "format": "sketchanim.strokes",
    "version": 1,
    "canvas": {"width": 800, "height": 600},
    "fps": 24,
    "views": {
        "side": {
            "eye": [4, 1, 0],
            "target": [0, 1, 0],
            "up": [0, 1, 0],
            "projection": "orthographic",
            "ortho_height": 2.5,
        },
        "cam": {"eye": [1, 1, 3], "target": [0, 1, 0], "fov_y_deg": 40},
    },
    "body_lines": {"spine": {"from": "Hips", "to": "Head"}, "leg": ["Hips", "LUpLeg", "LLeg"]},
    "strokes": [
        {
            "id": "k1",
            "kind": "key",
            "body_line": "spine",
            "key_time": 0.0,
            "view": "side",
            "points": [[412, 820, 0.0], [415, 790, 0.016], [421, 760, 0.033]],
        },
        {
            "id": "k2",
            "kind": "key",
            "body_line": {"from": "Hips", "to": "Head"},
            "key_time": 0.5,
            "smooth": 2,
            "orient": "as-drawn",
            "points": [[100, 500, 2.0, 0.7], [130, 480, 2.016, 0.8]],
        },
    ],
}


def validator():
    return jsonschema.Draft202012Validator(stroke_schema())


def test_the_schema_is_a_valid_json_schema():
    jsonschema.Draft202012Validator.check_schema(stroke_schema())


@pytest.mark.parametrize("path", FIXTURE_STROKES, ids=[p.name for p in FIXTURE_STROKES])
def test_every_fixture_validates_and_reads(path):
    validator().validate(json.loads(path.read_text()))
    sketch = read_sketch_json(path)
    assert sketch.strokes


def test_a_good_file_reads_into_the_data_model():
    validator().validate(GOOD)
    sketch = decode_sketch_json(json.dumps(GOOD))
    assert sketch.canvas == (800, 600) and sketch.fps == 24
    side, cam = sketch.views["side"], sketch.views["cam"]
    assert side.projection == "orthographic" and side.ortho_height == 2.5
    assert cam.projection == "perspective" and cam.fov_y == pytest.approx(math.radians(40))
    assert cam.width == 800 and cam.height == 600
    assert sketch.body_lines["leg"].joints == ("Hips", "LUpLeg", "LLeg")
    k1, k2 = sketch.strokes
    assert k1.body_line.spec == "spine" and k1.view == "side" and k1.smooth == 0
    assert k2.body_line.from_joint == "Hips" and k2.smooth == 2 and k2.orient == "as-drawn"
    assert np.allclose(k2.pressure, [0.7, 0.8]) and k1.pressure is None
    assert np.allclose(k1.times, [0.0, 0.016, 0.033])
    assert k1.where == "stroke 'k1' (strokes[0])"


def edited(path, value):
    """GOOD with the item at JSON path `path` (a tuple of keys) set to `value` (or removed
    when value is DELETE)."""
    doc = copy.deepcopy(GOOD)
    target = doc
    for key in path[:-1]:
        target = target[key]
    if value is DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return doc


DELETE = object()

BAD = [
    (("version",), 2, "version 2 is not supported; this sketchanim reads version 1"),
    (("format",), "strokes", "'format' must be 'sketchanim.strokes'"),
    (("strokes", 0, "kind"), "squiggle", "stroke 'k1' (strokes[0].kind): unknown kind 'squiggle'"),
    (("strokes", 0, "points"), [], "stroke 'k1' (strokes[0].points): the stroke has no samples"),
    (
        ("strokes", 0, "points", 1),
        [1, 2],
        "stroke 'k1' (strokes[0].points[1]): a point is [x, y, t]",
    ),
    (("strokes", 0, "points", 2, 2), 0.001, "stroke 'k1' (strokes[0].points[2]): times decrease"),
    (("strokes", 0, "keytime"), 1.0, "stroke 'k1' (strokes[0]): unknown field 'keytime'"),
    (("strokes", 1, "id"), "k1", "stroke 'k1' (strokes[1]): id 'k1' is also the id of strokes[0]"),
    (
        ("strokes", 0, "key_time"),
        -1,
        "stroke 'k1' (strokes[0].key_time): key_time must not be negative",
    ),
    (("strokes", 0, "smooth"), 0, "smooth is true, false or a number"),
    (("views", "side", "fov_y_deg"), 30, "views.side: an orthographic view takes no 'fov_y_deg'"),
    (
        ("views", "cam", "ortho_height"),
        2,
        "views.cam: give either 'ortho_height' (orthographic) or",
    ),
    (
        ("views", "side", "projection"),
        "perspective",
        "views.side: a perspective view needs 'fov_y_deg'",
    ),
    (("views", "side", "eye"), [0, 1, 0], "views.side: eye and target are the same point"),
    (("canvas", "width"), 0, "canvas.width: must be positive"),
    (("fps",), -3, "fps: must be positive"),
    (("strokes",), [], "strokes: the file has no strokes"),
    (
        ("body_lines", "leg"),
        "Hips",
        "body_lines.leg: a named body line is {from, to} or a joint list",
    ),
]


@pytest.mark.parametrize("path, value, message", BAD, ids=[m[:40] for _, _, m in BAD])
def test_bad_files_are_rejected_by_reader_and_schema_alike(path, value, message):
    doc = edited(path, value)
    with pytest.raises(InputError) as info:
        decode_sketch_json(json.dumps(doc))
    assert message in str(info.value)
    reader_only = {"times decrease", "also the id of", "same point"}
    if not any(r in message for r in reader_only):
        assert not validator().is_valid(doc), message


def test_times_that_decrease_name_the_stroke_and_the_point():
    doc = edited(("strokes", 1, "points"), [[0, 0, 0.0], [1, 0, 0.01], [2, 0, 0.05], [3, 0, 0.04]])
    with pytest.raises(InputError) as info:
        decode_sketch_json(json.dumps(doc))
    assert str(info.value) == (
        "stroke 'k2' (strokes[1].points[3]): times decrease (0.05 s then 0.04 s)"
    )


def test_nan_coordinates_are_rejected_with_their_place():
    text = json.dumps(GOOD).replace("[415, 790, 0.016]", "[415, NaN, 0.016]")
    with pytest.raises(InputError, match=r"strokes\[0\]\.points\[1\]\): not a finite number"):
        decode_sketch_json(text)


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"format": ', "is not valid JSON: Expecting value at line 1 column 12"),
        ("[1, 2]", "the top level must be a JSON object"),
        (b"\xff\xfe{}", "is not UTF-8"),
    ],
)
def test_malformed_documents(text, message):
    with pytest.raises(InputError, match=message):
        decode_sketch_json(text)


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "nope.json"
    with pytest.raises(InputError) as info:
        read_sketch_json(path)
    assert str(info.value) == f"{path}: no such file"


def test_defaults():
    doc = {
        "format": "sketchanim.strokes",
        "version": 1,
        "strokes": [{"points": [[0, 0, 0], [1, 1, 0.1]]}],
    }
    sketch = decode_sketch_json(json.dumps(doc))
    assert sketch.canvas == (1000.0, 1000.0) and sketch.fps is None
    (s,) = sketch.strokes
    assert s.id == "stroke0" and s.kind == "auto" and s.orient == "auto" and s.view is None
