"""Helpers of the batch tests and benchmarks: stroke files drawn over any rig, Quick, Draw!
data, and running ``sketchanim batch`` as a process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from support import bend_polyline

from sketchanim.cli.inspect import describe_character

SKETCHANIM = [sys.executable, "-m", "sketchanim.cli.main"]


def key_line_document(character: Path, *, seconds: float = 5.0, n_keys: int = 6) -> dict:
    """A stroke file of ``n_keys`` key lines over ``seconds`` on the character's longest
    chain (on the canvas of its default view), each the rest line bent another way."""
    description = describe_character(Path(character))
    pixels = {joint["name"]: np.array(joint["pixel"]) for joint in description["joints"]}

    def length(chain):
        points = np.array([pixels[name] for name in chain["joints"]])
        return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())

    chain = max(description["chains"], key=length)
    rest = np.array([pixels[name] for name in chain["joints"]])
    strokes = []
    for k, key_time in enumerate(np.linspace(0.0, seconds, n_keys)):
        bent = bend_polyline(rest, curl=0.5 * np.sin(k), tilt=0.15 * np.cos(k), samples=40)
        drawn = k * 1.0 + np.linspace(0.0, 0.4, len(bent))
        strokes.append(
            {
                "id": f"k{k}",
                "kind": "key",
                "body_line": {"from": chain["from"], "to": chain["to"]},
                "key_time": round(float(key_time), 6),
                "points": [
                    [round(float(x), 2), round(float(y), 2), round(float(t), 4)]
                    for (x, y), t in zip(bent, drawn, strict=True)
                ],
            }
        )
    return {"format": "sketchanim.strokes", "version": 1, "fps": 30, "strokes": strokes}


def quickdraw_lines(n_drawings: int) -> str:
    """ndjson of ``n_drawings`` Quick, Draw! raw drawings: one pen stroke each, a gentle arc
    drawn in 0.3 s, bent a little more in each drawing."""
    lines = []
    for k in range(n_drawings):
        u = np.linspace(0.0, 1.0, 20)
        xs = 100 + 40 * np.sin(np.pi * u) * (1 + 0.3 * k)
        ys = 50 + 300 * u
        ts = 300 * u
        row = [[round(float(v), 1) for v in values] for values in (xs, ys, ts)]
        lines.append(json.dumps({"word": "line", "key_id": str(k), "drawing": [row]}))
    return "\n".join(lines) + "\n"


def run_batch(*args, cwd=None, env=None, timeout=300) -> subprocess.CompletedProcess:
    """``sketchanim batch ARGS`` as a process (text output)."""
    return subprocess.run(
        [*SKETCHANIM, "batch", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )
