"""What a render shows, as numbers: the posed skeleton and meshes at chosen times, the camera
and how its canvas sits in the image, and the drawing laid over it.

Pure numpy: ``formats/renderer.py`` turns a :class:`Frame` into pixels with VTK.

The camera is a :class:`~sketchanim.engine.view.View` — with ``--strokes``, the strokes' own
view, so that a world point lands on the image pixel the view projects it to. A canvas
whose shape differs from the image's is fitted inside it (scaled by
``min(image W / canvas W, image H / canvas H)``, centred), as an image viewer letterboxes.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .clip import Clip, sample_clip
from .errors import InputError
from .joint_names import match_joints
from .mesh import MeshSet, skin_points
from .skeleton import Skeleton, world_matrices
from .tolerances import GRID_ROUNDING
from .view import BUILTIN_VIEWS, ORTHOGRAPHIC, View, frame_points

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Views ``render`` frames an animation in without strokes: the built-in framings, ``side``
#: (``left``: the eye on −X sees the character's right side, and travel along +Z, its
#: facing, goes left to right) and ``three-quarter`` (the eye 35° round from the front
#: towards +X, the character's left, and 20° above).
_AZIMUTH, _ELEVATION = math.radians(35.0), math.radians(20.0)
RENDER_VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    **BUILTIN_VIEWS,
    "side": BUILTIN_VIEWS["left"],
    "three-quarter": (
        (
            -math.sin(_AZIMUTH) * math.cos(_ELEVATION),
            -math.sin(_ELEVATION),
            -math.cos(_AZIMUTH) * math.cos(_ELEVATION),
        ),
        (0.0, 1.0, 0.0),
    ),
}
#: Room left around the whole motion when a view is framed on it (1 = touching the edges).
MOTION_MARGIN = 1.15


@dataclass(frozen=True)
class ImageCamera:
    """A view's camera for an image of ``width × height`` pixels.

    Attributes
    ----------
    view : View
    width, height : int
        Image size in pixels.
    scale : float
        Image pixels per canvas pixel.
    offset : (2,) float
        Image pixel of the canvas's top-left corner.
    view_height : float
        What the image's height spans: metres (orthographic) or the vertical field of view
        in degrees (perspective).
    """

    view: View
    width: int
    height: int
    scale: float
    offset: FloatArray
    view_height: float

    @property
    def orthographic(self) -> bool:
        return self.view.projection == ORTHOGRAPHIC

    def canvas_to_image(self, pixels: FloatArray) -> FloatArray:
        """Image pixels (origin top-left, +y down) of canvas pixels ``(..., 2)``."""
        return self.offset + np.asarray(pixels, dtype=np.float64) * self.scale

    def project(self, points: FloatArray) -> FloatArray:
        """Image pixels ``(..., 2)`` of world points ``(..., 3)``."""
        return self.canvas_to_image(self.view.project(points))


def image_camera(view: View, width: int, height: int) -> ImageCamera:
    """Fit ``view``'s canvas in a ``width × height`` image (see the module docstring)."""
    scale = min(width / view.width, height / view.height)
    offset = np.array([width - view.width * scale, height - view.height * scale]) / 2.0
    if view.projection == ORTHOGRAPHIC:
        assert view.ortho_height is not None
        span = view.ortho_height * height / (view.height * scale)
    else:
        # focal length in image pixels is the canvas focal length times the scale
        span = math.degrees(2.0 * math.atan((height / 2.0) / (view.focal * scale)))
    return ImageCamera(view, int(width), int(height), float(scale), offset, float(span))


# posing ---------------------------------------------------------------------------------------


def posed_worlds(skeleton: Skeleton, clip: Clip | None, times: FloatArray) -> FloatArray:
    """Joint world matrices ``(T, J, 4, 4)`` of ``clip`` at ``times`` (the rest pose at
    every time when there is no clip)."""
    times = np.asarray(times, dtype=np.float64)
    if clip is None:
        n = len(times)
        rest = world_matrices(
            skeleton,
            skeleton.rotations[None],
            skeleton.translations[None],
            skeleton.scales[None],
        )
        return np.broadcast_to(rest, (n, *rest.shape[1:])).copy()
    sample = sample_clip(clip, times)
    return world_matrices(skeleton, sample.rotations, sample.translations, sample.scales)


def carried_worlds(
    target: Skeleton, source: Skeleton, source_worlds: FloatArray
) -> tuple[FloatArray, int]:
    """World matrices ``(T, J_target, 4, 4)`` of ``target``'s joints moved by an animation
    of ``source`` (another file of the same character: a BVH or glTF written from it).

    Joints are matched by name (:mod:`~sketchanim.engine.joint_names`). Both files hold
    one rest pose, each in its own joint frames (a BVH has no rest rotations), so a
    matched joint carries the source joint's motion relative to its rest:
    ``W_t = W_s(t) · W_s(rest)⁻¹ · W_t(rest)``.
    An unmatched joint follows its parent rigidly. Returns the worlds and how many joints
    matched.
    """
    match = match_joints(target.names, source.names)
    columns = np.full(target.n_joints, -1, dtype=np.int64)
    columns[match.a] = match.b
    target_rest = posed_worlds(target, None, np.zeros(1))[0]
    source_rest = posed_worlds(source, None, np.zeros(1))[0]
    n_frames = source_worlds.shape[0]
    worlds = np.empty((n_frames, target.n_joints, 4, 4))
    local_rest = target.rest_local_matrices()
    for j, p in enumerate(target.parents):
        c = columns[j]
        if c >= 0:
            carry = np.linalg.solve(source_rest[c], target_rest[j])  # W_s(rest)⁻¹ · W_t(rest)
            worlds[:, j] = source_worlds[:, c] @ carry
        elif p >= 0:
            worlds[:, j] = worlds[:, p] @ local_rest[j]
        else:
            worlds[:, j] = target_rest[j]
    return worlds, len(match.a)


def bones(skeleton: Skeleton) -> IntArray:
    """Parent-child joint pairs ``(B, 2)``: the sticks of a skeleton drawing."""
    pairs = [(p, j) for j, p in enumerate(skeleton.parents) if p >= 0]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


# what a frame shows ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Stroke2D:
    """A polyline laid over the image: image pixels ``(N, 2)``, an sRGB colour, a width in
    pixels and an opacity."""

    points: FloatArray
    color: tuple[float, float, float]
    width: float
    opacity: float = 1.0


@dataclass(frozen=True)
class Dots2D:
    """Dots over the image at image pixels ``(N, 2)``, ``size`` pixels across."""

    points: FloatArray
    color: tuple[float, float, float]
    size: float


@dataclass(frozen=True)
class Overlay:
    """What is drawn over the 3D scene, in order: lines, then dots, then labels (text, the
    image pixel it is anchored at, and which of its sides sits there: ``left``,
    ``right``, ``top-left``, ``bottom-left``)."""

    lines: tuple[Stroke2D, ...] = ()
    dots: tuple[Dots2D, ...] = ()
    labels: tuple[tuple[str, FloatArray, str], ...] = ()


@dataclass(frozen=True)
class Frame:
    """One image's content: mesh points per mesh ``(V_m, 3)``, joint world positions
    ``(J, 3)``, the overlay and the corner label."""

    time: float
    mesh_points: tuple[FloatArray, ...]
    joints: FloatArray
    overlay: Overlay = field(default_factory=Overlay)
    label: str = ""


def time_label(time: float, index: int, count: int) -> str:
    """The corner label: the time and the frame's place among those rendered."""
    return f"t = {time:.3f} s   {index + 1}/{count}"


# a motion to render ---------------------------------------------------------------------------

#: Frames posed and skinned at a time: vectorised, yet bounded in memory for long clips of
#: dense meshes (32 frames of a 100k-point mesh are 77 MB).
CHUNK_FRAMES = 32
#: The most frames one render makes (an hour at 60 fps).
MAX_FRAMES = 216_000


@dataclass(frozen=True)
class Motion:
    """What is rendered: a skeleton, its joint worlds at any times, and meshes bound to it.

    Attributes
    ----------
    skeleton : Skeleton
        The skeleton drawn, whose joints the meshes' influences index.
    clip : Clip or None
        The animation of ``source`` (None: the rest pose).
    source : Skeleton
        The skeleton the clip animates: ``skeleton`` itself, or the skeleton of another
        file of the same character whose motion is carried over (:func:`carried_worlds`).
    mesh_set : MeshSet
        Meshes bound to :attr:`skeleton` (none: the skeleton is drawn alone).
    """

    skeleton: Skeleton
    clip: Clip | None
    source: Skeleton
    mesh_set: MeshSet = field(default_factory=MeshSet)

    @property
    def span(self) -> tuple[float, float]:
        if self.clip is None:
            return (0.0, 0.0)
        return (float(self.clip.times[0]), float(self.clip.times[-1]))

    def worlds(self, times: FloatArray) -> FloatArray:
        """Joint world matrices ``(T, J, 4, 4)`` of :attr:`skeleton` at ``times``."""
        worlds = posed_worlds(self.source, self.clip, times)
        if self.source is self.skeleton:
            return worlds
        return carried_worlds(self.skeleton, self.source, worlds)[0]

    def poses(self, times: FloatArray) -> Iterator[tuple[FloatArray, tuple[FloatArray, ...]]]:
        """Per time, in order: joint world positions ``(J, 3)`` and each mesh's skinned
        points ``(V, 3)``, computed :data:`CHUNK_FRAMES` at a time."""
        times = np.asarray(times, dtype=np.float64)
        for start in range(0, len(times), CHUNK_FRAMES):
            worlds = self.worlds(times[start : start + CHUNK_FRAMES])
            skinned = [skin_points(mesh, worlds) for mesh in self.mesh_set.meshes]
            for k in range(worlds.shape[0]):
                yield worlds[k, :, :3, 3], tuple(points[k] for points in skinned)

    def extremes(self, times: FloatArray, axes: FloatArray) -> FloatArray:
        """The points of the motion at ``times`` that are extreme along ``axes (3, 3)``
        (rows: a camera's right, up, forward): enough to frame all of it."""
        keep = []
        for joints, meshes in self.poses(times):
            points = np.concatenate([joints, *meshes])
            coords = points @ axes.T
            keep.append(points[np.concatenate([coords.argmin(axis=0), coords.argmax(axis=0)])])
        return np.concatenate(keep) if keep else np.zeros((1, 3))


def motion_view(motion: Motion, name: str, times: FloatArray, width: int, height: int) -> View:
    """An orthographic framing, from one of :data:`RENDER_VIEWS`, of the whole motion at
    ``times`` (every joint and mesh point of every frame) with :data:`MOTION_MARGIN` round
    it: a travelling character stays in frame."""
    if name not in RENDER_VIEWS:
        raise InputError(f"unknown view {name!r}; views: {', '.join(RENDER_VIEWS)}")
    direction, up = (np.array(v, dtype=np.float64) for v in RENDER_VIEWS[name])
    direction /= np.linalg.norm(direction)
    right = np.cross(direction, up)
    right /= np.linalg.norm(right)
    axes = np.stack([right, np.cross(right, direction), direction])
    points = motion.extremes(times, axes)
    return frame_points(name, direction, up, points, width, height, margin=MOTION_MARGIN)


def frame_times(
    selection: str | int | Sequence[float],
    span: tuple[float, float],
    clip_times: FloatArray | None,
    keys: Sequence[float],
    grid_fps: float | None = None,
) -> FloatArray:
    """The times a render shows.

    ``selection`` is ``"all"`` (the clip's own frames; with ``grid_fps``, for a movie, the
    grid ``k / grid_fps`` over the clip's span instead), ``"keys"`` (``keys``), a count
    ``N`` (evenly spaced over the span, both ends included) or explicit times in seconds.
    """
    t0, t1 = span
    if isinstance(selection, str) and selection == "all":
        if grid_fps is not None:
            n = int(np.floor((t1 - t0) * grid_fps + GRID_ROUNDING)) + 1
            _check_count(n)
            return t0 + np.arange(n) / grid_fps
        return np.asarray(clip_times if clip_times is not None else [t0], dtype=np.float64)
    if isinstance(selection, str) and selection == "keys":
        if not keys:
            raise InputError("--frames keys: the strokes hold no key times")
        return np.asarray(sorted(keys), dtype=np.float64)
    if isinstance(selection, int):
        _check_count(selection)
        return np.linspace(t0, t1, selection) if selection > 1 else np.array([t0])
    times = np.asarray(list(selection), dtype=np.float64)
    _check_count(len(times))
    if not np.all(np.isfinite(times)):
        raise InputError("--frames: times must be finite numbers of seconds")
    return times


def _check_count(n: int) -> None:
    if not 1 <= n <= MAX_FRAMES:
        raise InputError(f"a render makes 1 to {MAX_FRAMES} frames; this one asks for {n}")
