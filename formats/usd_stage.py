"""The edges between sketchanim and usd-core: opening a USD file only after checking what
it will make usd-core read, and turning whatever usd-core raises or prints into one typed
line.

Opening (:func:`open_stage`) validates before it trusts:

- the file is a regular file within ``Limits.max_file_bytes``; a text layer (``#usda``)
  is UTF-8 (usd-core's Python strings are; a stray byte is reported with its line);
- every layer it composes (sublayers, references, payloads, value clips) is found, lies
  inside the character's folder (or its ``.usdz``) — the rule of asset files
  (:mod:`.usd_material`), so that no other file of the machine is flattened into an
  output — is a regular file within the size limit, and is itself checked so, before
  usd-core composes the stage; the stage then composes without errors.

Every call into usd-core runs inside :func:`usd_calls`: usd-core's own diagnostics are
collected instead of printed (a warning of usd-core is not a line of sketchanim's), a
``pxr.Tf.ErrorException`` becomes an :class:`InputError` (reading, exit status 3) or
:class:`OutputError` (writing, exit status 4) with usd-core's first message on one line,
and text that is not UTF-8 (``UnicodeDecodeError`` in usd-core's Python bindings) is
reported as such.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from sketchanim.engine.errors import InputError, OutputError, SketchanimError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits

from .files import check_input_file

_TEXT_MAGIC = b"#usda"
_TEXT_CHUNK = 1 << 20
_LOCATED = re.compile(r"^(?P<file>.*?):(?P<line>\d+):(?P<column>\d+): (?P<message>.*)$", re.S)
_MESSAGE_LIMIT = 300
#: The versioned C++ namespace usd-core's parser messages name its functions by.
_NAMESPACE = re.compile(r"pxrInternal_v[0-9_]+__pxrReserved__::")


@contextlib.contextmanager
def usd_calls(error: type[SketchanimError], *, file: str) -> Iterator[list[str]]:
    """Calls into usd-core: its diagnostics collected, not printed (the list yielded gets
    its warnings, one line each and each once, when the block ends: a writer reports them,
    a reader, which refuses what it cannot read, drops them); its exceptions turned into
    ``error`` naming ``file``."""
    from pxr import Tf, UsdUtils

    delegate = UsdUtils.CoalescingDiagnosticDelegate()
    warnings: list[str] = []
    try:
        yield warnings
    except Tf.ErrorException as err:
        raise error(_action(error) + pxr_message(err), file=file) from None
    except UnicodeDecodeError:
        raise error(_action(error) + "holds a name or text that is not UTF-8", file=file) from None
    finally:
        for item in delegate.TakeUncoalescedDiagnostics():
            if item.diagnosticCode != Tf.TF_DIAGNOSTIC_WARNING_TYPE:
                continue
            try:
                text = f"usd-core: {_one_line(item.commentary)}"
            except UnicodeDecodeError:
                continue
            if text not in warnings:
                warnings.append(text)
        del delegate


def _action(error: type[SketchanimError]) -> str:
    return "" if issubclass(error, InputError) else "cannot write output: "


def pxr_message(err: BaseException) -> str:
    """usd-core's first message of ``err`` on one line: a parse error as ``line N: …``,
    without the C++ function and source file usd-core prefixes."""
    texts = []
    for item in getattr(err, "args", ()):
        try:
            text = str(getattr(item, "commentary", item))
        except UnicodeDecodeError:
            continue
        if text.strip():
            texts.append(text.strip())
    located = [m for m in map(_LOCATED.match, texts) if m is not None]
    if located:
        text = f"line {located[0]['line']}: {located[0]['message']}"
    elif texts:
        text = texts[0]
    else:
        text = "usd-core reported an error"
    return _one_line(text)


def _one_line(text: str) -> str:
    text = _NAMESPACE.sub("", " ".join(str(text).split()))
    return text if len(text) <= _MESSAGE_LIMIT else text[: _MESSAGE_LIMIT - 1] + "…"


def open_stage(path: Path, limits: Limits = DEFAULT_LIMITS, *, isolated: bool = True) -> Any:
    """The composed ``Usd.Stage`` of ``path``, opened only after every layer it composes
    passed the checks of the module docstring and, ``isolated``, after usd-core survived
    opening it in a child process (:mod:`.usd_isolation`); InputError naming the file
    otherwise."""
    from pxr import Usd

    from .usd_isolation import check_survivable

    where = str(path)
    try:
        check_input_file(path, limits)
        if isolated:
            check_survivable(path, limits)
        with usd_calls(InputError, file=where):
            layers = _composed_layers(path, limits)
            stage = Usd.Stage.Open(layers[0])
            if stage is None:
                raise InputError("is not a valid USD file")
            errors = stage.GetCompositionErrors() if hasattr(stage, "GetCompositionErrors") else []
            if errors:
                raise InputError(f"cannot compose its stage: {_composition_error(errors[0])}")
    except InputError as err:
        raise err.located(file=where) from None
    return stage


def _composition_error(error: Any) -> str:
    """usd-core's composition error on one line; a cycle's report names anonymous session
    layers by their memory address, so only its first words are kept."""
    text = _one_line(str(error))
    if text.startswith("Cycle detected"):
        return "a composition arc cycles back to a layer it comes from"
    return text


def _composed_layers(path: Path, limits: Limits) -> list[Any]:
    """The root layer of ``path`` and every layer it composes, each checked before it is
    opened (held, so that usd-core composes the stage from these very layers)."""
    from pxr import Sdf, Tf

    _check_text(path, "the file")
    try:
        root = Sdf.Layer.FindOrOpen(str(path))
    except Tf.ErrorException as err:
        raise InputError(f"is not a valid USD file: {pxr_message(err)}") from None
    if root is None:
        raise InputError("is not a valid USD file")
    layers = [root]
    seen = {root.identifier}
    pending = [root]
    while pending:
        layer = pending.pop()
        for kind, asset in _dependencies(layer):
            label = _label(layer, path, kind, asset)
            resolved = _resolve(layer, asset)
            if not resolved:
                raise InputError(f"{label} cannot be found")
            _check_layer_file(resolved, path, label, limits)
            if kind == "value clip" or resolved in seen:
                continue  # a clip layer is read when a value is asked for: checked, not held
            seen.add(resolved)
            try:
                sub = Sdf.Layer.FindOrOpen(resolved)
            except Tf.ErrorException as err:
                raise InputError(f"{label} is not a valid USD layer: {pxr_message(err)}") from None
            if sub is None:
                raise InputError(f"{label} is not a valid USD layer")
            layers.append(sub)
            pending.append(sub)
    return layers


def _label(layer: Any, path: Path, kind: str, asset: str) -> str:
    """How a message names a layer's dependency: ``its sublayer @x@`` for the input file's
    own, ``layer sub/a.usda: its reference or payload @y@`` for another layer's."""
    real = layer.realPath or layer.identifier
    if os.path.realpath(real) == os.path.realpath(path):
        return f"its {kind} @{asset}@"
    try:
        name = os.path.relpath(real, os.path.dirname(os.path.realpath(path)))
    except ValueError:
        name = real
    return f"layer {name}: its {kind} @{asset}@"


def _dependencies(layer: Any) -> Iterator[tuple[str, str]]:
    """``(kind, authored asset path)`` of everything ``layer`` makes usd-core read: its
    sublayers, references and payloads, and the layers of its value clips."""
    sublayers = set(layer.subLayerPaths)
    for asset in layer.GetCompositionAssetDependencies():
        if asset:
            yield ("sublayer" if asset in sublayers else "reference or payload"), asset
    for asset in _clip_assets(layer):
        yield "value clip", asset


def _clip_assets(layer: Any) -> list[str]:
    """The asset paths of every value clip set authored in ``layer`` (``clips`` metadata:
    ``assetPaths``, ``manifestAssetPath``; a ``templateAssetPath`` as its folder)."""
    from pxr import Sdf

    found: list[str] = []

    def visit(spec_path: Any) -> None:
        if not spec_path.IsPrimPath():
            return
        spec = layer.GetPrimAtPath(spec_path)
        if spec is None or not spec.HasInfo("clips"):
            return
        for clip_set in dict(spec.GetInfo("clips")).values():
            if not isinstance(clip_set, dict):
                continue
            for value in clip_set.values():
                if isinstance(value, Sdf.AssetPath):
                    found.append(value.path)
                elif isinstance(value, Sdf.AssetPathArray):
                    found.extend(a.path for a in value)
            template = clip_set.get("templateAssetPath")
            if isinstance(template, str) and template:
                found.append(os.path.dirname(template) or ".")

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    return [a for a in found if a]


def _resolve(layer: Any, asset: str) -> str:
    """The resolved path of ``asset`` as ``layer`` authors it ("" when it is not found)."""
    from pxr import Ar, Sdf

    anchored = Sdf.ComputeAssetPathRelativeToLayer(layer, asset)
    resolved = str(Ar.GetResolver().Resolve(anchored))
    if not resolved and os.path.isdir(anchored):  # a value clip template's folder
        return anchored
    return resolved


def _check_layer_file(resolved: str, source: Path, label: str, limits: Limits) -> None:
    """A composed layer: inside the character's folder or package, a regular file (a
    folder for a clip template) within the size limit, UTF-8 when it is text."""
    from pxr import Ar

    from .usd_material import lies_inside

    outer = (
        Ar.SplitPackageRelativePathOuter(resolved)[0]
        if Ar.IsPackageRelativePath(resolved)
        else resolved
    )
    if not lies_inside(outer, source):
        raise InputError(f"{label} lies outside the character's folder")
    if os.path.isdir(outer):
        return
    try:
        check_input_file(outer, limits)
    except InputError as err:
        raise InputError(f"{label} {err.message}") from None
    if outer == resolved:
        _check_text(Path(outer), label)


def _check_text(path: Path, label: str) -> None:
    """A text layer (``#usda``) must be UTF-8: the first byte that is not is reported with
    its line (usd-core would hand it to Python as a string that does not decode). Read in
    pieces cut at line ends, so a large file is never held whole."""
    try:
        with open(path, "rb") as handle:
            if handle.read(len(_TEXT_MAGIC)) != _TEXT_MAGIC:
                return
            handle.seek(0)
            line, carry = 1, b""
            while True:
                chunk = handle.read(_TEXT_CHUNK)
                data = carry + chunk
                cut = data.rfind(b"\n") + 1 if chunk else len(data)
                piece, carry = data[:cut], data[cut:]
                try:
                    piece.decode("utf-8")
                except UnicodeDecodeError as err:
                    at = line + piece.count(b"\n", 0, err.start)
                    where = "" if label == "the file" else f"{label}: "
                    raise InputError(
                        f"{where}line {at}: byte 0x{piece[err.start]:02x} is not UTF-8 "
                        "(a USD text file is UTF-8)"
                    ) from None
                line += piece.count(b"\n")
                if not chunk:
                    return
    except OSError as err:
        raise InputError(f"{label}: cannot read: {err.strerror}") from None


# writing ------------------------------------------------------------------------------------

_UNSAVED = itertools.count()
#: The C++ types of attribute values that can hold a NaN or an infinity.
_FLOATING = re.compile(
    r"float|double|half|Gf(Vec\d[dfh]|Matrix|Quat|Range|Rect|Interval|Frustum)|TimeCode"
)


def new_layer(file_format: str) -> Any:
    """A new, empty, unsaved layer of ``file_format`` (``"usda"``, ``"usdc"``) whose
    identifier names no file (nothing is ever written there; usd-core needs an identifier
    to know the format). :func:`save_layer` names it after the file it writes:
    usd-core then writes that format whatever the file's suffix (a ``.part`` temporary)."""
    from pxr import Sdf

    name = f"sketchanim-unsaved-{os.getpid()}-{next(_UNSAVED)}.{file_format}"
    identifier = os.path.join(tempfile.gettempdir(), name)
    return Sdf.Layer.New(Sdf.FileFormat.FindById(file_format), identifier)


def save_layer(layer: Any, path: Path, *, where: str) -> None:
    """Write ``layer`` (from :func:`new_layer`) to ``path`` in its own format; OutputError
    naming ``where`` (the output) when usd-core cannot."""
    from pxr import Tf

    if not path.parent.is_dir():  # usd-core would make the folder again
        raise OutputError(f"cannot write output: {write_problem(path, '')}", file=where)
    layer.identifier = str(path)
    try:
        saved = layer.Save(force=True)
        problem = "usd-core could not save the layer"
    except Tf.ErrorException as err:
        saved, problem = False, pxr_message(err)
    if not saved:
        raise OutputError(f"cannot write output: {write_problem(path, problem)}", file=where)


def write_problem(path: Path, problem: str) -> str:
    """Why usd-core could not write ``path``: its folder vanished, else ``problem``."""
    if not path.parent.is_dir():
        return f"folder {str(path.parent)!r} vanished during the write"
    return problem


def non_finite_value(layer: Any, skip: tuple[str, ...] = ()) -> str | None:
    """The first spec of ``layer`` (an attribute's value or time sample, or a metadata
    value such as ``customData``) holding a NaN or an infinity, as ``path`` or
    ``path (key)``; None when every value is finite. Specs under the prims ``skip`` are
    not looked at."""
    from pxr import Sdf

    found: list[str] = []
    skipped = [Sdf.Path(p) for p in skip]

    def visit(path: Any) -> None:
        if found or any(path.HasPrefix(p) for p in skipped):
            return
        spec = layer.GetObjectAtPath(path)
        if spec is None:
            return
        for key in spec.ListInfoKeys():
            if key in ("default", "timeSamples"):
                continue
            if not _finite(spec.GetInfo(key)):
                found.append(f"{path} ({key})")
                return
        if not isinstance(spec, Sdf.AttributeSpec):
            return
        if not _FLOATING.search(str(spec.typeName.scalarType.type.typeName)):
            return
        values = [spec.default] if spec.HasDefaultValue() else []
        for time in layer.ListTimeSamplesForPath(path):
            values.append(layer.QueryTimeSample(path, time))
        if not all(_finite(v) for v in values):
            found.append(str(path))

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    if not found:
        for key in layer.pseudoRoot.ListInfoKeys():
            if not _finite(layer.pseudoRoot.GetInfo(key)):
                return f"the layer's {key}"
    return found[0] if found else None


def _finite(value: Any) -> bool:
    """Whether a USD value holds no NaN or infinity (numbers, Gf and Vt values, and the
    values inside dictionaries and lists)."""
    from pxr import Gf

    if value is None or isinstance(value, (str, bytes, bool, int)):
        return True
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    if isinstance(value, (Gf.Quatd, Gf.Quatf, Gf.Quath)):
        return _finite([value.GetReal(), *value.GetImaginary()])
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        # A value numpy does not take (a GfRange, a token array): its text says.
        return _NON_FINITE_TEXT.search(repr(value)) is None
    return bool(np.all(np.isfinite(array)))


_NON_FINITE_TEXT = re.compile(r"\b(nan|inf)\b", re.IGNORECASE)
