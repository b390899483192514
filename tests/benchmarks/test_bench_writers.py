"""Writer costs (issue targets: a 600-frame clip of a 65-joint skeleton in-process: GLB <= 50
ms, USDC <= 150 ms, BVH <= 100 ms). Run: python -m pytest tests/benchmarks --benchmark-only"""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation

from sketchanim.engine.clip import Clip
from sketchanim.formats.gltf import decode_character_gltf, encode_clip_gltf

N_JOINTS = 65
N_FRAMES = 600


def skeleton_gltf(n_joints=N_JOINTS) -> bytes:
    """A 65-joint tree (a spine with branches) as a GLB with a skin and no mesh."""
    rng = np.random.default_rng(0)
    nodes = []
    parents = [-1] + [int(rng.integers(0, j)) if j % 4 == 0 else j - 1 for j in range(1, n_joints)]
    children = {j: [] for j in range(n_joints)}
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    rots = Rotation.random(n_joints, random_state=1).as_quat()
    for j in range(n_joints):
        nodes.append(
            pygltflib.Node(
                name=f"joint{j}",
                children=children[j],
                translation=[0.0, 0.1, 0.01 * (j % 3)],
                rotation=[float(v) for v in rots[j]],
            )
        )
    ibm = np.tile(np.eye(4, dtype=np.float32), (n_joints, 1, 1)).tobytes()
    document = pygltflib.GLTF2(
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0])],
        nodes=nodes,
        skins=[pygltflib.Skin(joints=list(range(n_joints)), inverseBindMatrices=0)],
        accessors=[
            pygltflib.Accessor(
                bufferView=0, componentType=pygltflib.FLOAT, count=n_joints, type=pygltflib.MAT4
            )
        ],
        bufferViews=[pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=len(ibm))],
        buffers=[pygltflib.Buffer(byteLength=len(ibm))],
    )
    document.set_binary_blob(ibm)
    return b"".join(document.save_to_bytes())


@pytest.fixture(scope="module")
def character_and_clip():
    character = decode_character_gltf(skeleton_gltf(), name="bench")
    skeleton = character.skeleton
    rng = np.random.default_rng(2)
    angles = np.cumsum(rng.normal(0, 0.02, (N_FRAMES, N_JOINTS, 3)), axis=0)
    rotations = (
        (
            Rotation.from_rotvec(angles.reshape(-1, 3))
            * Rotation.from_quat(np.tile(skeleton.rotations, (N_FRAMES, 1)))
        )
        .as_quat()
        .reshape(N_FRAMES, N_JOINTS, 4)
    )
    translations = np.tile(skeleton.translations, (N_FRAMES, 1, 1))
    translations[:, 5] *= 1.0 + 0.2 * np.sin(np.arange(N_FRAMES) / 20)[:, None]  # a stretch
    clip = Clip(
        fps=30.0,
        times=np.arange(N_FRAMES) / 30.0,
        rotations=rotations,
        translations=translations,
        scales=np.ones((N_FRAMES, N_JOINTS, 3)),
        joint_names=skeleton.names,
    )
    return character, clip


def test_write_glb_600_frames_65_joints(benchmark, character_and_clip):
    character, clip = character_and_clip
    data, _ = benchmark(encode_clip_gltf, character, clip, binary=True)
    assert data[:4] == b"glTF"


def test_write_usdc_600_frames_65_joints(benchmark, character_and_clip, tmp_path):
    from sketchanim.formats.usd import write_clip_usd

    character, clip = character_and_clip
    benchmark(write_clip_usd, tmp_path / "bench.usdc", character, clip)
    assert (tmp_path / "bench.usdc").stat().st_size > 0


def test_write_bvh_600_frames_65_joints(benchmark, character_and_clip):
    from sketchanim.formats.bvh import encode_clip_bvh

    character, clip = character_and_clip
    data, _ = benchmark(encode_clip_bvh, character, clip)
    assert data.startswith(b"HIERARCHY")
