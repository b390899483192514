"""Twist cans (§4.3.1, §5.3.3) and the differential twist of eq 5.12 in the exact matcher."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import FIXTURES
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from support import (
    bend_polyline,
    curve_stroke,
    joint_positions,
    key_stroke,
    rest_line_pixels,
    skeleton_from_positions,
    sketch_of,
    timed,
    winding,
)

from sketchanim.engine.errors import InputError
from sketchanim.engine.keyframes import interpolate_hermite
from sketchanim.engine.pipeline import convert_sketch, line_curve, twist_field
from sketchanim.engine.skeleton import world_matrices
from sketchanim.engine.twist import TwistCan, key_twist_field, twist_profile
from sketchanim.engine.view import framing_view
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import read_sketch_json


def cans(*pairs, u=None):
    return tuple(TwistCan(s=s, angle=math.radians(a), u=u) for s, a in pairs)


def world_rotations(skeleton, clip):
    """Orthonormal world rotations ``(T, J, 3, 3)`` of a clip (scales divided out)."""
    linear = world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[..., :3, :3]
    return linear / np.linalg.norm(linear, axis=-2, keepdims=True)


def turn_between(before, after):
    """The world rotation vectors ``(..., 3)`` taking frames ``before`` to ``after``."""
    delta = after @ np.swapaxes(before, -1, -2)
    return Rotation.from_matrix(delta.reshape(-1, 3, 3)).as_rotvec().reshape(delta.shape[:-1])


# γ(s) along a line and over time -----------------------------------------------------


def test_profile_is_exact_at_the_cans_and_held_beyond():
    s = np.linspace(0.0, 1.0, 101)
    profile = twist_profile(cans((0.2, 10.0), (0.5, 70.0), (0.9, -20.0)), s)
    assert profile[[20, 50, 90]] == pytest.approx(np.radians([10.0, 70.0, -20.0]), abs=1e-15)
    assert np.all(profile[:21] == profile[20]) and np.all(profile[90:] == profile[90])
    # C1 with zero slope at the end cans: halfway between two cans is their mean
    two = twist_profile(cans((0.0, 0.0), (1.0, 90.0)), np.array([0.5]))
    assert two[0] == pytest.approx(math.radians(45.0), abs=1e-15)
    assert np.all(twist_profile(cans((0.3, 40.0)), s) == math.radians(40.0))
    assert np.all(twist_profile((), s) == 0.0)


def test_keys_blend_with_the_hermite_basis_of_the_keys():
    s = np.linspace(0.0, 1.0, 11)
    key_times = np.array([0.0, 1.0, 3.0])
    key_cans = [cans((0.0, 0.0), (1.0, 90.0)), (), cans((0.5, -30.0))]
    times = np.linspace(-0.5, 3.5, 41)
    field = key_twist_field(key_times, key_cans, s, times)
    profiles = np.stack([twist_profile(c, s) for c in key_cans])
    assert field == pytest.approx(interpolate_hermite(key_times, profiles, times), abs=0)
    at_keys = key_twist_field(key_times, key_cans, s, key_times)
    assert at_keys == pytest.approx(profiles, abs=1e-15)
    assert np.all(key_twist_field(key_times, [(), (), ()], s, times) == 0.0)


# The twist on the skeleton ------------------------------------------------------------


@pytest.fixture(scope="module")
def bent_rig():
    """A bent chain A-B-C-D-E (not collinear at rest, random rest frames) with an off-line
    child W on C (a wing), drawn in the front view."""
    positions = np.array(
        [
            [0.0, 0.0, 0.0],
            [0.05, 0.3, 0.02],
            [0.0, 0.6, -0.03],
            [0.1, 0.85, 0.0],
            [0.05, 1.1, 0.04],
            [0.3, 0.62, 0.1],
        ]
    )
    skeleton = skeleton_from_positions(
        ["A", "B", "C", "D", "E", "W"], [-1, 0, 1, 2, 3, 2], positions, seed=3
    )
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    line, px = rest_line_pixels(skeleton, [0, 1, 2, 3, 4], view)
    return skeleton, view, line, px


def bent_keys(px, twist_last):
    first = key_stroke("k0", bend_polyline(px, curl=0.6), 0.0, start="A", end="E")
    last = key_stroke("k1", bend_polyline(px, curl=-0.5, stretch=1.3), 1.0, start="A", end="E")
    return first, dataclasses.replace(last, twist=twist_last)


def test_each_bone_turns_about_itself_by_gamma_and_joints_stay(bent_rig):
    skeleton, _, line, px = bent_rig
    plain = convert_sketch(sketch_of(*bent_keys(px, ())), skeleton)
    at_groups = cans(*zip(line.s, [0.0, 30.0, 75.0, 120.0, 150.0], strict=True))
    twisted = convert_sketch(sketch_of(*bent_keys(px, at_groups)), skeleton)
    clip0, clip1 = plain.clip, twisted.clip
    assert np.array_equal(clip0.times, clip1.times)
    # the line's joints (and every other joint's distance to its parent) are where they were
    pos0, pos1 = joint_positions(skeleton, clip0), joint_positions(skeleton, clip1)
    assert np.abs(pos1[:, :5] - pos0[:, :5]).max() < 1e-12
    # each rotated joint (and the tip E) turned about its own bone by γ(s_g, t)
    gamma = key_twist_field(
        np.array([0.0, 1.0]), [(), at_groups], line.s, clip0.times
    )  # (T, G): exact at the cans at t = 1
    turns = turn_between(world_rotations(skeleton, clip0), world_rotations(skeleton, clip1))
    for g, joint in enumerate([0, 1, 2, 3, 4]):
        end = pos0[:, joint + 1] if joint < 4 else pos0[:, 4]
        start = pos0[:, joint] if joint < 4 else pos0[:, 3]
        axis = (end - start) / np.linalg.norm(end - start, axis=1, keepdims=True)
        assert turns[:, joint] == pytest.approx(gamma[:, g, None] * axis, abs=1e-9)
    last = int(np.flatnonzero(clip0.times == 1.0)[0])
    assert np.linalg.norm(turns[last, 3]) == pytest.approx(math.radians(120.0), abs=1e-12)
    # the wing on C inherits C's turn: same world turn, same local rotation
    assert turns[:, 5] == pytest.approx(turns[:, 2], abs=1e-12)
    assert np.array_equal(clip1.rotations[:, 5], clip0.rotations[:, 5])
    assert not np.allclose(pos1[:, 5], pos0[:, 5])  # so it swings with the spine


def test_zero_twist_changes_nothing_bit_for_bit(bent_rig):
    skeleton, _, _, px = bent_rig
    plain = convert_sketch(sketch_of(*bent_keys(px, ())), skeleton).clip
    zero = convert_sketch(sketch_of(*bent_keys(px, cans((0.1, 0.0), (0.8, 0.0)))), skeleton).clip
    for name in ("times", "rotations", "translations", "scales"):
        assert np.array_equal(getattr(plain, name), getattr(zero, name))


@pytest.fixture(scope="module")
def worm():
    return read_character_gltf(FIXTURES / "characters" / "worm.glb").skeleton


def test_a_collinear_chain_takes_eq_5_12_as_the_thesis_solves_it(worm):
    """The worm's bones are collinear at rest. Each local rotation is then eq 5.12,
    ``q̂_i = q_i Q(Δγ_i, x̄)``, with ``q_i`` the solve of §5.4.1 in the twisted parent's
    frame: the rest rotation turned about the view direction ``f`` (as seen from the twisted
    parent), and ``Δγ_i = γ(s_i) − γ(s_{i−1})`` about the bone's own axis ``x̄``."""
    view = framing_view("front", worm.rest_positions(), 1000, 1000)
    path = list(range(10))
    line, px = rest_line_pixels(worm, path, view)
    spread = cans((0.0, -20.0), (0.5, 60.0), (1.0, 150.0))
    strokes = [
        key_stroke("k0", bend_polyline(px, curl=1.0), 0.0, start="Worm0", end="Worm9"),
        key_stroke("k1", bend_polyline(px, wave=0.8), 1.0, start="Worm0", end="Worm9"),
    ]
    plain = convert_sketch(sketch_of(*strokes), worm).clip
    strokes = [dataclasses.replace(k, twist=spread) for k in strokes]
    twisted = convert_sketch(sketch_of(*strokes), worm).clip
    gamma = twist_profile(spread, line.s)
    frames = world_rotations(worm, twisted)
    rest = Rotation.from_quat(worm.rotations).as_matrix()
    for joint in path:
        delta = gamma[joint] - (gamma[joint - 1] if joint else 0.0)  # Δγ_i
        q_hat = Rotation.from_quat(twisted.rotations[:, joint]).as_matrix()
        bone = twisted.translations[:, joint + 1] if joint < 9 else twisted.translations[:, 9]
        if joint == 9:  # the tip's bone is the one that reaches it, seen from its own frame
            bone = np.einsum("tji,tj->ti", q_hat, bone)
        bone = bone / np.linalg.norm(bone, axis=1, keepdims=True)
        q = q_hat @ Rotation.from_rotvec(-bone * delta).as_matrix()  # undo eq 5.12's twist
        turn = Rotation.from_matrix(q @ rest[joint].T).as_rotvec()  # q_i = Q(θ, f') q_rest
        f_local = (
            view.forward
            if joint == 0
            else np.einsum("tji,j->ti", frames[:, joint - 1], view.forward)
        )
        assert np.cross(turn, f_local) == pytest.approx(np.zeros_like(turn), abs=1e-9), joint
        assert np.any(np.abs(delta) > 0.1) or joint == 0
    assert np.abs(joint_positions(worm, twisted) - joint_positions(worm, plain)).max() < 1e-12


def winding_path():
    points, times = timed(winding(), lambda a: 900.0 + 0 * a)
    return curve_stroke(points, times, "Worm0", "Worm9", behaviour="path")


def bounce_roll_bounce():
    """The fixture's bounce, roll and bounce in one stroke, in its own view."""
    sketch = read_sketch_json(FIXTURES / "strokes" / "worm_bounce_roll_bounce.json")
    return sketch.strokes[0], sketch.views


@pytest.mark.parametrize("motion", ["path", "bounce-roll-bounce"])
def test_a_space_time_curve_blends_its_cans_over_u(worm, motion):
    if motion == "path":
        stroke, views = winding_path(), {}
    else:
        stroke, views = bounce_roll_bounce()
    curve_cans = (
        TwistCan(s=0.0, angle=math.radians(10.0), u=0.2),
        TwistCan(s=1.0, angle=math.radians(50.0), u=0.2),
        TwistCan(s=0.5, angle=math.radians(-40.0), u=0.7),
    )
    plain = convert_sketch(sketch_of(stroke, views=views), worm)
    result = convert_sketch(
        sketch_of(dataclasses.replace(stroke, twist=curve_cans), views=views), worm
    )
    assert np.array_equal(plain.clip.times, result.clip.times)
    curve = line_curve(result.lines[0])
    line = result.lines[0].line
    at = np.array([curve.clip_time(0.2), curve.clip_time(0.7)])
    profiles = np.stack(
        [twist_profile(curve_cans[:2], line.s), twist_profile(curve_cans[2:], line.s)]
    )
    gamma = interpolate_hermite(at, profiles, result.clip.times)  # (T, G)
    turns = turn_between(world_rotations(worm, plain.clip), world_rotations(worm, result.clip))
    pos = joint_positions(worm, plain.clip)
    assert np.abs(joint_positions(worm, result.clip) - pos).max() < 1e-12
    for g in range(10):
        a, b = (g, g + 1) if g < 9 else (8, 9)
        axis = pos[:, b] - pos[:, a]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        assert turns[:, g] == pytest.approx(gamma[:, g, None] * axis, abs=1e-9)
    # at the clip times of the cans' u the field is the cans' own profile
    field = twist_field(result.lines[0], line.s, at)
    assert field == pytest.approx(profiles, abs=1e-15)
    assert field[1] == pytest.approx(np.full(10, math.radians(-40.0)), abs=1e-15)
    assert abs(gamma).max() > 0.5


def test_cans_must_fit_their_stroke(bent_rig):
    skeleton, _, _, px = bent_rig
    first, last = bent_keys(px, (TwistCan(s=0.5, angle=1.0, u=0.3),))
    with pytest.raises(InputError) as err:
        convert_sketch(sketch_of(first, last), skeleton)
    assert str(err.value) == (
        "stroke 'k1': twist can 0 (s 0.5) gives 'u', which only a space-time curve's cans "
        "take; this stroke is a key line"
    )
    first, last = bent_keys(px, cans((0.5, 10.0), (0.5, 20.0)))
    with pytest.raises(InputError) as err:
        convert_sketch(sketch_of(first, last), skeleton)
    assert str(err.value) == (
        "stroke 'k1': twist can 1 is at s 0.5 like an earlier can of the stroke; give each "
        "place one angle"
    )


def test_other_lines_keep_their_strokes_and_joints_off_lines_inherit():
    """The humanoid's three lines; cans on the primary Head-to-LeftFoot line only. Every
    line's joints stay where the untwisted solve put them (the secondary leg and arms lines
    still follow their strokes, the thigh offset from the hips stays), and the toes, off
    every line, turn with the foot they hang from."""
    sketch = read_sketch_json(FIXTURES / "strokes" / "humanoid_keys.json")
    skeleton = read_character_gltf(FIXTURES / "characters" / "humanoid.glb").skeleton
    plain = convert_sketch(sketch, skeleton)
    spread = cans((0.0, 0.0), (0.5, 60.0), (1.0, -30.0))
    strokes = tuple(
        dataclasses.replace(s, twist=spread) if s.id.startswith("left") else s
        for s in sketch.strokes
    )
    twisted = convert_sketch(dataclasses.replace(sketch, strokes=strokes), skeleton)
    assert [p.line.label for p in twisted.lines][0] == "mixamorig:Head:mixamorig:LeftFoot"
    pos0, pos1 = joint_positions(skeleton, plain.clip), joint_positions(skeleton, twisted.clip)
    on_lines = sorted({j for p in plain.lines for j in p.line.joints})
    assert np.abs(pos1[:, on_lines] - pos0[:, on_lines]).max() < 1e-12
    frames0, frames1 = (
        world_rotations(skeleton, plain.clip),
        world_rotations(skeleton, twisted.clip),
    )
    for name in ("mixamorig:RightUpLeg", "mixamorig:RightLeg", "mixamorig:LeftArm"):
        j = skeleton.index(name)
        assert frames1[:, j] == pytest.approx(frames0[:, j], abs=1e-12), name
    foot, toe = skeleton.index("mixamorig:LeftFoot"), skeleton.index("mixamorig:LeftToeBase")
    turns = turn_between(frames0, frames1)
    assert turns[:, toe] == pytest.approx(turns[:, foot], abs=1e-12)
    assert np.linalg.norm(turns[:, foot], axis=1).max() == pytest.approx(math.radians(30.0))
    assert np.array_equal(twisted.clip.rotations[:, toe], plain.clip.rotations[:, toe])


def test_a_fast_twist_is_sampled_finely_enough_to_play_the_right_way(bent_rig):
    """Three turns of the head in a third of a second: samples are added so no bone turns
    about itself more than 45° from one to the next (a player interpolating the rotations
    would otherwise take the short way round, backwards)."""
    skeleton, _, line, px = bent_rig
    first = key_stroke("k0", bend_polyline(px, curl=0.6), 0.0, start="A", end="E")
    last = key_stroke("k1", bend_polyline(px, curl=0.6), 1 / 3, start="A", end="E")
    last = dataclasses.replace(last, twist=cans((0.0, 0.0), (1.0, 1080.0)))
    plain = convert_sketch(sketch_of(first, dataclasses.replace(last, twist=())), skeleton)
    result = convert_sketch(sketch_of(first, last), skeleton)
    assert len(plain.clip.times) == 11 and len(result.clip.times) > 11
    gamma = key_twist_field(np.array([0.0, 1 / 3]), [(), last.twist], line.s, result.clip.times)
    assert np.degrees(np.abs(np.diff(gamma, axis=0))).max() <= 45.0
    assert np.degrees(gamma[-1, -1]) == pytest.approx(1080.0)


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(
        st.tuples(st.floats(0.0, 1.0), st.floats(-720.0, 720.0)),
        min_size=1,
        max_size=5,
        unique_by=lambda can: can[0],
    )
)
def test_any_cans_turn_each_bone_by_gamma_and_move_no_joint_of_the_line(bent_rig, drawn):
    skeleton, _, line, px = bent_rig
    twist = cans(*drawn)
    plain = convert_sketch(sketch_of(*bent_keys(px, ())), skeleton).clip
    result = convert_sketch(sketch_of(*bent_keys(px, twist)), skeleton).clip
    assert np.array_equal(plain.times, result.times)  # at most 36° a frame: none added
    pos0, pos1 = joint_positions(skeleton, plain), joint_positions(skeleton, result)
    assert np.abs(pos1[:, :5] - pos0[:, :5]).max() < 1e-9
    gamma = key_twist_field(np.array([0.0, 1.0]), [(), twist], line.s, plain.times)
    turns = turn_between(world_rotations(skeleton, plain), world_rotations(skeleton, result))
    for joint in range(5):
        a, b = (joint, joint + 1) if joint < 4 else (3, 4)
        axis = pos0[:, b] - pos0[:, a]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        # a rotation vector is the turn modulo whole turns
        wrapped = (gamma[:, joint] + np.pi) % (2 * np.pi) - np.pi
        got = np.einsum("ti,ti->t", turns[:, joint], axis)
        assert np.abs(np.sin((got - wrapped) / 2)).max() < 1e-9
        assert np.linalg.norm(turns[:, joint] - got[:, None] * axis, axis=1).max() < 1e-9


def test_a_twist_stroke_is_pointed_to_the_twist_list(bent_rig):
    """DESIGN.md's separate twist-can stroke is not read: the cans are a list on the stroke
    they turn (issue 12)."""
    skeleton, _, _, px = bent_rig
    first, last = bent_keys(px, ())
    can = dataclasses.replace(first, id="can", kind="twist", key_time=None, where="")
    with pytest.raises(InputError) as err:
        convert_sketch(sketch_of(first, last, can), skeleton)
    assert str(err.value) == (
        "stroke 'can': kind 'twist' is not supported by this version of sketchanim "
        "(supported: key, space-time, auto, wave, reference); give twist cans as a 'twist' list "
        "on the key or space-time stroke"
    )
