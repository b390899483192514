import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sketchanim.engine.errors import InputError
from sketchanim.engine.sketch import Stroke
from sketchanim.engine.strokes import (
    arc_length_parameter,
    clean_stroke,
    is_a_tap,
    sample_polyline,
)


def stroke(points, times=None):
    points = np.asarray(points, dtype=float)
    if times is None:
        times = np.arange(len(points)) * 0.01
    return Stroke(id="s", kind="key", points=points, times=times)


def test_duplicate_samples_are_dropped_keeping_the_first_time():
    s = clean_stroke(stroke([[0, 0], [0, 0], [1, 0], [1, 0], [1, 0], [2, 0]]))
    assert s.points.tolist() == [[0, 0], [1, 0], [2, 0]]
    assert np.allclose(s.times, [0.0, 0.02, 0.05])


@given(
    arrays(
        np.float64,
        st.tuples(st.integers(2, 30), st.just(2)),
        elements=st.sampled_from([0.0, 1.0, 2.5, -3.0]),
    )
)
def test_cleaning_is_idempotent(points):
    try:
        once = clean_stroke(stroke(points))
    except InputError:
        return
    twice = clean_stroke(once)
    assert np.array_equal(once.points, twice.points)
    assert np.array_equal(once.times, twice.times)
    assert np.all(np.linalg.norm(np.diff(once.points, axis=0), axis=1) > 0)


@pytest.mark.parametrize(
    "points, times, message",
    [
        ([], [], "stroke 's': the stroke has no samples"),
        ([[1, 2]], [0.0], "stroke 's': the stroke has a single sample; a line needs at least two"),
        ([[1, 2], [np.nan, 3]], [0.0, 0.1], "stroke 's', sample 1: not a finite number"),
        ([[1, 2], [3, np.inf]], [0.0, 0.1], "stroke 's', sample 1: not a finite number"),
        ([[1, 2], [3, 4]], [0.0, np.nan], "stroke 's', sample 1: not a finite number"),
        ([[1, 2], [1, 2], [1, 2]], [0.0, 0.1, 0.2], "stroke 's': the stroke has no length"),
    ],
)
def test_bad_strokes_are_input_errors_naming_the_stroke(points, times, message):
    with pytest.raises(InputError) as info:
        clean_stroke(stroke(np.reshape(points, (-1, 2)), np.asarray(times, dtype=float)))
    assert str(info.value).startswith(message)


def test_a_stroke_whose_times_decrease_cannot_be_made():
    # The one check of decreasing times, which every reader's strokes pass through.
    with pytest.raises(InputError) as info:
        stroke([[1, 2], [3, 4], [5, 6], [7, 8]], [0.0, 0.2, 0.1, 0.3])
    assert str(info.value) == "stroke 's', sample 2: times decrease (0.2 s then 0.1 s)"
    with pytest.raises(InputError) as info:
        Stroke(
            id="k2",
            kind="key",
            points=np.zeros((5, 2)),
            times=[0.0, 0.01, 0.03, 0.05, 0.04],
            sample_where=lambda i: f"stroke 'k2' (strokes[1].points[{i}])",
        )
    assert (
        str(info.value) == "stroke 'k2' (strokes[1].points[4]): times decrease (0.05 s then 0.04 s)"
    )


def test_cleaning_keeps_naming_samples_as_read():
    # Samples 1 and 2 repeat sample 0 and are dropped; the NaN check has run by then, so
    # the name of a later sample must still be its index in the file.
    cleaned = clean_stroke(
        Stroke(
            id="s",
            kind="key",
            points=[[0, 0], [0, 0], [0, 0], [1, 0], [2, 0]],
            times=[0.0, 0.1, 0.2, 0.3, 0.4],
            sample_where=lambda i: f"points[{i}]",
        )
    )
    assert cleaned.n_samples == 3
    assert [cleaned.where_of(i) for i in range(3)] == ["points[0]", "points[3]", "points[4]"]


@pytest.mark.parametrize(
    "points, tap",
    [
        ([[3, 4]], True),
        ([[3, 4], [3, 4], [3, 4]], True),
        ([[3, 4], [3, 5]], False),
        ([[3, 4], [np.nan, 4]], False),
        (np.zeros((0, 2)), False),
    ],
)
def test_a_tap_is_a_stroke_whose_samples_are_at_one_point(points, tap):
    assert is_a_tap(stroke(np.reshape(points, (-1, 2)))) is tap


def test_arc_length_parameter_and_sampling():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0]])
    u = arc_length_parameter(pts)
    assert np.allclose(u, [0.0, 0.75, 1.0])
    got = sample_polyline(pts, u, np.array([0.0, 0.5, 0.875, 1.0, 1.5]))
    assert np.allclose(got, [[0, 0], [2, 0], [3, 0.5], [3, 1], [3, 1]])
