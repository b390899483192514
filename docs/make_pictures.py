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
    # A wave travelling down the tail (§5.3.2): eight frames over one period (0.75 s).
    "dragon_tail_wave_sheet.png": (
        "dragon_tail_wave.json",
        "dragon.glb",
        [
            "--sheet",
            "4x2",
            "--size",
            "400x300",
            "--frames",
            ",".join(f"{1.0 + k * 0.75 / 8:g}" for k in range(8)),
        ],
    ),
    # Twist cans (issue 12): the worm's head turns a quarter turn, then a third the other way.
    "worm_twist_sheet.png": (
        "worm_twist.json",
        "worm.glb",
        ["--sheet", "5x1", "--size", "360x360", "--frames", "0,0.5,1,1.5,2"],
    ),
    # Elastic key lines (issue 13): the worm swings past its left sway and snaps upright.
    "worm_elastic_sheet.png": (
        "worm_elastic.json",
        "worm.glb",
        ["--sheet", "6x2", "--size", "200x200", "--frames", "12"],
    ),
    # ICP mapping (issue 13): the same zigzag read by arc length (0 s: the bones cut its
    # corners) and with "mapping": "icp" (1 s: a joint on each corner).
    "worm_zigzag_sheet.png": (
        "worm_zigzag.json",
        "worm.glb",
        ["--sheet", "2x1", "--size", "420x480", "--frames", "0,1"],
    ),
    "humanoid_keys_sheet.png": (
        "humanoid_keys.json",
        "humanoid.glb",
        ["--sheet", "4x1", "--size", "320x320", "--frames", "keys"],
    ),
    # Refinements (§5.3.1): a key over-sketched at the apex of the lamp's last hop (its
    # time found on the curve), and the dragon's wing keys, drawn from the front, looping
    # while it flies its path (seen from the side with the strokes; from the front below).
    "lamp_hops_tuck_sheet.png": (
        "lamp_hops_tuck.json",
        "lamp.glb",
        [
            "--sheet",
            "5x2",
            "--size",
            "320x240",
            "--frames",
            "1.2,1.35,1.5,1.6,1.7,1.785,1.9,2.0,2.2,2.4",
        ],
    ),  # fmt: skip
    "dragon_loop_sheet.png": (
        "dragon_loop.json",
        "dragon.glb",
        ["--sheet", "5x2", "--size", "320x240"],
    ),
    # Every refinement at once: path, looping wings, tail wave and twist (issue 12).
    "dragon_layered_sheet.png": (
        "dragon_layered.json",
        "dragon.glb",
        ["--sheet", "5x2", "--size", "320x240"],
    ),
    # A track (issue 13, §4.3): one line of action passing from the left leg to the right,
    # back, then to the raised left arm and the raised right arm; keys and the frames between.
    "humanoid_track_sheet.png": (
        "humanoid_track.json",
        "humanoid.glb",
        [
            "--sheet",
            "5x2",
            "--size",
            "240x320",
            "--frames",
            "0,0.3,0.6,0.9,1.2,1.5,1.8,2,2.2,2.4",
        ],
    ),  # fmt: skip
    # Contacts on the exact path (issue 13): both feet planted while the hips sway and drop.
    "humanoid_planted_sheet.png": (
        "humanoid_planted.json",
        "humanoid.glb",
        ["--sheet", "5x1", "--size", "300x400", "--frames", "0,0.5,1,1.5,2"],
    ),
}

#: Pictures drawn without the strokes, from another camera: name -> (stroke file,
#: character, render options).
PICTURES_FROM_ELSEWHERE: dict[str, tuple[str, str, list[str]]] = {
    "dragon_layered_front_sheet.png": (
        "dragon_layered.json",
        "dragon.glb",
        ["--view", "front", "--sheet", "5x2", "--size", "320x240"],
    ),
    "humanoid_planted_side_sheet.png": (
        "humanoid_planted.json",
        "humanoid.glb",
        ["--view", "side", "--sheet", "5x1", "--size", "240x400", "--frames", "0,0.5,1,1.5,2"],
    ),
    "dragon_loop_front_sheet.png": (
        "dragon_loop.json",
        "dragon.glb",
        [
            "--view",
            "front",
            "--sheet",
            "5x2",
            "--size",
            "320x240",
            "--frames",
            "0,0.125,0.25,0.35,0.475,0.6,0.725,0.85,0.95,1.2",
        ],
    ),  # fmt: skip
}


def sketchanim(*args: str | Path) -> None:
    command = [sys.executable, "-m", "sketchanim.cli.main", *(str(a) for a in args), "-q"]
    subprocess.run(command, check=True)


def make_pictures(folder: Path) -> list[Path]:
    """Write every picture of :data:`PICTURES` into ``folder``; returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    with tempfile.TemporaryDirectory() as scratch:
        every = [(p, True) for p in PICTURES.items()]
        every += [(p, False) for p in PICTURES_FROM_ELSEWHERE.items()]
        for (name, (strokes, character, options)), overlaid in every:
            stroke_file = FIXTURES / "strokes" / strokes
            animation = Path(scratch) / f"{Path(name).stem}.glb"
            sketchanim("convert", stroke_file, "-c", FIXTURES / "characters" / character,
                       "-o", animation)  # fmt: skip
            overlay = ["--strokes", stroke_file] if overlaid else []
            sketchanim("render", animation, "-o", folder / name, *overlay, *options)
            written.append(folder / name)
    return written


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs"
    for path in make_pictures(target):
        print(path)
