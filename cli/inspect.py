"""``sketchanim inspect``: what a stroke-file author needs to know about a character."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.skeleton import maximal_chains
from sketchanim.engine.view import framing_view
from sketchanim.formats.registry import read_character


def describe_character(
    path: Path,
    *,
    canvas: tuple[float, float] = (1000.0, 1000.0),
    view: str = "front",
    limits: Limits = DEFAULT_LIMITS,
) -> dict[str, Any]:
    """A JSON-ready description: joints (tree order, with parents, rest world positions
    and their pixels in ``view``), maximal linear chains, the rest bounding box and the
    framing of ``view`` (a built-in view: front, back, left, right, top); the file read
    within ``limits``."""
    character = read_character(path, limits=limits)
    skeleton = character.skeleton
    rest = skeleton.rest_positions()
    width, height = canvas
    framing = framing_view(view, rest, width, height)
    pixels = framing.project(rest)
    joints = [
        {
            "index": j,
            "name": skeleton.names[j],
            "parent": skeleton.names[p] if p >= 0 else None,
            "position": [round(float(v), 6) for v in rest[j]],
            "pixel": [round(float(v), 2) for v in pixels[j]],
        }
        for j, p in enumerate(skeleton.parents)
    ]
    chains = [
        {
            "from": skeleton.names[c[0]],
            "to": skeleton.names[c[-1]],
            "bones": len(c) - 1,
            "joints": [skeleton.names[j] for j in c],
        }
        for c in maximal_chains(skeleton)
    ]
    low, high = rest.min(axis=0), rest.max(axis=0)
    return {
        "file": str(path),
        "format": character.source_format,
        "joint_count": skeleton.n_joints,
        "joints": joints,
        "chains": chains,
        "rest_bounds": {
            "min": [round(float(v), 6) for v in low],
            "max": [round(float(v), 6) for v in high],
            "size": [round(float(v), 6) for v in high - low],
        },
        "view": {
            "name": framing.name,
            "projection": framing.projection,
            "eye": [round(float(v), 6) for v in framing.eye],
            "target": [round(float(v), 6) for v in framing.target],
            "up": [round(float(v), 6) for v in framing.up],
            "ortho_height": round(float(framing.ortho_height or 0.0), 6),
            "canvas": {"width": width, "height": height},
        },
    }


def format_description(d: dict[str, Any]) -> str:
    """The text form of :func:`describe_character`."""
    out = [
        f"{d['file']}: {d['format']}, {d['joint_count']} joints",
        "",
        f"joints (rest world position, metres; pixel in view {d['view']['name']!r}):",
    ]
    depth: dict[str, int] = {}
    for joint in d["joints"]:
        level = 0 if joint["parent"] is None else depth[joint["parent"]] + 1
        depth[joint["name"]] = level
        x, y, z = joint["position"]
        px, py = joint["pixel"]
        out.append(
            f"  {'  ' * level}{joint['name']}  ({x:.4f}, {y:.4f}, {z:.4f})  [{px:.1f}, {py:.1f}]"
        )
    out += ["", f"maximal linear chains ({len(d['chains'])}):"]
    for chain in d["chains"]:
        out.append(f"  {chain['from']} -> {chain['to']}  ({chain['bones']} bones)")

    def vec(values: list[float]) -> str:
        return "(" + ", ".join(f"{v:.4f}" for v in values) + ")"

    b = d["rest_bounds"]
    v = d["view"]
    out += [
        "",
        f"rest bounding box (metres): min {vec(b['min'])}  max {vec(b['max'])}",
        f"view {v['name']!r}: orthographic, eye {vec(v['eye'])}, target {vec(v['target'])}, "
        f"up {vec(v['up'])}, ortho_height {v['ortho_height']:.4f}, "
        f"canvas {v['canvas']['width']:g}x{v['canvas']['height']:g}",
    ]
    return "\n".join(out)


#: Largest tracing sheet side, in pixels.
MAX_SHEET_SIDE = 8192


def render_tracing_sheet(
    path: Path,
    output: Path,
    *,
    canvas: tuple[float, float],
    view: str,
    limits: Limits = DEFAULT_LIMITS,
) -> str:
    """``inspect --render``: the rest pose in ``view`` on the stroke canvas, pixel for
    pixel (a 1000×1000 canvas is a 1000×1000 PNG), with the canvas frame, the skeleton,
    and the end joints of the maximal chains dotted and named — a sheet to draw strokes
    over in Krita or Inkscape. Returns the summary line."""
    import numpy as np

    from sketchanim.engine.errors import UsageError
    from sketchanim.engine.overlay import canvas_frame
    from sketchanim.engine.scene import (
        Dots2D,
        Frame,
        Overlay,
        bones,
        image_camera,
        posed_worlds,
    )
    from sketchanim.formats.image_files import render_output_kind, write_render
    from sketchanim.formats.renderer import Renderer, mesh_looks, require_render_extra

    from .convert import refuse_overwriting_inputs

    require_render_extra()
    width, height = (int(round(v)) for v in canvas)
    if not (16 <= width <= MAX_SHEET_SIDE and 16 <= height <= MAX_SHEET_SIDE):
        raise UsageError(f"--render draws the canvas pixel for pixel: 16 to {MAX_SHEET_SIDE} px")
    kind = render_output_kind(output, sheet=None)
    if kind != "png":
        raise UsageError(f"--render writes a .png tracing sheet, not {output}")
    refuse_overwriting_inputs(output, [(path, f"the character {path}")])
    character = read_character(path, limits=limits)
    skeleton = character.skeleton
    camera = image_camera(
        framing_view(view, skeleton.rest_positions(), width, height), width, height
    )
    worlds = posed_worlds(skeleton, None, np.zeros(1))
    mesh_set = character.meshes()
    from sketchanim.engine.mesh import skin_points

    points = tuple(skin_points(mesh, worlds)[0] for mesh in mesh_set.meshes)
    joints = worlds[0, :, :3, 3]
    chains = maximal_chains(skeleton)
    ends = sorted({j for chain in chains for j in (chain[0], chain[-1])})
    pixels = camera.project(joints[ends])
    labels = tuple(
        _end_label(_short_name(skeleton.names, j), pixels[k], width) for k, j in enumerate(ends)
    )
    overlay = Overlay(
        lines=(canvas_frame(camera),),
        dots=(Dots2D(pixels, (0.80, 0.16, 0.10), 7.0),),
        labels=labels,
    )
    frame = Frame(0.0, points, joints, overlay, f"{path.name}: rest pose, view {view!r}")
    renderer = Renderer(width, height, mesh_looks(mesh_set), bones(skeleton), skeleton.n_joints)
    try:
        image = renderer.render(camera, frame)
    finally:
        renderer.close()
    write_render(output, iter([image]), kind="png", fps=1.0, count=1)
    return (
        f"wrote {output}: tracing sheet {width}x{height}, view {view!r}, "
        f"{len(ends)} chain ends labelled"
    )


def _short_name(names: tuple[str, ...], j: int) -> str:
    """A joint's name without its ``prefix:`` namespace where that is still unique (stroke
    files may name joints so, DESIGN.md), else in full."""
    from sketchanim.engine.skeleton import strip_namespace

    short = strip_namespace(names[j])
    return short if sum(strip_namespace(n) == short for n in names) == 1 else names[j]


def _end_label(name: str, pixel: Any, width: int) -> tuple[str, Any, str]:
    """A chain end's label beside its dot, pointing away from the middle of the sheet (two
    ends side by side, feet, do not write over each other) unless it would leave the
    sheet, then above the dot, towards the middle."""
    import numpy as np

    font = max(10, round(width / 60))
    text_width = 0.62 * font * len(name)  # Courier: 0.6 em per character
    x, y = float(pixel[0]), float(pixel[1])
    right = x >= width / 2.0
    if right and x + 8.0 + text_width > width:
        return name, np.array([x, y - font]), "right"
    if not right and x - 8.0 - text_width < 0.0:
        return name, np.array([x, y - font]), "left"
    return name, np.array([x + 8.0 if right else x - 8.0, y]), "left" if right else "right"
