"""The engine's one forward kinematics: against an independent composition of 4x4 node
matrices, and solved back for the translations."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURE_CHARACTERS, SHARED_GLTF
from scipy.spatial.transform import Rotation

from sketchanim.engine.skeleton import (
    forward_kinematics,
    translations_for_positions,
    world_matrices,
)
from sketchanim.formats.gltf import read_character_gltf

RIGS = FIXTURE_CHARACTERS + SHARED_GLTF


def random_pose(skeleton, n_frames, seed):
    """Rest translations jittered, random rotations, scales between 0.5 and 2."""
    rng = np.random.default_rng(seed)
    n = skeleton.n_joints
    quats = Rotation.random(n_frames * n, random_state=seed).as_quat().reshape(n_frames, n, 4)
    translations = skeleton.translations * rng.uniform(0.5, 1.5, (n_frames, n, 1))
    scales = rng.uniform(0.5, 2.0, (n_frames, n, 3))
    return quats, translations, scales


def compose_nodes(parents, quats, translations, scales):
    """World matrices by a plain walk over the tree, one 4x4 ``T R S`` node at a time."""
    n_frames, n = quats.shape[:2]
    world = np.zeros((n_frames, n, 4, 4))
    for f in range(n_frames):
        for j in range(n):
            local = np.eye(4)
            local[:3, :3] = Rotation.from_quat(quats[f, j]).as_matrix() @ np.diag(scales[f, j])
            local[:3, 3] = translations[f, j]
            world[f, j] = local if parents[j] < 0 else world[f, parents[j]] @ local
    return world


@pytest.mark.parametrize("rig", RIGS, ids=[p.name for p in RIGS])
def test_world_matrices_compose_the_joints_local_transforms(rig):
    skeleton = read_character_gltf(rig).skeleton
    quats, translations, scales = random_pose(skeleton, 3, seed=skeleton.n_joints)
    got = world_matrices(skeleton, quats, translations, scales)
    want = compose_nodes(skeleton.parents, quats, translations, scales)
    size = max(1.0, float(np.abs(want[..., :3, 3]).max()))
    assert np.abs(got - want).max() <= 1e-12 * size
    # The rest pose is the same composition of the rest transforms.
    rest = world_matrices(
        skeleton, skeleton.rotations[None], skeleton.translations[None], skeleton.scales[None]
    )[0]
    assert np.abs(rest - skeleton.rest_world_matrices()).max() <= 1e-12 * size


@pytest.mark.parametrize("rig", RIGS, ids=[p.name for p in RIGS])
def test_translations_for_positions_inverts_forward_kinematics(rig):
    """Solved under other scales, the translations put every joint back where it was."""
    skeleton = read_character_gltf(rig).skeleton
    quats, translations, scales = random_pose(skeleton, 4, seed=1)
    rot = Rotation.from_quat(quats.reshape(-1, 4)).as_matrix().reshape(*quats.shape[:2], 3, 3)
    linear, positions = forward_kinematics(
        skeleton.parents, rot * scales[..., None, :], translations
    )
    # The same scales: the translations themselves come back.
    same, same_linear = translations_for_positions(
        skeleton.parents, rot * scales[..., None, :], positions
    )
    size = max(1.0, float(np.abs(positions).max()))
    assert np.abs(same - translations).max() <= 1e-11 * size
    assert np.array_equal(same_linear, linear)
    # Other scales: new translations, the same joint positions.
    other = rot * np.random.default_rng(2).uniform(0.5, 2.0, scales.shape)[..., None, :]
    solved, other_linear = translations_for_positions(skeleton.parents, other, positions)
    again_linear, again = forward_kinematics(skeleton.parents, other, solved)
    assert np.abs(again - positions).max() <= 1e-11 * size
    assert np.array_equal(again_linear, other_linear)
    roots = skeleton.parents < 0
    assert np.array_equal(solved[:, roots], positions[:, roots])
