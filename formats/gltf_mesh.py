"""glTF meshes to and from the format-neutral form of :mod:`sketchanim.engine.mesh`.

Reading (for the USD writer and renders): every mesh node's triangle primitives (strips and
fans turned into triangles), with positions, normals, ``TEXCOORD_0`` and all ``JOINTS_n`` /
``WEIGHTS_n`` sets; a skinned node's inverse bind matrices are its skin's; a mesh under a
joint without a skin (RobotExpressive's rigid parts) is bound rigidly to that joint; any
other mesh is static, baked at its rest world transform. Materials keep their base colour
factor and texture, metallic and roughness factors, alpha mode and sidedness; what the
neutral form cannot hold (morph targets, vertex colours, normal/occlusion/emissive textures,
material extensions) is listed in :attr:`MeshSet.dropped`.

Writing (glTF for a character read from USD or BVH): the joints as a node tree at their rest
TRS, one skin per distinct set of inverse bind matrices (a skeleton without meshes gets one
from its rest pose, so clients build bones), and each mesh as a skinned primitive with at
most four influences per vertex (the strongest, renormalised; what three.js and most
engines read), its material and texture.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.character import Character
from sketchanim.engine.errors import InputError
from sketchanim.engine.mesh import Material, MeshSet, SkinnedMesh, Texture
from sketchanim.engine.skeleton import Skeleton

from .gltf import (
    GltfSource,
    depth_first,
    float32_values,
    inverse_bind_matrices,
    node_parents,
    node_world_matrices,
)
from .gltf_checks import MAX_MAGNITUDE, singular_linear_parts
from .gltf_document import (
    FLOAT,
    UNSIGNED_BYTE,
    UNSIGNED_INT,
    UNSIGNED_SHORT,
    GltfDocument,
    decode_data_uri,
)

FloatArray = NDArray[np.float64]

TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN = 4, 5, 6
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
#: Influences per vertex written to glTF (JOINTS_0/WEIGHTS_0 only).
MAX_INFLUENCES = 4
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")


# reading ------------------------------------------------------------------------------------


def read_gltf_meshes(source: GltfSource, skeleton: Skeleton) -> MeshSet:
    """The meshes of a character read from glTF (see the module docstring). The document
    is checked already (:mod:`.gltf_checks`); what depends on the data is checked here:
    vertex indices, joint indices, attribute counts, integer types."""
    document = source.document
    nodes = document.objects("nodes")
    meshes = document.objects("meshes")
    skins = document.objects("skins")
    worlds = node_world_matrices(document)
    parent_of = node_parents(document)
    joint_of_node = {int(n): j for j, n in enumerate(source.joint_nodes)}
    rest_world = skeleton.rest_world_matrices()
    materials, textures, dropped = _read_materials(document)
    names = _UniqueNames()
    out: list[SkinnedMesh] = []
    for node_index in depth_first(document, parent_of):
        node = nodes[node_index]
        if node.get("mesh") is None:
            continue
        mesh_index = node["mesh"]
        mesh = meshes[mesh_index]
        label = mesh.get("name") or node.get("name") or f"mesh{mesh_index}"
        world = worlds[node_index]
        # A node that flattens its mesh (a zero scale, often how a part is hidden) has no
        # inverse; its points are placed in the world and its normals, meaningless, dropped.
        flattened = bool(singular_linear_parts(world)) and node.get("skin") is None
        skin_remap = None
        inverse_binds = None
        rigid_joint = None
        if node.get("skin") is not None:
            skin_index = node["skin"]
            skin_remap = np.array(
                [joint_of_node[int(n)] for n in skins[skin_index]["joints"]], dtype=np.int64
            )
            inverse_binds = np.tile(np.eye(4), (skeleton.n_joints, 1, 1))
            ibm = inverse_bind_matrices(document, skin_index)
            for k in range(len(skin_remap) - 1, -1, -1):  # the first listing of a joint wins
                inverse_binds[skin_remap[k]] = ibm[k]
        else:
            up = parent_of.get(node_index)
            while up is not None and up not in joint_of_node:
                up = parent_of.get(up)
            if up is not None:
                rigid_joint = joint_of_node[up]
                inverse_binds = np.tile(np.eye(4), (skeleton.n_joints, 1, 1))
                inverse_binds[rigid_joint] = np.linalg.inv(rest_world[rigid_joint]) @ (
                    np.eye(4) if flattened else world
                )
        primitives = mesh["primitives"]
        for p_index, primitive in enumerate(primitives):
            where = f"mesh {label!r} primitive {p_index}"
            at = f"meshes[{mesh_index}].primitives[{p_index}]"
            attributes = primitive["attributes"]
            mode = primitive.get("mode", TRIANGLES)
            if (
                mode not in (TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN)
                or "POSITION" not in attributes
            ):
                dropped.append(f"{where}: points or lines (only triangles are carried)")
                continue
            points = _vectors(document, attributes, "POSITION", 3, at)
            n = len(points)
            if primitive.get("indices") is not None:
                flat = _unsigned(document, primitive["indices"], "indices", at)[:, 0]
            else:
                flat = np.arange(n, dtype=np.int64)
            if len(flat) and flat.max() >= n:
                raise InputError(
                    f"indices hold vertex {int(flat.max())}, past its {n} vertices", where=at
                )
            faces = _triangles(flat, mode)
            normals = _vectors(document, attributes, "NORMAL", 3, at, n)
            uvs = _vectors(document, attributes, "TEXCOORD_0", 2, at, n)
            if primitive.get("targets"):
                dropped.append(f"{where}: {len(primitive['targets'])} morph targets")
            if "COLOR_0" in attributes:
                dropped.append(f"{where}: vertex colours")
            joints = weights = None
            if skin_remap is not None:
                if "JOINTS_0" not in attributes or "WEIGHTS_0" not in attributes:
                    dropped.append(f"{where}: a skinned primitive without JOINTS_0/WEIGHTS_0")
                    continue
                joints, weights = _influences(document, attributes, skin_remap, n, at)
            else:
                if rigid_joint is not None:
                    joints = np.full((n, 1), rigid_joint, dtype=np.int64)
                    weights = np.ones((n, 1))
                if rigid_joint is None or flattened:
                    points = _placed(points, world, node_index)
                if normals is not None and flattened:
                    dropped.append(f"{where}: its normals (its node's transform flattens it)")
                    normals = None
                elif normals is not None and rigid_joint is None:
                    normals = normals @ np.linalg.inv(world[:3, :3])
                    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
            out.append(
                SkinnedMesh(
                    name=names.make(f"{label}_{p_index}" if len(primitives) > 1 else label),
                    points=points,
                    faces=faces,
                    normals=normals,
                    uvs=uvs,
                    joints=joints,
                    weights=weights,
                    inverse_binds=inverse_binds if joints is not None else None,
                    material=primitive.get("material"),
                )
            )
    return MeshSet(tuple(out), tuple(materials), tuple(textures), tuple(dropped))


def _placed(points: FloatArray, world: FloatArray, node: int) -> FloatArray:
    """``points (V, 3)`` moved by a node's world transform, refused beyond
    ±:data:`MAX_MAGNITUDE` (a large scale on large coordinates), where outputs overflow."""
    with np.errstate(over="ignore", invalid="ignore"):
        placed = points @ world[:3, :3].T + world[:3, 3]
    if not np.all(np.abs(placed) <= MAX_MAGNITUDE):
        raise InputError(
            f"places its mesh's points beyond ±{MAX_MAGNITUDE:g}", where=f"nodes[{node}]"
        )
    return placed


def _vectors(
    document: GltfDocument,
    attributes: dict[str, Any],
    name: str,
    width: int,
    where: str,
    n: int | None = None,
) -> FloatArray | None:
    """Attribute ``name`` as float vectors ``(n, width)`` (None when absent), checked to
    be VEC``width`` with ``n`` elements when ``n`` is given."""
    if name not in attributes:
        return None
    index = attributes[name]
    values = document.accessor(index)
    if values.shape[1] != width:
        raise InputError(
            f"{name} is accessors[{index}], not a VEC{width} accessor", where=f"{where}.attributes"
        )
    if n is not None and len(values) != n:
        raise InputError(
            f"{name} is accessors[{index}], of {len(values)} values for {n} vertices",
            where=f"{where}.attributes",
        )
    return values.astype(np.float64)


def _unsigned(document: GltfDocument, index: int, name: str, where: str) -> NDArray[np.int64]:
    """An accessor of unsigned integers (vertex or joint indices), as int64 ``(count, width)``."""
    values = document.accessor(index)
    if values.dtype.kind != "u":
        raise InputError(
            f"{name} is accessors[{index}], not of unsigned integers (normalized: false)",
            where=where,
        )
    return values.astype(np.int64)


def _triangles(indices: NDArray[np.int64], mode: int) -> NDArray[np.int64]:
    """Counter-clockwise triangles ``(F, 3)`` of a triangle list, strip or fan."""
    if mode == TRIANGLES:
        return indices[: len(indices) // 3 * 3].reshape(-1, 3)
    if len(indices) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    k = np.arange(len(indices) - 2)
    if mode == TRIANGLE_FAN:
        return np.stack([np.full_like(k, indices[0]), indices[k + 1], indices[k + 2]], axis=1)
    even = k % 2 == 0  # a strip alternates its winding
    a = np.where(even, indices[k], indices[k + 1])
    b = np.where(even, indices[k + 1], indices[k])
    return np.stack([a, b, indices[k + 2]], axis=1)


def _influences(
    document: GltfDocument,
    attributes: dict[str, Any],
    remap: NDArray[np.int64],
    n: int,
    where: str,
) -> tuple[NDArray[np.int64], FloatArray]:
    """Every JOINTS_n/WEIGHTS_n set as skeleton joint indices ``(V, 4·sets)`` and weights
    normalised per vertex (a vertex without weight is bound to the skin's first joint)."""
    joint_sets, weight_sets = [], []
    k = 0
    at = f"{where}.attributes"
    while f"JOINTS_{k}" in attributes and f"WEIGHTS_{k}" in attributes:
        j = _unsigned(document, attributes[f"JOINTS_{k}"], f"JOINTS_{k}", at)
        w = document.accessor(attributes[f"WEIGHTS_{k}"])
        if j.shape != (n, 4) or w.shape != (n, 4):
            raise InputError(f"JOINTS_{k}/WEIGHTS_{k} are not VEC4 per vertex", where=at)
        joint_sets.append(j)
        weight_sets.append(w.astype(np.float64))
        k += 1
    joints = np.concatenate(joint_sets, axis=1)
    weights = np.clip(np.concatenate(weight_sets, axis=1), 0.0, None)
    if np.any(joints >= len(remap)):
        raise InputError(
            f"a JOINTS index is {int(joints.max())}, past the skin's {len(remap)} joints",
            where=at,
        )
    total = weights.sum(axis=1, keepdims=True)
    empty = total[:, 0] <= 0
    weights = np.where(total > 0, weights / np.where(total > 0, total, 1.0), 0.0)
    weights[empty, 0] = 1.0
    return remap[joints], weights


def _read_materials(
    document: GltfDocument,
) -> tuple[list[Material], list[Texture], list[str]]:
    dropped: list[str] = []
    textures: list[Texture] = []
    texture_of_image: dict[int, int] = {}
    names = _UniqueNames()
    gltf_textures = document.objects("textures")
    images = document.objects("images")
    materials = []
    for i, m in enumerate(document.objects("materials")):
        name = m.get("name") if isinstance(m.get("name"), str) and m.get("name") else f"material{i}"
        where = f"material {name!r}"
        at = f"materials[{i}]"
        pbr = m.get("pbrMetallicRoughness", {})
        factor = _floats(pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0]), 4, "baseColorFactor", at)
        texture = None
        info = pbr.get("baseColorTexture")
        if info is not None:
            t = info["index"]
            image_index = gltf_textures[t].get("source")
            if info.get("texCoord", 0) != 0 or "KHR_texture_transform" in info.get(
                "extensions", {}
            ):
                dropped.append(f"{where}: its base colour texture's coordinates set or transform")
            if image_index is None:
                dropped.append(f"{where}: a base colour texture in an extension image format")
            else:
                if image_index not in texture_of_image:
                    data, mime = _image_bytes(document, image_index)
                    if mime in ("image/png", "image/jpeg"):
                        image = images[image_index]
                        stem = image.get("name") or f"image{image_index}"
                        textures.append(
                            Texture(names.make(_UNSAFE.sub("_", str(stem))), data, mime)
                        )
                        texture_of_image[image_index] = len(textures) - 1
                    else:
                        dropped.append(f"{where}: a base colour texture of type {mime}")
                texture = texture_of_image.get(image_index)
        for key in ("normalTexture", "occlusionTexture", "emissiveTexture"):
            if key in m:
                dropped.append(f"{where}: its {key}")
        if "metallicRoughnessTexture" in pbr:
            dropped.append(f"{where}: its metallicRoughnessTexture")
        emissive = _floats(m.get("emissiveFactor", [0.0, 0.0, 0.0]), 3, "emissiveFactor", at)
        if any(emissive):
            dropped.append(f"{where}: its emissive colour")
        for extension in m.get("extensions", {}):
            dropped.append(f"{where}: {extension}")
        alpha_mode = m.get("alphaMode", "OPAQUE")
        materials.append(
            Material(
                name=name,
                base_color=(factor[0], factor[1], factor[2], factor[3]),
                base_color_texture=texture,
                metallic=_floats([pbr.get("metallicFactor", 1.0)], 1, "metallicFactor", at)[0],
                roughness=_floats([pbr.get("roughnessFactor", 1.0)], 1, "roughnessFactor", at)[0],
                double_sided=bool(m.get("doubleSided", False)),
                alpha_mode=alpha_mode if alpha_mode in ("OPAQUE", "MASK", "BLEND") else "OPAQUE",
                alpha_cutoff=_floats([m.get("alphaCutoff", 0.5)], 1, "alphaCutoff", at)[0],
            )
        )
    return materials, textures, dropped


def _floats(value: Any, n: int, name: str, where: str) -> list[float]:
    """``n`` numbers of a material (JSON numbers are finite: the parser refuses others)."""
    if (
        not isinstance(value, list)
        or len(value) != n
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise InputError(f"{name} must be {'a number' if n == 1 else f'{n} numbers'}", where=where)
    return [float(v) for v in value]


def _image_bytes(document: GltfDocument, index: int) -> tuple[bytes, str]:
    """An image's bytes (external file, data URI or buffer view) and its MIME type."""
    image = document.objects("images")[index]
    if index in document.images:
        data = document.images[index]
    elif isinstance(image.get("uri"), str):
        data = decode_data_uri(image["uri"], f"images[{index}]")
    else:
        view = document.objects("bufferViews")[image["bufferView"]]
        start = view.get("byteOffset", 0)
        data = document.buffers[view["buffer"]][start : start + view["byteLength"]]
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return data, "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return data, "image/jpeg"
    return data, str(image.get("mimeType") or "an unknown image type")


class _UniqueNames:
    def __init__(self) -> None:
        self.used: set[str] = set()

    def make(self, name: str) -> str:
        candidate, k = name, 2
        while candidate in self.used:
            candidate, k = f"{name}_{k}", k + 1
        self.used.add(candidate)
        return candidate


# writing ------------------------------------------------------------------------------------


def skeleton_document(character: Character) -> tuple[dict[str, Any], bytearray, list[str]]:
    """A glTF document (without animations or buffers) of a character read from another
    format: its joint tree, skins and meshes, the binary data, and warnings."""
    skeleton = character.skeleton
    mesh_set = character.meshes()
    warnings = [
        f"the character's {d} cannot be written to glTF from {character.source_format.upper()}"
        for d in mesh_set.dropped
    ]
    writer = _BinaryWriter()
    children: dict[int, list[int]] = {j: [] for j in range(skeleton.n_joints)}
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            children[int(p)].append(j)
    nodes: list[dict[str, Any]] = []
    for j in range(skeleton.n_joints):
        node: dict[str, Any] = {
            "name": skeleton.names[j],
            "translation": [float(v) for v in skeleton.translations[j]],
            "rotation": [float(v) for v in skeleton.rotations[j]],
            "scale": [float(v) for v in skeleton.scales[j]],
        }
        if children[j]:
            node["children"] = children[j]
        nodes.append(node)
    roots = [j for j, p in enumerate(skeleton.parents) if p < 0]

    skins: list[dict[str, Any]] = []
    skin_of: dict[bytes, int] = {}

    def skin_for(inverse_binds: FloatArray) -> int:
        key = np.ascontiguousarray(inverse_binds, dtype="<f4").tobytes()
        if key not in skin_of:
            flat = np.transpose(inverse_binds, (0, 2, 1)).reshape(-1, 16)  # column-major
            accessor = writer.add(float32_values(flat, "inverse bind matrices"), FLOAT, "MAT4")
            skin: dict[str, Any] = {
                "joints": list(range(skeleton.n_joints)),
                "inverseBindMatrices": accessor,
            }
            if len(roots) == 1:
                skin["skeleton"] = roots[0]
            skins.append(skin)
            skin_of[key] = len(skins) - 1
        return skin_of[key]

    meshes: list[dict[str, Any]] = []
    mesh_nodes: list[int] = []
    over_four = 0
    for mesh in mesh_set.meshes:
        primitive, n_over = _primitive(writer, mesh, skeleton.n_joints)
        over_four += n_over
        meshes.append({"name": mesh.name, "primitives": [primitive]})
        node = {"name": mesh.name, "mesh": len(meshes) - 1}
        if mesh.inverse_binds is not None:
            node["skin"] = skin_for(mesh.inverse_binds)
        nodes.append(node)
        mesh_nodes.append(len(nodes) - 1)
    if not skins:
        skin_for(np.linalg.inv(skeleton.rest_world_matrices()))
    if over_four:
        warnings.append(
            f"{over_four} vertices have more than {MAX_INFLUENCES} joint influences; glTF keeps "
            f"the {MAX_INFLUENCES} strongest of each, renormalised"
        )

    document: dict[str, Any] = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"name": character.name, "nodes": roots + mesh_nodes}],
        "nodes": nodes,
        "skins": skins,
    }
    if meshes:
        document["meshes"] = meshes
    _write_materials(document, writer, mesh_set)
    document["accessors"] = writer.accessors
    document["bufferViews"] = writer.views
    return document, writer.blob, warnings


def _primitive(
    writer: _BinaryWriter, mesh: SkinnedMesh, n_joints: int
) -> tuple[dict[str, Any], int]:
    points = float32_values(mesh.points, f"the points of mesh {mesh.name!r}")
    attributes = {
        "POSITION": writer.add(
            points,
            FLOAT,
            "VEC3",
            target=ARRAY_BUFFER,
            min=[float(v) for v in points.min(axis=0)],
            max=[float(v) for v in points.max(axis=0)],
        )
    }
    if mesh.normals is not None:
        length = np.linalg.norm(mesh.normals, axis=1, keepdims=True)
        normals = np.where(length > 0, mesh.normals / np.where(length > 0, length, 1.0), 0.0)
        normals[length[:, 0] <= 0] = (0.0, 1.0, 0.0)  # glTF normals must be unit
        attributes["NORMAL"] = writer.add(
            float32_values(normals, f"the normals of mesh {mesh.name!r}"),
            FLOAT,
            "VEC3",
            target=ARRAY_BUFFER,
        )
    if mesh.uvs is not None:
        attributes["TEXCOORD_0"] = writer.add(
            float32_values(mesh.uvs, f"the uvs of mesh {mesh.name!r}"),
            FLOAT,
            "VEC2",
            target=ARRAY_BUFFER,
        )
    over = 0
    if mesh.joints is not None and mesh.weights is not None:
        joints, weights, over = strongest_influences(mesh.joints, mesh.weights, n_joints)
        kind = UNSIGNED_BYTE if n_joints <= 256 else UNSIGNED_SHORT
        attributes["JOINTS_0"] = writer.add(
            joints.astype(np.uint8 if kind == UNSIGNED_BYTE else np.uint16),
            kind,
            "VEC4",
            target=ARRAY_BUFFER,
        )
        attributes["WEIGHTS_0"] = writer.add(
            float32_values(weights, f"the weights of mesh {mesh.name!r}"),
            FLOAT,
            "VEC4",
            target=ARRAY_BUFFER,
        )
    primitive: dict[str, Any] = {"attributes": attributes, "mode": TRIANGLES}
    faces = mesh.faces.reshape(-1)
    if len(faces):
        wide = mesh.n_points > 65535
        primitive["indices"] = writer.add(
            faces.astype(np.uint32 if wide else np.uint16),
            UNSIGNED_INT if wide else UNSIGNED_SHORT,
            "SCALAR",
            target=ELEMENT_ARRAY_BUFFER,
        )
    if mesh.material is not None:
        primitive["material"] = mesh.material
    return primitive, over


def strongest_influences(
    joints: NDArray[np.int64], weights: FloatArray, n_joints: int
) -> tuple[NDArray[np.int64], FloatArray, int]:
    """At most four influences per vertex: a joint listed twice is merged, the four
    strongest kept and renormalised, unused slots index joint 0 with weight 0 (as the
    Khronos validator expects). Returns ``(V, 4)`` joints, weights and the number of
    vertices that had more than four."""
    n = len(joints)
    out_j = np.zeros((n, MAX_INFLUENCES), dtype=np.int64)
    out_w = np.zeros((n, MAX_INFLUENCES))
    over = 0
    rows = max(1, 4_000_000 // max(n_joints, 1))  # a dense (rows, J) block at a time
    for start in range(0, n, rows):
        stop = min(n, start + rows)
        dense = np.zeros((stop - start, n_joints))
        r = np.repeat(np.arange(stop - start), joints.shape[1])
        np.add.at(dense, (r, joints[start:stop].reshape(-1)), weights[start:stop].reshape(-1))
        over += int(np.count_nonzero((dense > 0).sum(axis=1) > MAX_INFLUENCES))
        k = min(MAX_INFLUENCES, n_joints)
        top = np.argsort(-dense, axis=1, kind="stable")[:, :k]
        w = np.take_along_axis(dense, top, axis=1)
        total = w.sum(axis=1, keepdims=True)
        w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 0.0)
        out_j[start:stop, :k] = np.where(w > 0, top, 0)
        out_w[start:stop, :k] = w
    return out_j, out_w, over


def _write_materials(document: dict[str, Any], writer: _BinaryWriter, mesh_set: MeshSet) -> None:
    if mesh_set.textures:
        images = []
        for texture in mesh_set.textures:
            view = writer.view(texture.data)
            images.append({"name": texture.name, "bufferView": view, "mimeType": texture.mime_type})
        document["images"] = images
        document["samplers"] = [{}]
        document["textures"] = [{"sampler": 0, "source": i} for i in range(len(images))]
    materials = []
    for material in mesh_set.materials:
        pbr: dict[str, Any] = {
            "baseColorFactor": [float(v) for v in material.base_color],
            "metallicFactor": float(material.metallic),
            "roughnessFactor": float(material.roughness),
        }
        if material.base_color_texture is not None:
            pbr["baseColorTexture"] = {"index": material.base_color_texture}
        entry: dict[str, Any] = {"name": material.name, "pbrMetallicRoughness": pbr}
        if material.double_sided:
            entry["doubleSided"] = True
        if material.alpha_mode != "OPAQUE":
            entry["alphaMode"] = material.alpha_mode
            if material.alpha_mode == "MASK":
                entry["alphaCutoff"] = float(material.alpha_cutoff)
        materials.append(entry)
    if materials:
        document["materials"] = materials


class _BinaryWriter:
    """Accumulates buffer views (4-byte aligned) and accessors of one binary blob."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        self.blob.extend(b"\x00" * (-len(self.blob) % 4))
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.blob.extend(data)
        self.views.append(view)
        return len(self.views) - 1

    def add(
        self,
        values: NDArray[Any],
        component: int,
        kind: str,
        *,
        target: int | None = None,
        **extra: Any,
    ) -> int:
        data = np.ascontiguousarray(values).astype(values.dtype.newbyteorder("<")).tobytes()
        view = self.view(data, target)  # every attribute written is a multiple of 4 bytes
        self.accessors.append(
            {
                "bufferView": view,
                "componentType": component,
                "count": int(values.shape[0]),
                "type": kind,
                **extra,
            }
        )
        return len(self.accessors) - 1
