import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sketchanim.engine.errors import InputError
from sketchanim.engine.sketch import Stroke
from sketchanim.engine.strokes import arc_length_parameter, clean_stroke, sample_polyline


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
        ([], [], "no samples"),
        ([[1, 2]], [0.0], "single sample"),
        ([[1, 2], [np.nan, 3]], [0.0, 0.1], "not a finite number"),
        ([[1, 2], [3, np.inf]], [0.0, 0.1], "not a finite number"),
        ([[1, 2], [3, 4]], [0.0, np.nan], "not a finite number"),
        ([[1, 2], [3, 4], [5, 6]], [0.0, 0.2, 0.1], "times decrease at sample 2"),
        ([[1, 2], [1, 2], [1, 2]], [0.0, 0.1, 0.2], "no length"),
    ],
)
def test_bad_strokes_are_input_errors_naming_the_stroke(points, times, message):
    with pytest.raises(InputError, match=message) as info:
        clean_stroke(stroke(np.reshape(points, (-1, 2)), np.asarray(times, dtype=float)))
    assert info.value.where == "stroke 's'"


def test_arc_length_parameter_and_sampling():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0]])
    u = arc_length_parameter(pts)
    assert np.allclose(u, [0.0, 0.75, 1.0])
    got = sample_polyline(pts, u, np.array([0.0, 0.5, 0.875, 1.0, 1.5]))
    assert np.allclose(got, [[0, 0], [2, 0], [3, 0.5], [3, 1], [3, 1]])
