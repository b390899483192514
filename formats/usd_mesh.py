"""A character's meshes (the format-neutral :class:`MeshSet`) written into a USD stage beside
its skeleton.

Each mesh becomes a ``Mesh`` with ``points``, ``faceVertexCounts``/``faceVertexIndices``,
``normals``, ``primvars:st`` (glTF's v flipped: USD's st origin is bottom-left),
``primvars:skel:jointIndices`` and ``jointWeights`` (vertex interpolation, ``elementSize``
the influences per vertex, indices in the skeleton's joint order) and a
``primvars:skel:geomBindTransform``; a static mesh is a plain ``Mesh`` (its points are in the
world already).

Binding: the Skeleton's ``bindTransforms`` are the world bind matrices the skinned meshes
imply (``B_j = (B⁻¹_j)⁻¹`` of the first mesh with several joints that uses joint ``j``; the
rest pose for joints no such mesh uses), and each mesh's ``geomBindTransform`` is
``G = B_j · B⁻¹_j(mesh)``, the same for every joint the mesh uses — so UsdSkel's skinning
``Σ w · W_j · B_j⁻¹ · G · p`` equals the mesh's own ``Σ w · W_j · B⁻¹_j(mesh) · p``. A mesh
rigidly under a joint (RobotExpressive's parts) thus gets ``G = B_j · W_j⁻¹ · N``, not its
world matrix ``N``.

Each mesh gets its material's base colour as ``primvars:displayColor``.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.mesh import MeshSet, SkinnedMesh

FloatArray = NDArray[np.float64]
_INVALID = re.compile(r"[^A-Za-z0-9_]")
#: Geom bind transforms of one mesh's joints agree within this (relative to the mesh's size).
BIND_TOLERANCE = 1e-6


def bind_transforms(mesh_set: MeshSet, rest_world: FloatArray) -> FloatArray:
    """World bind matrices ``(J, 4, 4)`` of the skeleton (see the module docstring)."""
    bind = np.array(rest_world, dtype=np.float64)
    claimed = np.zeros(len(bind), dtype=bool)
    for mesh in mesh_set.meshes:
        if mesh.joints is None or mesh.inverse_binds is None or mesh.weights is None:
            continue
        used = np.unique(mesh.joints[mesh.weights > 0])
        if len(used) < 2:
            continue
        fresh = used[~claimed[used]]
        bind[fresh] = np.linalg.inv(mesh.inverse_binds[fresh])
        claimed[fresh] = True
    return bind


def geom_bind_transform(mesh: SkinnedMesh, bind: FloatArray) -> tuple[FloatArray, float]:
    """The mesh's ``geomBindTransform`` under the skeleton's ``bind`` matrices and how far
    (in the mesh's units) the joints it uses disagree on it (0 when the binding is exact)."""
    assert mesh.joints is not None and mesh.weights is not None and mesh.inverse_binds is not None
    used = np.unique(mesh.joints[mesh.weights > 0])
    if len(used) == 0:
        used = np.array([int(mesh.joints[0, 0])]) if mesh.joints.size else np.array([0])
    each = bind[used] @ mesh.inverse_binds[used]
    size = float(np.ptp(mesh.points, axis=0).max()) if mesh.n_points else 1.0
    spread = float(np.abs(each - each[:1]).max()) * max(size, 1e-12)
    return each[0], spread


def write_meshes(
    stage: Any, root: Any, skeleton_prim: Any, mesh_set: MeshSet, bind: FloatArray
) -> list[str]:
    """Define ``mesh_set``'s meshes under ``root``; returns warnings."""
    from pxr import Gf, Sdf, UsdGeom, UsdSkel, Vt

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

    for mesh in mesh_set.meshes:
        points = mesh.points
        usd_mesh = UsdGeom.Mesh.Define(stage, root.GetPath().AppendChild(unique(mesh.name)))
        usd_mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
        usd_mesh.CreateFaceVertexCountsAttr(
            Vt.IntArray.FromNumpy(np.full(len(mesh.faces), 3, dtype=np.int32))
        )
        usd_mesh.CreateFaceVertexIndicesAttr(
            Vt.IntArray.FromNumpy(mesh.faces.reshape(-1).astype(np.int32))
        )
        usd_mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        usd_mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        lo, hi = points.min(axis=0), points.max(axis=0)
        usd_mesh.CreateExtentAttr(
            Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])
        )
        if mesh.normals is not None:
            usd_mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(mesh.normals.astype(np.float32)))
            usd_mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        if mesh.uvs is not None:
            st = np.stack([mesh.uvs[:, 0], 1.0 - mesh.uvs[:, 1]], axis=1).astype(np.float32)
            primvar = UsdGeom.PrimvarsAPI(usd_mesh).CreatePrimvar(
                "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex
            )
            primvar.Set(Vt.Vec2fArray.FromNumpy(st))
        color = (0.8, 0.8, 0.8)
        if mesh.material is not None:
            color = mesh_set.materials[mesh.material].base_color[:3]
        usd_mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, color))]))

        if mesh.joints is None or mesh.weights is None:
            continue
        geom_bind, spread = geom_bind_transform(mesh, bind)
        if spread > BIND_TOLERANCE:
            warnings.append(
                f"mesh {mesh.name!r} is bound with a bind pose of its own that the skeleton's "
                f"bind transforms cannot hold (off by {spread:.3g}); it may deform wrongly"
            )
        k = mesh.joints.shape[1]
        binding = UsdSkel.BindingAPI.Apply(usd_mesh.GetPrim())
        binding.CreateJointIndicesPrimvar(False, k).Set(
            Vt.IntArray.FromNumpy(mesh.joints.reshape(-1).astype(np.int32))
        )
        binding.CreateJointWeightsPrimvar(False, k).Set(
            Vt.FloatArray.FromNumpy(mesh.weights.reshape(-1).astype(np.float32))
        )
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(geom_bind.T.tolist()))
        binding.CreateSkeletonRel().SetTargets([skeleton_prim.GetPath()])
    return warnings
