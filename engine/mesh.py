"""Meshes bound to a skeleton, in one format-neutral form: what a writer re-emits when the
character came from another format (a glTF character written as USD, a USD character
written as glTF), and what a render draws.

Linear blend skinning (glTF's and UsdSkel's default, the one every client implements): a
bind-space point ``p`` of a mesh lands at

    p' = Σ_k w_k · W[j_k] · B⁻¹[j_k] · p

with ``W`` the joints' world matrices in the engine frame (+Y up, metres) and ``B⁻¹`` the
mesh's own inverse bind matrices (a glTF skin's ``inverseBindMatrices``; for UsdSkel
``(F · bindTransform_j)⁻¹ · F · geomBindTransform`` with ``F`` the stage-to-engine fold). At
the bind pose ``W = B`` and every point stays where it is. A mesh without joints is static:
its points are already in the world.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Texture:
    """An image a material uses, as the file's bytes.

    Attributes
    ----------
    name : str
        A file-name-safe stem, unique within its :class:`MeshSet`.
    data : bytes
        The encoded image (PNG or JPEG as glTF allows).
    mime_type : str
        ``image/png`` or ``image/jpeg``.
    """

    name: str
    data: bytes
    mime_type: str

    @property
    def suffix(self) -> str:
        return ".jpg" if self.mime_type == "image/jpeg" else ".png"


@dataclass(frozen=True)
class Material:
    """The part of a physically based material every target format can hold.

    Attributes
    ----------
    name : str
    base_color : (4,) float
        Linear RGBA factor (glTF ``baseColorFactor``, UsdPreviewSurface ``diffuseColor`` and
        ``opacity``).
    base_color_texture : int or None
        Index into :attr:`MeshSet.textures`, sampled with the mesh's ``uvs``.
    metallic, roughness : float
        Factors in [0, 1].
    double_sided : bool
    alpha_mode : ``"OPAQUE"``, ``"MASK"`` or ``"BLEND"``
    alpha_cutoff : float
        The threshold of ``MASK``.
    """

    name: str
    base_color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    base_color_texture: int | None = None
    metallic: float = 1.0
    roughness: float = 1.0
    double_sided: bool = False
    alpha_mode: str = "OPAQUE"
    alpha_cutoff: float = 0.5


@dataclass(frozen=True)
class SkinnedMesh:
    """One triangle mesh and its binding to the skeleton.

    Attributes
    ----------
    name : str
    points : (V, 3) float
        Bind-space positions (world positions for a static mesh).
    faces : (F, 3) int
        Counter-clockwise triangles (glTF's winding), indices into ``points``.
    normals : (V, 3) float or None
    uvs : (V, 2) float or None
        Texture coordinates with glTF's origin, the image's top-left corner.
    joints : (V, K) int or None
        Skeleton joint indices of each vertex's influences; None for a static mesh.
    weights : (V, K) float or None
        Their weights, each row summing to 1 (unused columns weigh 0).
    inverse_binds : (J, 4, 4) float or None
        Per skeleton joint, the matrix ``B⁻¹`` of the module docstring (identity for joints
        the mesh does not use).
    material : int or None
        Index into :attr:`MeshSet.materials`.
    """

    name: str
    points: FloatArray
    faces: IntArray
    normals: FloatArray | None = None
    uvs: FloatArray | None = None
    joints: IntArray | None = None
    weights: FloatArray | None = None
    inverse_binds: FloatArray | None = None
    material: int | None = None

    def __post_init__(self) -> None:
        for name in ("points", "faces", "normals", "uvs", "joints", "weights", "inverse_binds"):
            value = getattr(self, name)
            if value is not None:
                arr = np.array(value, dtype=np.int64 if name in ("faces", "joints") else None)
                arr.setflags(write=False)
                object.__setattr__(self, name, arr)
        if (self.joints is None) != (self.weights is None) or (
            self.joints is not None and self.inverse_binds is None
        ):
            raise ValueError("a skinned mesh needs joints, weights and inverse binds together")

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def skinned(self) -> bool:
        return self.joints is not None


@dataclass(frozen=True)
class MeshSet:
    """A character's meshes with their materials and textures.

    Attributes
    ----------
    meshes, materials, textures : tuples
    dropped : tuple of str
        What the source holds that this form does not (morph targets, textures other than
        the base colour): a writer that goes through it warns with these.
    """

    meshes: tuple[SkinnedMesh, ...] = ()
    materials: tuple[Material, ...] = ()
    textures: tuple[Texture, ...] = ()
    dropped: tuple[str, ...] = field(default=())


#: Reads a character's meshes when a writer or a render first needs them.
MeshLoader = Callable[[], MeshSet]


def skin_points(mesh: SkinnedMesh, world: FloatArray) -> FloatArray:
    """Linear blend skinning of ``mesh`` by joint world matrices ``world (..., J, 4, 4)``
    (engine frame): the skinned points ``(..., V, 3)``. A static mesh's points are returned
    as they are, broadcast over the leading axes."""
    world = np.asarray(world, dtype=np.float64)
    lead = world.shape[:-3]
    if mesh.joints is None or mesh.weights is None or mesh.inverse_binds is None:
        return np.broadcast_to(mesh.points, (*lead, *mesh.points.shape)).copy()
    skinning = world @ mesh.inverse_binds  # (..., J, 4, 4)
    out = np.zeros((*lead, mesh.n_points, 3))
    for k in range(mesh.joints.shape[1]):
        weight = mesh.weights[:, k]
        used = weight > 0
        if not np.any(used):
            continue
        m = skinning[..., mesh.joints[used, k], :, :]  # (..., v, 4, 4)
        moved = np.einsum("...vij,vj->...vi", m[..., :3, :3], mesh.points[used]) + m[..., :3, 3]
        out[..., used, :] += weight[used, None] * moved
    return out
