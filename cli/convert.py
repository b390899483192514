"""``sketchanim convert``: read the strokes and the character, run the pipeline, write."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np

from sketchanim.engine.body_line import is_automatic, resolve_path
from sketchanim.engine.character import Character
from sketchanim.engine.elastic import with_default_interpolation
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.looping import loop_period
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import ConvertResult, convert_sketch
from sketchanim.engine.skeleton import Skeleton
from sketchanim.engine.sketch import BodyLineRef, Sketch
from sketchanim.engine.tolerances import DEFAULT_STRETCH_LIMITS
from sketchanim.formats.files import STDOUT_NAME, same_file, stdout_target
from sketchanim.formats.registry import output_format as pick_output_format
from sketchanim.formats.registry import read_character, read_sketch, write_clip


@dataclass(frozen=True)
class ConvertSummary:
    """What ``convert`` tells its user: a few lines of summary, the warnings, and (for
    ``--verbose``) the reader's notes and more ``details``; ``timings`` are seconds spent
    reading the inputs, in the engine and writing (what ``batch --report`` shows)."""

    lines: tuple[str, ...]
    warnings: tuple[str, ...]
    notes: tuple[str, ...] = ()
    timings: tuple[tuple[str, float], ...] = ()
    details: tuple[str, ...] = ()
    #: The files written beside the output (a USD file's textures), from its folder.
    assets: tuple[str, ...] = ()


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
    output: Path | None,
    *,
    fps: float | None = None,
    stretch: str = "translate",
    stretch_limits: tuple[float, float] | None = DEFAULT_STRETCH_LIMITS,
    preserve_volume: bool = False,
    view: str | None = None,
    body_line: str | None = None,
    drawing: int | None = None,
    bvh_order: str = "ZXY",
    output_format: str | None = None,
    keep_animations: bool = False,
    preview: str | None = None,
    limits: Limits = DEFAULT_LIMITS,
    load_character: Callable[..., Character] = read_character,
    interpolation: str | None = None,
    mapping: str | None = None,
    solver: str = "exact",
) -> ConvertSummary:
    """Convert one stroke file on one character into one output file, or onto standard
    output when ``output`` is None (``output_format`` then says the format).

    ``load_character`` reads the character (``batch`` passes one that keeps what it read).

    With ``preview``, also renders the result with the strokes over it (see
    :func:`preview_kind`), from what is in memory.

    Raises ``click.UsageError`` (exit status 2), before any work, when the output (or the
    preview) is one of the inputs: the stroke file, the character or a file the character
    was read from. ``limits`` bound what the inputs may ask for (exit status 3 beyond).
    """
    # Fail on a bad output, or one that would overwrite an input, before reading anything.
    fmt = pick_output_format(output if output is not None else "-", output_format)
    inputs = [
        (strokes, f"the stroke file {strokes}"),
        (character_path, f"the character {character_path}"),
    ]
    preview_as = preview_kind(preview, output) if preview is not None else None
    preview_path = Path(preview) if preview is not None else None
    for target in (output, preview_path):
        refuse_overwriting_inputs(target, inputs)
    started = time.perf_counter()
    sketch = read_sketch(strokes, drawing=drawing, limits=limits)
    if interpolation is not None:  # --interpolation: for the keys whose file says none
        sketch = with_default_interpolation(sketch, interpolation)
    character = load_character(character_path, limits=limits)
    for target in (output, preview_path):
        refuse_overwriting_inputs(
            target,
            [(p, f"{p}, which the character was read from") for p in character.source_files],
        )
    options = ConvertOptions(
        fps=fps,
        stretch=stretch,
        stretch_limits=stretch_limits,
        preserve_volume=preserve_volume,
        default_view=view,
        default_body_line=body_line_option(body_line, character.skeleton, sketch),
        mapping=mapping,
        solver=solver,
    )
    read = time.perf_counter()
    try:
        result = convert_sketch(sketch, character.skeleton, options, limits=limits)
    except InputError as err:
        raise err.located(file=str(strokes)) from None
    engine = time.perf_counter()
    with contextlib.ExitStack() as stack:
        target = output if output is not None else stack.enter_context(stdout_target(f".{fmt}"))
        written = write_clip(
            target,
            character,
            result.clip,
            output=fmt,
            animation_name=strokes.stem,
            keep_animations=keep_animations,
            bvh_order=bvh_order,
            assets_beside=output is not None,
        )
    timings = (("read", read - started), ("engine", engine - read))
    timings += (("write", time.perf_counter() - engine),)
    clip = result.clip
    written_to = output if output is not None else STDOUT_NAME
    lines = [
        f"wrote {written_to}: {clip.n_frames} frame{'s' if clip.n_frames != 1 else ''}, "
        f"{clip.duration:.3f} s at {clip.fps:g} fps"
    ]
    for index, planned in enumerate(result.lines):
        role = "primary" if index == 0 else "secondary"
        n = len(planned.keys)
        if planned.curve is not None:
            hops = len(planned.curve.hops)
            what = f"space-time {planned.curve.summary}" + (f" ({hops} hops)" if hops > 1 else "")
            if n:
                what += f", {n} key{'s' if n != 1 else ''} drawn over it"
        elif planned.track is not None:  # §4.3: one line of action over several body lines
            what = f"{n} key{'s' if n != 1 else ''} on body lines {', '.join(planned.track.labels)}"
            lines.append(
                f"  {role} track {planned.track.name!r} in view {planned.view.name!r}: {what}"
            )
            continue
        else:
            what = f"{n} key{'s' if n != 1 else ''}"
            period = loop_period(planned.keys, np.array([k.key_time for k in planned.keys]))
            if period is not None:
                what += f", looping every {period:g} s"
        lines.append(f"  {role} line {planned.line.label} in view {planned.view.name!r}: {what}")
    if stretch == "scale":
        report = result.report
        where = f" at {report.max_shear_joint}" if report.max_shear_joint else ""
        lines.append(f"  --stretch scale: largest shear {report.max_shear_deg:.3f} deg{where}")
    details: list[str] = []
    if result.optimized is not None:
        solver_lines, details = optimize_summary(result, character.skeleton)
        lines.extend(solver_lines)
    warnings = (*sketch.warnings, *result.warnings, *written.warnings)
    if preview is not None and preview_as is not None:
        from .render import render_preview

        rendered = render_preview(character, result, sketch, preview, preview_as)
        lines.extend(f"  {line}" for line in rendered.lines)
        warnings = (*warnings, *rendered.warnings)
    return ConvertSummary(
        lines=tuple(lines),
        warnings=tuple(dict.fromkeys(warnings)),
        notes=sketch.notes,
        timings=timings,
        details=tuple(details),
        assets=written.assets,
    )


def optimize_summary(result: ConvertResult, skeleton: Skeleton) -> tuple[list[str], list[str]]:
    """The lines ``convert --solver optimize`` prints about its solve (its steps, the final
    cost of each term and the fit error against the lines), and the ``--verbose`` details
    (each step's costs before and after, the pins it held)."""
    from sketchanim.engine.fit_error import fit_error

    report = result.optimized
    assert report is not None
    steps = ", ".join(
        f"{step.name} {step.iterations} iteration{'s' if step.iterations != 1 else ''}"
        for step in report.steps
    )
    seconds = sum(step.seconds for step in report.steps)
    costs = ", ".join(f"{term} {value:.3g}" for term, value in report.costs.items())
    lines = [
        f"  solver optimize: {steps} ({seconds:.2f} s)",
        f"  cost: {costs} (total {report.total:.4g})",
    ]
    if result.targets:
        error = fit_error(skeleton, result.clip, result.targets)
        lines.append(
            f"  fit error: angle {error.angle_deg_max:.3f} deg max ({error.angle_deg_mean:.3f} "
            f"mean), length {100 * error.length_max:.2f} % max, root {error.root_px_max:.2f} px "
            f"max ({error.root_px_mean:.2f} mean)"
        )
    else:  # a track's lines change over the clip: its cost terms say how well it fits
        lines.append("  fit error: not measured on tracks (their body lines change)")
    details = []
    for step in report.steps:
        details.append(
            f"  {step.name} step: {step.unknowns} unknowns, {step.residuals} residuals, "
            f"{step.evaluations} evaluations, {step.message}"
        )
        for term in step.final:
            details.append(f"    {term}: {step.initial[term]:.4g} -> {step.final[term]:.4g}")
    details.extend(f"  pinned: {where}" for where in report.pins)
    return lines, details


def preview_kind(preview: str, output: Path | None) -> str:
    """The render kind of ``--preview`` (checked before any work): a .png (a contact
    sheet of the motion), .gif, .mp4 or a folder, never the output itself."""
    from sketchanim.formats.image_files import render_output_kind
    from sketchanim.formats.renderer import require_render_extra

    require_render_extra()
    if output is not None and same_file(preview, output):
        raise click.UsageError(f"--preview {preview} is the output")
    kind = render_output_kind(preview, sheet=None)
    return "sheet" if kind == "png" else kind


def refuse_overwriting_inputs(
    output: Path | None, inputs: Iterable[tuple[str | Path, str]]
) -> None:
    """A usage error (exit status 2) when ``output`` is one of ``inputs`` (each a path and
    how to name it) after following symlinks, a hard link included: writing the output
    would destroy the input being read."""
    if output is None:
        return
    for path, description in inputs:
        if same_file(output, path):
            raise click.UsageError(
                f"the output {output} is {description}; sketchanim never overwrites its inputs"
            )
