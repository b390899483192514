"""Which reader or writer handles a file: one suffix registry, the modules imported only when
a file of theirs is read or written (so ``sketchanim --help`` never loads pygltflib)."""

from __future__ import annotations

from pathlib import Path

from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError, OutputError
from sketchanim.engine.sketch import Sketch

CHARACTER_SUFFIXES = {
    ".gltf": "gltf",
    ".glb": "gltf",
    ".usd": "usd",
    ".usda": "usd",
    ".usdc": "usd",
    ".usdz": "usd",
}
SKETCH_SUFFIXES = {".json": "json"}
OUTPUT_FORMATS = {".glb": "glb", ".gltf": "gltf", ".usda": "usda", ".usdc": "usdc", ".usd": "usd"}


def read_character(path: str | Path) -> Character:
    """Read a rigged character, chosen by the file's suffix."""
    path = Path(path)
    kind = CHARACTER_SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise InputError(
            f"unknown character format {path.suffix or '(no suffix)'!r}; "
            f"sketchanim reads {', '.join(sorted(CHARACTER_SUFFIXES))}",
            file=str(path),
        )
    if kind == "usd":
        from .usd import read_character_usd

        return read_character_usd(path)
    from .gltf import read_character_gltf

    return read_character_gltf(path)


def read_sketch(path: str | Path) -> Sketch:
    """Read a stroke file, chosen by the file's suffix."""
    path = Path(path)
    kind = SKETCH_SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise InputError(
            f"unknown stroke file format {path.suffix or '(no suffix)'!r}; "
            f"sketchanim reads {', '.join(sorted(SKETCH_SUFFIXES))}",
            file=str(path),
        )
    from .strokes_json import read_sketch_json

    return read_sketch_json(path)


def output_format(path: str | Path, override: str | None = None) -> str:
    """The output format of ``path``: ``override`` when given, else from its suffix."""
    if override is not None:
        if override not in OUTPUT_FORMATS.values():
            raise OutputError(
                f"unknown output format {override!r}; formats: "
                f"{', '.join(sorted(set(OUTPUT_FORMATS.values())))}",
                file=str(path),
            )
        return override
    suffix = Path(path).suffix.lower()
    if suffix not in OUTPUT_FORMATS:
        raise OutputError(
            f"cannot tell the output format from {suffix or '(no suffix)'!r}; "
            f"use one of {', '.join(OUTPUT_FORMATS)}",
            file=str(path),
        )
    return OUTPUT_FORMATS[suffix]


def write_clip(
    path: str | Path,
    character: Character,
    clip: Clip,
    *,
    output: str,
    animation_name: str = "sketchanim",
    keep_animations: bool = False,
) -> None:
    """Write ``clip`` on ``character`` to ``path`` in format ``output``."""
    if output in ("glb", "gltf"):
        from .gltf import write_clip_gltf

        write_clip_gltf(
            path,
            character,
            clip,
            animation_name=animation_name,
            keep_animations=keep_animations,
            binary=output == "glb",
        )
        return
    if output in ("usda", "usdc", "usd"):
        from .usd import write_clip_usd

        target = Path(path)
        if target.suffix.lower() != f".{output}":
            raise OutputError(
                f"a USD file written as {output} needs the suffix .{output}", file=str(path)
            )
        write_clip_usd(target, character, clip, keep_animations=keep_animations)
        return
    raise OutputError(f"unknown output format {output!r}", file=str(path))
