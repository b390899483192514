import numpy as np
import pytest

from sketchanim.engine.keyframes import hermite_basis
from sketchanim.engine.smoothing import FIT_SAMPLES, fit_hermite_curve
from sketchanim.engine.strokes import arc_length_parameter, sample_polyline


def hermite(p0, m0, p1, m1, n=400):
    u = np.linspace(0, 1, n)
    b = hermite_basis(u)
    return b[0][:, None] * p0 + b[1][:, None] * m0 + b[2][:, None] * p1 + b[3][:, None] * m1


def deviation(a, b):
    """Largest distance from the samples of `a` to the polyline `b`."""
    dense = sample_polyline(b, arc_length_parameter(b), np.linspace(0, 1, 4000))
    return float(np.max(np.min(np.linalg.norm(a[:, None] - dense[None], axis=2), axis=1)))


def test_fit_keeps_the_end_points_exactly():
    rng = np.random.default_rng(3)
    pts = np.cumsum(rng.normal(0, 5, size=(80, 2)), axis=0)
    for n in (1, 2, 4):
        out = fit_hermite_curve(pts, n)
        assert out.shape == (FIT_SAMPLES, 2)
        assert np.allclose(out[0], pts[0]) and np.allclose(out[-1], pts[-1])


def test_a_c_curve_is_recovered_closely_and_noise_is_smoothed():
    curve = hermite(
        np.array([0.0, 0.0]),
        np.array([300.0, 0.0]),
        np.array([0.0, 400.0]),
        np.array([-300.0, 0.0]),
    )
    rng = np.random.default_rng(0)
    noisy = curve + rng.normal(0, 2.0, curve.shape)
    noisy[0], noisy[-1] = curve[0], curve[-1]
    fitted = fit_hermite_curve(noisy, 1)
    assert deviation(fitted, curve) < 3.0  # within the noise, though the noise is 2 px
    roughness_in = np.abs(np.diff(noisy, 2, axis=0)).mean()
    roughness_out = np.abs(np.diff(fitted, 2, axis=0)).mean()
    assert roughness_out < roughness_in / 5


def test_more_segments_fit_a_wiggly_line_better():
    t = np.linspace(0, 1, 300)
    wiggly = np.stack([600 * t, 60 * np.sin(3 * np.pi * t)], axis=1)
    errors = [deviation(fit_hermite_curve(wiggly, n), wiggly) for n in (1, 2, 4, 8)]
    assert errors[0] > errors[1] > errors[2] > errors[3]
    assert errors[3] < 1.0


def test_fit_is_parameterised_by_arc_length():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [1000.0, 0.0]])
    out = fit_hermite_curve(pts, 1)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert np.allclose(steps, steps.mean(), rtol=1e-2)


def test_segments_must_be_positive():
    with pytest.raises(ValueError):
        fit_hermite_curve(np.array([[0.0, 0.0], [1.0, 1.0]]), 0)
