import math

import numpy as np
import pytest

from sketchanim.engine.errors import InputError
from sketchanim.engine.view import View, framing_view


def ortho(**kw):
    args = dict(
        name="o",
        eye=(0, 1, 5),
        target=(0, 1, 0),
        up=(0, 1, 0),
        projection="orthographic",
        ortho_height=2.0,
        fov_y=None,
        width=800,
        height=600,
    )
    args.update(kw)
    return View(**args)


def persp(**kw):
    args = dict(
        name="p",
        eye=(1, 2, 4),
        target=(0, 1, 0),
        up=(0, 1, 0),
        projection="perspective",
        ortho_height=None,
        fov_y=math.radians(40),
        width=800,
        height=600,
    )
    args.update(kw)
    return View(**args)


def test_orthographic_projection_formula():
    v = ortho()
    # camera coordinates of (0.5, 1.5, 0): x = 0.5, y = 0.5; H/h = 300 px per metre.
    assert np.allclose(v.project(np.array([0.5, 1.5, 0.0])), [400 + 150, 300 - 150])
    assert np.allclose(v.project(np.array([0.5, 1.5, -7.0])), [550, 150])


def test_perspective_projection_formula():
    v = persp(eye=(0, 0, 5), target=(0, 0, 0))
    f = 300 / math.tan(math.radians(20))
    p = np.array([1.0, 0.5, 0.0])  # z = 5 in camera coordinates
    assert np.allclose(v.project(p), [400 + f * 1 / 5, 300 - f * 0.5 / 5])


@pytest.mark.parametrize("make", [ortho, persp])
def test_rays_pass_through_their_pixels(make):
    v = make()
    rng = np.random.default_rng(1)
    px = rng.uniform(0, 800, size=(50, 2))
    origins, directions = v.rays(px)
    assert np.allclose(np.linalg.norm(directions, axis=1), 1.0)
    for lam in (0.5, 3.0, 10.0):
        assert np.allclose(v.project(origins + lam * directions), px, atol=1e-8)


@pytest.mark.parametrize("make", [ortho, persp])
def test_unproject_lands_on_the_action_plane(make):
    v = make()
    plane_point = np.array([0.3, 0.8, -0.5])
    px = np.array([[100.0, 200.0], [650.0, 420.0]])
    world = v.unproject(px, plane_point)
    assert np.allclose((world - plane_point) @ v.forward, 0.0, atol=1e-12)
    assert np.allclose(v.project(world), px)


def test_camera_frame_follows_the_design_conventions():
    v = ortho()
    assert np.allclose(v.forward, [0, 0, -1])
    assert np.allclose(v.right, [1, 0, 0])
    assert np.allclose(v.camera_up, [0, 1, 0])


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(eye=(0, 1, 0)), "same point"),
        (dict(up=(0, 0, 1)), "parallel"),
        (dict(ortho_height=0.0), "ortho_height"),
        (dict(projection="fisheye"), "projection"),
    ],
)
def test_bad_views_are_input_errors(kw, message):
    with pytest.raises(InputError, match=message):
        ortho(**kw)


def test_default_front_view_frames_the_rest_pose():
    rest = np.array([[0.0, 0.0, 0.0], [0.2, 1.8, 0.1], [-0.6, 1.4, -0.1], [0.6, 1.4, 0.0]])
    v = framing_view("front", rest, 1000, 500)
    assert v.projection == "orthographic"
    assert np.allclose(v.target, [0.0, 0.9, 0.0])
    assert np.allclose(v.forward, [0, 0, -1])
    # max(box height 1.8, box width 1.2 * H/W = 0.6) * 1.5
    assert v.ortho_height == pytest.approx(2.7)
    px = v.project(rest)
    assert np.all(px >= 0) and np.all(px[:, 0] <= 1000) and np.all(px[:, 1] <= 500)


def test_unknown_builtin_view():
    with pytest.raises(InputError, match="unknown view 'diagonal'"):
        framing_view("diagonal", np.zeros((2, 3)), 100, 100)
