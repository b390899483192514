"""Which reader or writer handles a file: one suffix registry, the modules imported only when
a file of theirs is read or written (so a glTF-to-glTF conversion never loads usd-core or
svgelements: USD's import cost is paid only for USD files)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sketchanim.engine.errors import InputError, OutputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits

if TYPE_CHECKING:  # (not imported for the suffix tables: batch's planning stays light)
    from sketchanim.engine.character import Character
    from sketchanim.engine.clip import Clip
    from sketchanim.engine.sketch import Sketch

from .files import read_input

CHARACTER_SUFFIXES = {
    ".gltf": "gltf",
    ".glb": "gltf",
    ".usd": "usd",
    ".usda": "usd",
    ".usdc": "usd",
    ".usdz": "usd",
    ".bvh": "bvh",
}
SKETCH_SUFFIXES = {
    ".json": "json",
    ".svg": "svg",
    ".inkml": "inkml",
    ".ndjson": "quickdraw",
}
OUTPUT_FORMATS = {
    ".glb": "glb",
    ".gltf": "gltf",
    ".usda": "usda",
    ".usdc": "usdc",
    ".usd": "usd",
    ".usdz": "usdz",
    ".bvh": "bvh",
}
USD_OUTPUTS = ("usda", "usdc", "usd", "usdz")


def read_character(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> Character:
    """Read a rigged character, chosen by the file's suffix, within ``limits``."""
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

        return read_character_usd(path, limits=limits)
    if kind == "bvh":
        from .bvh import read_character_bvh

        return read_character_bvh(path, limits=limits)
    from .gltf import read_character_gltf

    return read_character_gltf(path, limits=limits)


def read_sketch(
    path: str | Path, *, drawing: int | None = None, limits: Limits = DEFAULT_LIMITS
) -> Sketch:
    """Read a stroke file, chosen by its suffix (and, for ``.json``, by its content: a
    sketchanim stroke file is an object, Quick, Draw! data a drawing or a list of them),
    within ``limits`` (the file's size, its strokes and their samples).

    ``drawing`` picks a drawing of a Quick, Draw! file (default the first).
    """
    path = Path(path)
    kind = SKETCH_SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise InputError(
            f"unknown stroke file format {path.suffix or '(no suffix)'!r}; "
            f"sketchanim reads {', '.join(sorted(SKETCH_SUFFIXES))}",
            file=str(path),
        )
    if kind == "json":
        # One read: what the file holds decides which reader decodes it.
        return read_input(
            path,
            lambda data: _decode_json_strokes(data, drawing, limits),
            limits=limits,
        )
    if drawing is not None and kind != "quickdraw":
        raise InputError("--drawing picks a drawing of a Quick, Draw! file", file=str(path))
    if kind == "svg":
        from .strokes_svg import read_sketch_svg

        return read_sketch_svg(path, limits=limits)
    if kind == "inkml":
        from .strokes_inkml import read_sketch_inkml

        return read_sketch_inkml(path, limits=limits)
    from .strokes_quickdraw import read_sketch_quickdraw

    return read_sketch_quickdraw(path, drawing=drawing or 0, limits=limits)


def is_quickdraw_file(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> bool:
    """Whether :func:`read_sketch` reads ``path`` as Quick, Draw! data (an ``.ndjson``, or a
    ``.json`` holding a drawing or a list of them); False for a file it cannot read (its
    reading says why)."""
    path = Path(path)
    kind = SKETCH_SUFFIXES.get(path.suffix.lower())
    if kind != "json":
        return kind == "quickdraw"
    try:
        return read_input(path, _is_quickdraw_json, limits=limits)
    except InputError:
        return False


def _decode_json_strokes(data: bytes, drawing: int | None, limits: Limits) -> Sketch:
    """A ``.json`` file's strokes: a sketchanim stroke file, or Quick, Draw! raw data."""
    if _is_quickdraw_json(data):
        from .strokes_quickdraw import decode_sketch_quickdraw

        return decode_sketch_quickdraw(data, drawing=drawing or 0, limits=limits)
    if drawing is not None:
        raise InputError("--drawing picks a drawing of a Quick, Draw! file")
    from .strokes_json import decode_sketch_json

    return decode_sketch_json(data, limits=limits)


def _is_quickdraw_json(data: bytes) -> bool:
    """JSON holding Quick, Draw! raw data (a drawing, or a list of them)."""
    head = data[:4096].lstrip()
    if head.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte order mark
        head = head[3:].lstrip()
    if head.startswith(b"["):
        return True
    if head.startswith(b"{") and b'"drawing"' in head and b"sketchanim.strokes" not in head:
        from .json_text import parse_json

        try:
            document: Any = parse_json(data.decode("utf-8-sig"))
        except (InputError, ValueError):  # JSONDecodeError and UnicodeDecodeError too
            return False
        return isinstance(document, dict) and "drawing" in document and "format" not in document
    return False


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


@dataclass(frozen=True)
class Written:
    """What :func:`write_clip` wrote: ``warnings`` (what the format could not hold) and
    ``assets``, the files it wrote beside the output (a USD text or crate file's textures),
    each by its path from the output's folder."""

    warnings: tuple[str, ...] = ()
    assets: tuple[str, ...] = ()


def write_clip(
    path: str | Path,
    character: Character,
    clip: Clip,
    *,
    output: str,
    animation_name: str = "sketchanim",
    keep_animations: bool = False,
    bvh_order: str = "ZXY",
    assets_beside: bool = True,
) -> Written:
    """Write ``clip`` on ``character`` to ``path`` in format ``output``; returns what the
    format could not hold, and the files written beside the output (:class:`Written`).

    ``assets_beside=False`` says that ``path`` is a stand-in whose folder is not where the
    output ends up (standard output): a USD text or crate file then leaves its textures
    out, with a warning, instead of writing them beside ``path``."""
    if output in ("glb", "gltf"):
        from .gltf import write_clip_gltf

        return Written(
            tuple(
                write_clip_gltf(
                    path,
                    character,
                    clip,
                    animation_name=animation_name,
                    keep_animations=keep_animations,
                    binary=output == "glb",
                )
            )
        )
    if output in USD_OUTPUTS:
        from .usd import write_clip_usd

        target = Path(path)
        if target.suffix.lower() != f".{output}":
            raise OutputError(
                f"a USD file written as {output} needs the suffix .{output}", file=str(path)
            )
        report = write_clip_usd(
            target,
            character,
            clip,
            keep_animations=keep_animations,
            assets_beside=assets_beside,
        )
        return Written(tuple(report.warnings), tuple(report.assets))
    if output == "bvh":
        from .bvh import write_clip_bvh

        return Written(tuple(write_clip_bvh(path, character, clip, rotation_order=bvh_order)))
    raise OutputError(f"unknown output format {output!r}", file=str(path))


def read_animation(
    path: str | Path, *, animation: int = 0, limits: Limits = DEFAULT_LIMITS
) -> tuple[Character, Clip | None]:
    """The character a file holds (as :func:`read_character` reads it) and its animation,
    on that character's skeleton in the engine's frame (+Y up, metres; ``joint_names ==
    character.skeleton.names``), or None when the file holds no animation.

    - glTF/GLB: animation ``animation`` (sketchanim writes its own at index 0), see
      :func:`.gltf_animation.animation_clip_gltf`; a file without animations gives None.
    - USD: the Skeleton's bound ``SkelAnimation``; None when none is bound.
    - BVH: the MOTION table; ``Frames: 0`` holds no motion and gives None (a BVH always
      has a MOTION section, so that is how a BVH says "no animation").

    ``animation`` picks among a glTF file's animations; USD and BVH hold one (any other
    index is an InputError). Errors are :class:`InputError` naming the file; ``limits``
    bound what the file may ask for.
    """
    path = Path(path)
    character = read_character(path, limits=limits)
    kind = CHARACTER_SUFFIXES[path.suffix.lower()]
    try:
        if kind == "gltf":
            from .gltf_animation import animation_clip_gltf

            return character, animation_clip_gltf(character, animation, limits=limits)
        if animation != 0:
            raise InputError(f"has one animation (index 0), not {animation!r}")
        if kind == "usd":
            from .usd import UsdSource, animation_clip_usd

            source = character.source
            if not isinstance(source, UsdSource) or source.animation_path is None:
                return character, None
            return character, animation_clip_usd(character, path, limits=limits)
        from .bvh import BvhSource, motion_clip_bvh

        source = character.source
        if not isinstance(source, BvhSource) or source.n_frames == 0:
            return character, None
        return character, motion_clip_bvh(character, limits=limits)
    except InputError as err:
        raise err.located(file=str(path)) from None
