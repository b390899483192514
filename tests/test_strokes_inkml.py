"""The InkML reader: trace formats, units, delta encoding, timing and the messages for files
it cannot read."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES, shared_or_skip

from sketchanim.engine.errors import InputError
from sketchanim.formats.strokes_inkml import NO_TIME_NOTE, decode_sketch_inkml, read_sketch_inkml

STROKES = FIXTURES / "strokes"
XYT = '<channel name="X"/><channel name="Y"/><channel name="T" units="ms"/>'


def ink(body, channels=XYT, namespace=' xmlns="http://www.w3.org/2003/InkML"'):
    fmt = f"<traceFormat>{channels}</traceFormat>" if channels else ""
    return f"<ink{namespace}>{fmt}{body}</ink>"


def test_a_tablet_recording_with_time_and_force_reads_in_seconds_and_pressure():
    sketch = read_sketch_inkml(STROKES / "tablet_xytf.inkml")
    spine, hop = sketch.strokes
    assert (spine.id, hop.id) == ("spine", "hop")
    assert spine.where == "stroke 'spine' (<trace> 0)" and hop.where == "stroke 'hop' (<trace> 2)"
    assert sketch.notes == ("ignored <trace> 1 (type='penUp': the pen was lifted)",)
    # T in ms from the document's first sample; the two traces share one clock.
    np.testing.assert_allclose(spine.times, [0, 0.016, 0.033, 0.05, 0.066, 0.083, 0.1, 0.116])
    np.testing.assert_allclose(
        hop.times, 0.6 + np.array([0, 50, 100, 150, 200, 250, 300, 400]) / 1e3
    )
    for stroke in sketch.strokes:
        assert (np.diff(stroke.times) >= 0).all()
        assert stroke.key_time == stroke.times[0]
        assert stroke.kind == "auto" and stroke.body_line is None and stroke.view is None
        assert ((stroke.pressure >= 0) & (stroke.pressure <= 1)).all()
    np.testing.assert_allclose(
        hop.pressure, np.array([310, 520, 700, 810, 760, 640, 420, 120]) / 1023
    )
    # 100 units per mm: CSS pixels are 96 per inch.
    px = 96 / 25.4 / 100
    np.testing.assert_allclose(np.diff(spine.points[:2], axis=0), [[30 * px, -400 * px]])
    # The canvas is the box of every trace (X 5200…9700, Y 7000…9800) padded by 10 %.
    width, height = 4500 * px, 2800 * px
    assert sketch.canvas == pytest.approx((1.2 * width, 1.2 * height))
    np.testing.assert_allclose(spine.points[0], [0.1 * width, 0.1 * height + 2800 * px])


def test_delta_encoding_decodes_to_the_explicit_values():
    sketch = read_sketch_inkml(STROKES / "tablet_delta.inkml")
    arc, line = sketch.strokes
    # 100 500 2.5, '10'-20'.02, "0"4"0, "-1 3 0, 2 1-.01, !150 !420 '.03 -- each prefix holds
    # for its channel until the next one.
    x = [100, 110, 120, 129, 140, 150]
    y = [500, 480, 464, 451, 439, 420]
    t = [2.5, 2.52, 2.54, 2.56, 2.57, 2.60]
    origin = arc.points[0] - [100, 500]
    np.testing.assert_allclose(arc.points, np.column_stack([x, y]) + origin, atol=1e-9)
    np.testing.assert_allclose(arc.times, np.array(t) - 2.5, atol=1e-12)
    np.testing.assert_allclose(
        line.points, [[300, 500], [310, 490], [325, 482], [330, 470]] + origin
    )
    np.testing.assert_allclose(line.times, [0.7, 0.72, 0.74, 0.76])
    assert (arc.id, line.id) == ("arc", "trace1")
    assert arc.pressure is None and sketch.notes == ()


def test_the_shared_wacom_file_loads_at_constant_speed_with_a_note():
    sketch = read_sketch_inkml(shared_or_skip() / "strokes" / "inkml" / "wacom_reference.inkml")
    assert sketch.warnings == (NO_TIME_NOTE,)
    assert NO_TIME_NOTE == (
        "no T (time) channel: traces drawn at constant speed, 1 s each, one after another"
    )
    assert len(sketch.strokes) == 13
    width, height = sketch.canvas
    for i, stroke in enumerate(sketch.strokes):
        assert stroke.id == f"trace{i}" and stroke.key_time == i
        assert stroke.times[0] == i and stroke.times[-1] == i + 1
        assert (np.diff(stroke.times) >= 0).all()
        assert ((stroke.pressure >= 0) & (stroke.pressure <= 1)).all()
        assert (stroke.points >= 0).all() and (stroke.points <= [width, height]).all()
    # The X and Y resolutions differ (3972 and 5295 per inch): converted to CSS pixels, the
    # handwriting is about 4 in x 1.4 in, not the raw units' 4 x 1.1.
    assert width == pytest.approx(1.2 * 96 * (12474 + 905) / 3971.75757, rel=1e-3)
    assert height == pytest.approx(1.2 * 96 * (7327 + 1) / 5295.24854, rel=1e-3)


def test_time_units_and_force_without_a_max():
    channels = (
        '<channel name="X"/><channel name="Y"/><channel name="T" units="s"/><channel name="F"/>'
    )
    sketch = decode_sketch_inkml(ink("<trace>0 0 10 2, 5 0 10.5 4, 9 0 11 1</trace>", channels))
    (stroke,) = sketch.strokes
    np.testing.assert_allclose(stroke.times, [0, 0.5, 1.0])
    np.testing.assert_allclose(stroke.pressure, [0.5, 1.0, 0.25])  # by the trace's largest F
    default_ms = '<channel name="X"/><channel name="Y"/><channel name="T"/>'
    sketch = decode_sketch_inkml(ink("<trace>0 0 0, 5 0 250</trace>", default_ms))
    np.testing.assert_allclose(sketch.strokes[0].times, [0, 0.25])


def test_channels_are_read_in_their_order_and_others_skipped():
    channels = '<channel name="T"/><channel name="Y"/><channel name="S"/><channel name="X"/>'
    sketch = decode_sketch_inkml(ink("<trace>0 7 T 1, 20 9 F 4</trace>", channels))
    (stroke,) = sketch.strokes
    np.testing.assert_allclose(np.diff(stroke.points, axis=0), [[3, 2]])
    np.testing.assert_allclose(stroke.times, [0, 0.02])


def test_a_context_chooses_the_format_and_no_namespace_is_fine():
    body = (
        "<definitions>"
        '<traceFormat xml:id="xy"><channel name="X"/><channel name="Y"/></traceFormat>'
        '<context xml:id="timed"><inkSource><traceFormat><channel name="X"/>'
        '<channel name="Y"/><channel name="T" units="s"/></traceFormat></inkSource></context>'
        '<context xml:id="plain" traceFormatRef="#xy"/>'
        '<context xml:id="alias" contextRef="#timed"/>'
        "</definitions>"
        '<traceGroup contextRef="#alias"><trace>0 0 5, 1 0 6</trace></traceGroup>'
        '<trace contextRef="#plain">0 0, 3 4</trace>'
        '<context contextRef="#timed"/>'
        "<trace>0 0 7, 1 1 8</trace>"
    )
    sketch = decode_sketch_inkml(ink(body, channels="", namespace=""))
    first, second, third = sketch.strokes
    np.testing.assert_allclose(first.times, [0, 1])
    np.testing.assert_allclose(second.times, [1, 2])  # no T: 1 s after the trace before
    np.testing.assert_allclose(third.times, [2, 3])
    assert sketch.warnings == (
        "1 of 3 traces have no T (time) channel: each drawn at constant speed over 1 s, "
        "starting when the trace before it ends",
    )


def test_without_a_trace_format_traces_are_x_y():
    sketch = decode_sketch_inkml(ink("<trace>10 10, 20 30, 20 30</trace>", channels=""))
    np.testing.assert_allclose(sketch.strokes[0].times, [0, 1, 1])
    assert sketch.warnings == (NO_TIME_NOTE,)


@pytest.mark.parametrize(
    "text, message",
    [
        (ink("<traceGroup/>"), "has no <trace> to read as a stroke"),
        (ink('<trace type="penUp">0 0 0, 1 1 1</trace>'), "has no <trace> to read as a stroke"),
        (
            ink('<trace>0 0 0, 1 1 1</trace><trace xml:id="t7">0 0 0, 1 1</trace>'),
            "stroke 't7' (<trace> 1, point 1): a point has 2 values but the traceFormat has "
            "3 channels (X Y T)",
        ),
        (
            ink("<trace>0 0 0 4, 1 1 1</trace>"),
            "stroke 'trace0' (<trace> 0, point 0): a point has 4 values but the traceFormat has "
            "3 channels (X Y T)",
        ),
        (
            ink("<trace>0 0 0, 1 1 1</trace>")[:-6],
            "is not valid XML: no element found: line 1, column 164",
        ),
        ("<svg><trace>0 0</trace></svg>", "is not an InkML document (the root element is <svg>)"),
        (
            ink("<trace>0 0 5, 1 1 4</trace>"),
            "stroke 'trace0' (<trace> 0, point 1): times decrease (0.001 s then 0 s)",
        ),
        (
            # A device clock from 1970 (ms): the times are on the sketch's clock, from 0.
            ink("<trace>0 0 1700000000000, 1 1 1700000000250, 2 2 1700000000240</trace>"),
            "stroke 'trace0' (<trace> 0, point 2): times decrease (0.25 s then 0.24 s)",
        ),
        (
            ink("<trace>'0 0 5, 1 1 4</trace>"),
            "stroke 'trace0' (<trace> 0, point 0): the first point is a difference ('); a trace "
            "starts with explicit values",
        ),
        (
            ink("<trace>0 0 0, 1 ? 1</trace>"),
            "stroke 'trace0' (<trace> 0, point 1): cannot read '? 1' (values are numbers, each "
            """perhaps after a ', " or ! prefix)""",
        ),
        (
            ink("<trace>0 0 0, 1e999 0 1</trace>"),
            "stroke 'trace0' (<trace> 0, point 1): not a finite number (NaN or infinity)",
        ),
        (ink("<trace> </trace>"), "stroke 'trace0' (<trace> 0): the stroke has no samples"),
        (
            ink('<trace contextRef="#nowhere">0 0 0</trace>'),
            "<trace>: '#nowhere' names no <context>",
        ),
        (
            ink("<trace xml:id='a'>0 0 0</trace><trace xml:id='a'>1 1 1</trace>"),
            "stroke 'a' (<trace> 1): id 'a' is also the id of <trace> 0",
        ),
        (
            ink("<trace>0 0</trace>", '<channel name="X"/><channel name="F"/>'),
            "<traceFormat>: the traceFormat has no X and Y channels",
        ),
        (
            ink(
                "<trace>0 0 0</trace>",
                '<channel name="X"/><channel name="Y"/><channel name="T" units="h"/>',
            ),
            "<traceFormat>: the T channel's units 'h' are not a time unit (s, ms or us)",
        ),
    ],
)
def test_unreadable_files_are_input_errors(text, message):
    with pytest.raises(InputError) as err:
        decode_sketch_inkml(text)
    assert str(err.value) == message


def test_reading_names_the_file(tmp_path):
    with pytest.raises(InputError) as err:
        read_sketch_inkml(tmp_path / "missing.inkml")
    assert str(err.value) == f"{tmp_path / 'missing.inkml'}: no such file"
    path = tmp_path / "truncated.inkml"
    path.write_bytes((STROKES / "tablet_xytf.inkml").read_bytes()[:900])
    with pytest.raises(InputError) as err:
        read_sketch_inkml(path)
    assert str(err.value).startswith(f"{path}: is not valid XML: ")
