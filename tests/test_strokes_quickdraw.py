"""The Quick, Draw! reader: raw drawings from a JSON array or ndjson, one drawing picked,
on a canvas fitted to it, with messages for the data it cannot read."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import shared_or_skip

from sketchanim.engine.errors import InputError
from sketchanim.formats.strokes_quickdraw import (
    decode_sketch_quickdraw,
    padded_canvas,
    read_sketch_quickdraw,
)

DRAWING = {
    "word": "cat",
    "countrycode": "GB",
    "recognized": True,
    "key_id": "5651840127197184",
    "drawing": [
        [[110, 150, 190], [40, 20, 40], [0, 40, 90]],
        [[100, 200], [90, 90], [400, 520]],
    ],
}


def shared_files():
    return sorted((shared_or_skip() / "strokes" / "quickdraw").glob("*.json"))


def test_a_drawing_reads_with_seconds_key_times_and_a_padded_canvas():
    sketch = decode_sketch_quickdraw(json.dumps(DRAWING))
    first, second = sketch.strokes
    assert (first.id, second.id) == ("d0.s0", "d0.s1")
    assert second.where == "stroke 'd0.s1' (drawing 0, stroke 1)"
    np.testing.assert_allclose(first.times, [0, 0.04, 0.09])
    np.testing.assert_allclose(second.times, [0.4, 0.52])
    assert (first.key_time, second.key_time) == (0.0, 0.4)
    for stroke in sketch.strokes:
        assert stroke.kind == "auto" and stroke.body_line is None and stroke.pressure is None
    # Box x 100..200, y 20..90, padded by 10 %: 120 x 84, the box's corner at (10, 7).
    assert sketch.canvas == pytest.approx((120.0, 84.0))
    np.testing.assert_allclose(first.points, [[20, 27], [60, 7], [100, 27]])
    np.testing.assert_allclose(second.points, [[10, 77], [110, 77]])
    assert sketch.notes == ()


def test_padded_canvas():
    canvas, shift = padded_canvas([np.array([[10.0, 20.0], [110.0, 70.0]])])
    assert canvas == pytest.approx((120.0, 60.0))
    np.testing.assert_allclose(shift, [0.0, -15.0])
    canvas, shift = padded_canvas([np.array([[5.0, 0.0], [5.0, 100.0]])])  # a vertical line
    assert canvas == pytest.approx((20.0, 120.0))
    np.testing.assert_allclose(shift, [5.0, 10.0])
    canvas, _ = padded_canvas([np.array([[3.0, 3.0]])])
    assert canvas == (1.0, 1.0)


def test_the_shared_raw_files_load_every_drawing():
    for path in shared_files():
        drawings = json.loads(path.read_text())
        assert len(drawings) == 50
        for n, raw in enumerate(drawings):
            sketch = read_sketch_quickdraw(path, drawing=n)
            assert sketch.notes == (
                f"the file holds 50 drawings; read drawing {n} ({raw['word']!r})",
            )
            assert len(sketch.strokes) == len(raw["drawing"])
            times = np.concatenate([s.times for s in sketch.strokes])
            assert (np.diff(times) >= 0).all()  # one clock across the drawing's strokes
            assert 0 <= times[0] < 0.1 < times[-1] < 60.0  # seconds, not milliseconds
            for stroke, row in zip(sketch.strokes, raw["drawing"], strict=True):
                np.testing.assert_allclose(stroke.times, np.array(row[2]) / 1000)
                assert stroke.key_time == stroke.times[0]
                steps = np.diff(stroke.points, axis=0)
                np.testing.assert_allclose(steps, np.diff(np.array(row[:2]).T, axis=0))
            points = np.concatenate([s.points for s in sketch.strokes])
            width, height = sketch.canvas
            assert points.min(axis=0) == pytest.approx([width / 12, height / 12])
            assert points.max(axis=0) == pytest.approx([width * 11 / 12, height * 11 / 12])


def test_ndjson_reads_like_the_json_array(tmp_path):
    for path in shared_files():
        drawings = json.loads(path.read_text())
        ndjson = tmp_path / f"{path.stem}.ndjson"
        ndjson.write_text("\n".join(json.dumps(d) for d in drawings[:10]) + "\n\n")
        for n in (0, 9):
            from_array = read_sketch_quickdraw(path, drawing=n)
            from_lines = read_sketch_quickdraw(ndjson, drawing=n)
            assert from_lines.canvas == from_array.canvas
            for a, b in zip(from_array.strokes, from_lines.strokes, strict=True):
                np.testing.assert_array_equal(a.points, b.points)
                np.testing.assert_array_equal(a.times, b.times)
        with pytest.raises(InputError) as err:
            read_sketch_quickdraw(ndjson, drawing=10)
        assert (
            str(err.value) == f"{ndjson}: there is no drawing 10: the file has 10 drawings (0 to 9)"
        )


def test_drawing_picks_one_of_several():
    other = dict(DRAWING, word="dog", drawing=[[[0, 10], [0, 10], [0, 100]]])
    text = "\n".join(json.dumps(d) for d in (DRAWING, other))
    sketch = decode_sketch_quickdraw(text, drawing=1)
    (stroke,) = sketch.strokes
    assert stroke.id == "d1.s0" and stroke.where == "stroke 'd1.s0' (drawing 1, stroke 0)"
    assert sketch.notes == ("the file holds 2 drawings; read drawing 1 ('dog')",)
    assert len(decode_sketch_quickdraw(json.dumps([DRAWING, other]), drawing=0).strokes) == 2


@pytest.mark.parametrize(
    "drawing, message",
    [
        (3, "there is no drawing 3: the file has 2 drawings (0 to 1)"),
        (-1, "there is no drawing -1: the file has 2 drawings (0 to 1)"),
    ],
)
def test_a_drawing_out_of_range_says_how_many_there_are(drawing, message):
    for text in (json.dumps([DRAWING, DRAWING]), f"{json.dumps(DRAWING)}\n{json.dumps(DRAWING)}"):
        with pytest.raises(InputError) as err:
            decode_sketch_quickdraw(text, drawing=drawing)
        assert str(err.value) == message
    with pytest.raises(InputError) as err:
        decode_sketch_quickdraw(json.dumps(DRAWING), drawing=1)
    assert str(err.value) == "there is no drawing 1: the file has 1 drawing (0)"


def with_strokes(*strokes):
    return json.dumps(dict(DRAWING, drawing=list(strokes)))


@pytest.mark.parametrize(
    "text, message",
    [
        (
            with_strokes([[1, 2], [3, 4]]),
            "stroke 'd0.s0' (drawing 0, stroke 0): the stroke has no time row: this is "
            "simplified Quick, Draw! data ([xs, ys]); sketchanim needs the raw data, "
            "[xs, ys, ts] with t in milliseconds",
        ),
        (
            with_strokes([[1, 2], [3, 4], [0, 5]], [[1, 2, 3], [3, 4, 5], [9, 10]]),
            "stroke 'd0.s1' (drawing 0, stroke 1): the rows have 3 x, 3 y and 2 t values",
        ),
        (
            with_strokes([[1, 2], [3, 4], [0, 5], [1, 1]]),
            "stroke 'd0.s0' (drawing 0, stroke 0): a stroke is [xs, ys, ts] (three lists of "
            "numbers), not 4 lists",
        ),
        (
            with_strokes([[1, "2"], [3, 4], [0, 5]]),
            "stroke 'd0.s0' (drawing 0, stroke 0): x[1] is not a finite number (got '2')",
        ),
        (
            with_strokes([[1, 2, 3], [3, 4, 5], [0, 50, 20]]),
            "stroke 'd0.s0' (drawing 0, stroke 0, point 2): times decrease (0.05 s then 0.02 s)",
        ),
        (
            with_strokes([[], [], []]),
            "stroke 'd0.s0' (drawing 0, stroke 0): the stroke has no samples",
        ),
        (with_strokes(), "drawing 0: the drawing has no strokes"),
        (
            json.dumps({"word": "cat"}),
            "drawing 0: a drawing is an object whose 'drawing' is a list of [xs, ys, ts] strokes",
        ),
        ("[]", "the file has no drawings"),
        ("", "the file has no drawings"),
        (
            '[{"word": "cat",',
            "is not valid JSON: Expecting property name enclosed in double quotes at line 1 "
            "column 17",
        ),
        (
            '{"word": "cat",\n{"word"',
            "line 1 is not valid JSON: Expecting property name enclosed in double quotes at "
            "column 16",
        ),
        ("42", "the top level must be a JSON array of drawings or one drawing"),
        (b"\xff\xfe", "is not UTF-8 text (invalid start byte at byte 0)"),
    ],
)
def test_unreadable_data_is_an_input_error(text, message):
    with pytest.raises(InputError) as err:
        decode_sketch_quickdraw(text)
    assert str(err.value) == message


def test_reading_names_the_file(tmp_path):
    with pytest.raises(InputError) as err:
        read_sketch_quickdraw(tmp_path / "missing.ndjson")
    assert str(err.value) == f"{tmp_path / 'missing.ndjson'}: no such file"
    path = tmp_path / "simplified.ndjson"
    path.write_text(with_strokes([[1, 2], [3, 4]]))
    with pytest.raises(InputError) as err:
        read_sketch_quickdraw(path)
    assert str(err.value).startswith(
        f"{path}: stroke 'd0.s0' (drawing 0, stroke 0): the stroke has no time row"
    )
