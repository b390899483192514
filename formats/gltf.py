"""glTF 2.0 characters in, animated glTF/GLB out.

Reading: the skins' joints become the skeleton, in parent-before-child order. glTF is +Y up
in metres already; the transforms of non-joint nodes above or between joints (a ``Z_UP``
matrix, an armature's scale) are folded into the joints below them, so the skeleton's rest
pose is the character's true world rest pose, and the writer undoes the fold exactly. The
document is plain JSON (:mod:`.gltf_document`); meshes are decoded only when a writer of
another format or a render asks (:mod:`.gltf_mesh`).

Writing (DESIGN.md "Writers"): the input asset is re-emitted — meshes, skins, inverse bind
matrices, materials, textures, their bytes unchanged — with one new animation; the input's
own animations are dropped (``keep_animations`` keeps them after the new one) together with
every accessor and buffer view only they used, and externally referenced buffers and images
are embedded, so the file stands alone. Channels target joint nodes only, one per (node,
path) whose value leaves the rest pose; LINEAR samplers share one float time accessor with
``min``/``max``; quaternions are unit and hemisphere-continuous; an animated node never keeps
a ``matrix`` (it is decomposed into TRS). A character read from USD or BVH is written as its
joint tree with a skin (inverse bind matrices from its bind pose) and its meshes, if it has
any, skinned with their joint weights.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import pickle
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError, OutputError, UnrepresentableValue
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.mesh import MeshSet
from sketchanim.engine.skeleton import Skeleton
from sketchanim.engine.tolerances import CHANNEL_TOLERANCE
from sketchanim.engine.transforms import (
    decompose_matrices,
    make_hemisphere_continuous,
    trs_to_matrices,
)

from .files import MAX_MAGNITUDE as MAX_DISTANCE
from .files import read_input, write_atomically
from .gltf_checks import MAX_MAGNITUDE, check_document, singular_linear_parts
from .gltf_document import (
    FLOAT,
    GLB_BIN,
    GLB_JSON,
    GLB_MAGIC,
    GltfDocument,
    parse_gltf,
)

FloatArray = NDArray[np.float64]

DATA_URI_HEADER = "data:application/octet-stream;base64,"
#: The smallest and largest scale a joint's rest world transform may have: far beyond any
#: real rig (a centimetre armature is 0.01), near enough 1 that the matcher's inverses and
#: products stay well inside float64.
WORLD_SCALE_RANGE = (1e-12, 1e12)
#: The largest magnitude a float32 holds: a value beyond it cannot be written to glTF.
FLOAT32_MAX = float(np.finfo(np.float32).max)
#: Extensions whose data sketchanim cannot move when it re-packs the buffers.
UNPACKABLE_EXTENSIONS = ("EXT_meshopt_compression", "KHR_meshopt_compression")


@dataclass
class GltfSource:
    """What the glTF writer needs to re-emit a character read from glTF.

    Attributes
    ----------
    document : GltfDocument
        The parsed asset (never mutated; the writer works on a copy).
    joint_nodes : (J,) int
        The node of each skeleton joint.
    pre : (J, 4, 4) float
        Transform of the non-joint nodes between each joint and its skeleton parent (for a
        root joint: the world transform of its parent node); identity for most joints.
    repacked : dict
        The writer's re-packed document (pickled) and buffer, by ``keep_animations``, made
        by the first write: a batch writes many files from one character.
    """

    document: GltfDocument
    joint_nodes: NDArray[np.int64]
    pre: FloatArray
    repacked: dict[bool, tuple[bytes, bytes]] = field(
        default_factory=dict, repr=False, compare=False
    )


@functools.cache
def generator() -> str:
    """``sketchanim <version>``, for ``asset.generator`` and the other formats' metadata."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"sketchanim {version('sketchanim')}"
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "sketchanim"


# reading ------------------------------------------------------------------------------------


def read_character_gltf(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> Character:
    """Read a skinned glTF/GLB file into a :class:`Character`; every InputError (exit
    status 3), its meshes' included when they are decoded later, names the file."""
    path = Path(path)
    character = read_input(
        path,
        lambda data: decode_character_gltf(data, name=path.stem, folder=path.parent, limits=limits),
        limits=limits,
    )
    loader = character.mesh_loader
    assert loader is not None

    def located_meshes() -> MeshSet:
        try:
            return loader()
        except InputError as err:
            raise err.located(file=str(path)) from None

    return dataclasses.replace(character, mesh_loader=functools.cache(located_meshes))


def decode_character_gltf(
    data: bytes,
    *,
    name: str = "character",
    folder: Path | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> Character:
    """A :class:`Character` from the bytes of a ``.gltf`` or ``.glb`` file (external
    resources resolved in ``folder``), the document checked first (:mod:`.gltf_checks`)
    and the joints' rest transforms after: invertible, and their world scales within
    :data:`WORLD_SCALE_RANGE`."""
    document = parse_gltf(data, folder=folder, limits=limits)
    check_document(document, limits)
    skins = document.objects("skins")
    if not skins:
        raise InputError(
            "has no skin; sketchanim needs a rigged character (a glTF skin with joints)"
        )
    nodes = document.objects("nodes")
    parent_of = node_parents(document)
    joint_set = {int(j) for skin in skins for j in skin["joints"]}
    local = node_local_matrices(document)
    order = [n for n in depth_first(document, parent_of) if n in joint_set]

    index_of = {node: j for j, node in enumerate(order)}
    parents = np.full(len(order), -1, dtype=np.int64)
    pre = np.tile(np.eye(4), (len(order), 1, 1))
    folded: dict[int, int] = {}  # a non-joint node above joints -> the first joint below it
    for j, node in enumerate(order):
        chain = np.eye(4)
        up = parent_of.get(node)
        while up is not None and up not in joint_set:
            folded.setdefault(up, node)
            chain = compose_bounded(local[up], chain, up)
            up = parent_of.get(up)
        pre[j] = chain
        if up is not None:
            parents[j] = index_of[up]
    _check_rest_invertible(nodes, local, order, folded)

    translations = np.zeros((len(order), 3))
    rotations = np.zeros((len(order), 4))
    scales = np.ones((len(order), 3))
    for j, node_index in enumerate(order):
        node = nodes[node_index]
        if "matrix" not in node and np.array_equal(pre[j], np.eye(4)):
            t, r, s = _node_trs(node)
            translations[j], rotations[j], scales[j] = t, r / np.linalg.norm(r), s
        else:
            t, r, s = decompose_matrices(pre[j] @ local[node_index])
            translations[j], rotations[j], scales[j] = t, r, s

    skeleton = Skeleton(
        names=tuple(_joint_names(nodes, order)),
        parents=parents,
        translations=translations,
        rotations=rotations,
        scales=scales,
    )
    _check_world_scales(skeleton, order)
    source = GltfSource(document=document, joint_nodes=np.array(order, dtype=np.int64), pre=pre)
    from .gltf_mesh import read_gltf_meshes

    return Character(
        skeleton=skeleton,
        name=name,
        source_format="gltf",
        source=source,
        mesh_loader=functools.cache(lambda: read_gltf_meshes(source, skeleton)),
        source_files=tuple(document.files),
    )


def _check_rest_invertible(
    nodes: list[dict[str, Any]], local: FloatArray, order: list[int], folded: dict[int, int]
) -> None:
    """Refuse a joint, or a node folded into joints, whose rest transform is singular (a
    zero scale, a flattened matrix): the matcher and every writer invert it."""
    relevant = [*order, *sorted(folded)]
    for k in np.flatnonzero(singular_linear_parts(local[relevant]))[:1]:
        index = relevant[k]
        node = nodes[index]
        if index in folded:
            role = f"a node above the joint nodes[{folded[index]}] (folded into it)"
        else:
            role = "a joint"
        field = "matrix" if "matrix" in node else f"scale {node.get('scale')}"
        raise InputError(
            f"{field} is singular; {role} must have an invertible rest transform",
            where=f"nodes[{index}]",
        )


def _check_world_scales(skeleton: Skeleton, order: list[int]) -> None:
    """Refuse a joint whose rest world transform scales by less or more than
    :data:`WORLD_SCALE_RANGE` (products of locals that each pass the checks but compound
    over a chain), or whose rest transform, local or world, moves it beyond
    ±:data:`MAX_DISTANCE` (1e9: what the USD and BVH readers read, so that an output reads
    back). Walks the joints parents first, so every product is of checked factors and
    cannot overflow."""
    lo, hi = WORLD_SCALE_RANGE
    local = skeleton.rest_local_matrices()
    world = np.empty_like(local)
    for j, p in enumerate(skeleton.parents):
        world[j] = local[j] if p < 0 else world[p] @ local[j]
        s = np.linalg.svd(world[j, :3, :3], compute_uv=False)
        far = float(np.max(np.abs(world[j, :3, 3])))
        near = float(np.max(np.abs(local[j, :3, 3])))
        if not (lo <= s[-1] and s[0] <= hi and max(far, near) <= MAX_DISTANCE):
            if near > MAX_DISTANCE:
                what = f"rest transform moves it {near:.3g} from its parent"
            elif far > MAX_DISTANCE:
                what = f"rest world transform moves it {far:.3g} away"
            else:
                what = f"rest world transform scales it by {s[-1]:.3g} to {s[0]:.3g}"
            raise InputError(
                f"joint {skeleton.names[j]!r}: its {what}; sketchanim reads scales from "
                f"{lo:g} to {hi:g} and distances up to {MAX_DISTANCE:g}",
                where=f"nodes[{order[j]}]",
            )


def node_parents(document: GltfDocument) -> dict[int, int]:
    """Node index -> its parent's index (the document is checked to be a forest)."""
    return {
        int(child): index
        for index, node in enumerate(document.objects("nodes"))
        for child in node.get("children", [])
    }


def depth_first(document: GltfDocument, parent_of: dict[int, int]) -> list[int]:
    """Every node once, parents before children: the scene's roots first, in order
    (iterative: a chain of any length is walked without recursion)."""
    nodes = document.objects("nodes")
    roots: list[int] = []
    scenes = document.objects("scenes")
    if scenes:
        scene = scenes[document.json.get("scene", 0)]
        for n in scene.get("nodes", []):
            if n not in parent_of and n not in roots:
                roots.append(n)
    listed = set(roots)
    roots.extend(i for i in range(len(nodes)) if i not in parent_of and i not in listed)
    out: list[int] = []
    stack = list(reversed(roots))
    while stack:
        node = stack.pop()
        out.append(node)
        stack.extend(reversed(nodes[node].get("children", [])))
    return out


def _node_trs(node: dict[str, Any]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A node's translation, xyzw rotation (as stored) and scale, glTF's defaults where
    absent (their types and ranges are checked by :mod:`.gltf_checks`)."""
    return (
        np.array(node.get("translation", (0.0, 0.0, 0.0)), dtype=np.float64),
        np.array(node.get("rotation", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64),
        np.array(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64),
    )


def node_local_matrices(document: GltfDocument) -> FloatArray:
    """Every node's local matrix ``(N, 4, 4)`` (column vectors)."""
    nodes = document.objects("nodes")
    out = np.empty((len(nodes), 4, 4))
    for index, node in enumerate(nodes):
        if "matrix" in node:
            out[index] = np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
        else:
            t, r, s = _node_trs(node)
            out[index] = trs_to_matrices(t, r / np.linalg.norm(r), s)
    return out


def node_world_matrices(document: GltfDocument) -> FloatArray:
    """Rest world matrices of every node of the asset, ``(N, 4, 4)``; an InputError names
    a node whose products of transforms leave ±:data:`MAX_MAGNITUDE` (a chain of large
    scales), before any overflow reaches a mesh."""
    local = node_local_matrices(document)
    parent_of = node_parents(document)
    world = np.empty_like(local)
    for node in depth_first(document, parent_of):
        up = parent_of.get(node)
        world[node] = local[node] if up is None else compose_bounded(world[up], local[node], node)
    return world


def compose_bounded(parent: FloatArray, child: FloatArray, node: int) -> FloatArray:
    """``parent @ child``, refused (an InputError naming ``nodes[node]``) when an entry
    leaves ±:data:`MAX_MAGNITUDE` — a chain of large scales — before an overflow or a
    numpy warning can happen downstream."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = parent @ child
    if not np.all(np.abs(out) <= MAX_MAGNITUDE):  # NaN fails too
        raise InputError(
            f"its transform composed with the nodes above it leaves ±{MAX_MAGNITUDE:g}",
            where=f"nodes[{node}]",
        )
    return out


def _joint_names(nodes: list[dict[str, Any]], order: list[int]) -> list[str]:
    """A joint is its node's name; an unnamed node is ``node_<index>``; a name that several
    joints share gets ``_node<index>`` appended on each of them (and, should that name be
    taken too, ``_2``, ``_3``, … after it), so the names are unique."""
    raw = []
    for n in order:
        name = nodes[n].get("name")
        raw.append(name if name else f"node_{n}")
    counts: dict[str, int] = {}
    for name in raw:
        counts[name] = counts.get(name, 0) + 1
    taken = {name for name in raw if counts[name] == 1}
    out = []
    for name, n in zip(raw, order, strict=True):
        if counts[name] > 1:
            base = candidate = f"{name}_node{n}"
            k = 2
            while candidate in taken:
                candidate, k = f"{base}_{k}", k + 1
            name = candidate
            taken.add(name)
        out.append(name)
    return out


def inverse_bind_matrices(document: GltfDocument, skin_index: int) -> FloatArray:
    """A skin's inverse bind matrices ``(joints, 4, 4)`` (column vectors); identity when the
    skin has none (their type, count and invertibility are checked by :mod:`.gltf_checks`)."""
    skin = document.objects("skins")[skin_index]
    n = len(skin["joints"])
    if skin.get("inverseBindMatrices") is None:
        return np.tile(np.eye(4), (n, 1, 1))
    flat = document.accessor(skin["inverseBindMatrices"])
    return flat[:n].astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)


# writing ------------------------------------------------------------------------------------


def write_clip_gltf(
    path: str | Path,
    character: Character,
    clip: Clip,
    *,
    animation_name: str = "sketchanim",
    keep_animations: bool = False,
    binary: bool | None = None,
) -> list[str]:
    """Write ``character`` with ``clip`` as its animation to a GLB (``binary``) or a
    self-contained ``.gltf`` file (``binary=None`` decides by the suffix); returns warnings
    (what the file could not hold)."""
    path = Path(path)
    if binary is None:
        binary = path.suffix.lower() == ".glb"
    try:
        data, warnings = encode_clip_gltf(
            character,
            clip,
            binary=binary,
            animation_name=animation_name,
            keep_animations=keep_animations,
        )
    except OutputError as err:
        raise err.located(file=str(path)) from None
    write_atomically(path, data)
    return warnings


def encode_clip_gltf(
    character: Character,
    clip: Clip,
    *,
    binary: bool,
    animation_name: str = "sketchanim",
    keep_animations: bool = False,
) -> tuple[bytes, list[str]]:
    """The bytes of a GLB (``binary``) or self-contained ``.gltf`` holding the animation,
    and warnings."""
    if clip.joint_names != character.skeleton.names:
        raise ValueError("the clip is not for this character's skeleton")
    times = float32_values(clip.times, "the clip's times")
    if len(times) > 1 and np.any(np.diff(times) <= 0):
        raise UnrepresentableValue("clip times are too close together to be told apart in float32")
    source = character.source
    warnings: list[str] = []
    if character.source_format == "gltf" and isinstance(source, GltfSource):
        document, blob = _repacked_copy(source, keep_animations=keep_animations)
        joint_nodes, pre = source.joint_nodes, source.pre
    else:
        from .gltf_mesh import skeleton_document

        document, blob, warnings = skeleton_document(character)
        joint_nodes = np.arange(character.skeleton.n_joints, dtype=np.int64)
        pre = np.tile(np.eye(4), (character.skeleton.n_joints, 1, 1))

    channels = _node_channels(character.skeleton, joint_nodes, pre, clip)
    animation = _append_animation(document, blob, times, channels, animation_name)
    document["animations"] = [animation, *document.get("animations", [])]
    _clear_matrices(document, [n for n, _, _ in channels])
    asset = document.setdefault("asset", {})
    asset["version"] = "2.0"
    asset["generator"] = generator()
    return pack_gltf(document, bytes(blob), binary=binary), warnings


def pack_gltf(document: dict[str, Any], blob: bytes, *, binary: bool) -> bytes:
    """A GLB (JSON chunk padded with spaces, BIN chunk with zeros) or a ``.gltf`` whose one
    buffer is a data URI. Raises RuntimeError (an internal error) for a non-finite number."""
    import base64

    document["buffers"] = [{"byteLength": len(blob)}] if blob else []
    if blob and not binary:
        document["buffers"][0]["uri"] = DATA_URI_HEADER + base64.b64encode(blob).decode()
    if not document["buffers"]:
        del document["buffers"]
    try:
        text = json.dumps(document, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    except ValueError:
        # The readers refuse non-finite input and the engine keeps its values finite, so
        # this is a bug: say so (exit status 1) rather than write a file no client reads.
        raise RuntimeError(
            "the glTF document holds a non-finite number; nothing was written"
        ) from None
    if not binary:
        return text.encode("utf-8")
    json_chunk = text.encode("utf-8")
    json_chunk += b" " * (-len(json_chunk) % 4)
    chunks = struct.pack("<I4s", len(json_chunk), GLB_JSON) + json_chunk
    if blob:
        bin_chunk = blob + b"\x00" * (-len(blob) % 4)
        chunks += struct.pack("<I4s", len(bin_chunk), GLB_BIN) + bin_chunk
    return struct.pack("<4sII", GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def _repacked_copy(
    source: GltfSource, *, keep_animations: bool
) -> tuple[dict[str, Any], bytearray]:
    """A new copy of :func:`_repacked`'s document and buffer, re-packed once per source:
    unpickling the JSON document is several times faster than packing it again (or than
    ``copy.deepcopy``), which a batch of many files on one character pays per file."""
    packed = source.repacked.get(keep_animations)
    if packed is None:
        document, blob = _repacked(source, keep_animations=keep_animations)
        packed = (pickle.dumps(document, protocol=pickle.HIGHEST_PROTOCOL), bytes(blob))
        source.repacked[keep_animations] = packed
    return pickle.loads(packed[0]), bytearray(packed[1])


def _repacked(source: GltfSource, *, keep_animations: bool) -> tuple[dict[str, Any], bytearray]:
    """A copy of the source document with one buffer holding only the buffer views it still
    uses (their bytes unchanged), external images embedded as buffer views, and the input's
    animations dropped unless kept."""
    parsed = source.document
    used_extensions = parsed.json.get("extensionsUsed", [])
    for name in UNPACKABLE_EXTENSIONS:
        if name in used_extensions:
            raise OutputError(f"the character uses {name}, which sketchanim cannot re-pack")
    document = copy.deepcopy(parsed.json)
    if not keep_animations:
        document.pop("animations", None)

    accessor_map = _prune(document, "accessors", _accessor_references(document))
    for holder, key in _accessor_references(document):
        holder[key] = accessor_map[holder[key]]

    view_refs = list(_view_references(document))
    view_map = _prune(document, "bufferViews", view_refs)
    blob = bytearray()
    for view in document.get("bufferViews", []):
        start = view.get("byteOffset", 0)
        data = parsed.buffers[view["buffer"]][start : start + view["byteLength"]]
        blob.extend(b"\x00" * (-len(blob) % 4))
        view["buffer"], view["byteOffset"] = 0, len(blob)
        blob.extend(data)
    for holder, key in view_refs:
        holder[key] = view_map[holder[key]]
    for index, image in enumerate(document.get("images", [])):
        if index in parsed.images:
            blob.extend(b"\x00" * (-len(blob) % 4))
            views = document.setdefault("bufferViews", [])
            views.append(
                {"buffer": 0, "byteOffset": len(blob), "byteLength": len(parsed.images[index])}
            )
            blob.extend(parsed.images[index])
            image["bufferView"] = len(views) - 1
            image["mimeType"] = image.get("mimeType") or _image_mime(
                parsed.images[index], image["uri"]
            )
            del image["uri"]
    if not document.get("bufferViews"):
        document.pop("bufferViews", None)
    return document, blob


def _prune(document: dict[str, Any], key: str, references: list[tuple[Any, Any]]) -> dict[int, int]:
    """Keep only the referenced entries of ``document[key]``, in order; old -> new index."""
    items = document.get(key, [])
    used = sorted({holder[ref] for holder, ref in references})
    mapping = {old: new for new, old in enumerate(used)}
    if key in document:
        document[key] = [items[i] for i in used]
    return mapping


def _accessor_references(document: dict[str, Any]) -> list[tuple[Any, Any]]:
    """Every (container, key) in the document that holds an accessor index."""
    refs: list[tuple[Any, Any]] = []
    for mesh in document.get("meshes", []):
        for primitive in mesh.get("primitives", []):
            attributes = primitive.get("attributes", {})
            refs.extend((attributes, name) for name in attributes)
            if "indices" in primitive:
                refs.append((primitive, "indices"))
            for target in primitive.get("targets", []):
                refs.extend((target, name) for name in target)
    for skin in document.get("skins", []):
        if "inverseBindMatrices" in skin:
            refs.append((skin, "inverseBindMatrices"))
    for animation in document.get("animations", []):
        for sampler in animation.get("samplers", []):
            refs.extend((sampler, key) for key in ("input", "output") if key in sampler)
    for node in document.get("nodes", []):
        instancing = node.get("extensions", {}).get("EXT_mesh_gpu_instancing", {})
        attributes = instancing.get("attributes", {})
        refs.extend((attributes, name) for name in attributes)
    return refs


def _view_references(document: dict[str, Any]) -> list[tuple[Any, Any]]:
    """Every (container, key) holding a buffer view index: accessors (and their sparse
    parts), images, and any extension object (Draco, …) with a ``bufferView``."""
    refs: list[tuple[Any, Any]] = []
    stack = [value for key, value in document.items() if key != "bufferViews"]
    while stack:  # iterative: no recursion however deep the document nests
        value = stack.pop()
        if isinstance(value, dict):
            for key, item in value.items():
                if key == "bufferView" and isinstance(item, int) and not isinstance(item, bool):
                    refs.append((value, key))
                else:
                    stack.append(item)
        elif isinstance(value, list):
            stack.extend(value)
    return refs


def _image_mime(data: bytes, uri: str) -> str:
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    import mimetypes

    return mimetypes.guess_type(uri)[0] or "image/png"


def _append_animation(
    document: dict[str, Any],
    blob: bytearray,
    times: NDArray[np.float32],
    channels: list[tuple[int, str, NDArray[np.float32]]],
    name: str,
) -> dict[str, Any]:
    """Add the clip's data as one buffer view (times first, then each channel's values) and
    its accessors; return the animation object."""
    blob.extend(b"\x00" * (-len(blob) % 4))
    view_start = len(blob)
    views = document.setdefault("bufferViews", [])
    accessors = document.setdefault("accessors", [])
    view_index = len(views)

    def append(values: NDArray[np.float32], kind: str, **extra: Any) -> int:
        offset = len(blob) - view_start
        blob.extend(np.ascontiguousarray(values, dtype="<f4").tobytes())
        accessors.append(
            {
                "bufferView": view_index,
                "byteOffset": offset,
                "componentType": FLOAT,
                "count": int(values.shape[0]),
                "type": kind,
                **extra,
            }
        )
        return len(accessors) - 1

    time_accessor = append(times, "SCALAR", min=[float(times.min())], max=[float(times.max())])
    samplers: list[dict[str, Any]] = []
    targets: list[dict[str, Any]] = []
    for node_index, gltf_path, values in channels:
        output = append(values, "VEC4" if values.shape[1] == 4 else "VEC3")
        samplers.append({"input": time_accessor, "output": output, "interpolation": "LINEAR"})
        targets.append(
            {"sampler": len(samplers) - 1, "target": {"node": int(node_index), "path": gltf_path}}
        )
    views.append({"buffer": 0, "byteOffset": view_start, "byteLength": len(blob) - view_start})
    return {"name": name, "channels": targets, "samplers": samplers}


def _node_channels(
    skeleton: Skeleton, joint_nodes: NDArray[np.int64], pre: FloatArray, clip: Clip
) -> list[tuple[int, str, NDArray[np.float32]]]:
    """(node, path, values) of every joint channel that leaves the rest pose, in joint order.

    Values are node-local: the non-joint transforms the reader folded into a joint are
    taken back out.
    """
    out: list[tuple[int, str, NDArray[np.float32]]] = []
    translations, rotations, scales = clip.translations, clip.rotations, clip.scales
    folded = ~np.all(pre == np.eye(4), axis=(1, 2))
    rest_t = np.array(skeleton.translations)
    rest_r = np.array(skeleton.rotations)
    rest_s = np.array(skeleton.scales)
    if np.any(folded):
        translations = np.array(translations)
        rotations = np.array(rotations)
        scales = np.array(scales)
        for j in np.flatnonzero(folded):
            inverse = np.linalg.inv(pre[j])
            m = inverse @ trs_to_matrices(
                clip.translations[:, j], clip.rotations[:, j], clip.scales[:, j]
            )
            t, r, s = decompose_matrices(m)
            translations[:, j], rotations[:, j], scales[:, j] = t, make_hemisphere_continuous(r), s
            rest = inverse @ trs_to_matrices(rest_t[j], rest_r[j], rest_s[j])
            rest_t[j], rest_r[j], rest_s[j] = decompose_matrices(rest)
    for j in range(skeleton.n_joints):
        node = int(joint_nodes[j])
        rot = rotations[:, j]
        # q and -q are one rotation: compare against the nearer sign of the rest quaternion.
        rest_q = rest_r[j] if float(rot[0] @ rest_r[j]) >= 0 else -rest_r[j]
        for gltf_path, values, rest in (
            ("translation", translations[:, j], rest_t[j]),
            ("rotation", rot, rest_q),
            ("scale", scales[:, j], rest_s[j]),
        ):
            check_float32(values, f"the {gltf_path} of nodes[{node}] ({skeleton.names[j]!r})")
            if np.max(np.abs(values - rest)) > CHANNEL_TOLERANCE:
                if gltf_path == "rotation":
                    values = values / np.linalg.norm(values, axis=1, keepdims=True)
                out.append((node, gltf_path, values.astype(np.float32)))
    if not out:
        # glTF animations need a channel: a clip that stays at rest says so on the root.
        root = int(np.flatnonzero(skeleton.parents < 0)[0])
        out.append(
            (int(joint_nodes[root]), "translation", translations[:, root].astype(np.float32))
        )
    return out


def check_float32(values: NDArray[Any], what: str) -> None:
    """Refuse ``values`` bound for a glTF accessor that a float32 cannot hold, so that no
    glTF file ever holds a NaN or an infinity. A NaN or an infinity is a bug (the readers
    refuse them, the engine keeps its values finite): RuntimeError, an internal error with
    exit status 1. A finite value beyond float32 (a rig of absurd proportions stretched
    further) is :class:`OutputError`, exit status 4: glTF cannot hold it."""
    array = np.asarray(values, dtype=np.float64)
    if np.all(np.abs(array) <= FLOAT32_MAX):  # NaN fails
        return
    if not np.all(np.isfinite(array)):
        raise RuntimeError(f"{what} holds a non-finite value; nothing was written")
    raise UnrepresentableValue(
        f"cannot write glTF: {what} reaches {np.max(np.abs(array)):.3g}, beyond the float32 "
        "numbers glTF stores; nothing was written"
    )


def float32_values(values: NDArray[Any], what: str) -> NDArray[np.float32]:
    """``values`` as float32, checked by :func:`check_float32` first."""
    check_float32(values, what)
    return np.asarray(values, dtype=np.float32)


def _clear_matrices(document: dict[str, Any], animated: list[int]) -> None:
    """An animated node must not keep a ``matrix``: decompose it into TRS."""
    for node_index in sorted(set(animated)):
        node = document["nodes"][node_index]
        if "matrix" not in node:
            continue
        m = np.array(node.pop("matrix"), dtype=np.float64).reshape(4, 4).T
        t, r, s = decompose_matrices(m)
        node["translation"] = [float(v) for v in t]
        node["rotation"] = [float(v) for v in r]
        node["scale"] = [float(v) for v in s]
