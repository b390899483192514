"""USD meshes to and from the format-neutral :class:`MeshSet` of :mod:`sketchanim.engine.mesh`.

UsdSkel's linear blend skinning (row vectors in the file; written here with column vectors):
a skinned ``Mesh`` point ``p`` lands, in the Skeleton prim's space, at

    p_skel = Σ_k w_k · S_j · bind_j⁻¹ · G · p

with ``S_j`` the joint's skeleton-space transform, ``bind_j`` the Skeleton's
``bindTransforms`` and ``G`` the mesh's ``primvars:skel:geomBindTransform``; the mesh prim's
own transform is ignored and the Skeleton prim's local-to-world transform takes the result
to the world.

Reading (:func:`read_usd_meshes`, for the glTF writer): every ``Mesh`` bound to the
character's Skeleton through ``SkelBindingAPI`` (bindings inherited from ancestors too),
with its polygons triangulated as fans (holes left out), normals and texture coordinates of
any interpolation (faceVarying and uniform data de-indexed by splitting vertices),
``jointIndices``/``jointWeights`` of any ``elementSize``, constant ones (a rigid bind) given
to every point, indices through the mesh's own ``skel:joints`` remapped to the skeleton's
order; a ``GeomSubset`` of the ``materialBind`` family becomes a mesh of its own with its
material. In the engine frame, with ``F`` the fold the reader put into the root joints
(stage up axis and units times the Skeleton prim's world transform), the inverse bind
matrices are ``B⁻¹_j = (F · bind_j)⁻¹ · F · G``, so that the engine's joint world matrices
``W_j = F · S_j`` give the same skinning. A ``Mesh`` bound to no skeleton is static, baked at
its world transform. What is left out (other geometry, blend shapes, dual-quaternion
skinning, meshes of another skeleton) is listed in :attr:`MeshSet.dropped`.

Writing (:func:`write_meshes`, for a character from glTF): each mesh a ``Mesh`` with
``points``, ``faceVertexCounts``/``faceVertexIndices``, ``normals``, ``primvars:st`` (glTF's
v flipped: USD's st origin is bottom-left), ``primvars:skel:jointIndices``/``jointWeights``
(vertex interpolation, ``elementSize`` the influences per vertex) and a
``primvars:skel:geomBindTransform``; its material bound with ``MaterialBindingAPI``; a static
mesh is a plain ``Mesh`` (its points are in the world already).

Binding (:func:`plan_bindings`): a Skeleton's ``bindTransforms`` are the world bind matrices
the skinned meshes imply and each mesh's ``G = B_j · B⁻¹_j(mesh)`` is the same for every
joint it uses — so UsdSkel's ``Σ w · W_j · B_j⁻¹ · G · p`` is the mesh's own
``Σ w · W_j · B⁻¹_j(mesh) · p``. A mesh rigidly under a joint (RobotExpressive's parts) thus
gets ``G = B_j · W_j⁻¹ · N``, not its world matrix ``N``. Where two meshes bind one joint with
different bind poses no single ``bindTransforms`` serves both: the later mesh is bound to a
second Skeleton (same joints and rest pose, its own bind transforms) animated by the same
``SkelAnimation``, so every mesh deforms exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sketchanim.engine.errors import InputError
from sketchanim.engine.mesh import MeshSet, SkinnedMesh
from sketchanim.engine.tolerances import BIND_TOLERANCE

from .usd_material import MaterialReader, unique_prim_name

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
#: Interpolations whose values are one per point.
_PER_POINT = ("vertex", "varying")


# writing ------------------------------------------------------------------------------------


@dataclass
class BindPlan:
    """Which Skeleton prim binds each mesh, and with what.

    Attributes
    ----------
    binds : list of (J, 4, 4)
        The ``bindTransforms`` of each Skeleton prim; the first is the character's own.
    skeleton_of : list of int or None
        Per mesh of the set, the index into ``binds`` (None for a static mesh).
    geom_binds : list of (4, 4) or None
        Per mesh, its ``geomBindTransform``.
    """

    binds: list[FloatArray]
    skeleton_of: list[int | None] = field(default_factory=list)
    geom_binds: list[FloatArray | None] = field(default_factory=list)


def _used_joints(mesh: SkinnedMesh) -> IntArray:
    assert mesh.joints is not None and mesh.weights is not None
    used = np.unique(mesh.joints[mesh.weights > 0])
    if len(used) == 0:  # weightless: UsdSkel leaves it at its bind; any joint serves
        used = np.unique(mesh.joints[:, :1]) if mesh.joints.size else np.zeros(1, np.int64)
    return used


def _spread(candidates: FloatArray, mesh: SkinnedMesh) -> float:
    """How far apart candidate geom bind transforms ``(n, 4, 4)`` put the mesh's bounding
    box, relative to its size under the first (0 when they agree)."""
    lo, hi = (mesh.points.min(axis=0), mesh.points.max(axis=0)) if mesh.n_points else (0, 0)
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1)
    corners = np.vstack([corners, np.ones(corners.shape[1])])
    placed = candidates @ corners  # (n, 4, 8)
    size = float(np.linalg.norm(np.ptp(placed[0, :3], axis=1)))
    off = float(np.abs(placed - placed[:1]).max())
    return off / max(size, 1e-12)


def plan_bindings(mesh_set: MeshSet, rest_world: FloatArray) -> BindPlan:
    """The Skeleton prims' bind transforms and each mesh's binding (module docstring).

    Meshes with several joints come first, in order: each joins the first Skeleton whose
    bind transforms already claimed for its joints agree on one ``G`` (identity when none
    is claimed yet), and claims its other joints at ``G · B⁻¹_j(mesh)⁻¹``; else it opens a
    new Skeleton. A rigid mesh (one joint) fits any Skeleton, so it takes the first. Joints
    no mesh claims keep their rest world matrices."""
    n_joints = len(rest_world)
    binds = [np.array(rest_world, dtype=np.float64)]
    claimed = [np.zeros(n_joints, dtype=bool)]
    plan = BindPlan(binds, [None] * len(mesh_set.meshes), [None] * len(mesh_set.meshes))
    skinned = [
        (i, m, _used_joints(m))
        for i, m in enumerate(mesh_set.meshes)
        if m.inverse_binds is not None
    ]
    for i, mesh, used in sorted(skinned, key=lambda item: len(item[2]) < 2):
        assert mesh.inverse_binds is not None
        ibm = mesh.inverse_binds
        for s in range(len(binds) + 1):
            if s == len(binds):
                binds.append(np.array(rest_world, dtype=np.float64))
                claimed.append(np.zeros(n_joints, dtype=bool))
            held = used[claimed[s][used]]
            if len(used) < 2 or len(held) == 0:
                geom = binds[s][used[0]] @ ibm[used[0]] if len(used) < 2 else np.eye(4)
            else:
                candidates = binds[s][held] @ ibm[held]
                if _spread(candidates, mesh) > BIND_TOLERANCE:
                    continue
                geom = candidates[0]
            if len(used) >= 2:
                fresh = used[~claimed[s][used]]
                binds[s][fresh] = geom @ np.linalg.inv(ibm[fresh])
                claimed[s][fresh] = True
            plan.skeleton_of[i] = s
            plan.geom_binds[i] = geom
            break
    return plan


def write_meshes(
    stage: Any,
    root: Any,
    skeleton_prims: list[Any],
    mesh_set: MeshSet,
    plan: BindPlan,
    materials: list[Any],
) -> None:
    """Define ``mesh_set``'s meshes under ``root``, bound as ``plan`` says to
    ``skeleton_prims`` and to the UsdShade ``materials`` (one per :class:`Material`)."""
    from pxr import Gf, Sdf, UsdGeom, UsdShade, UsdSkel, Vt

    used: set[str] = set()
    for index, mesh in enumerate(mesh_set.meshes):
        points = mesh.points
        usd_mesh = UsdGeom.Mesh.Define(
            stage, root.GetPath().AppendChild(unique_prim_name(mesh.name, used, "Mesh"))
        )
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
        material = mesh_set.materials[mesh.material] if mesh.material is not None else None
        color = material.base_color[:3] if material is not None else (0.8, 0.8, 0.8)
        usd_mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, color))]))
        if material is not None and mesh.material is not None:
            if material.double_sided:
                usd_mesh.CreateDoubleSidedAttr(True)
            UsdShade.MaterialBindingAPI.Apply(usd_mesh.GetPrim()).Bind(materials[mesh.material])

        skeleton = plan.skeleton_of[index]
        geom_bind = plan.geom_binds[index]
        if mesh.joints is None or mesh.weights is None or skeleton is None or geom_bind is None:
            continue
        k = mesh.joints.shape[1]
        binding = UsdSkel.BindingAPI.Apply(usd_mesh.GetPrim())
        binding.CreateJointIndicesPrimvar(False, k).Set(
            Vt.IntArray.FromNumpy(mesh.joints.reshape(-1).astype(np.int32))
        )
        binding.CreateJointWeightsPrimvar(False, k).Set(
            Vt.FloatArray.FromNumpy(mesh.weights.reshape(-1).astype(np.float32))
        )
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(geom_bind.T.tolist()))
        binding.CreateSkeletonRel().SetTargets([skeleton_prims[skeleton].GetPath()])


# reading ------------------------------------------------------------------------------------


def read_usd_meshes(
    stage: Any,
    skeleton_path: str,
    joint_tokens: list[str],
    fold: FloatArray,
    axis_fix: FloatArray,
    materials: MaterialReader,
) -> MeshSet:
    """The meshes of a USD character (module docstring): ``fold`` is ``F`` (the transform
    folded into its root joints), ``axis_fix`` the stage-to-engine map of static meshes."""
    from pxr import Usd, UsdGeom, UsdSkel

    cache = UsdSkel.Cache()
    ours: dict[str, Any] = {}
    elsewhere: dict[str, str] = {}
    skel_query = None
    for prim in stage.Traverse():
        if not prim.IsA(UsdSkel.Root):
            continue
        root = UsdSkel.Root(prim)
        cache.Populate(root, Usd.PrimDefaultPredicate)
        for binding in cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate):
            skeleton = binding.GetSkeleton()
            mine = str(skeleton.GetPrim().GetPath()) == skeleton_path
            if mine:
                skel_query = cache.GetSkelQuery(skeleton)
            for query in binding.GetSkinningTargets():
                key = str(query.GetPrim().GetPath())
                if mine:
                    ours.setdefault(key, query)
                elif key not in ours:
                    elsewhere.setdefault(key, str(skeleton.GetPrim().GetPath()))

    dropped: list[str] = []
    index = {token: j for j, token in enumerate(joint_tokens)}
    bind = None
    if ours and skel_query is not None:
        if skel_query.HasBindPose():
            bind = _from_gf(skel_query.GetJointWorldBindTransforms())
        else:
            dropped.append(f"skinning of Skeleton {skeleton_path}, which has no bindTransforms")
    meshes: list[SkinnedMesh] = []
    names: set[str] = set()
    for prim in stage.Traverse():
        path = str(prim.GetPath())
        if path in elsewhere:
            dropped.append(f"prim {path}, bound to another Skeleton ({elsewhere[path]})")
            continue
        if path in ours and not prim.IsA(UsdGeom.Mesh):
            dropped.append(f"{prim.GetTypeName()} prim {path} (only Mesh prims are read)")
            continue
        if not prim.IsA(UsdGeom.Mesh) or not _shown(prim):
            continue
        where = f"Mesh {path}"
        geometry = _mesh_geometry(prim, materials, where, dropped)
        if geometry is None:
            continue
        query = ours.get(path)
        joints = weights = inverse_binds = None
        if query is not None and bind is not None:
            if query.HasBlendShapes():
                dropped.append(f"blend shapes of {where}")
            if str(query.GetSkinningMethod()) != "classicLinear":
                dropped.append(
                    f"{query.GetSkinningMethod()} skinning of {where} (read as linear blend)"
                )
            joints, weights = _influences(query, geometry.n_source_points, index, where)
            joints, weights = joints[geometry.point_of_vertex], weights[geometry.point_of_vertex]
            geom_bind = _from_gf([query.GetGeomBindTransform()])[0]
            inverse_binds = np.linalg.inv(fold @ bind) @ (fold @ geom_bind)
        else:
            world = (
                axis_fix
                @ _from_gf(
                    [UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())]
                )[0]
            )
            geometry.move(world)
        for part_faces, material, suffix in geometry.parts:
            part = _compact(geometry, part_faces)
            meshes.append(
                SkinnedMesh(
                    name=unique_prim_name(prim.GetName() + suffix, names, "Mesh"),
                    points=geometry.points[part],
                    faces=np.searchsorted(part, part_faces),
                    normals=None if geometry.normals is None else geometry.normals[part],
                    uvs=None if geometry.uvs is None else geometry.uvs[part],
                    joints=None if joints is None else joints[part],
                    weights=None if weights is None else weights[part],
                    inverse_binds=inverse_binds,
                    material=material,
                )
            )
    return MeshSet(
        tuple(meshes),
        tuple(materials.materials),
        tuple(materials.textures),
        tuple(dropped + materials.dropped),
    )


def _from_gf(matrices: Any) -> FloatArray:
    """``Gf.Matrix4d`` values (row vectors) -> column-vector 4x4 matrices."""
    return np.swapaxes(np.array(matrices, dtype=np.float64).reshape(-1, 4, 4), 1, 2)


def _shown(prim: Any) -> bool:
    """Visible, and not a guide or a proxy (a stand-in for the render geometry)."""
    from pxr import UsdGeom

    imageable = UsdGeom.Imageable(prim)
    return bool(
        imageable.ComputeVisibility() != UsdGeom.Tokens.invisible
        and imageable.ComputePurpose() in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render)
    )


@dataclass
class _Geometry:
    """A mesh's triangles over its split vertices; ``point_of_vertex`` maps each vertex to
    the authored point it came from; ``parts`` the triangles of each material."""

    points: FloatArray
    faces: IntArray
    normals: FloatArray | None
    uvs: FloatArray | None
    point_of_vertex: IntArray
    n_source_points: int
    parts: list[tuple[IntArray, int | None, str]]

    def move(self, world: FloatArray) -> None:
        self.points = self.points @ world[:3, :3].T + world[:3, 3]
        if self.normals is not None:
            normals = self.normals @ np.linalg.inv(world[:3, :3])
            length = np.linalg.norm(normals, axis=1, keepdims=True)
            self.normals = normals / np.where(length > 0, length, 1.0)
        if np.linalg.det(world[:3, :3]) < 0:  # a mirror turns the winding over
            self.faces = self.faces[:, [0, 2, 1]]
            self.parts = [(f[:, [0, 2, 1]], m, s) for f, m, s in self.parts]


def _mesh_geometry(
    prim: Any, materials: MaterialReader, where: str, dropped: list[str]
) -> _Geometry | None:
    from pxr import Usd, UsdGeom, UsdShade

    mesh = UsdGeom.Mesh(prim)
    time = Usd.TimeCode.Default()
    points = _values(mesh.GetPointsAttr(), 3, f"{where} points")
    if points is None or len(points) == 0:
        return None
    counts = _ints(mesh.GetFaceVertexCountsAttr(), f"{where} faceVertexCounts")
    corners = _ints(mesh.GetFaceVertexIndicesAttr(), f"{where} faceVertexIndices")
    if int(counts.sum()) != len(corners) or np.any(counts < 0):
        raise InputError(
            f"{where}: faceVertexCounts add up to {int(counts.sum())} for "
            f"{len(corners)} faceVertexIndices"
        )
    if len(corners) and (corners.min() < 0 or corners.max() >= len(points)):
        raise InputError(f"{where}: a faceVertexIndex is past its {len(points)} points")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    keep = counts >= 3
    holes = _ints(mesh.GetHoleIndicesAttr(), f"{where} holeIndices")
    keep[holes[(holes >= 0) & (holes < len(counts))]] = False
    if np.any(counts < 3):
        dropped.append(f"{int(np.sum(counts < 3))} faces of {where} with fewer than 3 corners")

    # Fan triangles over corners (c0, c_i, c_{i+1}), each tagged with its polygon.
    fan = np.maximum(counts - 2, 0) * keep
    polygon = np.repeat(np.arange(len(counts)), fan)
    step = np.arange(len(polygon)) - np.repeat(np.cumsum(fan) - fan, fan)
    first = starts[polygon]
    triangles = np.stack([first, first + step + 1, first + step + 2], axis=1)
    if mesh.GetOrientationAttr().Get(time) == UsdGeom.Tokens.leftHanded:
        triangles = triangles[:, [0, 2, 1]]

    binding = UsdShade.MaterialBindingAPI(prim)
    material, texcoord = materials.bound(binding.ComputeBoundMaterial()[0], prim)
    normals = _corner_values(prim, "normals", 3, corners, counts, len(points), where, dropped)
    st = _corner_values(prim, texcoord, 2, corners, counts, len(points), where, dropped)
    if texcoord != "st" and st is None:
        st = _corner_values(prim, "st", 2, corners, counts, len(points), where, dropped)

    # One vertex per distinct (point, normal, st) corner: split only where the data differs.
    columns = [corners[:, None].astype(np.float64)]
    columns += [c for c in (normals, st) if c is not None and len(c) == len(corners)]
    if len(columns) == 1:
        point_of_vertex = np.arange(len(points), dtype=np.int64)
        vertex_of_corner = corners
    else:
        rows, vertex_of_corner = np.unique(np.hstack(columns), axis=0, return_inverse=True)
        vertex_of_corner = vertex_of_corner.reshape(-1)
        point_of_vertex = rows[:, 0].astype(np.int64)
    first_corner = np.zeros(len(point_of_vertex), dtype=np.int64)
    first_corner[vertex_of_corner[::-1]] = np.arange(len(corners))[::-1]
    per_vertex = [
        None if c is None else (c[point_of_vertex] if len(c) == len(points) else c[first_corner])
        for c in (normals, st)
    ]
    faces = vertex_of_corner[triangles] if len(triangles) else np.zeros((0, 3), np.int64)
    uvs = per_vertex[1]
    if uvs is not None:
        uvs = np.stack([uvs[:, 0], 1.0 - uvs[:, 1]], axis=1)  # glTF's origin: top-left

    parts: list[tuple[IntArray, int | None, str]] = []
    left = np.ones(len(counts), dtype=bool)
    for subset in binding.GetMaterialBindSubsets():
        faces_of = _ints(subset.GetIndicesAttr(), f"{where} subset {subset.GetPrim().GetName()}")
        chosen = np.zeros(len(counts), dtype=bool)
        chosen[faces_of[(faces_of >= 0) & (faces_of < len(counts))]] = True
        chosen &= left
        left &= ~chosen
        bound = UsdShade.MaterialBindingAPI(subset.GetPrim()).ComputeBoundMaterial()[0]
        sub_material, _ = materials.bound(bound, prim) if bound else (material, texcoord)
        part = faces[chosen[polygon]]
        if len(part):
            parts.append((part, sub_material, "_" + subset.GetPrim().GetName()))
    rest = faces[left[polygon]]
    if len(rest) or not parts:
        parts.insert(0, (rest, material, ""))
    return _Geometry(
        points=points[point_of_vertex],
        faces=faces,
        normals=per_vertex[0],
        uvs=uvs,
        point_of_vertex=point_of_vertex,
        n_source_points=len(points),
        parts=parts,
    )


def _compact(geometry: _Geometry, faces: IntArray) -> IntArray:
    """The vertices ``faces`` use, sorted (a whole mesh keeps all of its vertices)."""
    if len(geometry.parts) == 1:
        return np.arange(len(geometry.points), dtype=np.int64)
    return np.unique(faces)


def _values(attr: Any, width: int, what: str) -> FloatArray | None:
    from pxr import Usd

    value = attr.Get(Usd.TimeCode.Default())
    if value is None:
        value = attr.Get(Usd.TimeCode.EarliestTime())
    if value is None:
        return None
    out = np.array(value, dtype=np.float64).reshape(-1, width)
    if not np.all(np.isfinite(out)):
        raise InputError(f"{what} hold a non-finite value")
    return out


def _ints(attr: Any, what: str) -> IntArray:
    value = attr.Get() if attr else None
    return np.array(value if value is not None else [], dtype=np.int64).reshape(-1)


def _corner_values(
    prim: Any,
    name: str,
    width: int,
    corners: IntArray,
    counts: IntArray,
    n_points: int,
    where: str,
    dropped: list[str],
) -> FloatArray | None:
    """A primvar (or the mesh's ``normals``) de-indexed: ``(P, width)`` when it has one
    value per point, else ``(C, width)`` per face corner; None when absent or malformed."""
    from pxr import UsdGeom

    primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    if primvar and primvar.HasValue():
        value = primvar.ComputeFlattened()
        interpolation = str(primvar.GetInterpolation())
    elif name == "normals":
        mesh = UsdGeom.Mesh(prim)
        value = mesh.GetNormalsAttr().Get()
        interpolation = str(mesh.GetNormalsInterpolation())
    else:
        return None
    if value is None or len(value) == 0:
        return None
    try:
        data = np.array(value, dtype=np.float64).reshape(len(value), -1)
    except (TypeError, ValueError):
        data = np.zeros((0, 0))
    if data.shape[1] != width or not np.all(np.isfinite(data)):
        dropped.append(f"{name} of {where} (not {width} finite numbers each)")
        return None
    expected = {
        "vertex": n_points,
        "varying": n_points,
        "faceVarying": len(corners),
        "uniform": len(counts),
        "constant": 1,
    }.get(interpolation)
    if expected is None or len(data) < expected:
        dropped.append(f"{name} of {where} ({len(data)} values, {interpolation})")
        return None
    if interpolation in _PER_POINT:
        return data[:n_points]
    if interpolation == "faceVarying":
        return data[: len(corners)]
    if interpolation == "uniform":
        return np.repeat(data[: len(counts)], counts, axis=0)
    return np.repeat(data[:1], len(corners), axis=0)


def _flattened(primvar: Any) -> FloatArray:
    value = primvar.ComputeFlattened() if primvar and primvar.HasValue() else None
    return np.array(value if value is not None else [], dtype=np.float64).reshape(-1)


def _influences(
    query: Any, n_points: int, index: dict[str, int], where: str
) -> tuple[IntArray, FloatArray]:
    """Skeleton joint indices and normalised weights ``(P, k)`` of a skinned mesh's points
    (constant influences given to every point; the mesh's ``skel:joints`` remapped)."""
    raw_j = _flattened(query.GetJointIndicesPrimvar()).astype(np.int64)
    raw_w = _flattened(query.GetJointWeightsPrimvar())
    k = int(query.GetNumInfluencesPerComponent())
    interpolation = str(query.GetInterpolation())
    rows = 1 if interpolation == "constant" else n_points
    if k < 1 or len(raw_j) != rows * k or len(raw_w) != rows * k:
        raise InputError(
            f"{where}: jointIndices/jointWeights hold {len(raw_j)}/{len(raw_w)} values for "
            f"{rows} {'prim' if rows == 1 else 'points'} of {k} influences"
        )
    j = raw_j.astype(np.int64).reshape(rows, k)
    w = raw_w.astype(np.float64).reshape(rows, k)
    order = query.GetJointOrder()
    if order:
        remap = np.array([index.get(str(t), -1) for t in order], dtype=np.int64)
    else:
        remap = np.arange(len(index), dtype=np.int64)
    if np.any(j < 0) or np.any(j >= len(remap)):
        raise InputError(f"{where}: a jointIndex is past its {len(remap)} joints")
    if not np.all(np.isfinite(w)):
        raise InputError(f"{where}: jointWeights hold a non-finite value")
    j = remap[j]
    w = np.where((j >= 0) & (w > 0), w, 0.0)  # a joint the skeleton lacks weighs nothing
    total = w.sum(axis=1, keepdims=True)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 0.0)
    w[total[:, 0] <= 0, 0] = 1.0
    j = np.maximum(j, 0)
    if rows == 1:
        j, w = np.repeat(j, n_points, axis=0), np.repeat(w, n_points, axis=0)
    return j, w


__all__ = [
    "BindPlan",
    "plan_bindings",
    "read_usd_meshes",
    "write_meshes",
]
