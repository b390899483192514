"""One conversion, every format: the same clip written as GLB, USDA and BVH, each read back by
an independent evaluator (our raw glTF reader, UsdSkel, bvhio), gives the same joint world
positions within 1e-4 of the character's size at every frame — on the fixtures and on every
rig in ../shared/characters/ (glTF, USD and BVH)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import FIXTURE_CHARACTERS, SHARED, SHARED_PRESENT
from gltf_eval import GltfFile
from test_gltf import clip_for
from test_usd import usd_joint_positions

from sketchanim.formats.gltf import encode_clip_gltf
from sketchanim.formats.registry import read_character, write_clip

try:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        import bvhio
except ImportError:  # pragma: no cover - a dev dependency
    bvhio = None

SHARED_RIGS = (
    sorted(
        p
        for p in SHARED.glob("characters/*")
        if p.suffix.lower() in (".glb", ".gltf", ".usda", ".usdz", ".bvh")
    )
    if SHARED_PRESENT
    else []
)
RIGS = FIXTURE_CHARACTERS + SHARED_RIGS


def bvh_positions(path, names):
    """Joint world positions (F, J, 3) by bvhio, in the order of ``names``."""
    if bvhio is None:
        pytest.skip("bvhio is not installed")
    root = bvhio.readAsHierarchy(str(path))
    layout = [joint for joint, _, _ in root.layout()]
    frames = bvhio.readAsBvh(str(path)).FrameCount
    by_name = {j.Name: i for i, j in enumerate(layout)}
    order = [by_name[n] for n in names]
    out = []
    for frame in range(frames):
        root.loadPose(frame, recursive=True)
        out.append(np.array([list(layout[i].PositionWorld) for i in order]))
    return np.stack(out)


@pytest.mark.parametrize("rig", RIGS, ids=[p.name for p in RIGS])
def test_glb_usda_and_bvh_carry_the_same_motion(rig, tmp_path, gltf_validator):
    character = read_character(rig)
    skeleton = character.skeleton
    clip = clip_for(character, fps=24.0).clip
    size = float(np.ptp(skeleton.rest_positions(), axis=0).max())

    glb = tmp_path / "out.glb"
    glb.write_bytes(encode_clip_gltf(character, clip, binary=True)[0])
    g = GltfFile(glb)
    times, worlds = g.world_at_keys(0)
    nodes = (
        character.source.joint_nodes
        if character.source_format == "gltf"
        else np.arange(skeleton.n_joints)
    )
    from_glb = worlds[:, nodes][..., :3, 3]
    assert not set(gltf_validator.error_codes(glb)) - {"ACCESSOR_WEIGHTS_NON_NORMALIZED"}

    usda = tmp_path / "out.usda"
    write_clip(usda, character, clip, output="usda")
    skel_path = character.source.skeleton_path if character.source_format == "usd" else None
    if skel_path is None:
        from pxr import Usd, UsdSkel

        stage = Usd.Stage.Open(str(usda))
        skel_path = next(str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    from_usd = usd_joint_positions(usda, skel_path, clip.times, clip.fps)

    bvh = tmp_path / "out.bvh"
    write_clip(bvh, character, clip, output="bvh")
    from sketchanim.formats.bvh import decode_character_bvh

    names = decode_character_bvh(bvh.read_bytes()).skeleton.names  # the sanitised names
    from_bvh = bvh_positions(bvh, names)

    # Every written frame, compared at the same times (BVH holds the fps grid).
    on_grid = np.flatnonzero(np.abs(clip.times * clip.fps - np.round(clip.times * clip.fps)) < 1e-6)
    assert len(from_bvh) == len(on_grid) and np.allclose(times, clip.times, atol=1e-6)
    assert np.abs(from_glb - from_usd).max() < 1e-4 * size
    assert np.abs(from_glb[on_grid] - from_bvh).max() < 1e-4 * size
    assert np.abs(from_usd[on_grid] - from_bvh).max() < 1e-4 * size
    # And the motion is a real one: the body moved.
    assert np.abs(from_glb - from_glb[:1]).max() > 0.05 * size
