"""Cameras: world points <-> canvas pixels (DESIGN.md "Conventions: Views").

``forward f = normalize(target − eye)``, ``right r = normalize(f × up)``, ``u = r × f``.
A world point ``p`` has camera coordinates ``x = (p−eye)·r``, ``y = (p−eye)·u``,
``z = (p−eye)·f``.

- orthographic, height ``h``: ``px = W/2 + x·H/h``, ``py = H/2 − y·H/h``;
- perspective, vertical field of view ``φ``: ``F = (H/2)/tan(φ/2)``,
  ``px = W/2 + F·x/z``, ``py = H/2 − F·y/z``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .tolerances import MIN_FRAMING_HEIGHT, PARALLEL_UP_FRACTION, SAME_POINT_M, TINY

FloatArray = NDArray[np.float64]

ORTHOGRAPHIC = "orthographic"
PERSPECTIVE = "perspective"

# Built-in framings: the direction the camera looks along and its up vector. `front` is
# DESIGN.md's default view; the others frame the character the same way from other sides.
BUILTIN_VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "front": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "back": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "left": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "right": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "top": ((0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
}


@dataclass(frozen=True)
class View:
    """A camera and the canvas it projects onto.

    Attributes
    ----------
    name : str
    eye, target, up : (3,) float, metres
    projection : ``"orthographic"`` or ``"perspective"``
    ortho_height : float or None
        World height (metres) the canvas height spans, orthographic only.
    fov_y : float or None
        Vertical field of view in radians, perspective only.
    width, height : float
        Canvas size in pixels.
    """

    name: str
    eye: FloatArray
    target: FloatArray
    up: FloatArray
    projection: str
    ortho_height: float | None
    fov_y: float | None
    width: float
    height: float
    forward: FloatArray = field(init=False, repr=False, compare=False)
    right: FloatArray = field(init=False, repr=False, compare=False)
    camera_up: FloatArray = field(init=False, repr=False, compare=False)
    basis: FloatArray = field(init=False, repr=False, compare=False)
    focal: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for attr in ("eye", "target", "up"):
            value = np.array(getattr(self, attr), dtype=np.float64)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise InputError(f"view {self.name!r}: {attr} must be three finite numbers")
            value.setflags(write=False)
            object.__setattr__(self, attr, value)
        if np.linalg.norm(self.target - self.eye) < SAME_POINT_M:
            raise InputError(f"view {self.name!r}: eye and target are the same point")
        f = self.target - self.eye
        up_length = max(float(np.linalg.norm(self.up)), TINY)
        if (
            float(np.linalg.norm(np.cross(f, self.up)))
            < PARALLEL_UP_FRACTION * float(np.linalg.norm(f)) * up_length
        ):
            raise InputError(f"view {self.name!r}: up is parallel to the viewing direction")
        if not (self.width > 0 and self.height > 0):
            raise InputError(f"view {self.name!r}: the canvas must have a positive size")
        if self.projection == ORTHOGRAPHIC:
            if self.ortho_height is None or not self.ortho_height > 0:
                raise InputError(f"view {self.name!r}: ortho_height must be positive")
        elif self.projection == PERSPECTIVE:
            if self.fov_y is None or not 0.0 < self.fov_y < math.pi:
                raise InputError(f"view {self.name!r}: fov_y_deg must be in (0, 180)")
        else:
            raise InputError(
                f"view {self.name!r}: projection must be 'orthographic' or 'perspective'"
            )

        # The camera frame, fixed once: forward f, right r, up u; rows r, u, f of `basis`
        # turn world vectors into camera coordinates.
        forward = f / np.linalg.norm(f)
        right = np.cross(forward, self.up)
        right /= np.linalg.norm(right)
        camera_up = np.cross(right, forward)
        basis = np.stack([right, camera_up, forward])
        for name, value in (
            ("forward", forward),
            ("right", right),
            ("camera_up", camera_up),
            ("basis", basis),
        ):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        # Pixels per world unit (orthographic) or the focal length in pixels (perspective).
        if self.ortho_height is not None and self.projection == ORTHOGRAPHIC:
            focal = self.height / self.ortho_height
        else:
            assert self.fov_y is not None
            focal = (self.height / 2.0) / math.tan(self.fov_y / 2.0)
        object.__setattr__(self, "focal", float(focal))

    # projection ---------------------------------------------------------------------------

    def camera_coordinates(self, points: FloatArray) -> FloatArray:
        """Camera coordinates ``(x, y, z)`` of world points ``(..., 3)``."""
        return (np.asarray(points, dtype=np.float64) - self.eye) @ self.basis.T

    def project(self, points: FloatArray) -> FloatArray:
        """Canvas pixels ``(..., 2)`` of world points ``(..., 3)``.

        A perspective projection of a point at or behind the eye has no pixel: it comes out
        non-finite, and callers that can meet such points check for it.
        """
        c = self.camera_coordinates(points)
        focal = self.focal
        if self.projection == ORTHOGRAPHIC:
            x, y = c[..., 0], c[..., 1]
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                x, y = c[..., 0] / c[..., 2], c[..., 1] / c[..., 2]
        return np.stack([self.width / 2.0 + focal * x, self.height / 2.0 - focal * y], axis=-1)

    def rays(self, pixels: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The world rays through canvas pixels ``(..., 2)``: origins and unit directions.

        Orthographic rays start on the plane of the eye and all point along ``f``;
        perspective rays all start at the eye.
        """
        px = np.asarray(pixels, dtype=np.float64)
        focal = self.focal
        x = (px[..., 0] - self.width / 2.0) / focal
        y = (self.height / 2.0 - px[..., 1]) / focal
        r, u, f = self.right, self.camera_up, self.forward
        if self.projection == ORTHOGRAPHIC:
            origins = self.eye + x[..., None] * r + y[..., None] * u
            directions = np.broadcast_to(f, origins.shape).copy()
        else:
            d = x[..., None] * r + y[..., None] * u + f
            directions = d / np.linalg.norm(d, axis=-1, keepdims=True)
            origins = np.broadcast_to(self.eye, directions.shape).copy()
        return origins, directions

    def unproject(self, pixels: FloatArray, plane_point: FloatArray) -> FloatArray:
        """World points ``(..., 3)`` where the rays through ``pixels`` meet the plane
        through ``plane_point`` with normal ``f`` (the action plane, DESIGN.md)."""
        origins, directions = self.rays(pixels)
        f = self.forward
        depth = (np.asarray(plane_point, dtype=np.float64) - origins) @ f
        return origins + directions * (depth / (directions @ f))[..., None]

    def with_canvas(self, width: float, height: float) -> View:
        return View(
            self.name,
            self.eye,
            self.target,
            self.up,
            self.projection,
            self.ortho_height,
            self.fov_y,
            width,
            height,
        )


#: The smallest canvas side (pixels) and the most one side may be times the other: a
#: character framed on a canvas of 1e-320 by 6 px is infinitely tall.
MIN_CANVAS_PX = 1e-6
MAX_CANVAS_ASPECT = 1e6


def check_canvas(width: float, height: float, where: str = "canvas") -> None:
    """Refuse a canvas no view can frame a character on (:data:`MIN_CANVAS_PX`,
    :data:`MAX_CANVAS_ASPECT`), naming ``where``."""
    if not (width >= MIN_CANVAS_PX and height >= MIN_CANVAS_PX):
        raise InputError(
            f"the canvas is {width:g} by {height:g} px; each side must be at least "
            f"{MIN_CANVAS_PX:g} px",
            where=where,
        )
    if max(width / height, height / width) > MAX_CANVAS_ASPECT:
        raise InputError(
            f"the canvas is {width:g} by {height:g} px; neither side may be more than "
            f"{MAX_CANVAS_ASPECT:g} times the other",
            where=where,
        )


def framing_view(
    name: str,
    rest_positions: FloatArray,
    width: float,
    height: float,
) -> View:
    """A built-in orthographic framing of a character's rest pose (DESIGN.md default view).

    The target is the centre of the bounding box of the rest joint positions;
    ``ortho_height = 1.5 × max(box height, box width × H/W)`` measured in the view's own
    camera axes, so the character fills two thirds of the canvas whichever side it is seen
    from. The eye sits in front of the box by one ``ortho_height`` plus its depth.
    """
    if name not in BUILTIN_VIEWS:
        raise InputError(f"unknown view {name!r}; built-in views: {', '.join(BUILTIN_VIEWS)}")
    direction, up = (np.array(v, dtype=np.float64) for v in BUILTIN_VIEWS[name])
    return frame_points(name, direction, up, rest_positions, width, height, margin=1.5)


def frame_points(
    name: str,
    direction: FloatArray,
    up: FloatArray,
    points: FloatArray,
    width: float,
    height: float,
    *,
    margin: float,
) -> View:
    """An orthographic view looking along ``direction`` at the centre of the box of
    ``points (..., 3)`` (in the view's own axes), ``ortho_height = margin ×
    max(box height, box width × H/W)``, the eye in front of the box by one
    ``ortho_height`` plus its depth."""
    direction = np.asarray(direction, dtype=np.float64)
    direction = direction / np.linalg.norm(direction)
    up = np.asarray(up, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    right = np.cross(direction, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, direction)
    if len(points):
        axes = np.stack([right, cam_up, direction])
        coords = points @ axes.T
        low, high = coords.min(axis=0), coords.max(axis=0)
        if np.all(np.isin(axes, (-1.0, 0.0, 1.0))):  # axis-aligned: the world box's centre
            centre = (points.min(axis=0) + points.max(axis=0)) / 2.0
        else:
            centre = ((low + high) / 2.0) @ axes
        extent_x, extent_y, extent_z = (float(v) for v in high - low)
    else:
        centre = np.zeros(3)
        extent_x = extent_y = extent_z = 0.0
    ortho_height = margin * max(extent_y, extent_x * height / width)
    if not ortho_height > MIN_FRAMING_HEIGHT:
        ortho_height = 1.0
    distance = ortho_height + extent_z
    return View(
        name,
        centre - direction * distance,
        centre,
        up,
        ORTHOGRAPHIC,
        float(ortho_height),
        None,
        float(width),
        float(height),
    )
