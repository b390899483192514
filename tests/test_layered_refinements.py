"""Every refinement of §5.3 at once (issue 12's "done when"): the dragon flies a path, its
wings flap in a loop drawn from the front, a wave travels down its tail and its body
twists as it travels (fixtures/strokes/dragon_layered.json). Each layer changes only what
it drives, and a layer made nothing (a wave of gain 0, cans of angle 0) gives the motion
without it back, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import FIXTURES

from sketchanim.engine.body_line import resolve_path
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.engine.skeleton import world_matrices
from sketchanim.engine.sketch import WAVE, Sketch
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.registry import read_sketch

LAYERED = FIXTURES / "strokes" / "dragon_layered.json"


@pytest.fixture(scope="module")
def dragon():
    return read_character_gltf(FIXTURES / "characters" / "dragon.glb").skeleton


@pytest.fixture(scope="module")
def sketch():
    return read_sketch(LAYERED)


def clip_of(sketch: Sketch, skeleton):
    return convert_sketch(sketch, skeleton).clip


def arrays(clip):
    return (clip.times, clip.rotations, clip.translations, clip.scales)


def with_strokes(sketch: Sketch, change) -> Sketch:
    strokes = tuple(s for s in map(change, sketch.strokes) if s is not None)
    return dataclasses.replace(sketch, strokes=strokes)


def assert_same(a, b):
    for x, y in zip(arrays(a), arrays(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_the_layered_dragon_moves_with_every_layer(sketch, dragon):
    kinds = [s.kind for s in sketch.strokes]
    assert kinds == ["space-time", "key", "key", WAVE]
    assert sketch.strokes[0].twist and sketch.strokes[1].loop
    clip = clip_of(sketch, dragon)
    for values in arrays(clip):
        assert np.all(np.isfinite(values))
    # The wings' loop spans the whole clip: the path's 3.29 s, not the keys' 0.25 s.
    assert clip.times[-1] == pytest.approx(3.291, abs=1e-3)


def test_a_wave_of_gain_0_is_no_wave(sketch, dragon):
    silent = with_strokes(
        sketch, lambda s: dataclasses.replace(s, gain=0.0) if s.kind == WAVE else s
    )
    without = with_strokes(sketch, lambda s: None if s.kind == WAVE else s)
    assert_same(clip_of(silent, dragon), clip_of(without, dragon))


def test_cans_of_angle_0_are_no_twist(sketch, dragon):
    def untwisted(stroke):
        cans = tuple(dataclasses.replace(c, angle=0.0) for c in stroke.twist)
        return dataclasses.replace(stroke, twist=cans)

    def unturned(stroke):
        return dataclasses.replace(stroke, twist=())

    assert_same(
        clip_of(with_strokes(sketch, untwisted), dragon),
        clip_of(with_strokes(sketch, unturned), dragon),
    )


def test_the_wave_moves_the_tail_and_keeps_the_rest_of_the_flight_line(sketch, dragon):
    layered = clip_of(sketch, dragon)
    without_wave = clip_of(with_strokes(sketch, lambda s: None if s.kind == WAVE else s), dragon)
    flight = resolve_path(dragon, sketch.strokes[0].body_line, sketch.body_lines)
    tail = resolve_path(dragon, sketch.strokes[3].body_line, sketch.body_lines)
    front = [j for j in flight if j not in tail[1:]]  # the head to the hips
    world = [positions(dragon, c) for c in (layered, without_wave)]
    np.testing.assert_allclose(world[0][:, front], world[1][:, front], atol=1e-9)
    moved = np.linalg.norm(world[0][:, tail[1:]] - world[1][:, tail[1:]], axis=-1)
    assert moved.max() > 0.05 * dragon_length(dragon, flight)  # a wave one can see


def positions(skeleton, clip):
    return world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[..., :3, 3]


def dragon_length(skeleton, path):
    rest = skeleton.rest_positions()
    return float(np.linalg.norm(np.diff(rest[path], axis=0), axis=-1).sum())
