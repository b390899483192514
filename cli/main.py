"""The ``sketchanim`` command line: parse, build options, call the pipeline, report.

Exit statuses: 0 ok, 1 internal error (a bug), 2 usage (click; also an output that would
overwrite an input), 3 invalid input data, 4 cannot write output, 130 interrupted (Ctrl-C,
SIGINT) and 143 terminated (SIGTERM) — 128 + the signal number, as shells report a process
a signal killed. An interrupted or terminated run removes its temporary files and leaves
any existing output as it was. Errors are one line on stderr; heavy modules (numpy, scipy,
usd-core) are imported inside the commands so ``sketchanim --help`` stays instant.
"""

from __future__ import annotations

import functools
import gc
import os
import re
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from sketchanim.engine.errors import SketchanimError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits

from .termination import EXIT_TERMINATED, Terminated, raise_terminated

F = TypeVar("F", bound=Callable[..., Any])

# Input and output errors carry their own statuses (InputError 3, OutputError 4) and click
# exits 2 on usage errors; these are the statuses decided here.
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 128 + signal.SIGINT  # 130

STRETCH_CHOICES = ("translate", "scale", "off")
FORMAT_CHOICES = ("glb", "gltf", "usda", "usdc", "usd", "usdz", "bvh")
ROTATION_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
VIEW_CHOICES = ("front", "back", "left", "right", "top")  # engine.view.BUILTIN_VIEWS
SOLVER_CHOICES = ("exact", "optimize")  # engine.options.SOLVERS
INTERPOLATION_CHOICES = ("polar", "elastic")  # engine.sketch.INTERPOLATIONS
MAPPING_CHOICES = ("arc-length", "icp")  # engine.sketch.MAPPINGS


#: Options ``convert`` and ``classify`` share, with one meaning.
body_line_option = click.option(
    "--body-line",
    "body_line",
    default=None,
    metavar="FROM:TO|A,B,C|NAME",
    help="Body line of strokes that name none (default auto: the nearest chain); FROM:TO "
    "as convert prints it, namespaces and all.",
)
drawing_option = click.option(
    "--drawing",
    type=click.IntRange(min=0),
    default=None,
    help="Which drawing of a Quick, Draw! file to read (default 0, the first).",
)


class ByteSize(click.ParamType):
    """A size in bytes: ``1048576``, or a number with ``K``, ``M``, ``G`` or ``T`` (powers
    of 1024; ``2G``, ``500M``, ``1.5G``; a trailing ``B`` or ``iB`` is allowed)."""

    name = "size"
    _FORM = re.compile(r"(\d+(?:\.\d*)?|\.\d+)\s*([kmgt]?)(?:i?b)?", re.IGNORECASE)
    _UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> int:
        if isinstance(value, int):
            return value
        match = self._FORM.fullmatch(str(value).strip())
        if match is None:
            self.fail(
                f"{value!r} is not a size: bytes, or a number with K, M, G or T (2G, 500M)",
                param,
                ctx,
            )
        number, unit = match.groups()
        size = int(float(number) * self._UNITS[unit.lower()])
        if size < 1:
            self.fail(f"{value!r}: the size must be at least 1 byte", param, ctx)
        return size


def _count_option(name: str, field: str, what: str) -> Callable[[F], F]:
    return click.option(
        name,
        field,
        type=click.IntRange(min=1),
        default=getattr(DEFAULT_LIMITS, field),
        show_default=True,
        metavar="N",
        help=f"Refuse inputs of more than N {what}.",
    )


#: The resource limits every command that reads input takes (engine/limits.py).
LIMIT_OPTIONS = (
    _count_option(
        "--max-samples", "max_samples", "samples in one stroke file (each stroke and all)"
    ),
    _count_option("--max-strokes", "max_strokes", "strokes in one stroke file"),
    _count_option("--max-frames", "max_frames", "frames in one clip (duration x fps)"),
    _count_option("--max-joints", "max_joints", "joints in one rig"),
    click.option(
        "--max-file-size",
        "max_file_bytes",
        type=ByteSize(),
        default=DEFAULT_LIMITS.max_file_bytes,
        show_default="2G",
        metavar="SIZE",
        help="Refuse input files larger than SIZE: bytes, or with K, M, G or T (500M, 2G).",
    ),
)


def limit_options(command: F) -> F:
    """The ``--max-*`` options, handed to ``command`` as one ``limits`` keyword."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        fields = ("max_samples", "max_strokes", "max_frames", "max_joints", "max_file_bytes")
        limits = Limits(**{name: kwargs.pop(name) for name in fields})
        return command(*args, limits=limits, **kwargs)

    for option in reversed(LIMIT_OPTIONS):
        wrapper = option(wrapper)
    return wrapper  # type: ignore[return-value]


def _limits(text: str) -> tuple[float, float] | None:
    """``--stretch-limits LO,HI`` (``0 < LO < 1 < HI``) or ``none``."""
    from sketchanim.engine.batch import parse_stretch_limits

    try:
        return parse_stretch_limits(text)
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="'--stretch-limits'") from None


def reports_errors(command: F) -> F:
    """Turn sketchanim's typed errors into one line on stderr and their exit status; any
    other exception is a bug (exit 1), shown with a traceback only when SKETCHANIM_DEBUG
    is set. Ctrl-C exits 130 and SIGTERM (see :func:`main`) 143, after the ``finally``
    blocks on the way have removed any temporary file."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except SketchanimError as err:
            click.echo(f"sketchanim: error: {err}", err=True)
            sys.exit(err.exit_status)
        except KeyboardInterrupt:
            click.echo("sketchanim: interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        except Terminated:
            click.echo("sketchanim: terminated", err=True)
            sys.exit(EXIT_TERMINATED)
        except (click.exceptions.Exit, click.ClickException, click.Abort):
            raise
        except Exception as err:
            if os.environ.get("SKETCHANIM_DEBUG"):
                raise
            click.echo(
                f"sketchanim: internal error: {type(err).__name__}: {err} "
                "(this is a bug; rerun with SKETCHANIM_DEBUG=1 for a traceback)",
                err=True,
            )
            sys.exit(EXIT_INTERNAL)

    return wrapper  # type: ignore[return-value]


class _Commands(click.Group):
    """The command group; the commands of :data:`LAZY_COMMANDS` live in their own modules,
    imported when named (they use this module's options, so it cannot import them)."""

    LAZY_COMMANDS = {"batch": "sketchanim.cli.batch"}

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *self.LAZY_COMMANDS})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.LAZY_COMMANDS and cmd_name not in self.commands:
            import importlib

            module = importlib.import_module(self.LAZY_COMMANDS[cmd_name])
            self.add_command(getattr(module, cmd_name))
        return super().get_command(ctx, cmd_name)


@click.group(cls=_Commands, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="sketchanim", prog_name="sketchanim")
def cli() -> None:
    """Turn sketched strokes (lines of action) into 3D character animation.

    \b
    Exit statuses: 0 ok, 1 internal error, 2 usage (or an output that is an
    input), 3 invalid input data, 4 cannot write output, 130 interrupted
    (Ctrl-C), 143 terminated (SIGTERM).
    """


@cli.command()
@click.argument("strokes", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-c",
    "--character",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Rigged character: .glb/.gltf with a skin, .usd/.usda/.usdc/.usdz with a UsdSkel "
    "Skeleton, or .bvh.",
)
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False, allow_dash=True),
    help="Output file; its suffix (.glb, .gltf, .usda, .usdc, .usd, .usdz, .bvh) picks the "
    "format. "
    "'-' writes to standard output (with --format). Never one of the inputs.",
)
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True, max=10000),
    default=None,
    help="Output frame rate (default: the stroke file's fps, else 30).",
)
@click.option(
    "--stretch",
    type=click.Choice(STRETCH_CHOICES),
    default="translate",
    show_default=True,
    help="Squash and stretch: move child joints along bones (translate), also scale "
    "the stretched joints (scale), or keep rest lengths (off).",
)
@click.option(
    "--stretch-limits",
    "stretch_limits",
    default="0.5,2",
    show_default=True,
    metavar="LO,HI|none",
    help="Hold each body line's length within LO to HI times its rest length (smoothly, "
    "with a warning when the strokes ask for more); none: no limits.",
)
@click.option(
    "--preserve-volume",
    is_flag=True,
    help="With --stretch scale: scale 1/sqrt(k) across a bone stretched by k.",
)
@click.option("--view", default=None, help="View of strokes that name none (default front).")
@click.option(
    "--interpolation",
    type=click.Choice(INTERPOLATION_CHOICES),
    default=None,
    help="How body lines move between key strokes whose file says none: polar (eq 5.3, "
    "the default) or elastic (a sprung chain that overshoots and follows through, still "
    "through every key; stiffness and damping from the keys' fields).",
)
@click.option(
    "--mapping",
    type=click.Choice(MAPPING_CHOICES),
    default=None,
    help="Where the joints lie along key strokes whose file says none: arc-length (their "
    "rest proportions, the default) or icp (where the rigid bones fit the drawing, found "
    "by iterative closest point, thesis 3.5.1); a line with a reference stroke keeps its own.",
)
@click.option(
    "--solver",
    type=click.Choice(SOLVER_CHOICES),
    default="exact",
    show_default=True,
    help="exact: the closed-form matcher (fast, exact on every segment). optimize: "
    "space-time least squares over all frames (thesis ch. 3-4), started from the exact "
    "solution: smoother motion, twist cans and contacts (the file's 'contacts', and joints "
    "on its 'ground' line) as soft terms; prints its cost per term and fit error.",
)
@body_line_option
@drawing_option
@click.option(
    "--format",
    "output_format",
    type=click.Choice(FORMAT_CHOICES),
    default=None,
    help="Output format, overriding the suffix.",
)
@click.option(
    "--bvh-order",
    type=click.Choice(ROTATION_ORDERS),
    default="ZXY",
    show_default=True,
    help="BVH rotation channel order (ZXY writes Zrotation Xrotation Yrotation).",
)
@click.option(
    "--keep-animations",
    is_flag=True,
    help="Keep the character's own animations after the new one (which is index 0).",
)
@click.option(
    "--preview",
    type=click.Path(),
    default=None,
    help="Also render the result with the strokes over it: a .png contact sheet, a .gif, "
    "an .mp4 or a folder of frames (as sketchanim render --strokes draws them).",
)
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but warnings and errors.")
@click.option(
    "-v",
    "--verbose",
    is_flag=True,
    help="Also say what the stroke reader skipped (and, with --solver optimize, each step).",
)
@limit_options
@reports_errors
def convert(
    strokes: Path,
    character: Path,
    output: str,
    fps: float | None,
    stretch: str,
    stretch_limits: str,
    preserve_volume: bool,
    view: str | None,
    interpolation: str | None,
    mapping: str | None,
    solver: str,
    body_line: str | None,
    drawing: int | None,
    output_format: str | None,
    bvh_order: str,
    keep_animations: bool,
    preview: str | None,
    quiet: bool,
    verbose: bool,
    limits: Limits,
) -> None:
    """Animate CHARACTER with the strokes of STROKES and write the result to OUTPUT.

    STROKES is a sketchanim stroke file (.json), an SVG (.svg), an InkML file (.inkml) or
    Quick, Draw! raw data (.ndjson, or a .json list of drawings).
    """
    from .convert import run_convert

    if preserve_volume and stretch != "scale":
        raise click.UsageError("--preserve-volume needs --stretch scale")
    if output == "-" and output_format is None:
        raise click.UsageError("-o - (standard output) needs --format")
    summary = run_convert(
        strokes,
        character,
        None if output == "-" else Path(output),
        fps=fps,
        stretch=stretch,
        stretch_limits=_limits(stretch_limits),
        preserve_volume=preserve_volume,
        view=view,
        body_line=body_line,
        drawing=drawing,
        bvh_order=bvh_order,
        output_format=output_format,
        keep_animations=keep_animations,
        preview=preview,
        limits=limits,
        interpolation=interpolation,
        mapping=mapping,
        solver=solver,
    )
    if verbose:
        for line in summary.notes:
            click.echo(f"sketchanim: note: {line}", err=True)
    for line in summary.warnings:
        click.echo(f"sketchanim: warning: {line}", err=True)
    if not quiet:
        for line in summary.lines:
            click.echo(line, err=True)
        if verbose:
            for line in summary.details:
                click.echo(line, err=True)


@cli.command()
@click.argument("character", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print a JSON document instead of text.")
@click.option(
    "--canvas",
    nargs=2,
    type=float,
    default=(1000.0, 1000.0),
    show_default=True,
    help="Canvas width and height the default view frames.",
)
@click.option(
    "--view",
    type=click.Choice(VIEW_CHOICES),
    default="front",
    show_default=True,
    help="Built-in view whose framing and joint pixels to show.",
)
@click.option(
    "--render",
    "render_to",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also draw a tracing sheet: the rest pose in the view on the canvas, pixel for "
    "pixel, with the canvas frame and the chain ends named (a .png to draw strokes over).",
)
@limit_options
@reports_errors
def inspect(
    character: Path,
    as_json: bool,
    canvas: tuple[float, float],
    view: str,
    render_to: Path | None,
    limits: Limits,
) -> None:
    """Show CHARACTER's joint tree, maximal linear chains, rest bounding box and the
    framing of a built-in view (the default view, front, unless --view says)."""
    from .inspect import describe_character, format_description

    if render_to is not None:
        from .inspect import render_tracing_sheet

        line = render_tracing_sheet(character, render_to, canvas=canvas, view=view, limits=limits)
        click.echo(line, err=True)

    description = describe_character(character, canvas=canvas, view=view, limits=limits)
    if as_json:
        import json

        click.echo(json.dumps(description, indent=2))
    else:
        click.echo(format_description(description))


@cli.command()
@click.argument("strokes", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-c",
    "--character",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Plan the strokes on this character's body lines, as convert does.",
)
@click.option("--view", "view", default=None, help="View of strokes that name none.")
@body_line_option
@drawing_option
@click.option("--json", "as_json", is_flag=True, help="Print a JSON document instead of text.")
@limit_options
@reports_errors
def classify(
    strokes: Path,
    character: Path | None,
    view: str | None,
    body_line: str | None,
    drawing: int | None,
    as_json: bool,
    limits: Limits,
) -> None:
    """Show what each stroke of STROKES is: a key line or a space-time curve (path, bounce,
    roll), its hops, and the cusps (with dwell) and loops found in it; with --character,
    what convert makes of it (the strokes it passes over, with its warnings)."""
    from .classify import describe_strokes, format_strokes

    if body_line is not None and character is None:
        raise click.UsageError("--body-line needs --character (body lines are its joints)")
    description = describe_strokes(
        strokes,
        character=character,
        view=view,
        body_line=body_line,
        drawing=drawing,
        limits=limits,
    )
    for line in description["warnings"]:
        click.echo(f"sketchanim: warning: {line}", err=True)
    if as_json:
        import json

        click.echo(json.dumps(description, indent=2))
    else:
        click.echo(format_strokes(description))


def _pair(text: str, what: str, low: int, high: int) -> tuple[int, int]:
    """``AxB`` as two integers in ``[low, high]`` (a usage error otherwise)."""
    parts = text.lower().split("x")
    try:
        a, b = (int(p) for p in parts)
    except ValueError:
        raise click.BadParameter(f"{text!r} is not {what}") from None
    if not (low <= a <= high and low <= b <= high):
        raise click.BadParameter(f"{text!r}: each of {what} must be {low} to {high}")
    return a, b


def _size(ctx: click.Context, param: click.Parameter, value: str) -> tuple[int, int]:
    return _pair(value, "WIDTHxHEIGHT", 16, 8192)


def _sheet(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[int, int] | None:
    return None if value is None else _pair(value, "COLSxROWS", 1, 64)


def _frames(ctx: click.Context, param: click.Parameter, value: str | None) -> Any:
    """``all``, ``keys``, a count ``N`` or times ``T1,T2,…`` in seconds."""
    if value is None or value in ("all", "keys"):
        return value
    if value.isdigit():
        count = int(value)
        if count < 1:
            raise click.BadParameter("a frame count must be at least 1")
        return count
    try:
        times = tuple(float(t) for t in value.split(","))
    except ValueError:
        raise click.BadParameter(
            f"{value!r} is not all, keys, a count or comma-separated times in seconds"
        ) from None
    if not all(t == t and abs(t) != float("inf") for t in times):
        raise click.BadParameter("times must be finite numbers of seconds")
    return times


@cli.command()
@click.argument("animation", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(),
    help="Picture(s) to write: .png (one frame, or a contact sheet with --sheet), .gif, "
    ".mp4 (H.264), or a folder of numbered PNGs (a path ending in / or an existing folder).",
)
@click.option(
    "--frames",
    callback=_frames,
    default=None,
    metavar="all|keys|N|T1,T2,...",
    help="Which times: the file's frames (all, default for movies and folders), the "
    "strokes' key times (keys, needs --strokes), N evenly spaced, or times in seconds. "
    "A .png defaults to the first frame, a sheet to one frame per cell.",
)
@click.option(
    "--sheet",
    callback=_sheet,
    default=None,
    metavar="COLSxROWS",
    help="Lay the frames out in a grid of cells of --size each (a .png output).",
)
@click.option(
    "--size",
    callback=_size,
    default="640x480",
    show_default=True,
    metavar="WxH",
    help="Image (or sheet cell) size in pixels.",
)
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True, max=1000),
    default=None,
    help="Frame rate of a .gif/.mp4 (default: the file's).",
)
@click.option(
    "--strokes",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Overlay this stroke file, through its view's camera.",
)
@click.option(
    "--view",
    default=None,
    help="Without --strokes: front (default), back, left, right, side, top or "
    "three-quarter, framed on the whole motion. With --strokes: the view of strokes that "
    "name none, as for convert.",
)
@click.option(
    "-c",
    "--character",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="The character the animation was made for: its meshes are drawn (for a BVH, or "
    "a glTF/USD written without them); joints are matched by name.",
)
@click.option("--skeleton", is_flag=True, help="Draw the skeleton over the mesh.")
@body_line_option
@drawing_option
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but warnings and errors.")
@limit_options
@reports_errors
def render(
    animation: Path,
    output: str,
    frames: Any,
    sheet: tuple[int, int] | None,
    size: tuple[int, int],
    fps: float | None,
    strokes: Path | None,
    view: str | None,
    character: Path | None,
    skeleton: bool,
    body_line: str | None,
    drawing: int | None,
    quiet: bool,
    limits: Limits,
) -> None:
    """Render ANIMATION (any file convert writes, or a character's rest pose) to pictures.

    The meshes are skinned from the file's own skin, flat-coloured by material; a file
    without meshes is drawn as sticks and dots. The same file and options give the same
    bytes.
    """
    from .render import RenderRequest, run_render

    if body_line is not None and strokes is None:
        raise click.UsageError("--body-line needs --strokes")
    request = RenderRequest(
        frames=frames, sheet=sheet, size=size, fps=fps, view=view, skeleton=skeleton
    )
    summary = run_render(
        animation,
        output,
        request,
        strokes=strokes,
        character=character,
        body_line=body_line,
        drawing=drawing,
        limits=limits,
    )
    for line in summary.warnings:
        click.echo(f"sketchanim: warning: {line}", err=True)
    if not quiet:
        for line in summary.lines:
            click.echo(line, err=True)


@cli.command()
@click.option(
    "--manifest", is_flag=True, help="The schema of batch manifests (sketchanim batch) instead."
)
@reports_errors
def schema(manifest: bool) -> None:
    """Print the JSON Schema of stroke files (version 1), or of batch manifests."""
    import json

    if manifest:
        from sketchanim.formats.manifest import manifest_schema

        click.echo(json.dumps(manifest_schema(), indent=2))
        return
    from sketchanim.formats.strokes_json import stroke_schema

    click.echo(json.dumps(stroke_schema(), indent=2))


# diff ---------------------------------------------------------------------------------------
# Its exit statuses follow diff(1): 0 equal within --tol, 1 different, 2 usage, 3 an input
# that cannot be read or holds no animation. An internal error (a bug) also exits 1, with
# the "internal error" line on stderr; a script tells them apart by that line.


@cli.command()
@click.argument("file_a", metavar="A", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("file_b", metavar="B", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--tol",
    "tolerance",
    type=click.FloatRange(min=0, max=1e9),
    metavar="X",
    default=1e-4,
    show_default=True,
    help="Largest joint position difference that is equal, in units of the character's "
    "height (the largest side of A's rest joint bounding box).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the whole report as JSON.")
@limit_options
@reports_errors
def diff(file_a: Path, file_b: Path, tolerance: float, as_json: bool, limits: Limits) -> None:
    """Compare the animations of A and B (any formats convert writes) by their joints'
    world positions; exit 0 when equal within --tol, 1 when different, 3 when a file
    cannot be read or holds no animation.

    \b
    Joints are matched by name (BVH's and USD's sanitised names too); positions are
    sampled on the union of both files' times, held at each file's ends.
    """
    import math

    from .diff import comparison_report, format_comparison, run_diff

    if math.isnan(tolerance):
        raise click.BadParameter("must be a number", param_hint="'--tol'")
    comparison = run_diff(file_a, file_b, tolerance=tolerance, limits=limits)
    if as_json:
        import json

        click.echo(json.dumps(comparison_report(comparison, file_a, file_b), indent=2))
    else:
        click.echo(format_comparison(comparison))
    if not comparison.equal:
        sys.exit(1)


def main() -> None:
    """The console script: SIGTERM becomes :class:`Terminated` (exit 143) so that an output
    being written leaves no temporary file; the handler is installed here, not on import,
    so that importing the CLI (the tests' CliRunner) leaves the process's signals alone."""
    signal.signal(signal.SIGTERM, raise_terminated)
    try:
        cli(prog_name="sketchanim")
    except Terminated:  # outside a command (while click parses the arguments)
        sys.exit(EXIT_TERMINATED)
    finally:
        # The interpreter's last collections at exit walk every object numpy, scipy,
        # usd-core or Dask made: 0.1 s of a 0.5 s convert, for nothing, as the process is
        # ending. Frozen, they are still freed and the atexit handlers still run; only
        # reference cycles are left to the operating system.
        gc.freeze()


if __name__ == "__main__":
    # ``python -m``: run the module as imported under its own name, whose options the
    # commands in other modules (batch) share, not this second copy.
    from sketchanim.cli.main import main as run

    run()
