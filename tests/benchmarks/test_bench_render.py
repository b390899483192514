"""Whole-process cost of ``sketchanim render`` (issue 8 target: 60 frames at 640×480 of a
~10k-triangle character to MP4 in ≤ 3 s on the 2-core machine). Run:
``python -m pytest tests/benchmarks -k render --benchmark-enable --benchmark-only``.

The humanoid fixture has 2,896 triangles; the ~10k-triangle character is the same rig with
its mesh split once (each triangle into four: 11,584), bound to the same joints.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES

from sketchanim.engine.character import Character
from sketchanim.engine.mesh import MeshSet, SkinnedMesh
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.formats.registry import read_character, read_sketch, write_clip

SKETCHANIM = [sys.executable, "-m", "sketchanim.cli.main"]
HUMANOID = FIXTURES / "characters" / "humanoid.glb"
KEYS = FIXTURES / "strokes" / "humanoid_keys.json"


def run(args):
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def split_once(mesh: SkinnedMesh) -> SkinnedMesh:
    """Each triangle into four at its edges' midpoints; a midpoint takes the influences of
    its edge's first end (enough for a benchmark's load)."""
    faces = mesh.faces
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = np.sort(edges, axis=1)
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    n = mesh.n_points
    mid = n + inverse.reshape(3, -1).T  # (F, 3): midpoints of edges 01, 12, 20
    a, b, c = faces.T
    ab, bc, ca = mid.T
    new_faces = np.concatenate(
        [np.stack(f, axis=1) for f in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]
    )

    def extend(values, mix):
        if values is None:
            return None
        return np.concatenate([values, mix(values[unique[:, 0]], values[unique[:, 1]])])

    def halfway(u, v):
        return (u + v) / 2.0

    def first(u, v):
        return u

    normals = extend(mesh.normals, halfway)
    if normals is not None:
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return replace(
        mesh,
        points=extend(mesh.points, halfway),
        faces=new_faces,
        normals=normals,
        uvs=extend(mesh.uvs, halfway),
        joints=extend(mesh.joints, first),
        weights=extend(mesh.weights, first),
    )


@pytest.fixture(scope="module")
def animations(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("render")
    character = read_character(HUMANOID)
    clip = convert_sketch(read_sketch(KEYS), character.skeleton).clip
    plain = folder / "humanoid.glb"
    write_clip(plain, character, clip, output="glb")
    meshes = character.meshes()
    dense_meshes = MeshSet(
        meshes=tuple(split_once(m) for m in meshes.meshes),
        materials=meshes.materials,
        textures=meshes.textures,
    )
    assert sum(len(m.faces) for m in dense_meshes.meshes) == 4 * 2896
    dense = Character(character.skeleton, "dense", "mesh", None, mesh_loader=lambda: dense_meshes)
    dense_path = folder / "dense.glb"
    write_clip(dense_path, dense, clip, output="glb")
    return {"humanoid": plain, "dense": dense_path}


def test_process_render_floor(benchmark):
    """What any render process pays before it draws: Python, numpy, scipy and VTK's
    OpenGL back end imported."""
    code = "import numpy, scipy.spatial.transform, vtkmodules.vtkRenderingOpenGL2"
    benchmark.pedantic(run, args=([sys.executable, "-c", code],), rounds=5, warmup_rounds=1)


@pytest.mark.parametrize("which", ["humanoid", "dense"])
def test_process_render_60_frames_mp4(benchmark, animations, tmp_path, which):
    out = tmp_path / "out.mp4"
    args = [*SKETCHANIM, "render", str(animations[which]), "-o", str(out), "--frames", "60"]
    benchmark.pedantic(run, args=(args,), rounds=5, warmup_rounds=1)
    assert out.stat().st_size > 10_000
