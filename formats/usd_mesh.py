"""A glTF character's meshes written into a USD stage beside its skeleton.

- A skinned mesh (a node with a ``skin``): each triangle primitive becomes a ``Mesh`` with
  ``points``, ``faceVertexCounts``/``faceVertexIndices``, ``normals``, ``primvars:st``
  (glTF's v flipped: USD's st origin is bottom-left), ``primvars:skel:jointIndices`` and
  ``jointWeights`` (vertex interpolation, ``elementSize`` 4, indices in the skeleton's
  joint order) and an identity ``primvars:skel:geomBindTransform`` (glTF vertices are in
  the space its inverse bind matrices expect).
- A mesh under a joint without a skin (a rigid part, as in RobotExpressive) is bound
  rigidly: constant ``jointIndices`` naming that joint, weight 1, its rest world transform
  as ``geomBindTransform``.
- Any other mesh is a static ``Mesh`` with its rest world transform.

Each mesh gets the primitive material's ``baseColorFactor`` as ``primvars:displayColor``.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from sketchanim.engine.character import Character

from .gltf import GltfSource, accessor_array, buffer_bytes, node_world_matrices

TRIANGLES = 4
_INVALID = re.compile(r"[^A-Za-z0-9_]")


def write_gltf_meshes(stage: Any, root: Any, skeleton_prim: Any, character: Character) -> list[str]:
    """Define the character's meshes under ``root``; returns warnings (skipped parts)."""
    from pxr import Gf, Sdf, UsdGeom, UsdSkel, Vt

    source = character.source
    assert isinstance(source, GltfSource)
    document = source.document
    buffers = buffer_bytes(source)
    worlds = node_world_matrices(source)
    joint_of_node = {int(n): j for j, n in enumerate(source.joint_nodes)}
    parent_of = {c: i for i, node in enumerate(document.nodes) for c in (node.children or ())}
    warnings: list[str] = []
    used: set[str] = set()

    def unique(name: str) -> str:
        base = _INVALID.sub("_", name) or "Mesh"
        if base[0].isdigit():
            base = "_" + base
        candidate, k = base, 2
        while candidate in used:
            candidate, k = f"{base}_{k}", k + 1
        used.add(candidate)
        return candidate

    for node_index, node in enumerate(document.nodes):
        if node.mesh is None:
            continue
        mesh = document.meshes[node.mesh]
        rigid_joint = None
        if node.skin is None:
            up = parent_of.get(node_index)
            while up is not None and up not in joint_of_node:
                up = parent_of.get(up)
            rigid_joint = joint_of_node.get(up) if up is not None else None
        for p_index, primitive in enumerate(mesh.primitives):
            label = f"mesh {node.mesh} primitive {p_index}"
            if (primitive.mode if primitive.mode is not None else TRIANGLES) != TRIANGLES:
                warnings.append(f"{label}: only triangle meshes are written to USD; skipped")
                continue
            attrs = primitive.attributes
            if attrs.POSITION is None:
                continue
            points = accessor_array(source, attrs.POSITION, buffers).astype(np.float64)
            if primitive.indices is not None:
                faces = (
                    accessor_array(source, primitive.indices, buffers).reshape(-1).astype(np.int64)
                )
            else:
                faces = np.arange(len(points), dtype=np.int64)
            faces = faces[: len(faces) // 3 * 3]
            name = unique(
                f"{mesh.name or node.name or 'Mesh'}_{p_index}"
                if len(mesh.primitives) > 1
                else (mesh.name or node.name or f"Mesh{node.mesh}")
            )
            usd_mesh = UsdGeom.Mesh.Define(stage, root.GetPath().AppendChild(name))
            usd_mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
            usd_mesh.CreateFaceVertexCountsAttr(
                Vt.IntArray.FromNumpy(np.full(len(faces) // 3, 3, dtype=np.int32))
            )
            usd_mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.astype(np.int32)))
            usd_mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
            usd_mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            lo, hi = points.min(axis=0), points.max(axis=0)
            usd_mesh.CreateExtentAttr(
                Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])
            )
            if attrs.NORMAL is not None:
                normals = accessor_array(source, attrs.NORMAL, buffers).astype(np.float32)
                usd_mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normals))
                usd_mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
            if attrs.TEXCOORD_0 is not None:
                uv = accessor_array(source, attrs.TEXCOORD_0, buffers).astype(np.float64)
                st = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1).astype(np.float32)
                primvar = UsdGeom.PrimvarsAPI(usd_mesh).CreatePrimvar(
                    "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex
                )
                primvar.Set(Vt.Vec2fArray.FromNumpy(st))
            color = _base_color(document, primitive.material)
            usd_mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*color)]))

            binding = None
            if node.skin is not None and attrs.JOINTS_0 is not None and attrs.WEIGHTS_0 is not None:
                skin = document.skins[node.skin]
                remap = np.array([joint_of_node[int(n)] for n in skin.joints], dtype=np.int64)
                joints = accessor_array(source, attrs.JOINTS_0, buffers).astype(np.int64)
                weights = accessor_array(source, attrs.WEIGHTS_0, buffers).astype(np.float64)
                total = weights.sum(axis=1, keepdims=True)
                weights = np.where(total > 0, weights / np.where(total > 0, total, 1.0), 0.0)
                indices = remap[np.clip(joints, 0, len(remap) - 1)]
                binding = UsdSkel.BindingAPI.Apply(usd_mesh.GetPrim())
                binding.CreateJointIndicesPrimvar(False, 4).Set(
                    Vt.IntArray.FromNumpy(indices.reshape(-1).astype(np.int32))
                )
                binding.CreateJointWeightsPrimvar(False, 4).Set(
                    Vt.FloatArray.FromNumpy(weights.reshape(-1).astype(np.float32))
                )
                binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
            elif rigid_joint is not None:
                binding = UsdSkel.BindingAPI.Apply(usd_mesh.GetPrim())
                binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([int(rigid_joint)]))
                binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
                binding.CreateGeomBindTransformAttr(Gf.Matrix4d(worlds[node_index].T.tolist()))
            else:
                UsdGeom.Xformable(usd_mesh).AddTransformOp().Set(
                    Gf.Matrix4d(worlds[node_index].T.tolist())
                )
            if binding is not None:
                binding.CreateSkeletonRel().SetTargets([skeleton_prim.GetPath()])
    return warnings


def _base_color(document: Any, material: int | None) -> tuple[float, float, float]:
    if material is None or material >= len(document.materials):
        return (0.8, 0.8, 0.8)
    pbr = document.materials[material].pbrMetallicRoughness
    factor = (pbr.baseColorFactor if pbr is not None else None) or [0.8, 0.8, 0.8, 1.0]
    return (float(factor[0]), float(factor[1]), float(factor[2]))
