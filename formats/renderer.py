"""Pixels of a :class:`~sketchanim.engine.scene.Frame`: VTK, off-screen.

VTK (the ``render`` extra) draws with OpenGL through EGL or OSMesa, with no display: the
meshes flat-shaded in one colour each under a headlight, the skeleton's sticks and joints
on a layer above them (seen through the mesh), and the 2D overlay — strokes, dots, labels —
on a top layer in image pixels. The same scene renders to the same pixels on one machine.
VTK is imported when a renderer is made, never by ``sketchanim --help``.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.errors import UsageError
from sketchanim.engine.mesh import MeshSet
from sketchanim.engine.scene import Frame, ImageCamera

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

BACKGROUND = (0.96, 0.96, 0.95)
SKELETON_COLOR = (0.10, 0.32, 0.72)
JOINT_COLOR = (0.05, 0.18, 0.45)
LABEL_COLOR = (0.15, 0.15, 0.15)
#: Segments of a dot's outline: round at the sizes drawn (≤ 16 px).
DOT_SIDES = 16
MISSING_EXTRA = (
    "rendering needs the optional packages of the 'render' extra: pip install 'sketchanim[render]'"
)


@dataclass(frozen=True)
class MeshLook:
    """How one mesh is drawn: its triangles and a flat sRGB colour."""

    faces: IntArray
    color: tuple[float, float, float]
    opacity: float = 1.0


def mesh_looks(mesh_set: MeshSet) -> list[MeshLook]:
    """Each mesh's triangles and flat colour: its material's base colour (times the mean
    colour of its base-colour texture, when it has one), linear to sRGB."""
    looks = []
    mean_of: dict[int, NDArray[np.float64]] = {}
    for mesh in mesh_set.meshes:
        rgba = np.array((0.8, 0.8, 0.8, 1.0))
        if mesh.material is not None and mesh.material < len(mesh_set.materials):
            material = mesh_set.materials[mesh.material]
            rgba = np.array(material.base_color, dtype=np.float64)
            index = material.base_color_texture
            if index is not None and 0 <= index < len(mesh_set.textures):
                if index not in mean_of:
                    mean_of[index] = _mean_linear_colour(mesh_set.textures[index].data)
                rgba[:3] *= mean_of[index]
        srgb = tuple(float(v) for v in _linear_to_srgb(np.clip(rgba[:3], 0.0, 1.0)))
        opacity = float(np.clip(rgba[3], 0.05, 1.0))
        looks.append(MeshLook(mesh.faces, (srgb[0], srgb[1], srgb[2]), opacity))
    return looks


def _mean_linear_colour(data: bytes) -> NDArray[np.float64]:
    """The mean linear RGB of an encoded image (white when it does not decode)."""
    from PIL import Image

    try:
        with Image.open(io.BytesIO(data)) as image:
            image.thumbnail((64, 64))
            rgb = np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0
    except Exception:  # a texture the converter carries but Pillow cannot read
        return np.ones(3)
    return _srgb_to_linear(rgb).reshape(-1, 3).mean(axis=0)


def _linear_to_srgb(c: FloatArray) -> FloatArray:
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def _srgb_to_linear(c: FloatArray) -> FloatArray:
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4))


#: The modules of the ``render`` extra: VTK, Pillow, imageio-ffmpeg.
RENDER_MODULES = ("vtkmodules", "PIL", "imageio_ffmpeg")


def require_render_extra() -> None:
    """A usage error naming the ``render`` extra unless its packages are installed; checked
    before any work (finding a module does not import it)."""
    import importlib.util

    for name in RENDER_MODULES:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            raise UsageError(MISSING_EXTRA)


def _vtk() -> Any:
    """The VTK modules the renderer uses, or a usage error naming the extra."""
    try:
        import vtkmodules.vtkRenderingFreeType  # noqa: F401  (text)
        import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (the OpenGL back end)
        from vtkmodules import vtkCommonCore, vtkCommonDataModel, vtkRenderingCore
        from vtkmodules.util import numpy_support
    except ImportError:
        raise UsageError(MISSING_EXTRA) from None
    vtkCommonCore.vtkObject.GlobalWarningDisplayOff()  # "bad X server connection" and the like

    class Modules:
        core = vtkCommonCore
        data = vtkCommonDataModel
        rendering = vtkRenderingCore
        numpy = numpy_support

    return Modules


class Renderer:
    """An off-screen VTK window of ``width × height`` pixels drawing ``looks`` (one per
    mesh, in the order of :attr:`Frame.mesh_points`) and, when ``bones`` is given, the
    skeleton's sticks (``(B, 2)`` joint pairs) and its ``n_joints`` joints."""

    def __init__(
        self,
        width: int,
        height: int,
        looks: Sequence[MeshLook],
        bones: IntArray | None,
        n_joints: int = 0,
    ) -> None:
        vtk = _vtk()
        self._vtk = vtk
        self.width, self.height = int(width), int(height)
        window = vtk.rendering.vtkRenderWindow()
        window.SetOffScreenRendering(1)
        window.SetSize(self.width, self.height)
        window.SetMultiSamples(0)
        window.SetNumberOfLayers(3)
        self._window = window
        scene = vtk.rendering.vtkRenderer()
        scene.SetBackground(*BACKGROUND)
        scene.SetLayer(0)
        sticks = vtk.rendering.vtkRenderer()
        sticks.SetLayer(1)
        sticks.SetActiveCamera(scene.GetActiveCamera())
        flat = vtk.rendering.vtkRenderer()
        flat.SetLayer(2)
        scene.UseFXAAOn()  # smooth edges for a fraction of multisampling's cost
        for renderer in (scene, sticks, flat):
            window.AddRenderer(renderer)
        self._scene, self._sticks, self._flat = scene, sticks, flat
        self._meshes = []
        for look in looks:
            poly, points = self._polydata(look.faces, cells_kind="polys")
            actor = self._actor(poly)
            prop = actor.GetProperty()
            prop.SetColor(*look.color)
            prop.SetOpacity(look.opacity)
            prop.SetInterpolationToFlat()
            prop.SetAmbient(0.25)
            prop.SetDiffuse(0.8)
            prop.SetSpecular(0.0)
            scene.AddActor(actor)
            self._meshes.append((poly, points))
        self._skeleton = None
        if bones is not None:
            lines, line_points = self._polydata(bones, cells_kind="lines")
            line_actor = self._actor(lines)
            line_actor.GetProperty().SetColor(*SKELETON_COLOR)
            line_actor.GetProperty().SetLineWidth(3.0)
            line_actor.GetProperty().LightingOff()
            dots, dot_points = self._polydata(
                np.arange(n_joints, dtype=np.int64)[:, None], cells_kind="verts"
            )
            dot_actor = self._actor(dots)
            dot_actor.GetProperty().SetColor(*JOINT_COLOR)
            dot_actor.GetProperty().SetPointSize(7.0)
            dot_actor.GetProperty().RenderPointsAsSpheresOn()
            dot_actor.GetProperty().LightingOff()
            sticks.AddActor(line_actor)
            sticks.AddActor(dot_actor)
            self._skeleton = (lines, line_points, dots, dot_points, n_joints)
        self._overlay: list[Any] = []

    # building blocks ------------------------------------------------------------------------

    def _polydata(self, cells: IntArray, *, cells_kind: str) -> tuple[Any, Any]:
        """A polydata over a points array replaced every frame, with fixed cells (``polys``
        triangles, ``lines`` pairs or ``verts`` singles)."""
        vtk = self._vtk
        poly = vtk.data.vtkPolyData()
        points = vtk.core.vtkPoints()
        points.SetDataTypeToDouble()
        poly.SetPoints(points)
        if len(cells):
            array = vtk.data.vtkCellArray()
            width = cells.shape[1]
            offsets = np.arange(0, (len(cells) + 1) * width, width, dtype=np.int64)
            array.SetData(
                vtk.numpy.numpy_to_vtkIdTypeArray(offsets, deep=True),
                vtk.numpy.numpy_to_vtkIdTypeArray(
                    np.ascontiguousarray(cells, dtype=np.int64).reshape(-1), deep=True
                ),
            )
            {"polys": poly.SetPolys, "lines": poly.SetLines, "verts": poly.SetVerts}[cells_kind](
                array
            )
        return poly, points

    def _actor(self, poly: Any) -> Any:
        mapper = self._vtk.rendering.vtkPolyDataMapper()
        mapper.SetInputData(poly)
        mapper.ScalarVisibilityOff()
        actor = self._vtk.rendering.vtkActor()
        actor.SetMapper(mapper)
        return actor

    def _set_points(self, points: Any, poly: Any, values: FloatArray) -> None:
        data = self._vtk.numpy.numpy_to_vtk(np.ascontiguousarray(values, dtype=np.float64), deep=1)
        points.SetData(data)
        poly.Modified()

    # a frame --------------------------------------------------------------------------------

    def render(self, camera: ImageCamera, frame: Frame) -> NDArray[np.uint8]:
        """The frame's pixels, ``(height, width, 3)`` uint8, rows top to bottom."""
        for (poly, points), values in zip(self._meshes, frame.mesh_points, strict=True):
            self._set_points(points, poly, values)
        if self._skeleton is not None:
            lines, line_points, dots, dot_points, n_joints = self._skeleton
            self._set_points(line_points, lines, frame.joints)
            self._set_points(dot_points, dots, frame.joints[:n_joints])
        self._place_camera(camera, frame)
        self._draw_overlay(frame)
        self._window.Render()
        return self._pixels()

    def _place_camera(self, camera: ImageCamera, frame: Frame) -> None:
        view = camera.view
        vtk_camera = self._scene.GetActiveCamera()
        forward = view.forward
        points = [frame.joints.reshape(-1, 3), *(p.reshape(-1, 3) for p in frame.mesh_points)]
        everything = np.concatenate(points) if points else np.zeros((1, 3))
        depth = (everything - view.eye) @ forward
        if camera.orthographic:
            # An orthographic image does not depend on where along f the eye is: put it
            # behind everything so that nothing is clipped by the near plane.
            size = float(np.ptp(everything, axis=0).max()) + 1.0
            eye = view.eye + forward * min(0.0, float(depth.min()) - size)
            vtk_camera.ParallelProjectionOn()
            vtk_camera.SetParallelScale(camera.view_height / 2.0)
        else:
            eye = view.eye
            vtk_camera.ParallelProjectionOff()
            vtk_camera.SetViewAngle(camera.view_height)
        vtk_camera.SetPosition(*eye)
        vtk_camera.SetFocalPoint(*(eye + forward))
        vtk_camera.SetViewUp(*view.up)
        low, high = everything.min(axis=0), everything.max(axis=0)
        pad = 0.01 * float(np.linalg.norm(high - low)) + 1e-3
        bounds = [v for pair in zip(low - pad, high + pad, strict=True) for v in pair]
        self._scene.ResetCameraClippingRange(bounds)
        self._sticks.ResetCameraClippingRange(bounds)

    def _draw_overlay(self, frame: Frame) -> None:
        for actor in self._overlay:
            self._flat.RemoveViewProp(actor)
        self._overlay = []
        overlay = frame.overlay
        for line in overlay.lines:
            if len(line.points) < 2:
                continue
            pairs = np.stack([np.arange(len(line.points) - 1), np.arange(1, len(line.points))], 1)
            actor = self._flat_actor(line.points, pairs, "lines")
            prop = actor.GetProperty()
            prop.SetColor(*line.color)
            prop.SetOpacity(line.opacity)
            prop.SetLineWidth(line.width)
            self._add_flat(actor)
        for dots in overlay.dots:
            if not len(dots.points):
                continue
            angle = np.arange(DOT_SIDES) * (2.0 * math.pi / DOT_SIDES)
            ring = np.stack([np.cos(angle), np.sin(angle)], axis=1) * (dots.size / 2.0)
            outline = (dots.points[:, None, :] + ring[None]).reshape(-1, 2)
            cells = np.arange(len(outline), dtype=np.int64).reshape(-1, DOT_SIDES)
            actor = self._flat_actor(outline, cells, "polys")
            actor.GetProperty().SetColor(*dots.color)
            self._add_flat(actor)
        for text, where, align in overlay.labels:
            self._add_flat(self._text(text, where, align))
        if frame.label:
            self._add_flat(self._text(frame.label, np.array([8.0, 6.0]), "top-left"))

    def _flat_actor(self, pixels: FloatArray, cells: IntArray, kind: str) -> Any:
        """A 2D actor at image pixels (origin top-left, +y down)."""
        vtk = self._vtk
        poly, points = self._polydata(np.asarray(cells, dtype=np.int64), cells_kind=kind)
        display = np.zeros((len(pixels), 3))
        display[:, 0] = pixels[:, 0]
        display[:, 1] = self.height - pixels[:, 1]
        self._set_points(points, poly, display)
        mapper = vtk.rendering.vtkPolyDataMapper2D()
        mapper.SetInputData(poly)
        mapper.ScalarVisibilityOff()
        actor = vtk.rendering.vtkActor2D()
        actor.SetMapper(mapper)
        return actor

    def _text(self, text: str, where: FloatArray, align: str) -> Any:
        """Text at image pixel ``where``: ``align`` says which of its corners (or the left
        or right middle) sits there: ``top-left``, ``left``, ``right``, ``bottom-left``."""
        actor = self._vtk.rendering.vtkTextActor()
        actor.SetInput(text)
        prop = actor.GetTextProperty()
        prop.SetFontFamilyToCourier()
        prop.SetFontSize(max(10, round(min(self.width, self.height) / 60)))
        prop.SetColor(*LABEL_COLOR)
        vertical, horizontal = {
            "top-left": ("top", "left"),
            "bottom-left": ("bottom", "left"),
            "left": ("centered", "left"),
            "right": ("centered", "right"),
        }[align]
        {
            "top": prop.SetVerticalJustificationToTop,
            "bottom": prop.SetVerticalJustificationToBottom,
            "centered": prop.SetVerticalJustificationToCentered,
        }[vertical]()
        {"left": prop.SetJustificationToLeft, "right": prop.SetJustificationToRight}[horizontal]()
        actor.SetDisplayPosition(int(round(where[0])), int(round(self.height - where[1])))
        return actor

    def _add_flat(self, actor: Any) -> None:
        self._flat.AddViewProp(actor)
        self._overlay.append(actor)

    def _pixels(self) -> NDArray[np.uint8]:
        vtk = self._vtk
        data = vtk.core.vtkUnsignedCharArray()
        self._window.GetPixelData(0, 0, self.width - 1, self.height - 1, 0, data, 0)
        rgb = vtk.numpy.vtk_to_numpy(data).reshape(self.height, self.width, 3)
        return np.ascontiguousarray(rgb[::-1])

    def close(self) -> None:
        self._window.Finalize()
