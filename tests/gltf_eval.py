"""An independent reader of glTF animations for the tests: decodes accessors itself,
evaluates node world transforms at the animation's key times and skins the meshes by linear
blend skinning (the glTF spec's formula), straight from the file — it shares no code with
sketchanim's readers."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

COMPONENTS = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def glb_chunks(data: bytes) -> tuple[dict, bytes]:
    """The JSON document and the binary chunk (``b""`` if none) of a GLB's bytes."""
    document, blob = None, b""
    offset = 12
    while offset < len(data):
        length, kind = struct.unpack_from("<I4s", data, offset)
        chunk = data[offset + 8 : offset + 8 + length]
        if kind == b"JSON":
            document = json.loads(chunk)
        elif kind == b"BIN\x00":
            blob = chunk
        offset += 8 + length
    assert document is not None, "a GLB without a JSON chunk"
    return document, blob


class GltfFile:
    def __init__(self, path: Path):
        self.path = Path(path)
        data = self.path.read_bytes()
        if data[:4] == b"glTF":
            self.json, self.bin = glb_chunks(data)
        else:
            self.json = json.loads(data)
            self.bin = b""
        self.buffers = []
        for buf in self.json.get("buffers", []):
            uri = buf.get("uri")
            if uri is None:
                self.buffers.append(self.bin)
            else:
                assert uri.startswith("data:"), "the tests only write self-contained files"
                self.buffers.append(base64.b64decode(uri.split(",", 1)[1]))

    def accessor(self, index: int) -> np.ndarray:
        acc = self.json["accessors"][index]
        view = self.json["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(COMPONENTS[acc["componentType"]]).newbyteorder("<")
        width = WIDTH[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        raw = self.buffers[view["buffer"]]
        stride = view.get("byteStride")
        count = acc["count"]
        if stride:
            rows = [np.frombuffer(raw, dtype, width, start + i * stride) for i in range(count)]
            values = np.array(rows)
        else:
            values = np.frombuffer(raw, dtype, count * width, start).reshape(count, width)
        if acc.get("normalized"):
            return values.astype(float) / np.iinfo(values.dtype).max
        return values

    def node_local(self, node: dict) -> np.ndarray:
        if "matrix" in node:
            return np.array(node["matrix"], dtype=float).reshape(4, 4).T
        return trs(
            node.get("translation", [0, 0, 0]),
            node.get("rotation", [0, 0, 0, 1]),
            node.get("scale", [1, 1, 1]),
        )

    def world_at_keys(self, animation: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Key times ``(T,)`` of an animation (one shared input) and every node's world
        matrix at them, ``(T, N, 4, 4)``."""
        anim = self.json["animations"][animation]
        inputs = {s["input"] for s in anim["samplers"]}
        assert len(inputs) == 1, "one shared time accessor"
        times = self.accessor(inputs.pop())[:, 0].astype(float)
        nodes = self.json["nodes"]
        n = len(nodes)
        t = np.array([nodes[i].get("translation", [0, 0, 0]) for i in range(n)], dtype=float)
        r = np.array([nodes[i].get("rotation", [0, 0, 0, 1]) for i in range(n)], dtype=float)
        s = np.array([nodes[i].get("scale", [1, 1, 1]) for i in range(n)], dtype=float)
        T = len(times)
        tt, rr, ss = (np.repeat(a[None], T, axis=0) for a in (t, r, s))
        animated = set()
        for ch in anim["channels"]:
            node, path = ch["target"]["node"], ch["target"]["path"]
            animated.add(node)
            values = self.accessor(anim["samplers"][ch["sampler"]]["output"]).astype(float)
            {"translation": tt, "rotation": rr, "scale": ss}[path][:, node] = values
        parent = {c: i for i, nd in enumerate(nodes) for c in nd.get("children", [])}
        world = np.zeros((T, n, 4, 4))
        order = []
        seen = set()

        def visit(i):
            if i in seen:
                return
            if i in parent:
                visit(parent[i])
            seen.add(i)
            order.append(i)

        for i in range(n):
            visit(i)
        for i in order:
            if i in animated or "matrix" not in nodes[i]:
                local = trs(tt[:, i], rr[:, i], ss[:, i])
            else:
                local = np.repeat(self.node_local(nodes[i])[None], T, axis=0)
            world[:, i] = local if i not in parent else world[:, parent[i]] @ local
        return times, world

    def rest_worlds(self) -> np.ndarray:
        """Every node's world matrix as stored (no animation), ``(N, 4, 4)``."""
        nodes = self.json["nodes"]
        parent = {c: i for i, nd in enumerate(nodes) for c in nd.get("children", [])}
        cache: dict[int, np.ndarray] = {}

        def world(i: int) -> np.ndarray:
            if i not in cache:
                local = self.node_local(nodes[i])
                cache[i] = local if i not in parent else world(parent[i]) @ local
            return cache[i]

        return np.stack([world(i) for i in range(len(nodes))])

    def skinned_points(self, worlds: np.ndarray) -> np.ndarray:
        """Every mesh node's triangle-primitive points posed by node world matrices
        ``worlds (T, N, 4, 4)``, concatenated, ``(T, V, 3)``.

        A skinned node's primitives are skinned by linear blend skinning as the glTF spec
        defines it, ``p' = Σ_k w_k · W[joints[j_k]] · IBM[j_k] · p`` over every
        ``JOINTS_n``/``WEIGHTS_n`` set (the node's own transform is ignored; weights
        normalised); any other mesh node's points move with the node. Morph targets are left
        at zero weight.
        """
        nodes = self.json["nodes"]
        out = []
        for index, node in enumerate(nodes):
            if "mesh" not in node:
                continue
            skin = self.json["skins"][node["skin"]] if "skin" in node else None
            if skin is not None:
                joints = skin["joints"]
                if "inverseBindMatrices" in skin:
                    flat = self.accessor(skin["inverseBindMatrices"]).astype(float)
                    ibm = flat.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major storage
                else:
                    ibm = np.tile(np.eye(4), (len(joints), 1, 1))
                skinning = worlds[:, joints] @ ibm  # (T, joints, 4, 4)
            for primitive in self.json["meshes"][node["mesh"]]["primitives"]:
                if primitive.get("mode", 4) not in (4, 5, 6):
                    continue
                attributes = primitive["attributes"]
                p = self.accessor(attributes["POSITION"]).astype(float)
                if skin is None:
                    m = worlds[:, index]
                    out.append(np.einsum("tij,vj->tvi", m[:, :3, :3], p) + m[:, None, :3, 3])
                    continue
                sets = []
                while f"JOINTS_{len(sets)}" in attributes:
                    k = len(sets)
                    sets.append(
                        (
                            self.accessor(attributes[f"JOINTS_{k}"]).astype(int),
                            self.accessor(attributes[f"WEIGHTS_{k}"]).astype(float),
                        )
                    )
                j = np.concatenate([a for a, _ in sets], axis=1)
                w = np.concatenate([b for _, b in sets], axis=1)
                # Weights that do not sum to 1 (RobotExpressive's hands reach 1.75) are
                # normalised, as three.js's GLTFLoader does.
                w = w / w.sum(axis=1, keepdims=True)
                posed = np.zeros((len(worlds), len(p), 3))
                for c in range(j.shape[1]):
                    m = skinning[:, j[:, c]]  # (T, V, 4, 4)
                    moved = np.einsum("tvij,vj->tvi", m[..., :3, :3], p) + m[..., :3, 3]
                    posed += w[None, :, c, None] * moved
                out.append(posed)
        return np.concatenate(out, axis=1)


def trs(t, r, s) -> np.ndarray:
    t, r, s = (np.asarray(a, dtype=float) for a in (t, r, s))
    lead = t.shape[:-1]
    m = np.zeros((*lead, 4, 4))
    m[..., :3, :3] = (
        Rotation.from_quat(r.reshape(-1, 4)).as_matrix().reshape(*lead, 3, 3) * s[..., None, :]
    )
    m[..., :3, 3] = t
    m[..., 3, 3] = 1
    return m
