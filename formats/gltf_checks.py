"""Checks of a whole glTF document before any of it is trusted (DESIGN.md "Readers validate
before they trust"): what the readers and the writer touch has the JSON type the spec gives
it, every index names an element that exists, the nodes form trees, accessors lie inside
their buffer views, float data is finite, and a skin lists each joint once with invertible
inverse bind matrices.

Each failure is an :class:`InputError` whose ``where`` is the JSON path of the element at
fault (``accessors[3]``, ``nodes[12]``, ``skins[0]``, ``meshes[0].primitives[1].attributes``)
and whose message starts with the field (``joints[4] is 99, which names nothing (there are
28)``). The checks run once, when the file is read; the readers of :mod:`.gltf`,
:mod:`.gltf_mesh` and :mod:`.gltf_animation` and the writer rely on them. What only a
character needs (non-degenerate joint rest transforms) is checked by the character reader.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits, check_limit

from .gltf_document import (
    FLOAT,
    GltfDocument,
    accessor_layout,
    check_view,
    index_in,
    json_kind,
    objects_of,
    sparse_parts,
)

#: The top-level arrays of objects glTF 2.0 defines.
ARRAYS = (
    "accessors",
    "animations",
    "buffers",
    "bufferViews",
    "cameras",
    "images",
    "materials",
    "meshes",
    "nodes",
    "samplers",
    "scenes",
    "skins",
    "textures",
)
#: The largest magnitude of a node's translation, scale or matrix entry. glTF animates in
#: float32 (up to 3.4e38); this leaves room for the clip's stretch and for the products
#: of a joint chain in float64, and is beyond any real asset.
MAX_MAGNITUDE = 1e30
#: How far a matrix's last row may be from (0, 0, 0, 1) and still be affine.
AFFINE_TOLERANCE = 1e-6
#: A linear part whose smallest singular value is below this fraction of its largest is
#: singular (a zero scale, a flattened matrix).
SINGULAR_RATIO = 1e-9
#: Primitive modes glTF 2.0 defines (POINTS to TRIANGLE_FAN).
MODES = range(7)
#: The material texture references, (holder, key): holder None is the material itself.
TEXTURE_INFOS = (
    ("pbrMetallicRoughness", "baseColorTexture"),
    ("pbrMetallicRoughness", "metallicRoughnessTexture"),
    (None, "normalTexture"),
    (None, "occlusionTexture"),
    (None, "emissiveTexture"),
)


def check_document(document: GltfDocument, limits: Limits = DEFAULT_LIMITS) -> None:
    """Check everything of ``document`` the readers and the writer rely on (module
    docstring); raises :class:`InputError` at the first fault."""
    doc = document.json
    counts = {key: len(objects_of(doc, key)) for key in ARRAYS}
    check_limit(
        limits,
        "max_joints",
        counts["nodes"],
        what="the node array (every node can be a joint)",
        where="nodes",
    )
    for key in ("extensionsUsed", "extensionsRequired"):
        _strings(doc.get(key, []), key)
    _check_json_objects(doc, counts["bufferViews"])
    _check_unicode(doc)
    for i, view in enumerate(document.objects("bufferViews")):
        check_view(view, i, document.buffers)
    users = _accessor_users(doc, counts)
    _check_accessors(document, users, limits)
    _check_images_textures_materials(doc, counts)
    _check_nodes(doc, counts)
    _check_scenes(doc, counts)
    _check_skins(document, counts)


def _strings(value: Any, where: str) -> None:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise InputError("must be an array of strings", where=where)


def _check_json_objects(doc: dict[str, Any], n_views: int) -> None:
    """Everywhere in the document (extensions included, ``extras`` left alone):
    ``extensions`` is an object, ``name`` a string, and an integer ``bufferView`` — which
    the writer renumbers wherever it is — names a buffer view. Iterative: the parser bounds
    the depth, but no walk here recurses."""
    # (value, parent entry, key): the path of an element is built only for a message.
    stack: list[tuple[Any, Any, Any]] = [(doc, None, None)]
    while stack:
        entry = stack.pop()
        value = entry[0]
        if isinstance(value, list):
            stack.extend((v, entry, i) for i, v in enumerate(value) if isinstance(v, (dict, list)))
            continue
        if entry[1] is not None:
            extensions = value.get("extensions")
            if extensions is not None and not isinstance(extensions, dict):
                raise InputError("extensions must be an object", where=_path(entry))
            name = value.get("name")
            if name is not None and not isinstance(name, str):
                raise InputError(f"name is {json_kind(name)}, not a string", where=_path(entry))
            view = value.get("bufferView")
            if isinstance(view, int) and not isinstance(view, bool):
                index_in(view, n_views, "bufferView", where=_path(entry))
        stack.extend(
            (v, entry, key)
            for key, v in value.items()
            if key != "extras" and isinstance(v, (dict, list))
        )


def _check_unicode(doc: dict[str, Any]) -> None:
    """Every string of the document, keys and ``extras`` included, is Unicode a UTF-8
    file can hold: JSON's ``\\ud800`` escapes decode to lone surrogates, which no writer
    can encode. Iterative, like every walk here."""
    stack: list[tuple[Any, Any, Any]] = [(doc, None, None)]
    while stack:
        entry = stack.pop()
        value = entry[0]
        items = enumerate(value) if isinstance(value, list) else value.items()
        for key, item in items:
            for text in (key, item):
                if isinstance(text, str) and not _encodable(text):
                    where = _path((item, entry, key))
                    raise InputError(
                        "holds a lone UTF-16 surrogate (a \\ud800-\\udfff escape alone), "
                        "not Unicode text",
                        where=where,
                    )
            if isinstance(item, (dict, list)):
                stack.append((item, entry, key))


def _encodable(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _path(entry: tuple[Any, Any, Any]) -> str:
    """The JSON path (``meshes[0].primitives[1]``) of a walk entry of
    :func:`_check_json_objects`."""
    parts = []
    while entry[1] is not None:
        key = entry[2]
        parts.append(f"[{key}]" if isinstance(key, int) else f".{key}")
        entry = entry[1]
    return "".join(reversed(parts)).lstrip(".")


def _accessor_users(doc: dict[str, Any], counts: dict[str, int]) -> dict[int, str]:
    """Every accessor reference of the document checked to be in range (meshes, skins,
    animation samplers, instancing); accessor -> the first reference to it, for messages."""
    users: dict[int, str] = {}
    n = counts["accessors"]

    def use(holder: dict[str, Any], key: str, where: str, what: str | None = None) -> None:
        if key in holder:
            index = index_in(holder[key], n, what or key, where=where)
            users.setdefault(index, f"{where}.{key}")

    def attributes(value: Any, where: str) -> None:
        if not isinstance(value, dict):
            raise InputError("must be an object of accessor indices", where=where)
        for name in value:
            use(value, name, where)

    for m, mesh in enumerate(objects_of(doc, "meshes")):
        if not mesh.get("primitives"):
            raise InputError("primitives must be a non-empty array", where=f"meshes[{m}]")
        for p, primitive in enumerate(objects_of(mesh, "primitives", f"meshes[{m}]")):
            where = f"meshes[{m}].primitives[{p}]"
            attributes(primitive.get("attributes"), f"{where}.attributes")
            use(primitive, "indices", where)
            for t, target in enumerate(objects_of(primitive, "targets", where)):
                attributes(target, f"{where}.targets[{t}]")
            mode = primitive.get("mode", 4)
            if isinstance(mode, bool) or not isinstance(mode, int) or mode not in MODES:
                raise InputError(f"mode is {mode!r}, not a primitive mode (0 to 6)", where=where)
            if "material" in primitive:
                index_in(primitive["material"], counts["materials"], "material", where=where)
    for s, skin in enumerate(objects_of(doc, "skins")):
        use(skin, "inverseBindMatrices", f"skins[{s}]")
    for a, animation in enumerate(objects_of(doc, "animations")):
        where = f"animations[{a}]"
        samplers = objects_of(animation, "samplers", where)
        for k, channel in enumerate(objects_of(animation, "channels", where)):
            at = f"{where}.channels[{k}]"
            index_in(channel.get("sampler"), len(samplers), "its sampler", where=at)
            target = channel.get("target")
            if not isinstance(target, dict):
                raise InputError("has no target object", where=at)
            if not isinstance(target.get("path"), str):
                raise InputError("its target's path must be a string", where=at)
            if target.get("node") is not None:
                index_in(target["node"], counts["nodes"], "its target node", where=at)
        for k, sampler in enumerate(samplers):
            at = f"{where}.samplers[{k}]"
            for key in ("input", "output"):
                index_in(sampler.get(key), n, f"its {key}", where=at)
                users.setdefault(sampler[key], f"{at}.{key}")
    for i, node in enumerate(objects_of(doc, "nodes")):
        instancing = node.get("extensions", {}).get("EXT_mesh_gpu_instancing")
        if instancing is not None:
            where = f"nodes[{i}].extensions.EXT_mesh_gpu_instancing"
            if not isinstance(instancing, dict):
                raise InputError("must be an object", where=where)
            attributes(instancing.get("attributes", {}), f"{where}.attributes")
    return users


def _check_accessors(document: GltfDocument, users: dict[int, str], limits: Limits) -> None:
    """Every accessor's layout (see :func:`.gltf_document.accessor_layout`), its sparse
    substitution, and its float data finite; an accessor without a buffer view (zeros) is
    bounded by the file size limit, as the others are by their buffers."""
    for i, accessor in enumerate(document.objects("accessors")):
        where = f"accessors[{i}]"
        layout = accessor_layout(document, i)
        if layout.data is None:
            check_limit(
                limits,
                "max_file_bytes",
                layout.count * layout.element,
                what="its zero-filled data (it has no bufferView)",
                where=where,
            )
        sparse = accessor.get("sparse")
        parts = sparse_parts(document, layout, sparse, where) if sparse is not None else None
        if accessor.get("componentType") != FLOAT:
            continue
        for values in (layout.rows() if layout.data is not None else None, parts and parts[1]):
            if values is None or np.isfinite(values).all():
                continue
            element = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
            user = users.get(i, "")
            if user.endswith(".input") and user.startswith("animations"):
                raise InputError("input holds a non-finite time", where=user[: -len(".input")])
            if user.endswith(".output") and user.startswith("animations"):
                raise InputError("output holds a non-finite value", where=user[: -len(".output")])
            read_as = f" (it is {user})" if user else ""
            raise InputError(
                f"holds a non-finite number (NaN or infinity) in element {element}{read_as}",
                where=where,
            )


def _check_images_textures_materials(doc: dict[str, Any], counts: dict[str, int]) -> None:
    for i, image in enumerate(objects_of(doc, "images")):
        where = f"images[{i}]"
        if image.get("uri") is None and image.get("bufferView") is None:
            raise InputError("has neither a uri nor a bufferView", where=where)
        if "mimeType" in image and not isinstance(image["mimeType"], str):
            raise InputError("mimeType must be a string", where=where)
    for i, texture in enumerate(objects_of(doc, "textures")):
        where = f"textures[{i}]"
        for key, of in (("source", "images"), ("sampler", "samplers")):
            if texture.get(key) is not None:
                index_in(texture[key], counts[of], key, where=where)
    for i, material in enumerate(objects_of(doc, "materials")):
        where = f"materials[{i}]"
        pbr = material.get("pbrMetallicRoughness", {})
        if not isinstance(pbr, dict):
            raise InputError("pbrMetallicRoughness must be an object", where=where)
        for holder_key, key in TEXTURE_INFOS:
            holder = pbr if holder_key else material
            at = f"{where}.{holder_key}" if holder_key else where
            if key not in holder:
                continue
            info = holder[key]
            if not isinstance(info, dict):
                raise InputError(f"{key} must be an object", where=at)
            index_in(info.get("index"), counts["textures"], "index", where=f"{at}.{key}")
            coordinates = info.get("texCoord", 0)
            if isinstance(coordinates, bool) or not isinstance(coordinates, int) or coordinates < 0:
                raise InputError("texCoord must be a non-negative integer", where=f"{at}.{key}")


def _numbers(value: Any, n: int, name: str, where: str) -> list[float]:
    """``value`` as ``n`` numbers within ±:data:`MAX_MAGNITUDE` (JSON numbers are finite:
    the parser refuses the others)."""
    if (
        not isinstance(value, list)
        or len(value) != n
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise InputError(f"{name} must be an array of {n} numbers", where=where)
    floats = [float(v) for v in value]
    largest = max(abs(v) for v in floats)
    if largest > MAX_MAGNITUDE:
        raise InputError(
            f"{name} holds {largest:.3g}, beyond the ±{MAX_MAGNITUDE:.0e} sketchanim reads",
            where=where,
        )
    return floats


def _check_nodes(doc: dict[str, Any], counts: dict[str, int]) -> None:
    """Every node's references and transform, then the graph: each node the child of at
    most one node, no node its own ancestor."""
    nodes = objects_of(doc, "nodes")
    parent_of: dict[int, int] = {}
    for i, node in enumerate(nodes):
        where = f"nodes[{i}]"
        for key, of in (("mesh", "meshes"), ("skin", "skins"), ("camera", "cameras")):
            if node.get(key) is not None:
                index_in(node[key], counts[of], key, where=where)
        if "matrix" in node:
            m = np.array(_numbers(node["matrix"], 16, "matrix", where)).reshape(4, 4).T
            if np.max(np.abs(m[3] - (0.0, 0.0, 0.0, 1.0))) > AFFINE_TOLERANCE:
                raise InputError(
                    "matrix is not an affine transform (its last row is not 0 0 0 1)", where=where
                )
        for key, n in (("translation", 3), ("rotation", 4), ("scale", 3)):
            if key in node:
                values = _numbers(node[key], n, key, where)
                if key == "rotation" and not np.linalg.norm(values) > 0:
                    raise InputError("rotation is a zero quaternion", where=where)
        children = node.get("children", [])
        if not isinstance(children, list):
            raise InputError("children must be an array of node indices", where=where)
        for k, child in enumerate(children):
            child = index_in(child, len(nodes), f"children[{k}]", where=where)
            if child == i:
                raise InputError(f"children[{k}] is the node itself", where=where)
            if child in parent_of:
                other = parent_of[child]
                twice = "twice" if other == i else f"and of nodes[{other}]"
                raise InputError(
                    f"children[{k}] is nodes[{child}], which is a child {twice}; glTF nodes "
                    "form trees",
                    where=where,
                )
            parent_of[child] = i
    _check_acyclic(len(nodes), parent_of)


def _check_acyclic(n_nodes: int, parent_of: dict[int, int]) -> None:
    """With one parent per node, a node is in a cycle exactly when walking up from it never
    reaches a root; each node is visited once (iterative, linear time)."""
    state = np.zeros(n_nodes, dtype=np.int8)  # 0 unseen, 1 on the current walk, 2 settled
    for start in range(n_nodes):
        walk = []
        node: int | None = start
        while node is not None and state[node] == 0:
            state[node] = 1
            walk.append(node)
            node = parent_of.get(node)
        if node is not None and state[node] == 1:
            down = walk[walk.index(node) :][::-1]  # parent before child
            first = down.index(min(down))
            down = down[first:] + down[:first]
            shown = " → ".join(str(n) for n in down[:10])
            shown += f" → {down[0]}" if len(down) <= 10 else " → …"
            raise InputError(
                f"is its own ancestor (nodes {shown}, each the parent of the next); glTF "
                "nodes form trees",
                where=f"nodes[{down[0]}]",
            )
        state[walk] = 2


def _check_scenes(doc: dict[str, Any], counts: dict[str, int]) -> None:
    for i, scene in enumerate(objects_of(doc, "scenes")):
        nodes = scene.get("nodes", [])
        if not isinstance(nodes, list):
            raise InputError("nodes must be an array of node indices", where=f"scenes[{i}]")
        for k, node in enumerate(nodes):
            index_in(node, counts["nodes"], f"nodes[{k}]", where=f"scenes[{i}]")
    if "scene" in doc:
        index_in(doc["scene"], counts["scenes"], "scene", where="scene")


def _check_skins(document: GltfDocument, counts: dict[str, int]) -> None:
    """Each skin: joints, a non-empty array of distinct nodes; its inverse bind matrices
    float MAT4s, one per joint at least, each affine and invertible."""
    for s, skin in enumerate(document.objects("skins")):
        where = f"skins[{s}]"
        joints = skin.get("joints")
        if not isinstance(joints, list) or not joints:
            raise InputError("joints must be a non-empty array of node indices", where=where)
        first: dict[int, int] = {}
        for k, joint in enumerate(joints):
            joint = index_in(joint, counts["nodes"], f"joints[{k}]", where=where)
            if joint in first:
                raise InputError(
                    f"joints[{k}] is nodes[{joint}], already joints[{first[joint]}]; a skin "
                    "lists each joint once",
                    where=where,
                )
            first[joint] = k
        if skin.get("skeleton") is not None:
            index_in(skin["skeleton"], counts["nodes"], "skeleton", where=where)
        if skin.get("inverseBindMatrices") is not None:
            _check_inverse_binds(document, skin, len(joints), where)


def _check_inverse_binds(
    document: GltfDocument, skin: dict[str, Any], n_joints: int, where: str
) -> None:
    index = skin["inverseBindMatrices"]
    accessor = document.objects("accessors")[index]
    if accessor.get("componentType") != FLOAT or accessor.get("type") != "MAT4":
        raise InputError(
            f"inverseBindMatrices is accessors[{index}], not of float MAT4s", where=where
        )
    matrices = document.accessor(index).astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
    if len(matrices) < n_joints:
        raise InputError(
            f"inverseBindMatrices (accessors[{index}]) holds {len(matrices)} matrices for "
            f"{n_joints} joints",
            where=where,
        )
    rows = np.max(np.abs(matrices[:, 3] - (0.0, 0.0, 0.0, 1.0)), axis=1)
    singular = singular_linear_parts(matrices)
    for k in np.flatnonzero((rows > AFFINE_TOLERANCE) | singular)[:1]:
        if rows[k] > AFFINE_TOLERANCE:
            what = "is not affine (its last row is not 0 0 0 1)"
        else:
            what = "is singular (a zero scale or a flattened axis)"
        raise InputError(f"inverseBindMatrices[{k}] {what}", where=where)


def singular_linear_parts(matrices: np.ndarray) -> np.ndarray:
    """Which of ``matrices (..., 4, 4)`` have a singular linear part ``(...,)`` bool: its
    smallest singular value zero or below :data:`SINGULAR_RATIO` of its largest."""
    s = np.linalg.svd(matrices[..., :3, :3], compute_uv=False)
    return ~(s[..., -1] > SINGULAR_RATIO * s[..., 0])
