"""``convert --stretch off`` in a perspective view, end to end: the written bones keep their
rest lengths and point along the strokes as seen by the camera."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner
from conftest import FIXTURES
from gltf_eval import GltfFile

from sketchanim.cli.main import cli
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import build_dynamic_lines, convert_sketch
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import read_sketch_json

STROKES = FIXTURES / "strokes" / "worm_perspective.json"
WORM = FIXTURES / "characters" / "worm.glb"


def convert(*args):
    result = CliRunner().invoke(
        cli, ["convert", str(STROKES), "-c", str(WORM), *map(str, args)], catch_exceptions=False
    )
    assert result.exit_code == 0, result.output
    return result


def test_perspective_stretch_off_writes_rigid_bones_along_the_strokes(tmp_path, gltf_validator):
    out = tmp_path / "rigid.glb"
    convert("--stretch", "off", "-o", out)
    assert gltf_validator.error_codes(out) == {}
    g = GltfFile(out)
    (anim,) = g.json["animations"]
    character = read_character_gltf(WORM)
    skeleton = character.skeleton
    nodes = [int(n) for n in character.source.joint_nodes]
    root_node = nodes[0]
    # Only rotations move, and the root: every other bone keeps its rest translation, so its
    # rest length exactly.
    paths = {(c["target"]["node"], c["target"]["path"]) for c in anim["channels"]}
    assert {p for n, p in paths if n != root_node} == {"rotation"}
    assert (root_node, "translation") in paths and "scale" not in {p for _, p in paths}

    times, world = g.world_at_keys()
    positions = world[:, nodes][..., :3, 3]  # (T, J, 3) as the file poses the joints
    rest = skeleton.rest_positions()
    bones = np.flatnonzero(skeleton.parents >= 0)
    lengths = np.linalg.norm(positions[:, bones] - positions[:, skeleton.parents[bones]], axis=-1)
    rest_lengths = np.linalg.norm(rest[bones] - rest[skeleton.parents[bones]], axis=-1)
    # The file's rotations are float32 but unit (the reader normalises them) and the bones'
    # translations are the rest ones: lengths are exact (measured 1.3e-15).
    assert np.abs(lengths / rest_lengths - 1.0).max() < 1e-12

    # Seen by the stroke file's camera, each child lies on the ray from its parent's pixel
    # along the dynamic line's chord (what the perspective matcher promises with stretch off).
    sketch = read_sketch_json(STROKES)
    result = convert_sketch(sketch, skeleton, ConvertOptions(stretch="off"))
    assert result.pose.inexact_frames == 0
    assert np.allclose(times, result.clip.times, atol=1e-6)
    (planned,) = result.lines
    line, view = planned.line, planned.view
    assert view.projection == "perspective"
    (dynamic,) = build_dynamic_lines(result.lines, result.clip.times, line_samples=129)
    targets = dynamic.at(line.s)
    px = view.project(positions)
    worst_off, worst_root = 0.0, 0.0
    for frame in range(len(times)):
        for seg in line.segments:
            if seg.offset or seg.degenerate:
                continue
            chord = targets[frame, seg.child_group] - targets[frame, seg.parent_group]
            unit = chord / np.linalg.norm(chord)
            got = px[frame, seg.child] - px[frame, seg.joint]
            assert got @ unit > 0
            worst_off = max(worst_off, abs(got[0] * unit[1] - got[1] * unit[0]))
        root_px = px[frame, line.groups[line.root_group][0]]
        worst_root = max(
            worst_root, float(np.linalg.norm(root_px - targets[frame, line.root_group]))
        )
    # float32 rotations in the file: measured 3.9e-6 px off the rays; the root's translation
    # puts it 8.8e-9 px from its stroke.
    assert worst_off < 1e-4 and worst_root < 1e-6


def test_perspective_stretch_off_bvh_has_position_channels_on_the_root_only(tmp_path):
    """BVH writes joint positions only where bones stretch: with ``--stretch off`` on the
    root alone (with stretch, every moved joint has them)."""
    rigid, stretched = tmp_path / "rigid.bvh", tmp_path / "stretched.bvh"
    convert("--stretch", "off", "-o", rigid)
    convert("-o", stretched)

    def channel_counts(path):
        return [
            int(line.split()[1])
            for line in path.read_text().splitlines()
            if line.strip().startswith("CHANNELS")
        ]

    assert channel_counts(rigid) == [6] + [3] * 9
    assert channel_counts(stretched).count(6) > 1
