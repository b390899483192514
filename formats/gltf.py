"""glTF 2.0 characters in, animated glTF/GLB out (pygltflib).

Reading: the skins' joints become the skeleton, in parent-before-child order. glTF is +Y up
in metres already; the transforms of non-joint nodes above or between joints (a ``Z_UP``
matrix, an armature's scale) are folded into the joints below them, so the skeleton's rest
pose is the character's true world rest pose, and the writer undoes the fold exactly.

Writing (DESIGN.md "Writers"): the input asset is re-emitted unchanged — mesh, skin,
inverse bind matrices, materials — with one new animation. Channels target joint nodes only,
one per (node, path) whose value leaves the rest pose; LINEAR samplers share one float time
accessor with ``min``/``max``; quaternions are unit and hemisphere-continuous; an animated
node never keeps a ``matrix`` (it is decomposed into TRS).
"""

from __future__ import annotations

import base64
import copy
import json
import mimetypes
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
from numpy.typing import NDArray

from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError, OutputError
from sketchanim.engine.skeleton import Skeleton
from sketchanim.engine.transforms import (
    decompose_matrices,
    make_hemisphere_continuous,
    trs_to_matrices,
)

from .files import read_input, write_atomically

FloatArray = NDArray[np.float64]

GLTF_SUFFIXES = (".gltf", ".glb")
#: A channel is written when its value leaves the rest pose by more than this.
CHANNEL_TOLERANCE = 1e-7


@dataclass
class GltfSource:
    """What the glTF writer needs to re-emit a character read from glTF.

    Attributes
    ----------
    document : pygltflib.GLTF2
        The parsed asset (never mutated; the writer works on a copy).
    folder : Path
        Where relative URIs of the asset resolve.
    joint_nodes : (J,) int
        The node of each skeleton joint.
    pre : (J, 4, 4) float
        Transform of the non-joint nodes between each joint and its skeleton parent (for a
        root joint: the world transform of its parent node); identity for most joints.
    """

    document: pygltflib.GLTF2
    folder: Path
    joint_nodes: NDArray[np.int64]
    pre: FloatArray


# reading ------------------------------------------------------------------------------------


def read_character_gltf(path: str | Path) -> Character:
    """Read a skinned glTF/GLB file into a :class:`Character` (InputError naming the file)."""
    path = Path(path)
    return read_input(
        path, lambda data: decode_character_gltf(data, name=path.stem, folder=path.parent)
    )


def decode_character_gltf(
    data: bytes, *, name: str = "character", folder: Path | None = None
) -> Character:
    """A :class:`Character` from the bytes of a ``.gltf`` or ``.glb`` file."""
    document = _parse_document(data)
    if not document.skins:
        raise InputError(
            "has no skin; sketchanim needs a rigged character (a glTF skin with joints)"
        )
    nodes = document.nodes
    parent_of = _node_parents(document)
    joint_set: set[int] = set()
    for skin_index, skin in enumerate(document.skins):
        if not skin.joints:
            raise InputError(f"skin {skin_index} has no joints")
        for j in skin.joints:
            if not 0 <= j < len(nodes):
                raise InputError(f"skin {skin_index} names node {j}, which does not exist")
            joint_set.add(int(j))
    order = [n for n in _depth_first(document, parent_of) if n in joint_set]

    local = np.stack([_node_matrix(node) for node in nodes]) if nodes else np.zeros((0, 4, 4))
    index_of = {node: j for j, node in enumerate(order)}
    parents = np.full(len(order), -1, dtype=np.int64)
    pre = np.tile(np.eye(4), (len(order), 1, 1))
    for j, node in enumerate(order):
        chain = np.eye(4)
        up = parent_of.get(node)
        while up is not None and up not in joint_set:
            chain = local[up] @ chain
            up = parent_of.get(up)
        pre[j] = chain
        if up is not None:
            parents[j] = index_of[up]

    translations = np.zeros((len(order), 3))
    rotations = np.zeros((len(order), 4))
    scales = np.ones((len(order), 3))
    for j, node_index in enumerate(order):
        node = nodes[node_index]
        if node.matrix is None and np.allclose(pre[j], np.eye(4), atol=0, rtol=0):
            translations[j] = node.translation or (0.0, 0.0, 0.0)
            rotations[j] = node.rotation or (0.0, 0.0, 0.0, 1.0)
            scales[j] = node.scale or (1.0, 1.0, 1.0)
            norm = np.linalg.norm(rotations[j])
            if not norm > 0:
                raise InputError(f"node {node_index} has a zero rotation quaternion")
            rotations[j] /= norm
        else:
            t, r, s = decompose_matrices(pre[j] @ local[node_index])
            translations[j], rotations[j], scales[j] = t, r, s

    skeleton = Skeleton(
        names=tuple(_joint_names(document, order)),
        parents=parents,
        translations=translations,
        rotations=rotations,
        scales=scales,
    )
    source = GltfSource(
        document=document,
        folder=folder or Path("."),
        joint_nodes=np.array(order, dtype=np.int64),
        pre=pre,
    )
    return Character(skeleton=skeleton, name=name, source_format="gltf", source=source)


def _parse_document(data: bytes) -> pygltflib.GLTF2:
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise InputError("is not a valid GLB file: truncated header")
        (total,) = struct.unpack_from("<I", data, 8)
        if total > len(data):
            raise InputError(f"is a truncated GLB file ({len(data)} of {total} bytes)")
        try:
            document = pygltflib.GLTF2.load_from_bytes(data)
        except Exception as err:  # pygltflib raises whatever its parsers raise
            raise InputError(f"is not a valid GLB file: {err}") from None
        if document is None:
            raise InputError("is not a valid GLB file: it has no JSON chunk")
        return document
    try:
        text = data.decode("utf-8-sig")
        json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"is not a valid glTF file: {err}") from None
    try:
        return pygltflib.GLTF2.gltf_from_json(text)
    except Exception as err:  # dataclasses-json raises many kinds
        raise InputError(f"is not a valid glTF file: {err}") from None


def _node_parents(document: pygltflib.GLTF2) -> dict[int, int]:
    parent_of: dict[int, int] = {}
    for index, node in enumerate(document.nodes):
        for child in node.children or ():
            if not 0 <= child < len(document.nodes):
                raise InputError(f"node {index} has child {child}, which does not exist")
            if child in parent_of:
                raise InputError(f"node {child} has two parents; glTF nodes form trees")
            parent_of[child] = index
    return parent_of


def _depth_first(document: pygltflib.GLTF2, parent_of: dict[int, int]) -> list[int]:
    """Every node once, parents before children: the scene's roots first, in order."""
    roots: list[int] = []
    if document.scenes:
        scene = document.scenes[document.scene or 0]
        roots.extend(scene.nodes or ())
    roots.extend(i for i in range(len(document.nodes)) if i not in parent_of and i not in roots)
    seen: set[int] = set()
    out: list[int] = []
    stack = list(reversed(roots))
    while stack:
        node = stack.pop()
        if node in seen:
            raise InputError(f"node {node} is reached twice; glTF nodes form trees")
        seen.add(node)
        out.append(node)
        stack.extend(reversed(document.nodes[node].children or ()))
    return out


def _node_matrix(node: pygltflib.Node) -> FloatArray:
    if node.matrix is not None:
        m = np.array(node.matrix, dtype=np.float64)
        if m.shape != (16,) or not np.all(np.isfinite(m)):
            raise InputError(f"node {node.name!r} has a malformed matrix")
        return m.reshape(4, 4).T  # glTF stores column-major
    t = np.array(node.translation or (0.0, 0.0, 0.0), dtype=np.float64)
    r = np.array(node.rotation or (0.0, 0.0, 0.0, 1.0), dtype=np.float64)
    s = np.array(node.scale or (1.0, 1.0, 1.0), dtype=np.float64)
    if t.shape != (3,) or r.shape != (4,) or s.shape != (3,):
        raise InputError(f"node {node.name!r} has a malformed translation, rotation or scale")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r)) and np.all(np.isfinite(s))):
        raise InputError(f"node {node.name!r} has a non-finite transform")
    if not np.linalg.norm(r) > 0:
        raise InputError(f"node {node.name!r} has a zero rotation quaternion")
    return trs_to_matrices(t, r / np.linalg.norm(r), s)


def _joint_names(document: pygltflib.GLTF2, order: list[int]) -> list[str]:
    """A joint is its node's name; an unnamed node is ``node_<index>``; a name that several
    joints share gets ``_node<index>`` appended on each of them."""
    raw = [document.nodes[n].name or f"node_{n}" for n in order]
    counts: dict[str, int] = {}
    for name in raw:
        counts[name] = counts.get(name, 0) + 1
    return [
        name if counts[name] == 1 else f"{name}_node{n}" for name, n in zip(raw, order, strict=True)
    ]


# writing ------------------------------------------------------------------------------------


def write_clip_gltf(
    path: str | Path,
    character: Character,
    clip: Clip,
    *,
    animation_name: str = "sketchanim",
    keep_animations: bool = False,
    binary: bool | None = None,
) -> None:
    """Write ``character`` with ``clip`` as its animation to a GLB (``binary``) or a
    self-contained ``.gltf`` file; ``binary=None`` decides by the suffix."""
    path = Path(path)
    if binary is None:
        binary = path.suffix.lower() == ".glb"
    data = encode_clip_gltf(
        character,
        clip,
        binary=binary,
        animation_name=animation_name,
        keep_animations=keep_animations,
    )
    write_atomically(path, data)


def encode_clip_gltf(
    character: Character,
    clip: Clip,
    *,
    binary: bool,
    animation_name: str = "sketchanim",
    keep_animations: bool = False,
) -> bytes:
    """The bytes of a GLB (``binary``) or self-contained ``.gltf`` holding the animation."""
    source = character.source
    if character.source_format != "gltf" or not isinstance(source, GltfSource):
        source = skeleton_source(character.skeleton)
    if clip.joint_names != character.skeleton.names:
        raise ValueError("the clip is not for this character's skeleton")
    document = copy.deepcopy(source.document)
    _embed_external(document, source.folder)
    blob = bytearray(document.buffers_to_binary_blob()) if document.buffers else bytearray()

    channels = _node_channels(character.skeleton, source, clip)
    times = clip.times.astype(np.float32)
    if len(times) > 1 and np.any(np.diff(times) <= 0):
        raise OutputError("clip times are too close together to be told apart in float32")

    def append(array: NDArray[np.float32]) -> int:
        """Append raw float32 data to the blob; return its byte offset in the new view."""
        while len(blob) % 4:
            blob.append(0)
        offset = len(blob) - view_start
        blob.extend(np.ascontiguousarray(array, dtype="<f4").tobytes())
        return offset

    while len(blob) % 4:
        blob.append(0)
    view_start = len(blob)
    view_index = len(document.bufferViews)
    accessors = document.accessors
    first_accessor = len(accessors)

    time_offset = append(times)
    accessors.append(
        pygltflib.Accessor(
            bufferView=view_index,
            byteOffset=time_offset,
            componentType=pygltflib.FLOAT,
            count=int(len(times)),
            type=pygltflib.SCALAR,
            min=[float(times.min())],
            max=[float(times.max())],
        )
    )
    animation = pygltflib.Animation(name=animation_name, channels=[], samplers=[])
    for node_index, gltf_path, values in channels:
        offset = append(values)
        accessors.append(
            pygltflib.Accessor(
                bufferView=view_index,
                byteOffset=offset,
                componentType=pygltflib.FLOAT,
                count=int(values.shape[0]),
                type=pygltflib.VEC4 if values.shape[1] == 4 else pygltflib.VEC3,
            )
        )
        animation.samplers.append(
            pygltflib.AnimationSampler(
                input=first_accessor, output=len(accessors) - 1, interpolation=pygltflib.ANIM_LINEAR
            )
        )
        animation.channels.append(
            pygltflib.AnimationChannel(
                sampler=len(animation.samplers) - 1,
                target=pygltflib.AnimationChannelTarget(node=int(node_index), path=gltf_path),
            )
        )
    document.bufferViews.append(
        pygltflib.BufferView(buffer=0, byteOffset=view_start, byteLength=len(blob) - view_start)
    )
    document.buffers = [pygltflib.Buffer(byteLength=len(blob))]
    document.animations = [animation, *(document.animations if keep_animations else [])]
    _clear_matrices(document, [n for n, _, _ in channels])

    if binary:
        document.set_binary_blob(bytes(blob))
        return b"".join(document.save_to_bytes())
    document.buffers[0].uri = pygltflib.DATA_URI_HEADER + base64.b64encode(bytes(blob)).decode()
    document.destroy_binary_blob()
    return document.gltf_to_json().encode("utf-8")


def skeleton_source(skeleton: Skeleton) -> GltfSource:
    """A glTF asset holding just a skeleton's joints as a node tree at their rest TRS (for a
    character read from USD or BVH, whose meshes glTF output does not carry)."""
    children: dict[int, list[int]] = {j: [] for j in range(skeleton.n_joints)}
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            children[int(p)].append(j)
    nodes = [
        pygltflib.Node(
            name=skeleton.names[j],
            children=children[j],
            translation=[float(v) for v in skeleton.translations[j]],
            rotation=[float(v) for v in skeleton.rotations[j]],
            scale=[float(v) for v in skeleton.scales[j]],
        )
        for j in range(skeleton.n_joints)
    ]
    roots = [j for j, p in enumerate(skeleton.parents) if p < 0]
    document = pygltflib.GLTF2(
        asset=pygltflib.Asset(generator="sketchanim"),
        scene=0,
        scenes=[pygltflib.Scene(nodes=roots)],
        nodes=nodes,
    )
    return GltfSource(
        document=document,
        folder=Path("."),
        joint_nodes=np.arange(skeleton.n_joints, dtype=np.int64),
        pre=np.tile(np.eye(4), (skeleton.n_joints, 1, 1)),
    )


def _node_channels(
    skeleton: Skeleton, source: GltfSource, clip: Clip
) -> list[tuple[int, str, NDArray[np.float32]]]:
    """(node, path, values) of every joint channel that leaves the rest pose, in joint order.

    Values are node-local: the non-joint transforms the reader folded into a joint are
    taken back out.
    """
    out: list[tuple[int, str, NDArray[np.float32]]] = []
    translations, rotations, scales = clip.translations, clip.rotations, clip.scales
    folded = ~np.all(np.isclose(source.pre, np.eye(4), rtol=0, atol=0), axis=(1, 2))
    if np.any(folded):
        translations = np.array(translations)
        rotations = np.array(rotations)
        scales = np.array(scales)
        for j in np.flatnonzero(folded):
            m = np.linalg.inv(source.pre[j]) @ trs_to_matrices(
                clip.translations[:, j], clip.rotations[:, j], clip.scales[:, j]
            )
            t, r, s = decompose_matrices(m)
            translations[:, j], rotations[:, j], scales[:, j] = t, make_hemisphere_continuous(r), s
    rest_t, rest_r, rest_s = _rest_node_trs(skeleton, source, folded)
    for j in range(skeleton.n_joints):
        node = int(source.joint_nodes[j])
        rot = rotations[:, j]
        # q and -q are one rotation: compare against the nearer sign of the rest quaternion.
        rest_q = rest_r[j] if float(rot[0] @ rest_r[j]) >= 0 else -rest_r[j]
        for gltf_path, values, rest in (
            ("translation", translations[:, j], rest_t[j]),
            ("rotation", rot, rest_q),
            ("scale", scales[:, j], rest_s[j]),
        ):
            if np.max(np.abs(values - rest)) > CHANNEL_TOLERANCE:
                v32 = values.astype(np.float32)
                if gltf_path == "rotation":
                    v32 = (values / np.linalg.norm(values, axis=1, keepdims=True)).astype(
                        np.float32
                    )
                out.append((node, gltf_path, v32))
    if not out:
        # glTF animations need a channel: a clip that stays at rest says so on the root.
        root = int(np.flatnonzero(skeleton.parents < 0)[0])
        out.append(
            (int(source.joint_nodes[root]), "translation", translations[:, root].astype(np.float32))
        )
    return out


def _rest_node_trs(
    skeleton: Skeleton, source: GltfSource, folded: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    t = np.array(skeleton.translations)
    r = np.array(skeleton.rotations)
    s = np.array(skeleton.scales)
    for j in np.flatnonzero(folded):
        m = np.linalg.inv(source.pre[j]) @ trs_to_matrices(t[j], r[j], s[j])
        t[j], r[j], s[j] = decompose_matrices(m)
    return t, r, s


def _clear_matrices(document: pygltflib.GLTF2, animated: list[int]) -> None:
    """An animated node must not keep a ``matrix``: decompose it into TRS."""
    for node_index in sorted(set(animated)):
        node = document.nodes[node_index]
        if node.matrix is None:
            continue
        m = np.array(node.matrix, dtype=np.float64).reshape(4, 4).T
        t, r, s = decompose_matrices(m)
        node.matrix = None
        node.translation = [float(v) for v in t]
        node.rotation = [float(v) for v in r]
        node.scale = [float(v) for v in s]


def _embed_external(document: pygltflib.GLTF2, folder: Path) -> None:
    """Bring externally referenced buffers and images into the output, so the written file
    stands alone wherever it is saved."""
    for buffer in document.buffers:
        if not buffer.uri:
            continue
        if buffer.uri.startswith("data:"):
            # pygltflib decodes only application/octet-stream data URIs; glTF also allows
            # application/gltf-buffer.
            if buffer.uri.startswith(pygltflib.DATA_URI_HEADER):
                continue
            header, _, payload = buffer.uri.partition(",")
            if not header.endswith(";base64"):
                raise InputError("has a buffer data URI that is not base64")
            raw = base64.b64decode(payload)
        else:
            try:
                raw = (folder / buffer.uri).read_bytes()
            except OSError as err:
                raise InputError(f"cannot read its buffer {buffer.uri!r}: {err.strerror}") from None
        buffer.uri = pygltflib.DATA_URI_HEADER + base64.b64encode(raw).decode()
    for image in document.images:
        if image.uri and not image.uri.startswith("data:"):
            try:
                raw = (folder / image.uri).read_bytes()
            except OSError as err:
                raise InputError(f"cannot read its image {image.uri!r}: {err.strerror}") from None
            mime = image.mimeType or mimetypes.guess_type(image.uri)[0] or "image/png"
            image.uri = f"data:{mime};base64," + base64.b64encode(raw).decode()
            image.mimeType = None


# data access for other writers ------------------------------------------------------------

_COMPONENTS = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def buffer_bytes(source: GltfSource) -> list[bytes]:
    """The bytes of every buffer of the asset (GLB chunk, data URI or external file)."""
    document = source.document
    out = []
    for buffer in document.buffers:
        if buffer.uri is None:
            out.append(bytes(document.binary_blob() or b""))
        elif buffer.uri.startswith("data:"):
            out.append(base64.b64decode(buffer.uri.partition(",")[2]))
        else:
            try:
                out.append((source.folder / buffer.uri).read_bytes())
            except OSError as err:
                raise InputError(f"cannot read its buffer {buffer.uri!r}: {err.strerror}") from None
    return out


def accessor_array(source: GltfSource, index: int, buffers: list[bytes] | None = None) -> NDArray:
    """An accessor's elements as a ``(count, width)`` array (normalised integers scaled to
    [0, 1], sparse accessors not supported)."""
    document = source.document
    accessor = document.accessors[index]
    if accessor.sparse is not None:
        raise InputError(f"accessor {index} is sparse, which sketchanim does not read")
    width = _WIDTHS[accessor.type]
    dtype = np.dtype(_COMPONENTS[accessor.componentType])
    if accessor.bufferView is None:
        return np.zeros((accessor.count, width), dtype=dtype)
    view = document.bufferViews[accessor.bufferView]
    data = (buffers or buffer_bytes(source))[view.buffer]
    start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
    stride = view.byteStride or dtype.itemsize * width
    rows = np.ndarray(
        shape=(accessor.count, width),
        dtype=dtype,
        buffer=data,
        offset=start,
        strides=(stride, dtype.itemsize),
    ).copy()
    if accessor.normalized and dtype.kind in "iu":
        rows = rows.astype(np.float64) / np.iinfo(dtype).max
    return rows


def inverse_bind_matrices(character: Character) -> dict[int, FloatArray]:
    """Skeleton joint index -> its inverse bind matrix ``(4, 4)`` (column vectors) from the
    first skin that holds the joint; a skin without matrices binds at identity."""
    source = character.source
    assert isinstance(source, GltfSource)
    joint_of_node = {int(n): j for j, n in enumerate(source.joint_nodes)}
    buffers = buffer_bytes(source)
    out: dict[int, FloatArray] = {}
    for skin in source.document.skins:
        if skin.inverseBindMatrices is None:
            matrices = np.tile(np.eye(4), (len(skin.joints), 1, 1))
        else:
            flat = accessor_array(source, skin.inverseBindMatrices, buffers).astype(np.float64)
            matrices = flat.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major in the file
        for node, matrix in zip(skin.joints, matrices, strict=False):
            out.setdefault(joint_of_node[int(node)], matrix)
    return out


def node_world_matrices(source: GltfSource) -> FloatArray:
    """Rest world matrices of every node of the asset, ``(N, 4, 4)``."""
    document = source.document
    local = [_node_matrix(node) for node in document.nodes]
    parent_of = _node_parents(document)
    world: dict[int, FloatArray] = {}
    for node in _depth_first(document, parent_of):
        up = parent_of.get(node)
        world[node] = local[node] if up is None else world[up] @ local[node]
    return (
        np.stack([world[i] for i in range(len(document.nodes))]) if local else np.zeros((0, 4, 4))
    )
