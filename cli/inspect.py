"""``sketchanim inspect``: what a stroke-file author needs to know about a character."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sketchanim.engine.skeleton import maximal_chains
from sketchanim.engine.view import framing_view
from sketchanim.formats.registry import read_character


def describe_character(
    path: Path, *, canvas: tuple[float, float] = (1000.0, 1000.0), view: str = "front"
) -> dict[str, Any]:
    """A JSON-ready description: joints (tree order, with parents, rest world positions
    and their pixels in ``view``), maximal linear chains, the rest bounding box and the
    framing of ``view`` (a built-in view: front, back, left, right, top)."""
    character = read_character(path)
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
