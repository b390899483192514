"""Regenerate the pictures the README shows, from bundled fixtures, with sketchanim itself.

    python docs/make_pictures.py            # writes docs/*.png
    python docs/make_pictures.py OUT_DIR    # writes them elsewhere (the tests do)

Each picture is a ``convert`` of a fixture stroke file followed by a ``render`` of the
result with the strokes overlaid, so a change to the motion shows in the README's
pictures when they are regenerated. Rendering is deterministic on one machine; another
machine's OpenGL driver may anti-alias edges differently.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"

#: picture name -> (stroke file, character, render options)
PICTURES: dict[str, tuple[str, str, list[str]]] = {
    "lamp_hops_sheet.png": (
        "lamp_hops.json",
        "lamp.glb",
        ["--sheet", "4x2", "--size", "320x240"],
    ),
    # The bounces and rolls of issue 9: regenerated once its fixes land, to show them.
    "worm_roll_sheet.png": (
        "worm_roll.json",
        "worm.glb",
        ["--sheet", "5x2", "--size", "320x240"],
    ),
    "worm_bounce_roll_bounce_sheet.png": (
        "worm_bounce_roll_bounce.json",
        "worm.glb",
        ["--sheet", "5x2", "--size", "320x240"],
    ),
    # Twist cans (issue 12): the worm's head turns a quarter turn, then a third the other way.
    "worm_twist_sheet.png": (
        "worm_twist.json",
        "worm.glb",
        ["--sheet", "5x1", "--size", "360x360", "--frames", "0,0.5,1,1.5,2"],
    ),
    "humanoid_keys_sheet.png": (
        "humanoid_keys.json",
        "humanoid.glb",
        ["--sheet", "4x1", "--size", "320x320", "--frames", "keys"],
    ),
}


def sketchanim(*args: str | Path) -> None:
    command = [sys.executable, "-m", "sketchanim.cli.main", *(str(a) for a in args), "-q"]
    subprocess.run(command, check=True)


def make_pictures(folder: Path) -> list[Path]:
    """Write every picture of :data:`PICTURES` into ``folder``; returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    with tempfile.TemporaryDirectory() as scratch:
        for name, (strokes, character, options) in PICTURES.items():
            stroke_file = FIXTURES / "strokes" / strokes
            animation = Path(scratch) / f"{Path(name).stem}.glb"
            sketchanim("convert", stroke_file, "-c", FIXTURES / "characters" / character,
                       "-o", animation)  # fmt: skip
            sketchanim("render", animation, "-o", folder / name, "--strokes", stroke_file,
                       *options)  # fmt: skip
            written.append(folder / name)
    return written


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs"
    for path in make_pictures(target):
        print(path)
