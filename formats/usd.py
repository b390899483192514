"""USD characters in (UsdSkel) and animated USD out, with usd-core (``pxr``).

Reading: the stage's first ``Skeleton`` (in traversal order) becomes the skeleton, its
``joints`` order kept (UsdSkel puts parents before children), its ``restTransforms`` the
rest pose (derived from ``bindTransforms`` when unauthored). A joint is named by the last
element of its joint path where that is unique, else by its full path. The stage's
``upAxis`` and ``metersPerUnit`` and the Skeleton prim's own world transform are folded into
the root joints, so the engine sees +Y up, metres, as for glTF; the writer takes them out
again. The meshes bound to the skeleton, their materials and textures are read only when
another format's writer asks for them (:mod:`.usd_mesh`, :mod:`.usd_material`).

Writing (DESIGN.md "Writers"): a ``SkelRoot`` holding the ``Skeleton`` (``joints`` as path
tokens, ``bindTransforms`` world, ``restTransforms`` local) bound by
``skel:animationSource`` (``SkelBindingAPI`` applied) to a ``SkelAnimation`` whose
``translations``, ``rotations`` (``quatf``, real part first) and ``scales`` are authored at
every time sample with equal counts, each array as long as the joint list — checked here for
the animation sketchanim writes, because usd-core's validators do not catch a mismatch.

- A character read from USD is re-emitted from its flattened stage with the new animation
  bound in place of its own. Its own animation is dropped (every ``SkelAnimation``, and the
  time samples of the transforms above the skeleton, frozen where the reader folded them)
  unless ``keep_animations``; its asset files (textures) are copied out of the source (its
  folder or ``.usdz``) and referenced relative to the output.
- A character from another format gets its meshes (:mod:`.usd_mesh`: points, faces,
  normals, UVs, joint influences, ``geomBindTransform``; a second Skeleton where two meshes
  bind one joint differently) and UsdPreviewSurface materials (:mod:`.usd_material`).
- Asset files go to ``<stem>_textures/`` beside a ``.usda``/``.usdc``/``.usd`` (left out,
  with a warning, when nothing can go beside it: standard output, a device), or into the
  package of a ``.usdz`` (``UsdUtils.CreateNewUsdzPackage``).
- ``timeCodesPerSecond`` and ``framesPerSecond`` are the clip's fps;
  ``startTimeCode``/``endTimeCode`` span the clip; the root layer's ``customLayerData``
  ``creator`` and its doc name ``sketchanim <version>``.

pxr is imported only when a USD file is read or written.
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import stat
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError, OutputError, UnrepresentableValue
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits, check_limit
from sketchanim.engine.mesh import MeshSet
from sketchanim.engine.skeleton import Skeleton
from sketchanim.engine.transforms import (
    decompose_matrices,
    make_hemisphere_continuous,
    trs_to_matrices,
)

from .files import MAX_MAGNITUDE, atomic_target, private_folder
from .usd_material import NO_TEXTURES_WARNING, AssetFile
from .usd_stage import (
    new_layer,
    non_finite_value,
    open_stage,
    pxr_message,
    save_layer,
    usd_calls,
    write_problem,
)

FloatArray = NDArray[np.float64]

WRITE_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
ANIMATION_NAME = "SketchanimAnimation"
#: The highest ``timeCodesPerSecond`` an animation is read at (the highest ``--fps``).
MAX_TIME_CODES_PER_SECOND = 10000.0
#: SkelAnimation ``scales`` are half floats: the largest finite one, and the smallest one
#: above zero (a smaller scale rounds to zero: a singular joint).
HALF_MAX = 65504.0
HALF_SUBNORMAL = 2.0**-24
#: Frames the writer computes and authors at once.
FRAME_CHUNK = 1024
#: usd-core's warnings the writer repeats (the rest are counted).
MAX_USD_WARNINGS = 5


@dataclass
class UsdSource:
    """What the USD writer needs to re-emit a character read from USD.

    Attributes
    ----------
    path : Path
        The file it was read from.
    skeleton_path : str
        The ``Skeleton`` prim's path.
    joint_tokens : list of str
        The skeleton's ``joints`` as authored.
    pre : (J, 4, 4)
        Transform folded into each joint: for a root joint the stage's up-axis and unit
        correction times the Skeleton prim's world transform; identity for the others.
    animation_path : str or None
        The ``SkelAnimation`` the skeleton was bound to.
    """

    path: Path
    skeleton_path: str
    joint_tokens: list[str]
    pre: FloatArray
    animation_path: str | None = None
    up_axis: str = "Y"
    meters_per_unit: float = 1.0


# conventions ----------------------------------------------------------------------------


def _from_gf(matrices: Any) -> FloatArray:
    """``Gf.Matrix4d`` values (row vectors, translation in the last row) -> our column-vector
    4x4 matrices."""
    return np.swapaxes(np.array(matrices, dtype=np.float64).reshape(-1, 4, 4), 1, 2)


def _to_gf(matrices: FloatArray) -> Any:
    from pxr import Vt

    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.swapaxes(matrices, -1, -2)))


def axis_correction(up_axis: str, meters_per_unit: float) -> FloatArray:
    """The 4x4 map from stage coordinates to the engine's (+Y up, metres): a Z-up stage is
    turned −90° about X, and lengths are scaled by ``metersPerUnit``."""
    m = np.eye(4)
    if up_axis.upper() == "Z":
        m[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    m[:3, :3] *= meters_per_unit
    return m


# reading --------------------------------------------------------------------------------


def read_character_usd(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> Character:
    """Read the first UsdSkel ``Skeleton`` of a ``.usd``/``.usda``/``.usdc``/``.usdz``.

    The file and every layer it composes are checked before usd-core opens them
    (:func:`.usd_stage.open_stage`); the skeleton's arrays are checked before they are
    used (:func:`_skeleton_arrays`), its joints against ``limits.max_joints``. Every failure
    is an InputError naming the file and the prim (and joint)."""
    path = Path(path)
    stage = open_stage(path, limits)
    try:
        with usd_calls(InputError, file=str(path)):
            return _character_from_stage(stage, path, limits)
    except InputError as err:
        raise err.located(file=str(path)) from None


def _character_from_stage(stage: Any, path: Path, limits: Limits) -> Character:
    from pxr import Usd, UsdGeom, UsdSkel

    skeleton_prim = next(
        (p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)),
        None,
    )
    if skeleton_prim is None:
        raise InputError("has no UsdSkel Skeleton; sketchanim needs a rigged character")
    skel = UsdSkel.Skeleton(skeleton_prim)
    where = f"Skeleton {skeleton_prim.GetPath()}"
    tokens, parents, rest, bind = _skeleton_arrays(skel, where, limits)
    names = _joint_names(tokens)
    n = len(tokens)
    if rest is not None:
        local = rest
    elif bind is not None:
        local = np.empty_like(bind)
        for j, p in enumerate(parents):
            local[j] = bind[j] if p < 0 else np.linalg.inv(bind[p]) @ bind[j]
    else:
        raise InputError(
            f"{where} has neither restTransforms nor bindTransforms for its {n} joints"
        )

    up = str(UsdGeom.GetStageUpAxis(stage))
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    if up not in ("Y", "Z"):
        raise InputError(f'its upAxis {up!r} is neither "Y" nor "Z"')
    if not (np.isfinite(mpu) and 1 / MAX_MAGNITUDE <= mpu <= MAX_MAGNITUDE):
        raise InputError(f"its metersPerUnit {mpu:g} is not a positive length")
    fix = axis_correction(up, mpu)
    skel_world = _from_gf(
        [UsdGeom.Xformable(skeleton_prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())]
    )[0]
    problem = _transform_problem(skel_world[None])
    if problem is not None:
        raise InputError(
            f"{where}: its world transform (its xformOps and its ancestors') {problem[1]}"
        )
    pre = np.tile(np.eye(4), (n, 1, 1))
    pre[parents < 0] = fix @ skel_world
    engine_rest = pre @ local
    problem = _transform_problem(engine_rest)
    if problem is not None:
        joint, text = problem
        what = "restTransforms" if rest is not None else "bindTransforms"
        raise InputError(
            f"{where}: joint {names[joint]!r}: its rest transform (from {what}, in metres) {text}"
        )
    t, r, s = decompose_matrices(engine_rest)

    skeleton = Skeleton(
        names=tuple(names),
        parents=parents,
        translations=t,
        rotations=r,
        scales=s,
    )
    binding = UsdSkel.BindingAPI(skeleton_prim)
    targets = binding.GetAnimationSourceRel().GetTargets() if binding else []
    source = UsdSource(
        path=path,
        skeleton_path=str(skeleton_prim.GetPath()),
        joint_tokens=tokens,
        pre=pre,
        animation_path=str(targets[0]) if targets else None,
        up_axis=up,
        meters_per_unit=mpu,
    )
    fold = fix @ skel_world

    def load_meshes() -> MeshSet:
        from .usd_material import MaterialReader
        from .usd_mesh import read_usd_meshes

        try:
            with usd_calls(InputError, file=str(path)):
                return read_usd_meshes(
                    stage, source.skeleton_path, tokens, fold, fix, MaterialReader(path)
                )
        except InputError as err:
            raise err.located(file=str(path)) from None

    return Character(
        skeleton=skeleton,
        name=path.stem,
        source_format="usd",
        source=source,
        mesh_loader=functools.cache(load_meshes),
        source_files=_layer_files(stage, path),
    )


def _skeleton_arrays(
    skel: Any, where: str, limits: Limits
) -> tuple[list[str], NDArray[np.int64], FloatArray | None, FloatArray | None]:
    """A Skeleton's ``joints`` (token[], valid joint paths, no repeats, at most
    ``limits.max_joints``), its parent indices (UsdSkel's topology: a joint's parent is
    its nearest listed ancestor; parents first), and its ``restTransforms`` and
    ``bindTransforms`` as column-vector matrices ``(J, 4, 4)`` (None where unauthored):
    matrix4d[] as long as the joints, finite, affine, not singular. ``jointNames``, when
    authored, is a token[] as long as the joints too."""
    from pxr import Sdf, UsdSkel

    attr = skel.GetJointsAttr()
    if not attr.HasAuthoredValue():
        raise InputError(f"{where} has no joints")
    _check_type(attr, Sdf.ValueTypeNames.TokenArray, where)
    value = attr.Get()
    check_limit(limits, "max_joints", len(value), what=f"{where}.joints")
    tokens = [str(t) for t in value]
    if not tokens:
        raise InputError(f"{where} has no joints")
    first: dict[str, int] = {}
    for j, token in enumerate(tokens):
        if not _is_joint_path(token):
            raise InputError(f"{where}.joints[{j}] {token!r} is not a joint path")
        if token in first:
            raise InputError(f"{where}.joints[{j}] {token!r} repeats joints[{first[token]}]")
        first[token] = j
    topology = UsdSkel.Topology(tokens)
    valid, reason = topology.Validate()
    if not valid:
        raise InputError(f"{where}: {reason}")
    parents = np.array(topology.GetParentIndices(), dtype=np.int64)
    if np.any(parents >= np.arange(len(parents))):
        raise InputError(f"{where}: its joints do not list parents before children")
    names_attr = skel.GetJointNamesAttr()
    if names_attr.HasAuthoredValue():
        _check_type(names_attr, Sdf.ValueTypeNames.TokenArray, where)
        _check_length(names_attr, len(names_attr.Get() or []), len(tokens), where)
    matrices = []
    for attr in (skel.GetRestTransformsAttr(), skel.GetBindTransformsAttr()):
        if not attr.HasAuthoredValue():
            matrices.append(None)
            continue
        _check_type(attr, Sdf.ValueTypeNames.Matrix4dArray, where)
        value = attr.Get() or []
        _check_length(attr, len(value), len(tokens), where)
        m = _from_gf(value) if len(value) else np.zeros((0, 4, 4))
        problem = _transform_problem(m)
        if problem is not None:
            name = _joint_names(tokens)[problem[0]]
            raise InputError(f"{where}.{attr.GetName()}: joint {name!r}: {problem[1]}")
        matrices.append(m)
    return tokens, parents, matrices[0], matrices[1]


def _check_type(attr: Any, expected: Any, where: str) -> None:
    """The type the file authors (a schema attribute reports the schema's type whatever
    the file says, so the strongest opinion's spec is asked)."""
    stack = attr.GetPropertyStack()
    authored = stack[0].typeName if stack else attr.GetTypeName()
    if authored != expected:
        raise InputError(f"{where}.{attr.GetName()} is {authored}; UsdSkel makes it {expected}")


def _check_length(attr: Any, length: int, n_joints: int, where: str) -> None:
    if length != n_joints:
        raise InputError(
            f"{where}.{attr.GetName()} holds {length} values for its {n_joints} joints"
        )


def _is_joint_path(token: str) -> bool:
    """A UsdSkel joint token: a prim path (``Hips/Spine``), no ``.``/``..`` element."""
    from pxr import Sdf

    if not token or any(part in (".", "..") for part in token.split("/")):
        return False
    valid = Sdf.Path.IsValidPathString(token)
    if not (valid if isinstance(valid, bool) else valid[0]):
        return False
    path = Sdf.Path(token)
    return bool(path.IsPrimPath() and not path.ContainsPrimVariantSelection())


def _transform_problem(matrices: FloatArray) -> tuple[int, str] | None:
    """The first joint whose 4x4 matrix (column vectors) a rig cannot have, and why: not
    finite, not affine, singular (a zero scale, collapsed axes), or scaled or moved beyond
    ``MAX_MAGNITUDE``; None when all are sound."""
    finite = np.all(np.isfinite(matrices), axis=(1, 2))
    linear = np.where(finite[:, None, None], matrices, np.eye(4))[:, :3, :3]
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        # A huge or tiny value overflows or underflows here; the checks below name it.
        norms = np.linalg.norm(linear, axis=1)  # (J, 3) the scale of each axis
        safe = np.where((norms > 0) & np.isfinite(norms), norms, 1.0)
        turned = np.linalg.det(linear / safe[:, None, :])  # ±1 unless the axes collapse
    reach = np.abs(np.where(finite[:, None], matrices[:, :3, 3], 0.0)).max(axis=1)
    bottom = np.where(finite[:, None], matrices[:, 3], (0.0, 0.0, 0.0, 1.0))
    checks = [
        (~finite, "is not finite (NaN or infinity)"),
        (np.abs(bottom - (0.0, 0.0, 0.0, 1.0)).max(axis=1) > 1e-6, "is not affine"),
        (
            (norms.min(axis=1) < 1 / MAX_MAGNITUDE) | (np.abs(turned) < 1e-9),
            "is singular (a zero scale or collapsed axes)",
        ),
        (norms.max(axis=1) > MAX_MAGNITUDE, f"scales by more than {MAX_MAGNITUDE:g}"),
        (reach > MAX_MAGNITUDE, f"moves by more than {MAX_MAGNITUDE:g}"),
    ]
    first = None
    for bad, text in checks:
        hits = np.flatnonzero(bad)
        if len(hits) and (first is None or hits[0] < first[0]):
            first = (int(hits[0]), text)
    return first


def _layer_files(stage: Any, path: Path) -> tuple[str, ...]:
    """The files of the stage's layers (sublayers, references, payloads) other than
    ``path``; a layer inside a ``.usdz`` counts as the package file."""
    from pxr import Ar

    files = set()
    for layer in stage.GetUsedLayers():
        real = layer.realPath
        if layer.anonymous or not real:
            continue
        if Ar.IsPackageRelativePath(real):
            real = Ar.SplitPackageRelativePathOuter(real)[0]
        files.add(real)
    files.discard(str(path.resolve()))
    return tuple(sorted(files))


def _joint_names(tokens: list[str]) -> list[str]:
    """A USD joint is the last element of its path where that is unique, else its path."""
    last = [t.rsplit("/", 1)[-1] for t in tokens]
    counts: dict[str, int] = {}
    for name in last:
        counts[name] = counts.get(name, 0) + 1
    return [name if counts[name] == 1 else token for name, token in zip(last, tokens, strict=True)]


# writing --------------------------------------------------------------------------------


@dataclass
class UsdReport:
    """What the USD writer says about what it wrote.

    Attributes
    ----------
    warnings : list of str
        What the file could not hold.
    animations : list of str
        The paths of the ``SkelAnimation`` prims sketchanim wrote (the ones it checks).
    assets : list of str
        The files written beside the output (a text or crate file's textures), each by its
        path from the output's folder (``out_textures/skin.png``).
    """

    warnings: list[str] = field(default_factory=list)
    animations: list[str] = field(default_factory=list)
    assets: list[str] = field(default_factory=list)


def write_clip_usd(
    path: str | Path,
    character: Character,
    clip: Clip,
    *,
    keep_animations: bool = False,
    assets_beside: bool = True,
) -> UsdReport:
    """Write ``character`` animated by ``clip`` to a ``.usda`` (text), ``.usdc``/``.usd``
    (binary crate) or ``.usdz`` (a package holding its textures) file, atomically.

    A text or crate file's textures go to the folder ``<stem>_textures`` beside it (each
    file atomically, removed again when the main file cannot be written), referenced by
    relative paths. ``assets_beside=False`` says nothing can go beside the output (it is
    standard output); a device or FIFO is treated so too: the textures are then left out,
    with a warning.
    """
    from .usd_material import textures_folder

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITE_SUFFIXES:
        raise OutputError(
            f"cannot write USD as {suffix or '(no suffix)'}; "
            f"use one of {', '.join(WRITE_SUFFIXES)}",
            file=str(path),
        )
    if clip.joint_names != character.skeleton.names:
        raise ValueError("the clip is not for this character's skeleton")
    package = suffix == ".usdz"
    beside = package or (assets_beside and _is_file_target(path))
    folder = textures_folder(path)
    try:
        with usd_calls(OutputError, file=str(path)) as usd_warnings:
            stage, report, files = build_stage(
                character,
                clip,
                keep_animations=keep_animations,
                assets_folder=folder if beside else None,
                binary=suffix != ".usda",
            )
            check_animation_arrays(stage, report.animations)
            _check_finite_stage(stage, character, report.animations)
            if package:
                _write_usdz(path, stage, files)
            else:
                _write_layer(path, stage, files)
                report.assets = [asset.relative for asset in files]
    except OutputError as err:
        raise err.located(file=str(path)) from None
    # What usd-core warned of while the output was made (a metadata value it could not copy).
    report.warnings.extend(usd_warnings[:MAX_USD_WARNINGS])
    if len(usd_warnings) > MAX_USD_WARNINGS:
        report.warnings.append(f"usd-core: {len(usd_warnings) - MAX_USD_WARNINGS} more warnings")
    return report


def _check_finite_stage(stage: Any, character: Character, animations: list[str]) -> None:
    """No NaN or infinity in what is about to be written (the animation sketchanim authored
    was checked as it was authored). A value copied from a USD source is an InputError
    naming the source; one from elsewhere means a reader let it through: a bug."""
    found = non_finite_value(stage.GetRootLayer(), skip=tuple(animations))
    if found is None:
        return
    source = character.source
    if isinstance(source, UsdSource):
        raise InputError(
            f"{found} holds a non-finite value (NaN or infinity)", file=str(source.path)
        )
    raise FloatingPointError(f"the USD output's {found} would hold a non-finite value")


def _is_file_target(path: Path) -> bool:
    """Whether ``path`` names a regular file or nothing yet (a device or FIFO has no
    folder of its own to put textures in)."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return True


def _write_layer(path: Path, stage: Any, files: list[AssetFile]) -> None:
    """The stage's root layer to ``path`` and the asset files beside it, every file through
    its own temporary sibling (``.part``: usd-core is told the format by the layer, not by
    the name). The main file is renamed into place first: when that fails, the asset
    files' temporary files go with it (and a textures folder made for them)."""
    made: list[Path] = []
    try:
        with contextlib.ExitStack() as stack:
            for asset in files:
                target = path.parent / asset.relative
                if not target.parent.exists():
                    made.append(target.parent)
                    try:
                        target.parent.mkdir()
                    except OSError as err:
                        made.pop()
                        raise OutputError(
                            f"cannot write output: cannot make {target.parent}: {err.strerror}",
                            file=str(path),
                        ) from None
                part = stack.enter_context(atomic_target(target, suffix=".part"))
                part.write_bytes(asset.data)
            # The last entered, renamed first.
            main = stack.enter_context(atomic_target(path, suffix=".part"))
            save_layer(stage.GetRootLayer(), main, where=str(path))
    except BaseException:
        for folder in made:
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


def _write_usdz(path: Path, stage: Any, files: list[AssetFile]) -> None:
    """A ``.usdz`` package (``UsdUtils.CreateNewUsdzPackage``) of the stage as a crate
    layer and its asset files, staged in a private temporary folder."""
    from pxr import Sdf, Tf, UsdUtils

    with private_folder(str(path)) as staging:
        # Named after the stage's default prim, not the output: the same conversion packs the
        # same bytes whether it goes to a file or to standard output.
        default = stage.GetDefaultPrim()
        layer = staging / f"{default.GetName() if default else 'scene'}.usdc"
        save_layer(stage.GetRootLayer(), layer, where=str(path))
        for asset in files:
            target = staging / asset.relative
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(asset.data)
        with atomic_target(path, suffix=".part") as tmp:
            try:
                packaged = UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(layer)), str(tmp))
                problem = "usdz packaging failed"
            except Tf.ErrorException as err:
                packaged, problem = False, pxr_message(err)
            if not packaged:
                problem = write_problem(tmp, problem)
                raise OutputError(f"cannot write output: {problem}", file=str(path))
            _clear_zip_times(tmp)


def _clear_zip_times(path: Path) -> None:
    """Set every entry's modification time in a zip file (usd-core stamps the packaging
    time) to 1980-01-01 00:00, the zip format's epoch, so the same inputs give the same
    bytes. Patched in place: rewriting the archive would lose usdz's 64-byte alignment."""
    import zipfile

    epoch = struct.pack("<HH", 0, (1 << 5) | 1)  # DOS time 00:00:00, date 1980-01-01
    with zipfile.ZipFile(path) as archive:
        infos = archive.infolist()
        directory = archive.start_dir
    with path.open("r+b") as handle:
        for info in infos:
            handle.seek(info.header_offset)
            if handle.read(4) != b"PK\x03\x04":
                raise OutputError("cannot write output: unexpected usdz layout", file=str(path))
            handle.seek(info.header_offset + 10)
            handle.write(epoch)
        offset = directory
        for _ in infos:
            handle.seek(offset)
            header = handle.read(46)
            if header[:4] != b"PK\x01\x02":
                raise OutputError("cannot write output: unexpected usdz layout", file=str(path))
            handle.seek(offset + 12)
            handle.write(epoch)
            name, extra, comment = struct.unpack_from("<HHH", header, 28)
            offset += 46 + name + extra + comment


def build_stage(
    character: Character,
    clip: Clip,
    *,
    keep_animations: bool = False,
    assets_folder: str | None = "textures",
    binary: bool = False,
) -> tuple[Any, UsdReport, list[AssetFile]]:
    """An in-memory stage holding ``character`` animated by ``clip``, and the asset files
    (textures) it references by paths relative to the output, under ``assets_folder``
    (None: no files can be written; textures are left out, with a warning). Its root
    layer is a crate (``binary``) or text layer not yet saved (:func:`.usd_stage.new_layer`);
    the animation is authored straight into it, so the clip's samples are held once."""
    from pxr import Usd, UsdGeom, UsdSkel

    from .gltf import generator
    from .usd_material import drop_metadata_assets, localize_assets

    report = UsdReport()
    source = character.source
    file_format = "usdc" if binary else "usda"
    if character.source_format == "usd" and isinstance(source, UsdSource):
        with usd_calls(InputError, file=str(source.path)):
            root = new_layer(file_format)
            root.TransferContent(open_stage(source.path).Flatten())
            drop_metadata_assets(root, source.path, report.warnings)
        stage = Usd.Stage.Open(root)
        skel_prim = stage.GetPrimAtPath(source.skeleton_path)
        skel_prims = [skel_prim]
        tokens = source.joint_tokens
        pre = source.pre
        # Say what the reader assumed, even where the source left it to the fallbacks.
        UsdGeom.SetStageUpAxis(
            stage, UsdGeom.Tokens.z if source.up_axis == "Z" else UsdGeom.Tokens.y
        )
        UsdGeom.SetStageMetersPerUnit(stage, source.meters_per_unit)
        if not stage.GetDefaultPrim():
            top = skel_prim
            while top.GetParent() and not top.GetParent().IsPseudoRoot():
                top = top.GetParent()
            stage.SetDefaultPrim(top)
        if not keep_animations:
            _drop_animations(stage, skel_prim)
        anim_path = skel_prim.GetPath().AppendChild(ANIMATION_NAME)
        k = 2
        while stage.GetPrimAtPath(anim_path):  # a kept animation of an earlier run
            anim_path, k = skel_prim.GetPath().AppendChild(f"{ANIMATION_NAME}_{k}"), k + 1
        try:
            files = localize_assets(stage, source.path, assets_folder, report.warnings)
        except InputError as err:
            raise err.located(file=str(source.path)) from None
    else:
        stage = Usd.Stage.Open(new_layer(file_format))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        root_name = _prim_name(character.name) or "Character"
        root = UsdSkel.Root.Define(stage, f"/{root_name}")
        stage.SetDefaultPrim(root.GetPrim())
        tokens = joint_paths(character.skeleton)
        pre = np.tile(np.eye(4), (character.skeleton.n_joints, 1, 1))
        skel_prims, files = _define_character(stage, root, character, tokens, assets_folder, report)
        skel_prim = skel_prims[0]
        anim_path = skel_prim.GetPath().AppendChild(ANIMATION_NAME)

    layer = stage.GetRootLayer()
    layer.customLayerData = {**dict(layer.customLayerData), "creator": generator()}
    # Also in place of Flatten's "Generated from Composed Stage of root layer <path>": an
    # output names no file of the machine that wrote it.
    layer.documentation = f"written by {generator()}"
    fps = float(clip.fps)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    codes = np.asarray(clip.times) * fps
    stage.SetStartTimeCode(float(codes[0]))
    stage.SetEndTimeCode(float(codes[-1]))

    anim = UsdSkel.Animation.Define(stage, anim_path)
    anim.CreateJointsAttr(tokens)
    for prim in skel_prims:
        UsdSkel.BindingAPI.Apply(prim).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    _author_samples(anim, clip, pre, codes, character.skeleton)
    report.animations.append(str(anim.GetPath()))
    return stage, report, files


def _define_character(
    stage: Any,
    root: Any,
    character: Character,
    tokens: list[str],
    assets_folder: str | None,
    report: UsdReport,
) -> tuple[list[Any], list[AssetFile]]:
    """The Skeleton prims (the second and later ones bind meshes whose bind poses the first
    cannot hold), materials and meshes of a character from another format."""
    from pxr import UsdSkel

    from .usd_material import texture_file_names, write_materials
    from .usd_mesh import plan_bindings, write_meshes

    mesh_set = character.meshes()
    report.warnings.extend(f"the USD writer leaves out {d}" for d in mesh_set.dropped)
    plan = plan_bindings(mesh_set, character.skeleton.rest_world_matrices())
    rest_local = _to_gf(character.skeleton.rest_local_matrices())
    skel_prims = []
    for k, bind in enumerate(plan.binds):
        skel = UsdSkel.Skeleton.Define(
            stage, root.GetPath().AppendChild("Skeleton" if k == 0 else f"Skeleton_{k + 1}")
        )
        skel.CreateJointsAttr(tokens)
        skel.CreateRestTransformsAttr(rest_local)
        skel.CreateBindTransformsAttr(_to_gf(bind))
        skel_prims.append(skel.GetPrim())
    names = texture_file_names(mesh_set.textures)
    files = (
        []
        if assets_folder is None
        else [
            AssetFile(f"{assets_folder}/{name}", t.data)
            for name, t in zip(names, mesh_set.textures, strict=True)
        ]
    )
    paths: list[str | None] = [f"./{f.relative}" for f in files] or [None] * len(names)
    if assets_folder is None and names:
        report.warnings.append(NO_TEXTURES_WARNING.format(n=len(names)))
    materials = write_materials(stage, root, mesh_set, paths)
    write_meshes(stage, root, skel_prims, mesh_set, plan, materials)
    return skel_prims, files


def _drop_animations(stage: Any, skel_prim: Any) -> None:
    """Remove the source's animation: every ``SkelAnimation`` (and the relationships that
    bind one), and the time samples of the transforms above the skeleton, which are frozen
    at the values the reader folded into the root joints."""
    from pxr import Usd, UsdGeom, UsdSkel

    animations = [p.GetPath() for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]
    for path in animations:
        stage.RemovePrim(path)
    gone = set(animations)
    for prim in stage.Traverse():
        rel = prim.GetRelationship("skel:animationSource")
        if rel and any(t in gone for t in rel.GetTargets()):
            prim.RemoveProperty("skel:animationSource")
    prim = skel_prim
    while prim and not prim.IsPseudoRoot():
        xformable = UsdGeom.Xformable(prim)
        if xformable and xformable.TransformMightBeTimeVarying():
            local = xformable.GetLocalTransformation(Usd.TimeCode.Default())
            reset = xformable.GetResetXformStack()
            for op in xformable.GetOrderedXformOps():
                prim.RemoveProperty(op.GetName())
            xformable.ClearXformOpOrder()
            xformable.MakeMatrixXform().Set(local)
            xformable.SetResetXformStack(reset)
        prim = prim.GetParent()


def _author_samples(
    anim: Any, clip: Clip, pre: FloatArray, codes: FloatArray, skeleton: Skeleton
) -> None:
    """Author the clip's translations, rotations and scales at every time code, computed
    :data:`FRAME_CHUNK` frames at a time (the writer's memory does not grow with the clip;
    the layer holds the samples once). The fold the reader put into root joints is taken
    out again; the values are checked finite (a bug otherwise) and scales within what a
    half float holds (OutputError naming the joint otherwise)."""
    from pxr import Usd, Vt

    folded = np.flatnonzero(~np.all(pre == np.eye(4), axis=(1, 2)))
    unfold = np.linalg.inv(pre[folded])
    signs = _HemisphereSigns()
    t_attr = anim.CreateTranslationsAttr()
    r_attr = anim.CreateRotationsAttr()
    s_attr = anim.CreateScalesAttr()
    for start in range(0, clip.n_frames, FRAME_CHUNK):
        frames = slice(start, start + FRAME_CHUNK)
        translations = np.array(clip.translations[frames])
        rotations = np.array(clip.rotations[frames])
        scales = np.array(clip.scales[frames])
        if len(folded):
            m = unfold @ trs_to_matrices(
                translations[:, folded], rotations[:, folded], scales[:, folded]
            )
            t, r, s = decompose_matrices(m)
            translations[:, folded], rotations[:, folded], scales[:, folded] = t, signs(r), s
        if not all(np.all(np.isfinite(a)) for a in (translations, rotations, scales)):
            # The readers and the engine keep every value finite: this is a bug.
            raise FloatingPointError("the USD animation would hold a non-finite value")
        _check_half_scales(scales, skeleton.names, start)
        translations, scales = _half_scales(skeleton.parents, translations, rotations, scales)
        # A quatf is written and printed real part first, (w, x, y, z), but GfQuatf stores
        # its imaginary part first, so Vt.QuatfArray.FromNumpy takes rows (x, y, z, w):
        # scipy's order as it is (checked by the round-trip tests against UsdSkel's own
        # evaluation).
        t32 = np.ascontiguousarray(translations, dtype=np.float32)
        r32 = np.ascontiguousarray(rotations, dtype=np.float32)
        s16 = np.ascontiguousarray(scales, dtype=np.float16)
        for k, code in enumerate(codes[frames]):
            time = Usd.TimeCode(float(code))
            t_attr.Set(Vt.Vec3fArray.FromNumpy(t32[k]), time)
            r_attr.Set(Vt.QuatfArray.FromNumpy(r32[k]), time)
            s_attr.Set(Vt.Vec3hArray.FromNumpy(s16[k]), time)


class _HemisphereSigns:
    """:func:`make_hemisphere_continuous` along frames, fed one chunk at a time (the same
    signs as one call over the whole clip)."""

    def __init__(self) -> None:
        self.last: FloatArray | None = None  # the previous chunk's last rows, as given
        self.flips: NDArray[np.int64] | None = None  # the sign flips counted up to them

    def __call__(self, q: FloatArray) -> FloatArray:
        out = np.array(q, dtype=np.float64)
        chained = out if self.last is None else np.concatenate([self.last[None], out])
        dots = np.sum(chained[1:] * chained[:-1], axis=-1)
        counts = np.cumsum(dots < 0.0, axis=0)
        if self.last is None or self.flips is None:
            start = np.zeros((1, *out.shape[1:-1]), dtype=np.int64)
            counts = np.concatenate([start, counts])
        else:
            counts = counts + self.flips
        self.last, self.flips = out[-1].copy(), counts[-1]
        out[counts % 2 == 1] *= -1.0
        return out


def _check_half_scales(scales: FloatArray, names: tuple[str, ...], first_frame: int) -> None:
    """OutputError when a scale is beyond what a SkelAnimation's half floats hold (it would
    be infinite) or so small that it would round to zero (a singular joint)."""
    size = np.abs(scales)
    bad = (size > HALF_MAX) | ((size > 0) & (size < HALF_SUBNORMAL / 2))
    if np.any(bad):
        frame, joint, axis = (int(i) for i in np.argwhere(bad)[0])
        raise UnrepresentableValue(
            f"cannot write USD: joint {names[joint]!r} scales by {scales[frame, joint, axis]:g} "
            f"in frame {first_frame + frame}; SkelAnimation scales are half floats, "
            f"{HALF_SUBNORMAL:.3g} to {HALF_MAX:g}"
        )


def _half_scales(
    parents: NDArray[np.int64],
    translations: FloatArray,
    rotations: FloatArray,
    scales: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """UsdSkel stores scales as half floats (3 significant digits): round them so, and
    re-solve the translations under the rounded scales, so joint positions stay exact."""
    half = scales.astype(np.float16).astype(np.float64)
    if np.array_equal(half, scales):
        return translations, scales
    from sketchanim.engine.skeleton import forward_kinematics, translations_for_positions
    from sketchanim.engine.transforms import quaternions_to_matrices

    # A frame where a joint's scale is zero (a part hidden) has no inverse to solve with;
    # its joints under the zero scale sit at the zero-scaled joint whatever their offsets.
    solvable = np.all(half != 0, axis=(1, 2))
    if not np.any(solvable):
        return translations, half
    rot = quaternions_to_matrices(rotations[solvable])
    _, positions = forward_kinematics(
        parents, rot * scales[solvable][..., None, :], translations[solvable]
    )
    out = np.array(translations)
    out[solvable], _ = translations_for_positions(
        parents, rot * half[solvable][..., None, :], positions
    )
    return out, half


def check_animation_arrays(stage: Any, paths: list[str] | None = None) -> None:
    """The SkelAnimations at ``paths`` (default: every one on the stage): translations,
    rotations and scales authored at the same time samples, each array as long as its joint
    list (usd-core's checker misses a mismatch, and Blender then drops the animation).
    Raises OutputError. The writer checks only what it wrote: a source's own animation kept
    by ``--keep-animations`` may legally sample its arrays at different times."""
    from pxr import UsdSkel

    if paths is None:
        prims = [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]
    else:
        prims = [stage.GetPrimAtPath(p) for p in paths]
    for prim in prims:
        anim = UsdSkel.Animation(prim)
        n = len(anim.GetJointsAttr().Get() or [])
        attrs = [anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()]
        samples = [tuple(a.GetTimeSamples()) for a in attrs]
        if len(set(samples)) != 1:
            raise OutputError(
                f"{prim.GetPath()}: translations, rotations and scales have different time samples"
            )
        for attr in attrs:
            for time in samples[0]:
                value = attr.Get(time)
                if value is None or len(value) != n:
                    raise OutputError(
                        f"{prim.GetPath()}.{attr.GetName()} at time {time} holds "
                        f"{0 if value is None else len(value)} values for {n} joints"
                    )


_INVALID = re.compile(r"[^A-Za-z0-9_]")


def _prim_name(name: str) -> str:
    """A valid USD prim name: other characters become ``_``; a leading digit gets ``_``."""
    clean = _INVALID.sub("_", name)
    if clean and clean[0].isdigit():
        clean = "_" + clean
    return clean


def joint_paths(skeleton: Skeleton) -> list[str]:
    """UsdSkel joint path tokens (``Hips/Spine/Chest``) from joint names made prim-safe,
    siblings kept unique."""
    paths: list[str] = []
    used: dict[str, set[str]] = {}
    for j, p in enumerate(skeleton.parents):
        parent = paths[p] if p >= 0 else ""
        name = _prim_name(skeleton.names[j]) or f"joint{j}"
        siblings = used.setdefault(parent, set())
        base, k = name, 2
        while name in siblings:
            name, k = f"{base}_{k}", k + 1
        siblings.add(name)
        paths.append(f"{parent}/{name}" if parent else name)
    return paths


def animation_clip_usd(
    character: Character, path: str | Path | None = None, *, limits: Limits = DEFAULT_LIMITS
) -> Clip:
    """The clip a USD file's bound ``SkelAnimation`` holds for ``character``'s skeleton (a
    character read from that file; ``path`` defaults to where it came from), in the
    engine's frame. Joints the animation does not list keep their rest transforms.

    Validated before use: the time samples (at most ``limits.max_frames``, finite), the
    stage's ``timeCodesPerSecond``, each array's type and length, finite values within
    ``MAX_MAGNITUDE``, non-zero rotations and scales. InputError names the prim."""
    source = character.source
    if not isinstance(source, UsdSource):
        raise ValueError("animation_clip_usd needs a character read from USD")
    file = Path(path or source.path)
    stage = open_stage(file, limits)
    try:
        with usd_calls(InputError, file=str(file)):
            return _animation_clip(stage, character, source, limits)
    except InputError as err:
        raise err.located(file=str(file)) from None


def _animation_clip(stage: Any, character: Character, source: UsdSource, limits: Limits) -> Clip:
    from pxr import Sdf, Usd, UsdSkel

    skel_prim = stage.GetPrimAtPath(source.skeleton_path)
    if not (skel_prim and skel_prim.IsA(UsdSkel.Skeleton)):
        raise InputError(f"has no Skeleton {source.skeleton_path}")
    targets = UsdSkel.BindingAPI(skel_prim).GetAnimationSourceRel().GetTargets()
    if not targets:
        raise InputError(f"Skeleton {source.skeleton_path} has no bound SkelAnimation")
    anim_prim = stage.GetPrimAtPath(targets[0])
    if not (anim_prim and anim_prim.IsA(UsdSkel.Animation)):
        raise InputError(
            f"Skeleton {source.skeleton_path}'s skel:animationSource {targets[0]} "
            "is not a SkelAnimation"
        )
    anim = UsdSkel.Animation(anim_prim)
    where = str(targets[0])
    joints_attr = anim.GetJointsAttr()
    if joints_attr.HasAuthoredValue():
        _check_type(joints_attr, Sdf.ValueTypeNames.TokenArray, where)
    anim_tokens = [str(t) for t in joints_attr.Get() or []]
    check_limit(limits, "max_joints", len(anim_tokens), what=f"{where}.joints")
    index = {t: j for j, t in enumerate(source.joint_tokens)}
    unknown = [t for t in anim_tokens if t not in index]
    if unknown:
        raise InputError(f"{where} animates {unknown[0]!r}, which is not a joint")
    if len(set(anim_tokens)) != len(anim_tokens):
        raise InputError(f"{where}.joints lists a joint twice")
    columns = [index[t] for t in anim_tokens]
    attrs = (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr())
    kinds = (
        Sdf.ValueTypeNames.Float3Array,
        Sdf.ValueTypeNames.QuatfArray,
        Sdf.ValueTypeNames.Half3Array,
    )
    for attr, kind in zip(attrs, kinds, strict=True):
        if attr.HasAuthoredValue() or attr.GetNumTimeSamples():
            _check_type(attr, kind, where)
    codes = sorted(set().union(*(a.GetTimeSamples() for a in attrs))) or [0.0]
    check_limit(limits, "max_frames", len(codes), what=where)
    if not np.all(np.isfinite(codes)):
        raise InputError(f"{where} has a time sample that is not a finite number")
    fps = float(stage.GetTimeCodesPerSecond())
    if not (np.isfinite(fps) and 1 / MAX_MAGNITUDE <= fps <= MAX_TIME_CODES_PER_SECOND):
        raise InputError(
            f"its timeCodesPerSecond {fps:g} is outside {1 / MAX_MAGNITUDE:g} to "
            f"{MAX_TIME_CODES_PER_SECOND:g}"
        )
    skeleton = character.skeleton
    n_frames = len(codes)
    # Rest in the file's own frame: the engine's rest with the fold taken out again.
    rest = np.linalg.inv(source.pre) @ skeleton.rest_local_matrices()
    t0, r0, s0 = decompose_matrices(rest)
    translations = np.tile(t0, (n_frames, 1, 1))
    rotations = np.tile(r0, (n_frames, 1, 1))
    scales = np.tile(s0, (n_frames, 1, 1))
    for k, code in enumerate(codes):
        time = Usd.TimeCode(code)
        t, r, s = (a.Get(time) for a in attrs)
        for value, attr in zip((t, r, s), attrs, strict=True):
            if value is not None and len(value) != len(columns):
                raise InputError(
                    f"{where}.{attr.GetName()} at time {code:g} holds {len(value)} "
                    f"values for {len(columns)} joints"
                )
        if t is not None:
            translations[k, columns] = np.array(t, dtype=np.float64)
        if r is not None:
            rotations[k, columns] = np.array(r, dtype=np.float64)  # GfQuatf rows are xyzw
        if s is not None:
            scales[k, columns] = np.array(s, dtype=np.float64)
    for name, values in (("translations", translations), ("rotations", rotations)):
        if not np.all(np.isfinite(values)):
            raise InputError(f"{where}.{name} holds a non-finite value")
    if not np.all(np.isfinite(scales)):
        raise InputError(f"{where}.scales holds a non-finite value (beyond a half float)")
    if np.abs(translations).max() > MAX_MAGNITUDE:
        raise InputError(f"{where}.translations moves a joint by more than {MAX_MAGNITUDE:g}")
    if not np.all(np.linalg.norm(rotations, axis=-1) > 0):
        raise InputError(f"{where} holds a zero rotation quaternion")
    # The fold the reader put into root joints goes back in; other joints are as authored
    # (a zero scale, which hides a part, included).
    folded = np.flatnonzero(~np.all(source.pre == np.eye(4), axis=(1, 2)))
    if np.any(scales[:, folded] == 0):
        raise InputError(f"{where}.scales holds a zero scale on a root joint")
    local = source.pre[folded] @ trs_to_matrices(
        translations[:, folded], rotations[:, folded], scales[:, folded]
    )
    translations[:, folded], rotations[:, folded], scales[:, folded] = decompose_matrices(local)
    times = (np.array(codes) - codes[0]) / fps
    return Clip(
        fps=fps,
        times=times,
        rotations=make_hemisphere_continuous(
            rotations / np.linalg.norm(rotations, axis=-1, keepdims=True), axis=0
        ),
        translations=translations,
        scales=scales,
        joint_names=skeleton.names,
    )
