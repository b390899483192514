"""``sketchanim render`` (and ``convert --preview``): an animation file to pictures."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError, UsageError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.options import DEFAULT_FPS
from sketchanim.engine.overlay import DrawnLine, drawn_lines, key_times, stroke_overlay
from sketchanim.engine.pipeline import ConvertResult, PlannedLine, plan_lines, resolve_views
from sketchanim.engine.scene import (
    RENDER_VIEWS,
    Frame,
    ImageCamera,
    Motion,
    Overlay,
    bones,
    carried_worlds,
    frame_times,
    image_camera,
    motion_view,
    time_label,
)
from sketchanim.engine.sketch import BodyLineRef, Sketch
from sketchanim.engine.view import View
from sketchanim.formats.image_files import check_render_size, render_output_kind, write_render
from sketchanim.formats.registry import read_animation, read_character, read_sketch
from sketchanim.formats.renderer import require_render_extra

from .convert import body_line_option, refuse_overwriting_inputs

FrameChoice = str | int | tuple[float, ...]
MOVIES = ("gif", "mp4")
#: Largest contact sheet, in pixels (a 1 GB image is not a picture anyone opens).
MAX_SHEET_PIXELS = 100_000_000


@dataclass(frozen=True)
class RenderSummary:
    lines: tuple[str, ...]
    warnings: tuple[str, ...]


@dataclass(frozen=True)
class RenderRequest:
    """How to render, as the options say it (see ``sketchanim render --help``)."""

    frames: FrameChoice | None = None
    sheet: tuple[int, int] | None = None
    size: tuple[int, int] = (640, 480)
    fps: float | None = None
    view: str | None = None
    skeleton: bool = False


def run_render(
    animation: Path,
    output: str,
    request: RenderRequest,
    *,
    strokes: Path | None = None,
    character: Path | None = None,
    body_line: str | None = None,
    drawing: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> RenderSummary:
    """Render the animation file ``animation`` (or a character's rest pose) to ``output``
    (a string: a trailing ``/`` says a folder), the inputs read within ``limits``."""
    require_render_extra()
    kind = render_output_kind(output, sheet=request.sheet)
    inputs = [(animation, f"the animation {animation}")]
    inputs += [(p, f"the input {p}") for p in (strokes, character) if p is not None]
    refuse_overwriting_inputs(Path(output), inputs)
    animated, clip = read_animation(animation, limits=limits)
    if character is not None:
        body = read_character(character, limits=limits)
        motion = Motion(body.skeleton, clip, animated.skeleton, body.meshes())
        matched = carried_worlds(body.skeleton, animated.skeleton, motion.worlds(np.zeros(1)))[1]
        if matched == 0:
            raise InputError(
                f"no joint of {character} has a namesake in {animation}; --character must "
                "be the character the animation was made for",
                file=str(character),
            )
    else:
        motion = Motion(animated.skeleton, clip, animated.skeleton, animated.meshes())
    sketch = None
    if strokes is not None:
        sketch = read_sketch(strokes, drawing=drawing, limits=limits)
    return render_motion(
        motion,
        output,
        kind,
        request,
        sketch=sketch,
        body_line=body_line,
        sketch_file=str(strokes) if strokes is not None else None,
    )


#: ``convert --preview x.png``: a contact sheet of this many frames, evenly spaced.
PREVIEW_SHEET = (4, 3)
PREVIEW_CELL = (320, 240)


def render_preview(
    character: Character, result: ConvertResult, sketch: Sketch, output: str, kind: str
) -> RenderSummary:
    """``convert --preview``: the conversion just made, rendered with its strokes over it
    from memory. A .png preview is a contact sheet (:data:`PREVIEW_SHEET` cells of
    :data:`PREVIEW_CELL`; one cell for a single pose), a movie or folder every frame."""
    clip = result.clip
    motion = Motion(character.skeleton, clip, character.skeleton, character.meshes())
    request = RenderRequest()
    if kind == "sheet":
        cols, rows = PREVIEW_SHEET if clip.n_frames > 2 else (1, 1)
        request = RenderRequest(frames=cols * rows, sheet=(cols, rows), size=PREVIEW_CELL)
    return render_motion(motion, output, kind, request, sketch=sketch, lines=result.lines)


def render_motion(
    motion: Motion,
    output: str | Path,
    kind: str,
    request: RenderRequest,
    *,
    sketch: Sketch | None = None,
    body_line: str | None = None,
    sketch_file: str | None = None,
    lines: Sequence[PlannedLine] | None = None,
) -> RenderSummary:
    """Render ``motion`` to ``output`` (of render kind ``kind``), with ``sketch``'s strokes
    over it when given (``lines``: the sketch already planned on ``motion.skeleton``)."""
    warnings: list[str] = []
    width, height = request.size
    clip = motion.clip
    clip_times = clip.times if clip is not None else np.zeros(1)
    drawn: list[DrawnLine] = []
    keys: list[float] = []
    if sketch is not None:
        if lines is None:
            lines, planning_warnings = _plan(sketch, motion, request.view, body_line, sketch_file)
            warnings.extend(planning_warnings)
        view: View = lines[0].view
        drawn = drawn_lines(lines, view.name)
        others = sorted({p.view.name for p in lines} - {view.name})
        if others:
            warnings.append(
                f"the render uses view {view.name!r}'s camera; strokes drawn in "
                f"{', '.join(repr(o) for o in others)} are not overlaid"
            )
        keys = key_times(lines)
    else:
        name = request.view or "front"
        if name not in RENDER_VIEWS:
            raise UsageError(f"unknown view {name!r}; views: {', '.join(RENDER_VIEWS)}")
        view = motion_view(motion, name, clip_times, width, height)
    check_render_size(output, kind, width, height)
    camera = image_camera(view, width, height)
    times = _times(request, kind, motion, clip, clip_times, keys, has_strokes=sketch is not None)
    fps = request.fps or (clip.fps if clip is not None else DEFAULT_FPS)
    if kind == "sheet":
        cols, rows = request.sheet or (1, 1)
        if cols * rows * width * height > MAX_SHEET_PIXELS:
            raise UsageError(
                f"a {cols}x{rows} sheet of {width}x{height} frames is over "
                f"{MAX_SHEET_PIXELS // 1_000_000} megapixels; use fewer or smaller cells"
            )
    images = _images(motion, camera, times, drawn, draw_skeleton=request.skeleton)
    warnings.extend(
        write_render(output, images, kind=kind, fps=fps, count=len(times), sheet=request.sheet)
    )
    n = len(times)
    what = f"{n} frame{'s' if n != 1 else ''}, {width}x{height}"
    if n > 1:
        what += f", {times.min():.3f}–{times.max():.3f} s"
    else:
        what += f", t = {times[0]:.3f} s"
    if kind in MOVIES:
        what += f" at {fps:g} fps"
    return RenderSummary(lines=(f"rendered {output}: {what}",), warnings=tuple(warnings))


def _plan(
    sketch: Sketch,
    motion: Motion,
    view: str | None,
    body_line: str | None,
    sketch_file: str | None,
) -> tuple[list[PlannedLine], list[str]]:
    """The strokes planned on the rendered skeleton, as ``convert`` plans them."""
    skeleton = motion.skeleton
    try:
        views, default_view = resolve_views(sketch, skeleton, view)
        ref: BodyLineRef | None = body_line_option(body_line, skeleton, sketch)
        lines, warnings = plan_lines(sketch, sketch.strokes, skeleton, views, default_view, ref)
    except InputError as err:
        raise err.located(file=sketch_file) from None
    if not lines:
        raise InputError("no stroke can be placed on the character", file=sketch_file)
    return lines, warnings


def _times(
    request: RenderRequest,
    kind: str,
    motion: Motion,
    clip: Clip | None,
    clip_times: NDArray[np.float64],
    keys: list[float],
    *,
    has_strokes: bool,
) -> NDArray[np.float64]:
    selection = request.frames
    if selection == "keys" and not has_strokes:
        raise UsageError("--frames keys needs --strokes (the key times are the strokes')")
    if selection is None:
        if kind == "png":
            selection = (float(clip_times[0]),)
        elif kind == "sheet":
            cols, rows = request.sheet or (1, 1)
            selection = cols * rows
        else:
            selection = "all"
    grid = None
    if kind in MOVIES and selection == "all" and clip is not None:
        grid = request.fps or clip.fps
    times = frame_times(selection, motion.span, clip_times, keys, grid)
    if kind == "png" and len(times) != 1:
        raise UsageError(
            f"a .png holds one frame and --frames gives {len(times)}; render a contact "
            "sheet with --sheet COLSxROWS, a .gif, an .mp4 or a folder of frames"
        )
    if kind == "sheet":
        cols, rows = request.sheet or (1, 1)
        if len(times) > cols * rows:
            raise UsageError(
                f"--frames gives {len(times)} frames and a {cols}x{rows} sheet holds {cols * rows}"
            )
    return times


def _images(
    motion: Motion,
    camera: ImageCamera,
    times: NDArray[np.float64],
    drawn: list[DrawnLine],
    *,
    draw_skeleton: bool,
) -> Iterator[NDArray[np.uint8]]:
    """The rendered frames, one at a time."""
    from sketchanim.formats.renderer import Renderer, mesh_looks

    meshes = motion.mesh_set
    show_skeleton = draw_skeleton or not meshes.meshes
    renderer = Renderer(
        camera.width,
        camera.height,
        mesh_looks(meshes),
        bones(motion.skeleton) if show_skeleton else None,
        motion.skeleton.n_joints,
    )
    try:
        for k, (joints, points) in enumerate(motion.poses(times)):
            time = float(times[k])
            overlay = stroke_overlay(drawn, camera, time, joints) if drawn else Overlay()
            frame = Frame(time, points, joints, overlay, time_label(time, k, len(times)))
            yield renderer.render(camera, frame)
    finally:
        renderer.close()
