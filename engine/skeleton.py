"""The skeleton as arrays in one explicit joint order, and the tree queries on it.

A skeleton is a ``parents`` array, not a graph of objects: joint ``j``'s parent is
``parents[j]`` (−1 for a root) and parents come before their children. Its rest transforms
are joint-local TRS (UsdSkel's ``restTransforms``); world transforms are derived.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .transforms import quaternions_to_matrices, trs_to_matrices

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _readonly(array: NDArray[np.generic], dtype: type = np.float64) -> NDArray[np.generic]:
    out: NDArray[np.generic] = np.array(array, dtype=dtype)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class Skeleton:
    """Joint names, hierarchy and rest pose.

    Attributes
    ----------
    names : tuple of str, (J,)
        Unique joint names.
    parents : (J,) int
        Parent index per joint, −1 for roots; ``parents[j] < j``.
    translations : (J, 3) float, metres
        Rest local translations.
    rotations : (J, 4) float, xyzw
        Rest local rotations (unit quaternions).
    scales : (J, 3) float
        Rest local scales.
    """

    names: tuple[str, ...]
    parents: IntArray
    translations: FloatArray
    rotations: FloatArray
    scales: FloatArray
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.names)
        object.__setattr__(self, "names", tuple(str(name) for name in self.names))
        object.__setattr__(self, "parents", _readonly(self.parents, np.int64))
        object.__setattr__(self, "translations", _readonly(self.translations))
        object.__setattr__(self, "rotations", _readonly(self.rotations))
        object.__setattr__(self, "scales", _readonly(self.scales))
        if self.parents.shape != (n,):
            raise ValueError(f"parents has shape {self.parents.shape}, expected ({n},)")
        for name, arr, width in (
            ("translations", self.translations, 3),
            ("rotations", self.rotations, 4),
            ("scales", self.scales, 3),
        ):
            if arr.shape != (n, width):
                raise ValueError(f"{name} has shape {arr.shape}, expected ({n}, {width})")
        if np.any(self.parents >= np.arange(n)) or np.any(self.parents < -1):
            raise ValueError("parents must come before their children (parents[j] < j)")
        if len(set(self.names)) != n:
            raise ValueError("joint names must be unique")
        object.__setattr__(self, "_index", {name: j for j, name in enumerate(self.names)})

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called exactly ``name`` (KeyError if absent)."""
        return self._index[name]

    def children(self, joint: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == joint)]

    def depths(self) -> IntArray:
        """Number of ancestors of each joint, ``(J,)``."""
        depth = np.zeros(self.n_joints, dtype=np.int64)
        for j, p in enumerate(self.parents):
            if p >= 0:
                depth[j] = depth[p] + 1
        return depth

    def ancestors(self, joint: int) -> list[int]:
        """``joint`` and its ancestors, from the joint up to its root."""
        table: list[tuple[int, ...]] | None = self.__dict__.get("_ancestors")
        if table is None:
            table = []
            parents = self.parents.tolist()
            for j, p in enumerate(parents):
                table.append((j,) if p < 0 else (j, *table[p]))
            self.__dict__["_ancestors"] = table
        return list(table[joint])

    def rest_local_matrices(self) -> FloatArray:
        """Rest local 4x4 matrices, ``(J, 4, 4)``."""
        return trs_to_matrices(self.translations, self.rotations, self.scales)

    def rest_world_matrices(self) -> FloatArray:
        """Rest world 4x4 matrices, ``(J, 4, 4)`` (computed once, read-only)."""
        cached: FloatArray | None = self.__dict__.get("_rest_world")
        if cached is None:
            local = self.rest_local_matrices()
            world = np.empty_like(local)
            # The rest pose is composed as 4x4 products, not through forward_kinematics: the
            # two round differently in the last bit (up to 7e-15 m on Fox), and every rest
            # frame, view and body line derives from this one, so moving it would change the
            # bytes of outputs for nothing.
            for j, p in enumerate(self.parents):
                world[j] = local[j] if p < 0 else world[p] @ local[j]
            world.setflags(write=False)
            self.__dict__["_rest_world"] = cached = world
        return cached

    def rest_positions(self) -> FloatArray:
        """Rest world joint positions, ``(J, 3)`` metres."""
        return self.rest_world_matrices()[:, :3, 3]

    def rest_rotation_matrices(self) -> FloatArray:
        """Rest local rotations as matrices, ``(J, 3, 3)``."""
        return quaternions_to_matrices(self.rotations)


def forward_kinematics(
    parents: IntArray, local_linear: FloatArray, local_translations: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """World linear parts and positions of a joint tree over frames: the engine's one
    forward kinematics (a joint's world transform is its parent's times its local one).

    Parameters
    ----------
    parents : (J,) int, parents before children, −1 for roots
    local_linear : (T, J, 3, 3)
        Each joint's local rotation times its scale, ``R_j · diag(s_j)``.
    local_translations : (T, J, 3)

    Returns
    -------
    world_linear : (T, J, 3, 3)
    world_positions : (T, J, 3)
    """
    n_frames, n_joints = local_translations.shape[:2]
    linear = np.empty((n_frames, n_joints, 3, 3))
    positions = np.empty((n_frames, n_joints, 3))
    for j, p in enumerate(parents):
        if p < 0:
            linear[:, j] = local_linear[:, j]
            positions[:, j] = local_translations[:, j]
        else:
            linear[:, j] = linear[:, p] @ local_linear[:, j]
            positions[:, j] = positions[:, p] + np.einsum(
                "tij,tj->ti", linear[:, p], local_translations[:, j]
            )
    return linear, positions


def translations_for_positions(
    parents: IntArray, local_linear: FloatArray, world_positions: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The local translations that put every joint at ``world_positions`` under new local
    linear parts: forward kinematics solved for the translations (a root's translation is
    its position). Used where scales change but joint positions must stay exact.

    Parameters
    ----------
    parents : (J,) int
    local_linear : (T, J, 3, 3)
        The new local ``R_j · diag(s_j)``; each parent's world linear part must be invertible.
    world_positions : (T, J, 3)

    Returns
    -------
    local_translations : (T, J, 3)
    world_linear : (T, J, 3, 3) under the new linear parts
    """
    n_frames, n_joints = world_positions.shape[:2]
    linear = np.empty((n_frames, n_joints, 3, 3))
    translations = np.empty((n_frames, n_joints, 3))
    for j, p in enumerate(parents):
        if p < 0:
            linear[:, j] = local_linear[:, j]
            translations[:, j] = world_positions[:, j]
        else:
            delta = world_positions[:, j] - world_positions[:, p]
            translations[:, j] = np.linalg.solve(linear[:, p], delta[..., None])[..., 0]
            linear[:, j] = linear[:, p] @ local_linear[:, j]
    return translations, linear


def world_matrices(
    skeleton: Skeleton,
    rotations: FloatArray,
    translations: FloatArray,
    scales: FloatArray,
) -> FloatArray:
    """Forward kinematics over frames, as 4x4 matrices (see :func:`forward_kinematics`).

    Parameters
    ----------
    rotations : (T, J, 3, 3) local rotation matrices, or (T, J, 4) xyzw quaternions
    translations, scales : (T, J, 3)

    Returns
    -------
    (T, J, 4, 4) world matrices.
    """
    rot = np.asarray(rotations, dtype=np.float64)
    if rot.shape[-1] == 4:
        rot = quaternions_to_matrices(rot)
    t = np.asarray(translations, dtype=np.float64)
    s = np.asarray(scales, dtype=np.float64)
    linear, positions = forward_kinematics(skeleton.parents, rot * s[..., None, :], t)
    world = np.zeros((*t.shape[:2], 4, 4))
    world[..., :3, :3] = linear
    world[..., :3, 3] = positions
    world[..., 3, 3] = 1.0
    return world


def strip_namespace(name: str) -> str:
    """``mixamorig:Hips`` -> ``Hips`` (everything up to the last ``:`` removed)."""
    return name.rsplit(":", 1)[-1]


def resolve_joint(skeleton: Skeleton, name: str) -> int:
    """Index of the joint a stroke file calls ``name``.

    An exact name wins; otherwise a name without its ``prefix:`` namespace matches when that
    is unambiguous (``Hips`` for ``mixamorig:Hips``); for USD skeletons the path's last
    element has been made the joint name by the reader. Raises :class:`InputError` naming
    the closest existing joints.
    """
    try:
        return skeleton.index(name)
    except KeyError:
        pass
    bare = strip_namespace(name)
    matches = [j for j, n in enumerate(skeleton.names) if strip_namespace(n) == bare]
    if len(matches) == 1:
        return matches[0]
    if len(matches) > 1:
        listed = ", ".join(skeleton.names[j] for j in matches)
        raise InputError(f"joint name {name!r} is ambiguous: it matches {listed}")
    candidates = list(skeleton.names)
    bare_to_full = {strip_namespace(n): n for n in skeleton.names}
    close = difflib.get_close_matches(name, candidates, n=3, cutoff=0.5)
    for b in difflib.get_close_matches(bare, list(bare_to_full), n=3, cutoff=0.5):
        if bare_to_full[b] not in close:
            close.append(bare_to_full[b])
    hint = f"; closest: {', '.join(close[:3])}" if close else ""
    raise InputError(f"unknown joint {name!r}{hint}")


def tree_path(skeleton: Skeleton, start: int, end: int) -> tuple[list[int], int]:
    """The joints on the tree path from ``start`` to ``end`` and the position of its root.

    The root is the path's joint nearest the skeleton root (the lowest common ancestor).
    Raises :class:`InputError` when the two joints are in different trees.
    """
    up_start = skeleton.ancestors(start)
    up_end = skeleton.ancestors(end)
    common = set(up_start) & set(up_end)
    if not common:
        raise InputError(
            f"joints {skeleton.names[start]!r} and {skeleton.names[end]!r} are in different "
            "trees of the skeleton; a body line must be connected"
        )
    lca = next(j for j in up_start if j in common)
    down = up_start[: up_start.index(lca) + 1]
    rise = up_end[: up_end.index(lca)]
    path = down + rise[::-1]
    return path, len(down) - 1


def maximal_chains(skeleton: Skeleton) -> list[list[int]]:
    """Maximal linear chains (§3.4): the tree paths between every two extremities.

    An extremity is a joint of degree 1 in the undirected joint tree (a leaf, or a root with
    a single child). Each unordered pair appears once, listed from the lower joint index.
    """
    degree = np.zeros(skeleton.n_joints, dtype=np.int64)
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            degree[j] += 1
            degree[p] += 1
    ends = [j for j in range(skeleton.n_joints) if degree[j] == 1]
    chains = []
    for a_pos, a in enumerate(ends):
        for b in ends[a_pos + 1 :]:
            try:
                path, _ = tree_path(skeleton, a, b)
            except InputError:
                continue
            chains.append(path)
    return chains
