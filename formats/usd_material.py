"""Materials, textures and other asset files between USD and the format-neutral
:class:`MeshSet`.

Writing (:func:`write_materials`): each :class:`Material` becomes a ``Material`` under the
character's ``Materials`` scope whose surface is a ``UsdPreviewSurface``: ``diffuseColor``
the base colour factor, ``opacity`` its alpha (1 for an opaque material, as glTF ignores the
alpha there), ``opacityThreshold`` the cutoff of a masked one, ``metallic``, ``roughness``.
A base colour texture is a ``UsdUVTexture`` (``sourceColorSpace`` sRGB, ``scale`` the factor,
which glTF multiplies in, ``wrapS``/``wrapT`` repeat) reading ``primvars:st`` through a
``UsdPrimvarReader_float2``, its ``rgb`` driving ``diffuseColor`` and, unless the material
is opaque, its ``a`` driving ``opacity``. The texture file is referenced by a relative path
(``./out_textures/name.png``), written beside the output or packaged into a ``.usdz``.

Reading (:class:`MaterialReader`): the bound material's ``UsdPreviewSurface`` (its
``diffuseColor``, ``opacity``, ``opacityThreshold``, ``metallic`` and ``roughness``, with the
UsdPreviewSurface defaults where unauthored) and a ``diffuseColor`` texture's image bytes,
PNG or JPEG, from a ``.usdz`` package too; a mesh without a material keeps its constant
``displayColor``. What the neutral form cannot hold (other textures, emission, the specular
workflow, other shading networks) is listed as dropped.

Asset files (:func:`read_asset`) are read only from inside the character's own folder (its
``.usdz`` package included): a path that escapes it (absolute elsewhere, ``..``, a symlink
out), names no regular file, or is larger than the glTF reader's limit, is an input error
naming the asset, so that no other file of the machine can end up in an output.
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sketchanim.engine.errors import InputError
from sketchanim.engine.mesh import Material, MeshSet, Texture

from .gltf_document import MAX_RESOURCE_BYTES

MATERIALS_SCOPE = "Materials"
NO_TEXTURES_WARNING = (
    "textures are not written: a USD text or crate file on standard output or a device "
    "cannot have its {n} texture files beside it; use .usdz for a self-contained file"
)
#: UsdPreviewSurface's defaults (its spec), used where an input is unauthored.
PREVIEW_DEFAULTS = {
    "diffuseColor": (0.18, 0.18, 0.18),
    "opacity": 1.0,
    "opacityThreshold": 0.0,
    "metallic": 0.0,
    "roughness": 0.5,
    "useSpecularWorkflow": 0,
}
#: Inputs the neutral material has no place for; their value does nothing by default.
_UNCARRIED = {
    "emissiveColor": (0.0, 0.0, 0.0),
    "normal": (0.0, 0.0, 1.0),
    "occlusion": 1.0,
    "clearcoat": 0.0,
    "displacement": 0.0,
    "specularColor": (0.0, 0.0, 0.0),
}
_INVALID = re.compile(r"[^A-Za-z0-9_]")
_UNSAFE_FILE = re.compile(r"[^A-Za-z0-9_.-]")


def unique_prim_name(name: str, used: set[str], fallback: str) -> str:
    """``name`` made a valid prim name (other characters become ``_``, a leading digit gets
    ``_``), made unique among ``used`` with ``_2``, ``_3``… and added to it."""
    base = _INVALID.sub("_", name) or fallback
    if base[0].isdigit():
        base = "_" + base
    candidate, k = base, 2
    while candidate in used:
        candidate, k = f"{base}_{k}", k + 1
    used.add(candidate)
    return candidate


def image_mime(data: bytes) -> str | None:
    """``image/png`` or ``image/jpeg`` by the file's signature, else None."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    return None


def textures_folder(output: Path) -> str:
    """The folder name an output's asset files go to: ``out.usda`` -> ``out_textures``."""
    return f"{output.stem}_textures"


# writing ------------------------------------------------------------------------------------


def write_materials(
    stage: Any, root: Any, mesh_set: MeshSet, texture_paths: list[str | None]
) -> list[Any]:
    """Define a UsdPreviewSurface ``Material`` per material of ``mesh_set`` under
    ``root``/Materials; ``texture_paths[i]`` is the relative asset path of texture ``i``
    (None: not written, the factor alone is kept). Returns the UsdShade materials."""
    from pxr import Gf, Sdf, UsdGeom, UsdShade

    if not mesh_set.materials:
        return []
    scope = UsdGeom.Scope.Define(stage, root.GetPath().AppendChild(MATERIALS_SCOPE))
    used: set[str] = set()
    out = []
    for material in mesh_set.materials:
        path = scope.GetPath().AppendChild(unique_prim_name(material.name, used, "Material"))
        usd_material = UsdShade.Material.Define(stage, path)
        surface = UsdShade.Shader.Define(stage, path.AppendChild("PreviewSurface"))
        surface.CreateIdAttr("UsdPreviewSurface")
        r, g, b, a = (float(v) for v in material.base_color)
        opaque = material.alpha_mode == "OPAQUE"
        diffuse = surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f)
        diffuse.Set(Gf.Vec3f(r, g, b))
        opacity = surface.CreateInput("opacity", Sdf.ValueTypeNames.Float)
        opacity.Set(1.0 if opaque else a)
        if material.alpha_mode == "MASK":
            surface.CreateInput("opacityThreshold", Sdf.ValueTypeNames.Float).Set(
                float(material.alpha_cutoff)
            )
        surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(material.metallic))
        surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(material.roughness))
        usd_material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
        index = material.base_color_texture
        file = texture_paths[index] if index is not None else None
        if file is not None:
            reader = UsdShade.Shader.Define(stage, path.AppendChild("PrimvarReader_st"))
            reader.CreateIdAttr("UsdPrimvarReader_float2")
            reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
            reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
            texture = UsdShade.Shader.Define(stage, path.AppendChild("BaseColorTexture"))
            texture.CreateIdAttr("UsdUVTexture")
            texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(file))
            texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
                reader.ConnectableAPI(), "result"
            )
            texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
            texture.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("repeat")
            texture.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("repeat")
            texture.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(r, g, b, a))
            texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
            diffuse.ConnectToSource(texture.ConnectableAPI(), "rgb")
            if not opaque:
                texture.CreateOutput("a", Sdf.ValueTypeNames.Float)
                opacity.ConnectToSource(texture.ConnectableAPI(), "a")
        out.append(usd_material)
    return out


def texture_file_names(textures: tuple[Texture, ...]) -> list[str]:
    """A distinct file name per texture: its name made file-safe, and the suffix of its
    type (``skin.png``)."""
    used: set[str] = set()
    return [f"{unique_prim_name(t.name, used, 'texture')}{t.suffix}" for t in textures]


# reading ------------------------------------------------------------------------------------


def read_asset(asset: Any, source: Path, what: str) -> bytes | None:
    """The bytes of an ``Sdf.AssetPath`` that resolves inside the character's folder (or
    its package); None when it does not resolve. InputError when it escapes (see the
    module docstring)."""
    from pxr import Ar

    resolved = str(asset.resolvedPath or "")
    if not resolved:
        return None
    outer = (
        Ar.SplitPackageRelativePathOuter(resolved)[0]
        if Ar.IsPackageRelativePath(resolved)
        else resolved
    )
    _check_inside(outer, source, f"{what}: asset {asset.path!r}")
    handle = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(resolved))
    if handle is None:
        return None
    if handle.GetSize() > MAX_RESOURCE_BYTES:
        raise InputError(
            f"{what}: asset {asset.path!r} is {handle.GetSize()} bytes, over the limit"
        )
    return bytes(handle.GetBuffer())


def lies_inside(path: str, source: Path) -> bool:
    """Whether ``path`` (symlinks followed) lies inside the folder of the character file
    ``source`` (the folder as named, or the folder of the file a symlink names)."""
    real = os.path.realpath(path)
    folders = {os.path.realpath(source.parent), os.path.dirname(os.path.realpath(source))}
    return any(real.startswith(folder.rstrip(os.sep) + os.sep) for folder in folders)


def _check_inside(path: str, source: Path, what: str) -> None:
    real = os.path.realpath(path)
    if not lies_inside(path, source):
        raise InputError(f"{what} lies outside the character's folder")
    try:
        info = os.stat(real)
    except OSError:
        raise InputError(f"{what} cannot be read") from None
    if not stat.S_ISREG(info.st_mode):
        raise InputError(f"{what} is not a regular file")
    if info.st_size > MAX_RESOURCE_BYTES:
        raise InputError(f"{what} is {info.st_size} bytes, over the limit")


@dataclass
class MaterialReader:
    """Reads the materials a USD character's meshes are bound to, each once.

    Attributes
    ----------
    source : Path
        The character's file (asset paths must stay inside its folder).
    materials, textures : lists
        What was read so far, in the order first met.
    dropped : list of str
        What the neutral form leaves out.
    """

    source: Path
    materials: list[Material] = field(default_factory=list)
    textures: list[Texture] = field(default_factory=list)
    dropped: list[str] = field(default_factory=list)
    _by_key: dict[Any, tuple[int | None, str]] = field(default_factory=dict)
    _texture_of: dict[str, int | None] = field(default_factory=dict)
    _names: set[str] = field(default_factory=set)

    def bound(self, material: Any, prim: Any) -> tuple[int | None, str]:
        """The index of the material of ``prim`` (a ``UsdShade.Material``, possibly
        invalid: then its ``displayColor``) and the primvar its texture reads (``st``)."""
        from pxr import UsdGeom

        sided = bool(UsdGeom.Mesh(prim).GetDoubleSidedAttr().Get())
        if material:
            key: Any = (str(material.GetPath()), sided)
            if key not in self._by_key:
                self._by_key[key] = self._preview_surface(material, sided)
            index, texcoord = self._by_key[key]
            if index is not None:
                return index, texcoord
        return self._display_color(prim, sided), "st"

    def _add(self, material: Material) -> int:
        self.materials.append(material)
        return len(self.materials) - 1

    def _display_color(self, prim: Any, sided: bool) -> int | None:
        from pxr import UsdGeom

        primvars = UsdGeom.PrimvarsAPI(prim)
        color = primvars.GetPrimvar("displayColor")
        if not color or not color.HasValue():
            return None
        if color.GetInterpolation() != UsdGeom.Tokens.constant:
            self.dropped.append(f"vertex colours (displayColor) of Mesh {prim.GetPath()}")
            return None
        values = color.ComputeFlattened()
        opacity_primvar = primvars.GetPrimvar("displayOpacity")
        opacity = 1.0
        if opacity_primvar and opacity_primvar.HasValue():
            flat = opacity_primvar.ComputeFlattened()
            opacity = float(flat[0]) if len(flat) else 1.0
        if not values or len(values) == 0:
            return None
        rgb = tuple(float(v) for v in values[0])
        key = ("displayColor", rgb, opacity, sided)
        if key not in self._by_key:
            self._by_key[key] = (
                self._add(
                    Material(
                        name=f"displayColor{len(self.materials)}",
                        base_color=(rgb[0], rgb[1], rgb[2], opacity),
                        metallic=PREVIEW_DEFAULTS["metallic"],  # type: ignore[arg-type]
                        roughness=PREVIEW_DEFAULTS["roughness"],  # type: ignore[arg-type]
                        double_sided=sided,
                        alpha_mode="OPAQUE" if opacity >= 1.0 else "BLEND",
                    )
                ),
                "st",
            )
        return self._by_key[key][0]

    def _preview_surface(self, material: Any, sided: bool) -> tuple[int | None, str]:
        from pxr import UsdShade

        where = f"material {material.GetPath()}"
        surface = material.ComputeSurfaceSource()[0]
        if not surface or surface.GetShaderId() != "UsdPreviewSurface":
            self.dropped.append(f"{where} (its surface is not a UsdPreviewSurface)")
            return None, "st"

        def value(name: str) -> Any:
            shader_input = surface.GetInput(name)
            authored = shader_input.Get() if shader_input else None
            return PREVIEW_DEFAULTS[name] if authored is None else authored

        def texture_source(name: str) -> tuple[Any, str] | None:
            shader_input = surface.GetInput(name)
            if not shader_input or not shader_input.HasConnectedSource():
                return None
            info = shader_input.GetConnectedSources()[0][0]
            shader = UsdShade.Shader(info.source.GetPrim())
            if not shader or shader.GetShaderId() != "UsdUVTexture":
                self.dropped.append(f"{where}: its {name} network (only a texture is read)")
                return None
            return shader, str(info.sourceName)

        for name, default in _UNCARRIED.items():
            shader_input = surface.GetInput(name)
            if shader_input and (
                shader_input.HasConnectedSource()
                or (
                    shader_input.Get() is not None
                    and tuple_of(shader_input.Get()) != tuple_of(default)
                )
            ):
                self.dropped.append(f"{where}: its {name}")
        for name in ("metallic", "roughness"):
            if texture_source(name) is not None:
                self.dropped.append(f"{where}: its {name} texture")
        specular = int(value("useSpecularWorkflow")) == 1
        if specular:
            self.dropped.append(f"{where}: its specular workflow (read as metallic 0)")

        rgb = [float(v) for v in value("diffuseColor")]
        texture = None
        texcoord = "st"
        diffuse_texture = texture_source("diffuseColor")
        if diffuse_texture is not None:
            shader, _ = diffuse_texture
            texture, texcoord, scale = self._texture(shader, where)
            rgb = [float(v) for v in scale[:3]]
        opacity = float(value("opacity"))
        opacity_texture = texture_source("opacity")
        blended = opacity < 1.0
        if opacity_texture is not None:
            shader, output = opacity_texture
            same = diffuse_texture is not None and shader.GetPath() == diffuse_texture[0].GetPath()
            if same and output == "a":
                blended = True
                opacity = float(self._scale(shader)[3])
            else:
                self.dropped.append(f"{where}: its opacity texture")
        threshold = float(value("opacityThreshold"))
        alpha_mode = "MASK" if threshold > 0 else ("BLEND" if blended else "OPAQUE")
        index = self._add(
            Material(
                name=material.GetPrim().GetName(),
                base_color=(rgb[0], rgb[1], rgb[2], opacity),
                base_color_texture=texture,
                metallic=0.0 if specular else float(value("metallic")),
                roughness=float(value("roughness")),
                double_sided=sided,
                alpha_mode=alpha_mode,
                alpha_cutoff=threshold if threshold > 0 else 0.5,
            )
        )
        return index, texcoord

    @staticmethod
    def _scale(shader: Any) -> tuple[float, ...]:
        scale = shader.GetInput("scale")
        value = scale.Get() if scale else None
        return tuple(float(v) for v in value) if value is not None else (1.0, 1.0, 1.0, 1.0)

    def _texture(self, shader: Any, where: str) -> tuple[int | None, str, tuple[float, ...]]:
        """A UsdUVTexture's image (index into :attr:`textures`), the primvar its ``st``
        reads and its ``scale``."""
        from pxr import UsdShade

        bias = shader.GetInput("bias")
        if bias and bias.Get() is not None and any(float(v) != 0 for v in bias.Get()):
            self.dropped.append(f"{where}: its texture's bias")
        texcoord = "st"
        st = shader.GetInput("st")
        if st and st.HasConnectedSource():
            reader = UsdShade.Shader(st.GetConnectedSources()[0][0].source.GetPrim())
            varname = reader.GetInput("varname") if reader else None
            if varname and varname.Get():
                texcoord = str(varname.Get())
        file = shader.GetInput("file")
        asset = file.Get() if file else None
        if asset is None or not asset.path:
            return None, texcoord, self._scale(shader)
        key = str(asset.resolvedPath or asset.path)
        if key not in self._texture_of:
            self._texture_of[key] = self._read_texture(asset, where, str(file.GetAttr().GetPath()))
        return self._texture_of[key], texcoord, self._scale(shader)

    def _read_texture(self, asset: Any, where: str, attribute: str) -> int | None:
        data = read_asset(asset, self.source, attribute)
        if data is None:
            self.dropped.append(f"{where}: its texture {asset.path!r}, which does not resolve")
            return None
        mime = image_mime(data)
        if mime is None:
            self.dropped.append(f"{where}: its texture {asset.path!r} (not PNG or JPEG)")
            return None
        stem = Path(str(asset.path).rstrip("]").split("[")[-1]).stem
        name = unique_prim_name(stem, self._names, "texture")
        self.textures.append(Texture(name, data, mime))
        return len(self.textures) - 1


def tuple_of(value: Any) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in value)
    except TypeError:
        return (float(value),)


@dataclass(frozen=True)
class AssetFile:
    """A file a written stage references: ``relative`` is its path from the output's folder
    (``out_textures/skin.png``; in a ``.usdz``, from the package's root)."""

    relative: str
    data: bytes


def localize_assets(
    stage: Any, source: Path, folder: str | None, warnings: list[str]
) -> list[AssetFile]:
    """Rewrite every asset path of a (flattened) source stage — flattening makes them
    absolute, into the source's folder or ``.usdz`` — to a file of its own under ``folder``
    (``./out_textures/skin.png``), and return those files' bytes, read from the source.

    With ``folder`` None nothing can be written beside the output: texture files are left
    out (their shader is disconnected, so the material keeps its plain values), with a
    warning. An asset that does not resolve is cleared, with a warning."""
    from pxr import Sdf, UsdShade

    files: list[AssetFile] = []
    relative_of: dict[str, str | None] = {}  # None: left out (nothing beside the output)
    names: set[str] = set()
    left_out: list[str] = []  # the attributes that lost a file

    def localized(asset: Any, where: str) -> Any:
        if not asset.path:
            return asset
        key = str(asset.resolvedPath or asset.path)
        if key not in relative_of:
            data = read_asset(asset, source, where)
            if data is None:
                warnings.append(f"{where}: asset {asset.path!r} does not resolve; it is left out")
                relative_of[key] = ""
            elif folder is None:
                relative_of[key] = None
            else:
                leaf = str(asset.path).rstrip("]").split("[")[-1].replace("\\", "/")
                stem, dot, ext = leaf.rsplit("/", 1)[-1].rpartition(".")
                base = unique_prim_name(stem if dot else ext, names, "asset")
                relative_of[key] = (
                    f"{folder}/{base}{dot}{_UNSAFE_FILE.sub('_', ext) if dot else ''}"
                )
                files.append(AssetFile(relative_of[key], data))
        relative = relative_of[key]
        if relative is None:
            left_out.append(where)
        return Sdf.AssetPath(f"./{relative}") if relative else Sdf.AssetPath()

    layer = stage.GetRootLayer()  # flattened: every opinion is in this one layer
    asset_types = (Sdf.ValueTypeNames.Asset, Sdf.ValueTypeNames.AssetArray)
    for prim in stage.TraverseAll():
        for attr in prim.GetAttributes():
            spec = layer.GetAttributeAtPath(attr.GetPath())
            if spec is None or attr.GetTypeName() not in asset_types:
                continue
            where = f"{prim.GetPath()}.{attr.GetName()}"
            lost = len(left_out)
            times = ([None] if spec.HasDefaultValue() else []) + list(attr.GetTimeSamples())
            for time in times:
                value = attr.Get() if time is None else attr.Get(time)
                if value is None:
                    continue
                if isinstance(value, Sdf.AssetPath):
                    new = localized(value, where)
                else:
                    new = Sdf.AssetPathArray([localized(v, where) for v in value])
                if time is None:
                    attr.Set(new)
                else:
                    attr.Set(new, time)
            if len(left_out) > lost and prim.IsA(UsdShade.Shader):
                _disconnect_consumers(stage, prim)
    n_left_out = sum(v is None for v in relative_of.values())
    if n_left_out:
        warnings.append(NO_TEXTURES_WARNING.format(n=n_left_out))
    return files


def _disconnect_consumers(stage: Any, shader_prim: Any) -> None:
    """Disconnect every shading input fed by ``shader_prim`` (a texture left out), so the
    inputs fall back to their own values."""
    from pxr import UsdShade

    for prim in stage.TraverseAll():
        connectable = UsdShade.ConnectableAPI(prim)
        if not connectable:
            continue
        for shader_input in connectable.GetInputs():
            sources = shader_input.GetConnectedSources()[0]
            if any(info.source.GetPrim() == shader_prim for info in sources):
                shader_input.ClearSources()


def drop_metadata_assets(layer: Any, source: Path, warnings: list[str]) -> None:
    """Leave out, with a warning, every asset path held in metadata of a flattened source
    layer (``customLayerData``, a prim's ``assetInfo`` or ``customData``, …).

    Flattening made them absolute, so they would name where the input sits (an output
    must be the same wherever its input is); written relative to the output they would
    name files that are not there; and usd-core's ``.usdz`` packager would copy the files
    they name into the package. Asset-valued attributes are :func:`localize_assets`'."""
    from pxr import Sdf

    folder = os.path.dirname(os.path.realpath(source))
    dropped = object()

    def shown(asset: Any) -> str:
        text = str(asset.path)
        outer = text.split("[", 1)[0]
        if os.path.isabs(outer) and lies_inside(outer, source):
            return "./" + os.path.relpath(os.path.realpath(outer), folder) + text[len(outer) :]
        return text

    def without_assets(value: Any, where: str) -> Any:
        if isinstance(value, Sdf.AssetPath | Sdf.AssetPathArray):
            assets = [value] if isinstance(value, Sdf.AssetPath) else list(value)
            for asset in assets:
                if asset.path:
                    warnings.append(
                        f"{where}: metadata asset @{shown(asset)}@ names a file the output "
                        "does not carry; it is left out"
                    )
            return dropped
        if isinstance(value, dict):
            kept = {k: without_assets(value[k], f"{where}.{k}") for k in sorted(value)}
            kept = {k: v for k, v in kept.items() if v is not dropped}
            return kept if kept or not value else dropped
        return value

    def visit(spec: Any, where: str) -> None:
        for key in sorted(spec.ListInfoKeys()):
            if key in ("default", "timeSamples", "subLayers"):
                continue
            value = spec.GetInfo(key)
            new = without_assets(value, f"{where} {key}")
            if new is dropped:
                spec.ClearInfo(key)
            elif new != value:
                spec.SetInfo(key, new)

    visit(layer.pseudoRoot, "the layer's")

    def visit_path(path: Any) -> None:
        spec = None if path.IsAbsoluteRootPath() else layer.GetObjectAtPath(path)
        if spec is not None:
            visit(spec, str(path))

    layer.Traverse(Sdf.Path.absoluteRootPath, visit_path)
