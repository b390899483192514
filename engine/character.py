"""A rigged character: its skeleton plus what a writer needs to re-emit the asset."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .mesh import MeshLoader, MeshSet
from .skeleton import Skeleton


@dataclass(frozen=True)
class Character:
    """A skeleton and the asset it came from.

    Attributes
    ----------
    skeleton : Skeleton
        Joints in parent-before-child order, rest pose normalised to +Y up, metres.
    name : str
        A display name (the file stem).
    source_format : str
        The reader that made it (``"gltf"``); writers of the same family re-emit ``source``.
    source : Any
        Format-specific payload (the parsed document, mesh and skin data). Opaque to the
        engine.
    mesh_loader : callable or None
        Returns the character's meshes in the format-neutral form of
        :mod:`sketchanim.engine.mesh`, decoded on first use (a conversion between files of
        one format never needs them).
    source_files : tuple of str
        The files it was read from besides the main one (a glTF's external buffers and
        images, a USD stage's sublayers and references), so that the CLI can refuse an
        output that would overwrite one of them.
    """

    skeleton: Skeleton
    name: str
    source_format: str
    source: Any = None
    mesh_loader: MeshLoader | None = None
    source_files: tuple[str, ...] = ()

    def meshes(self) -> MeshSet:
        """The character's meshes (none for a skeleton-only format such as BVH)."""
        return self.mesh_loader() if self.mesh_loader is not None else MeshSet()
