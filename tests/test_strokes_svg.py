"""The SVG stroke reader: transforms, viewBox, arc-length sampling and timing land strokes on
the right canvas points at the right times; every data-* attribute is read and checked."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import FIXTURES, shared_or_skip
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sketchanim.engine.errors import InputError
from sketchanim.engine.sketch import BodyLineRef
from sketchanim.formats.strokes_svg import NO_TIMING_NOTE, decode_sketch_svg, read_sketch_svg

WALK = FIXTURES / "strokes" / "inkscape_walk.svg"
TOLERANCE_PX = 0.05


def svg(body, root='viewBox="0 0 1000 1000"'):
    return f'<svg xmlns="http://www.w3.org/2000/svg" {root}>{body}</svg>'


def to_canvas(q):
    """The fixture's layer transform, translate(400,300) rotate(-20) scale(1.5), then the
    viewBox origin (-40, -20) moved to (0, 0)."""
    a = math.radians(-20.0)
    rotation = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return np.asarray(q, dtype=float) @ (1.5 * rotation).T + [400.0, 300.0] + [40.0, 20.0]


def cubic(controls, t):
    p0, p1, p2, p3 = (np.asarray(c, dtype=float) for c in controls)
    t = np.asarray(t)[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3


def cubic_at_arc_fractions(controls, fractions):
    """Points of a cubic Bézier at fractions of its arc length (a fine independent table)."""
    t = np.linspace(0.0, 1.0, 200_001)
    dense = cubic(controls, t)
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))))
    return cubic(controls, np.interp(np.asarray(fractions) * arc[-1], arc, t))


def segment_end(points, node):
    """The index of the sample at a node (a point given in canvas pixels)."""
    return int(np.argmin(np.linalg.norm(points - node, axis=1)))


@pytest.fixture(scope="module")
def walk():
    return read_sketch_svg(WALK)


def test_an_inkscape_file_reads_into_the_data_model(walk):
    assert walk.canvas == (840.0, 594.0)  # the viewBox, not width="210mm"
    assert walk.fps is None and walk.views == {} and walk.body_lines == {}
    spine, swing, arm, leg = walk.strokes
    assert [s.id for s in walk.strokes] == ["spine", "swing", "arm", "leg-key"]
    assert spine.where == "stroke 'spine' (<path id='spine'>)"
    assert leg.where == "stroke 'leg-key' (<line id='leg'>)"
    assert (spine.kind, spine.key_time, spine.view, spine.smooth) == ("key", 0.0, "left", 1)
    # Body lines stay as written: the engine reads them against the skeleton.
    assert spine.body_line == BodyLineRef(spec="Hips:Head")
    assert swing.kind == "space-time" and swing.behaviour == "bounce"
    assert (swing.start, swing.time_scale, swing.orient) == (0.5, 2.0, "as-drawn")
    assert swing.body_line == BodyLineRef(spec="RightShoulder, RightArm, RightForeArm")
    assert arm.body_line == BodyLineRef(spec="LeftArm:LeftHand")
    assert arm.key_time == 1.2
    assert leg.kind == "auto" and leg.body_line.describe() == "LeftUpLeg:LeftFoot"
    assert spine.pressure is None and arm.pressure is None
    defaults = (arm.orient, arm.smooth, arm.behaviour, arm.start, arm.time_scale)
    assert defaults == ("auto", 0, None, 0.0, 1.0)
    # <defs> holds a path (not drawn); the rect, text and circle are passed over.
    assert walk.notes == (
        "ignored <rect id='bg'> (not a stroke)",
        "ignored <text id='label'> (not a stroke)",
        "ignored <circle id='marker'> (not a stroke)",
    )


def test_a_polyline_keeps_its_vertices_under_the_group_transform(walk):
    arm = walk.strokes[2]
    vertices = [(-60, -40), (-20, -30), (10, -45), (40, -30)]
    np.testing.assert_allclose(arm.points, to_canvas(vertices), atol=1e-9)
    leg = walk.strokes[3]
    np.testing.assert_allclose(leg.points, to_canvas([(-30, 100), (-40, 170)]), atol=1e-9)


def test_an_arc_samples_onto_the_circle_at_equal_arc_length_steps(walk):
    swing = walk.strokes[1]
    # m -120,60 a 40,40 0 0 1 80,0: centre (-80, 60), r 40, from angle pi to 2 pi
    # (sweep-flag 1 turns clockwise on the y-down screen, over the top).
    n = segment_end(swing.points, to_canvas([(-40, 60)])[0])
    assert n == math.ceil(math.pi * 40 * 1.5 / 2.0)  # about 2 px apart on the canvas
    angles = math.pi + math.pi * np.arange(n + 1) / n
    expected = to_canvas(np.column_stack([-80 + 40 * np.cos(angles), 60 + 40 * np.sin(angles)]))
    assert np.abs(swing.points[: n + 1] - expected).max() < TOLERANCE_PX
    top = to_canvas([(-80, 20)])[0]  # over the top, not under
    assert np.linalg.norm(swing.points[: n + 1] - top, axis=1).min() < 1.0
    steps = np.linalg.norm(np.diff(swing.points[: n + 1], axis=0), axis=1)
    assert 1.9 < steps.min() and steps.max() <= 2.0


def test_a_cubic_bezier_samples_by_arc_length_onto_the_curve(walk):
    spine, swing = walk.strokes[:2]
    # The spine is one cubic, M 0,100 C 20,40 -30,-20 10,-80; an affine map takes the
    # control points to those of the mapped curve.
    controls = to_canvas([(0, 100), (20, 40), (-30, -20), (10, -80)])
    m = spine.n_samples - 1
    expected = cubic_at_arc_fractions(controls, np.arange(m + 1) / m)
    assert m >= 2 and np.abs(spine.points - expected).max() < TOLERANCE_PX
    steps = np.linalg.norm(np.diff(spine.points, axis=0), axis=1)
    assert steps.max() <= 2.0 and steps.max() - steps.min() < 1e-3
    # The swing's second segment: c 10,30 40,30 50,0 from (-40, 60).
    n = segment_end(swing.points, to_canvas([(-40, 60)])[0])
    controls = to_canvas([(-40, 60), (-30, 90), (0, 90), (10, 60)])
    m = swing.n_samples - 1 - n
    expected = cubic_at_arc_fractions(controls, np.arange(m + 1) / m)
    assert np.abs(swing.points[n:] - expected).max() < TOLERANCE_PX


def test_data_times_and_pressure_interpolate_by_arc_length_inside_segments(walk):
    spine, swing = walk.strokes[:2]
    # One node time per node (start, arc end, curve end): 1, 1.5, 2.25 s.
    n = segment_end(swing.points, to_canvas([(-40, 60)])[0])
    m = swing.n_samples - 1 - n
    np.testing.assert_allclose(swing.times[: n + 1], 1.0 + 0.5 * np.arange(n + 1) / n)
    np.testing.assert_allclose(swing.times[n:], 1.5 + 0.75 * np.arange(m + 1) / m)
    np.testing.assert_allclose(swing.pressure[: n + 1], 0.2 + 0.6 * np.arange(n + 1) / n)
    np.testing.assert_allclose(swing.pressure[n:], 0.8 - 0.3 * np.arange(m + 1) / m)
    arc = np.concatenate(([0], np.cumsum(np.linalg.norm(np.diff(spine.points, axis=0), axis=1))))
    np.testing.assert_allclose(spine.times, 0.4 * arc / arc[-1], atol=1e-6)
    assert spine.times[0] == 0.0 and spine.times[-1] == 0.4


def test_untimed_strokes_follow_one_another_at_constant_speed(walk):
    swing, arm, leg = walk.strokes[1:]
    # The arm has no timing: it starts when the swing ends and takes the default 1 s.
    arc = np.concatenate(([0], np.cumsum(np.linalg.norm(np.diff(arm.points, axis=0), axis=1))))
    np.testing.assert_allclose(arm.times, swing.times[-1] + arc / arc[-1])
    assert arm.times[0] == 2.25 and arm.times[-1] == 3.25
    np.testing.assert_allclose(leg.times, [3.25, 3.5])  # data-duration="0.25"

    sketch = decode_sketch_svg(
        svg('<polyline points="0,0 30,0 30,10"/><line x1="0" y1="0" x2="0" y2="50"/>')
    )
    first, second = sketch.strokes
    np.testing.assert_allclose(first.times, [0.0, 0.75, 1.0])
    np.testing.assert_allclose(second.times, [1.0, 2.0])
    assert sketch.warnings == (NO_TIMING_NOTE,)
    assert NO_TIMING_NOTE == "no data-times: strokes drawn at constant speed, one after another"


def test_the_viewbox_origin_is_the_canvas_origin_whatever_the_viewport():
    body = '<polyline points="100,50 500,350 300,200"/>'
    for root in (
        'viewBox="100 50 400 300"',
        'viewBox="100 50 400 300" width="800" height="300"',
        'viewBox="100 50 400 300" width="12cm" height="12cm" preserveAspectRatio="xMinYMax"',
    ):
        sketch = decode_sketch_svg(svg(body, root))
        assert sketch.canvas == (400.0, 300.0)
        expected = [[0, 0], [400, 300], [200, 150]]
        np.testing.assert_allclose(sketch.strokes[0].points, expected, atol=1e-9)
    sketch = decode_sketch_svg(svg(body, 'width="640" height="480"'))
    assert sketch.canvas == (640.0, 480.0)
    np.testing.assert_allclose(sketch.strokes[0].points, [[100, 50], [500, 350], [300, 200]])
    assert decode_sketch_svg(svg(body, "")).canvas == (1000.0, 1000.0)


def test_line_segments_keep_their_end_points_and_polygons_close():
    sketch = decode_sketch_svg(
        svg(
            '<path d="M 0 0 L 100 0 L 100 50 Z" data-times="0 1 2 3"/>'
            '<polygon points="0,0 100,0 100,50" data-times="0 1 2 3"/>'
            '<path d="M 0 0 h 10 M 20 0 h 10" data-times="0 1 1 2"/>'
        )
    )
    path, polygon, jump = sketch.strokes
    square = [[0, 0], [100, 0], [100, 50], [0, 0]]
    np.testing.assert_allclose(path.points, square)
    np.testing.assert_allclose(polygon.points, square)
    np.testing.assert_allclose(path.times, [0, 1, 2, 3])
    np.testing.assert_allclose(jump.points, [[0, 0], [10, 0], [20, 0], [30, 0]])
    assert sketch.notes == (
        "<path> 1 has 2 subpaths: read as one stroke, the pen jumping between them",
    )


def test_default_ids_are_tag_and_index_and_must_be_unique():
    sketch = decode_sketch_svg(
        svg('<path d="M0 0 L5 5"/><polyline points="0,0 5,5"/><path id="" d="M0 0 L1 1"/>')
    )
    assert [s.id for s in sketch.strokes] == ["path0", "polyline0", "path1"]
    assert sketch.strokes[2].where == "stroke 'path1' (<path> 1)"
    with pytest.raises(InputError) as err:
        decode_sketch_svg(
            svg('<polyline data-id="a" points="0,0 5,5"/><line data-id="a" x2="3" y2="4"/>')
        )
    assert str(err.value) == "stroke 'a' (<line> 0): id 'a' is also the id of <polyline> 0"


def test_each_use_of_an_element_is_a_stroke_of_its_own():
    sketch = decode_sketch_svg(
        svg(
            '<defs><path id="g" d="M0 0 L10 0"/></defs>'
            '<use href="#g" x="5" y="5"/><use href="#g" transform="translate(0 50)"/>'
        )
    )
    first, second = sketch.strokes
    assert (first.id, second.id) == ("g", "g.1")
    assert second.where == "stroke 'g.1' (<path id='g'> (<use> copy 1))"
    np.testing.assert_allclose(first.points, [[5, 5], [15, 5]])
    np.testing.assert_allclose(second.points, [[0, 50], [10, 50]])


@pytest.mark.parametrize(
    "spec, kept",
    [
        ("Hips:Head", "Hips:Head"),
        (" Hips : Head ", "Hips : Head"),
        ("Hips,Spine,Neck", "Hips,Spine,Neck"),
        ("mixamorig:Hips, mixamorig:Spine", "mixamorig:Hips, mixamorig:Spine"),
        ("mixamorig:Head:mixamorig:LeftFoot", "mixamorig:Head:mixamorig:LeftFoot"),
        ("auto", "auto"),
        ("tail", "tail"),
    ],
)
def test_data_body_line_is_kept_as_written_for_the_engine(spec, kept):
    sketch = decode_sketch_svg(svg(f'<line x2="5" data-body-line="{spec}"/>'))
    assert sketch.strokes[0].body_line == BodyLineRef(spec=kept)


def test_misspelt_attributes_get_a_note_and_foreign_ones_are_ignored():
    sketch = decode_sketch_svg(
        svg('<path d="M0 0 L5 5" data-keytime="1" data-name="Layer 1" data-times="0 1"/>')
    )
    assert sketch.strokes[0].key_time is None
    assert sketch.notes == (
        "ignored data-keytime on <path> 0 (not a sketchanim attribute; did you mean "
        "data-key-time?)",
    )


def test_data_attributes_are_read_from_the_element_not_its_group():
    sketch = decode_sketch_svg(svg('<g data-kind="key" data-times="0 1"><line x2="5"/></g>'))
    assert sketch.strokes[0].kind == "auto"
    assert sketch.warnings == (NO_TIMING_NOTE,)


POLYLINE = "<polyline id='p' points='0,0 10,0 20,5' {}/>"
BAD = [
    (
        'data-kind="squiggle"',
        "stroke 'p' (<polyline id='p'> data-kind): unknown kind 'squiggle'; "
        "kinds: key, space-time, wave, twist, reference, auto",
    ),
    (
        'data-key-time="-1"',
        "stroke 'p' (<polyline id='p'> data-key-time): key_time must not be negative",
    ),
    (
        'data-key-time="soon"',
        "stroke 'p' (<polyline id='p'> data-key-time): must be a finite number",
    ),
    (
        'data-key-time="inf"',
        "stroke 'p' (<polyline id='p'> data-key-time): must be a finite number",
    ),
    (
        'data-orient="backwards"',
        "stroke 'p' (<polyline id='p'> data-orient): orient must be 'auto' or 'as-drawn'",
    ),
    (
        'data-smooth="0"',
        "stroke 'p' (<polyline id='p'> data-smooth): smooth is true, false or a number of "
        "Hermite segments (≥ 1)",
    ),
    (
        'data-behaviour="hover"',
        "stroke 'p' (<polyline id='p'> data-behaviour): behaviour must be one of path, bounce, "
        "roll (got 'hover')",
    ),
    ('data-start="-2"', "stroke 'p' (<polyline id='p'> data-start): start must not be negative"),
    ('data-time-scale="0"', "stroke 'p' (<polyline id='p'> data-time-scale): must be positive"),
    ('data-duration="-1"', "stroke 'p' (<polyline id='p'> data-duration): must be positive"),
    (
        'data-times="0 1"',
        "stroke 'p' (<polyline id='p'> data-times): data-times has 2 times for 3 vertices",
    ),
    (
        'data-times="0 1 0.5"',
        "stroke 'p' (<polyline id='p'> data-times[2]): times decrease (1 s then 0.5 s)",
    ),
    (
        'data-times="0 one 2"',
        "stroke 'p' (<polyline id='p'> data-times): data-times must be numbers separated by "
        "spaces or commas (got 'one')",
    ),
    (
        'data-times="0,nan,2"',
        "stroke 'p' (<polyline id='p'> data-times[1]): not a finite number (NaN or infinity)",
    ),
    (
        'data-times="0 1 2" data-duration="2"',
        "stroke 'p' (<polyline id='p'>): give data-times or data-duration, not both",
    ),
    (
        'data-pressure="0 1.5 1"',
        "stroke 'p' (<polyline id='p'> data-pressure[1]): pressure must be in [0, 1] (got 1.5)",
    ),
    (
        'data-pressure="0 1"',
        "stroke 'p' (<polyline id='p'> data-pressure): data-pressure has 2 values for 3 vertices",
    ),
    (
        'data-body-line=" "',
        "stroke 'p' (<polyline id='p'> data-body-line): 'body_line' must not be empty",
    ),
    ('data-view=""', "stroke 'p' (<polyline id='p'> data-view): 'view' must be a view name"),
    ('data-id=""', "stroke '' (<polyline id='p'> data-id): 'id' must be a non-empty string"),
]


@pytest.mark.parametrize("attributes, message", BAD, ids=[a for a, _ in BAD])
def test_bad_attributes_are_rejected_where_they_are(attributes, message):
    with pytest.raises(InputError) as err:
        decode_sketch_svg(svg(POLYLINE.format(attributes)))
    assert str(err.value) == message


def test_times_that_decrease_into_a_curve_name_the_node_and_its_time():
    # The curve from node 1 to node 2 is sampled between them; the message gives the
    # times data-times holds, not those of the samples in between.
    with pytest.raises(InputError) as err:
        decode_sketch_svg(
            svg('<path id="c" d="M0 0 L10 0 C 20 0 20 10 10 10" data-times="0 1 0.5"/>')
        )
    assert (
        str(err.value)
        == "stroke 'c' (<path id='c'> data-times[2]): times decrease (1 s then 0.5 s)"
    )


def test_a_data_times_count_that_disagrees_names_the_element_and_both_counts():
    with pytest.raises(InputError) as err:
        decode_sketch_svg(svg('<path id="c" d="M0 0 L10 0 C 20 0 20 10 10 10" data-times="0 1"/>'))
    assert str(err.value) == (
        "stroke 'c' (<path id='c'> data-times): data-times has 2 times for 3 nodes "
        "(the start point and the end of each segment)"
    )
    with pytest.raises(InputError) as err:
        decode_sketch_svg(svg('<polygon points="0,0 5,0 5,5" data-times="0 1 2"/>'))
    assert str(err.value) == (
        "stroke 'polygon0' (<polygon> 0 data-times): data-times has 3 times for 4 nodes "
        "(its 3 vertices and the return to the first)"
    )


@pytest.mark.parametrize(
    "text, message",
    [
        (
            svg('<rect width="5" height="5"/><circle r="3"/><text>hello</text>'),
            "has no <path>, <polyline>, <polygon> or <line> to read as a stroke",
        ),
        (
            svg("<defs><path d='M0 0 L1 1'/></defs>"),
            "has no <path>, <polyline>, <polygon> or <line> to read as a stroke",
        ),
        (
            '<svg xmlns="http://www.w3.org/2000/svg"><path d="M0 0 L1 1"/>',
            "is not valid XML: no element found: line 1, column 61",
        ),
        (
            "<html><path d='M0 0 L1 1'/></html>",
            "is not an SVG document (the root element is <html>)",
        ),
        (svg('<path id="q" d="M0 0 L 5 5 Q"/>'), "<path id='q'>: 'd' is not valid path data"),
        (svg('<path d="M0 0 L 5 5 Q"/>'), "<path d='M0 0 L 5 5 Q'>: 'd' is not valid path data"),
        (svg("<path/>"), "<path>: has no 'd'"),
        (
            svg('<path d="L 5 5"/>'),
            "stroke 'path0' (<path> 0 d): path data must start with a moveto (M or m)",
        ),
        (
            svg("<line x2='1'/>", 'width="0" height="10"'),
            "<svg>: the <svg> width and height must be positive",
        ),
        (
            svg("<line x2='1'/>", 'viewBox="0 0 -5 10"'),
            "<svg>: the viewBox must be 'min-x min-y width height' with a positive width and "
            "height (got '0 0 -5 10')",
        ),
    ],
)
def test_unreadable_files_are_input_errors(text, message):
    with pytest.raises(InputError) as err:
        decode_sketch_svg(text)
    assert str(err.value) == message


def test_reading_names_the_file(tmp_path):
    with pytest.raises(InputError) as err:
        read_sketch_svg(tmp_path / "missing.svg")
    assert str(err.value) == f"{tmp_path / 'missing.svg'}: no such file"
    path = tmp_path / "bad.svg"
    path.write_text(svg('<polyline points="0,0 1,1" data-times="1 0"/>'))
    with pytest.raises(InputError) as err:
        read_sketch_svg(path)
    assert str(err.value) == (
        f"{path}: stroke 'polyline0' (<polyline> 0 data-times[1]): times decrease (1 s then 0 s)"
    )


def test_the_shared_illustrator_svgs_load():
    paths = sorted((shared_or_skip() / "strokes" / "svg").glob("*.svg"))
    assert paths
    for path in paths:
        sketch = read_sketch_svg(path)
        (stroke,) = sketch.strokes
        width, height = sketch.canvas
        assert sketch.warnings == (NO_TIMING_NOTE,)
        assert stroke.id == "path0" and stroke.n_samples > 50
        # The viewBox is the shape's box, so every sample is on the canvas; the path closes.
        assert (stroke.points >= 0).all() and (stroke.points <= [width, height]).all()
        np.testing.assert_allclose(stroke.points[0], stroke.points[-1], atol=1e-6)
        assert stroke.times[0] == 0.0 and stroke.times[-1] == 1.0
        assert (np.diff(stroke.times) >= 0).all()


@settings(max_examples=60, deadline=None)
@given(
    vertices=arrays(
        np.float64,
        st.tuples(st.integers(2, 12), st.just(2)),
        elements=st.floats(0, 1000, allow_nan=False, allow_infinity=False),
    ),
    origin=st.tuples(st.integers(-500, 500), st.integers(-500, 500)),
    data=st.data(),
)
def test_polylines_with_data_times_round_trip(vertices, origin, data):
    steps = data.draw(arrays(np.float64, len(vertices), elements=st.floats(0, 10)))
    times = np.cumsum(steps)
    user = vertices + origin
    points = " ".join(f"{float(x)!r},{float(y)!r}" for x, y in user)
    text = " ".join(repr(float(t)) for t in times)
    sketch = decode_sketch_svg(
        svg(
            f'<polyline points="{points}" data-times="{text}"/>',
            f'viewBox="{origin[0]} {origin[1]} 1000 1000"',
        )
    )
    (stroke,) = sketch.strokes
    np.testing.assert_allclose(stroke.points, vertices, rtol=0, atol=1e-9)
    assert np.array_equal(stroke.times, times)
