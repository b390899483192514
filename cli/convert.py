"""``sketchanim convert``: read the strokes and the character, run the pipeline, write."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sketchanim.engine.body_line import is_automatic, resolve_path
from sketchanim.engine.errors import InputError
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.engine.skeleton import Skeleton
from sketchanim.engine.sketch import BodyLineRef, Sketch
from sketchanim.formats.registry import output_format as pick_output_format
from sketchanim.formats.registry import read_character, read_sketch, write_clip


@dataclass(frozen=True)
class ConvertSummary:
    """What ``convert`` tells its user: a few lines of summary, the warnings, and (for
    ``--verbose``) the reader's notes."""

    lines: tuple[str, ...]
    warnings: tuple[str, ...]
    notes: tuple[str, ...] = ()


def body_line_option(text: str | None, skeleton: Skeleton, sketch: Sketch) -> BodyLineRef | None:
    """``--body-line``: a reference the engine reads like any body line written in a file
    (``FROM:TO``, ``A,B,C``, a name, ``auto``), checked against the character before any
    work so a mistake is reported at the option."""
    if text is None:
        return None
    ref = BodyLineRef(spec=text)
    if not is_automatic(ref, sketch.body_lines):
        try:
            resolve_path(skeleton, ref, sketch.body_lines)
        except InputError as err:
            raise InputError(err.message, where="--body-line") from None
    return ref


def run_convert(
    strokes: Path,
    character_path: Path,
    output: Path,
    *,
    fps: float | None = None,
    stretch: str = "translate",
    preserve_volume: bool = False,
    view: str | None = None,
    body_line: str | None = None,
    drawing: int | None = None,
    bvh_order: str = "ZXY",
    output_format: str | None = None,
    keep_animations: bool = False,
) -> ConvertSummary:
    """Convert one stroke file on one character into one output file."""
    fmt = pick_output_format(output, output_format)  # fail on a bad output before any work
    sketch = read_sketch(strokes, drawing=drawing)
    character = read_character(character_path)
    options = ConvertOptions(
        fps=fps,
        stretch=stretch,
        preserve_volume=preserve_volume,
        default_view=view,
        default_body_line=body_line_option(body_line, character.skeleton, sketch),
    )
    try:
        result = convert_sketch(sketch, character.skeleton, options)
    except InputError as err:
        raise err.located(file=str(strokes)) from None
    written = write_clip(
        output,
        character,
        result.clip,
        output=fmt,
        animation_name=strokes.stem,
        keep_animations=keep_animations,
        bvh_order=bvh_order,
    )
    clip = result.clip
    lines = [
        f"wrote {output}: {clip.n_frames} frame{'s' if clip.n_frames != 1 else ''}, "
        f"{clip.duration:.3f} s at {clip.fps:g} fps"
    ]
    for index, planned in enumerate(result.lines):
        role = "primary" if index == 0 else "secondary"
        n = len(planned.keys)
        if planned.curve is not None:
            hops = len(planned.curve.hops)
            what = f"space-time {planned.curve.summary}" + (f" ({hops} hops)" if hops > 1 else "")
        else:
            what = f"{n} key{'s' if n != 1 else ''}"
        lines.append(f"  {role} line {planned.line.label} in view {planned.view.name!r}: {what}")
    if stretch == "scale":
        report = result.report
        where = f" at {report.max_shear_joint}" if report.max_shear_joint else ""
        lines.append(f"  --stretch scale: largest shear {report.max_shear_deg:.3f} deg{where}")
    warnings = (*sketch.warnings, *result.warnings, *written)
    return ConvertSummary(
        lines=tuple(lines), warnings=tuple(dict.fromkeys(warnings)), notes=sketch.notes
    )
