"""Contacts on the exact path (issue 13 item 4): feet pinned by two-bone IK after the match."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES
from scipy.spatial.transform import Rotation

from sketchanim.cli.main import cli
from sketchanim.engine.contacts import BLEND_SECONDS, contact_weights
from sketchanim.engine.errors import InputError
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import ConvertResult, convert_sketch
from sketchanim.engine.skeleton import Skeleton, world_matrices
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import decode_sketch_json, read_sketch_json

HUMANOID = FIXTURES / "characters" / "humanoid.glb"
PLANTED = FIXTURES / "strokes" / "humanoid_planted.json"
KEYS = FIXTURES / "strokes" / "humanoid_keys.json"
FEET = ("mixamorig:LeftFoot", "mixamorig:RightFoot")


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return read_character_gltf(HUMANOID).skeleton


@pytest.fixture(scope="module")
def planted(skeleton: Skeleton) -> tuple[ConvertResult, ConvertResult]:
    """The fixture converted with its contacts and without them."""
    sketch = read_sketch_json(PLANTED)
    assert [c.joint for c in sketch.contacts] == list(FEET)
    pinned = convert_sketch(sketch, skeleton)
    free = convert_sketch(dataclasses.replace(sketch, contacts=()), skeleton)
    return pinned, free


def positions(skeleton: Skeleton, result: ConvertResult) -> np.ndarray:
    clip = result.clip
    return world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[..., :3, 3]


def limb_joints(skeleton: Skeleton) -> set[int]:
    """The feet and the two bones above each: the joints the IK may turn."""
    out = set()
    for foot in FEET:
        j = skeleton.index(foot)
        out |= {j, int(skeleton.parents[j]), int(skeleton.parents[skeleton.parents[j]])}
    return out


def test_pinned_feet_hold_their_world_position_while_the_hips_move(skeleton, planted) -> None:
    pinned, free = planted
    assert pinned.warnings == ()
    height = np.ptp(skeleton.rest_positions()[:, 1])
    times = pinned.clip.times
    inside = (times >= 0.3 - 1e-9) & (times <= 1.6 + 1e-9)
    hips = positions(skeleton, free)[inside, skeleton.index("mixamorig:Hips")]
    assert np.ptp(hips, axis=0).max() > 0.05 * height  # the line drives the body
    for foot in FEET:
        j = skeleton.index(foot)
        held = positions(skeleton, pinned)[inside, j]
        loose = positions(skeleton, free)[inside, j]
        assert np.abs(held - held[0]).max() < 1e-4 * height
        assert np.abs(loose - loose[0]).max() > 0.05 * height  # it would slide without
        # The orientation is held too.
        clip = pinned.clip
        world = world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)
        turns = (
            Rotation.from_matrix(world[inside, j, :3, :3])
            * Rotation.from_matrix(world[inside, j, :3, :3][0]).inv()
        )
        assert turns.magnitude().max() < 1e-9


def test_bone_lengths_are_kept(skeleton, planted) -> None:
    pinned, free = planted
    parents = skeleton.parents
    child = np.flatnonzero(parents >= 0)
    for result in planted:
        assert np.array_equal(result.clip.translations, free.clip.translations)
    held, loose = positions(skeleton, pinned), positions(skeleton, free)
    held_len = np.linalg.norm(held[:, child] - held[:, parents[child]], axis=-1)
    loose_len = np.linalg.norm(loose[:, child] - loose[:, parents[child]], axis=-1)
    np.testing.assert_allclose(held_len, loose_len, rtol=0, atol=1e-12)


def test_only_the_limbs_change(skeleton, planted) -> None:
    pinned, free = planted
    limbs = sorted(limb_joints(skeleton))
    others = [j for j in range(skeleton.n_joints) if j not in limbs]
    assert np.array_equal(pinned.clip.rotations[:, others], free.clip.rotations[:, others])
    assert np.array_equal(pinned.clip.scales, free.clip.scales)
    # The line's own joints (head to hips) are where the strokes put them.
    spine = [j for j in range(skeleton.n_joints) if not set(skeleton.ancestors(j)) & set(limbs)]
    assert skeleton.index("mixamorig:Head") in spine
    np.testing.assert_allclose(
        positions(skeleton, pinned)[:, spine], positions(skeleton, free)[:, spine], atol=1e-12
    )
    # Outside the intervals and their blends, nothing at all changes.
    weights = contact_weights(pinned.clip.times, 0.3, 1.6)
    away = weights == 0.0
    assert away.sum() >= 4
    assert np.array_equal(pinned.clip.rotations[away], free.clip.rotations[away])
    assert not np.array_equal(pinned.clip.rotations[~away], free.clip.rotations[~away])


def test_no_joint_pops_at_the_interval_ends(planted) -> None:
    pinned, free = planted
    clip = pinned.clip
    q = clip.rotations
    n_joints = q.shape[1]
    before = Rotation.from_quat(q[:-1].reshape(-1, 4))
    after = Rotation.from_quat(q[1:].reshape(-1, 4))
    steps = (after * before.inv()).magnitude().reshape(-1, n_joints)
    ends = np.flatnonzero(
        (np.abs(clip.times[:-1] - 0.3) <= BLEND_SECONDS + 0.05)
        | (np.abs(clip.times[:-1] - 1.6) <= BLEND_SECONDS + 0.05)
    )
    assert len(ends) >= 8
    assert np.degrees(steps[ends]).max() < 90.0
    # Stronger than the bound: the blend keeps every turn per frame small.
    assert np.degrees(steps).max() < 15.0


def test_the_weight_eases_in_and_out() -> None:
    times = np.array([0.0, 0.2, 0.25, 0.3, 1.0, 1.7, 1.75, 1.8, 2.0])
    np.testing.assert_allclose(
        contact_weights(times, 0.3, 1.7), [0, 0, 0.5, 1, 1, 1, 0.5, 0, 0], atol=1e-12
    )


def test_no_contacts_is_the_exact_match_bit_for_bit(tmp_path: Path) -> None:
    doc = json.loads(KEYS.read_text())
    (tmp_path / "empty").mkdir()
    (tmp_path / "none").mkdir()
    empty = tmp_path / "empty" / KEYS.name  # the same name: the output records it
    empty.write_text(json.dumps({**doc, "contacts": []}))
    outputs = []
    for source in (KEYS, empty):
        out = tmp_path / ("empty" if source == empty else "none") / "out.glb"
        result = run("convert", source, "-c", HUMANOID, "-o", out)
        assert result.exit_code == 0, result.output
        outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1]


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize(
    ("contact", "message"),
    [
        (
            {"joint": "LeftFot", "from": 0.0, "to": 1.0},
            "contacts[0].joint: unknown joint 'LeftFot'; closest: mixamorig:LeftFoot",
        ),
        (
            {"joint": "mixamorig:Hips", "from": 0.0, "to": 1.0},
            "contacts[0].joint: joint 'mixamorig:Hips' has fewer than two bones above it",
        ),
        (
            {"joint": "mixamorig:RightFoot", "from": 1.0, "to": 9.0},
            "contacts[0].to: the interval 1 to 9 s is outside the clip (0 to 2 s)",
        ),
        (
            {"joint": "mixamorig:RightFoot", "from": 1.0, "to": 0.5},
            "contacts[0].to: must be after 'from' (1 s)",
        ),
        (
            {"joint": "mixamorig:RightFoot", "from": -1.0, "to": 0.5},
            "contacts[0].from: must not be negative",
        ),
        (
            {"joint": "mixamorig:RightFoot", "from": 0.0, "to": 0.5, "at": 1},
            "contacts[0]: unknown field 'at'",
        ),
    ],
)
def test_a_bad_contact_is_refused_naming_it(tmp_path: Path, contact, message) -> None:
    doc = json.loads(KEYS.read_text())
    source = tmp_path / "bad.json"
    source.write_text(json.dumps({**doc, "contacts": [contact]}))
    out = tmp_path / "out.glb"
    result = run("convert", source, "-c", HUMANOID, "-o", out)
    assert result.exit_code == 3
    assert f"{source}: {message}" in result.output
    assert "Traceback" not in result.output
    assert not out.exists()


def test_contacts_must_be_a_list() -> None:
    doc = json.loads(KEYS.read_text())
    with pytest.raises(InputError, match="'contacts' must be a list") as err:
        decode_sketch_json(json.dumps({**doc, "contacts": {"joint": "x"}}))
    assert err.value.where == "contacts"


def test_a_contact_overrides_a_line_that_drives_the_leg(skeleton) -> None:
    """humanoid_keys.json: the right line runs from the hips to the right foot; pinned from
    1.4 s to 1.8 s, the foot holds while the hips move and the rest of the body is kept."""
    doc = json.loads(KEYS.read_text())
    doc["contacts"] = [{"joint": "mixamorig:RightFoot", "from": 1.4, "to": 1.8}]
    pinned = convert_sketch(decode_sketch_json(json.dumps(doc)), skeleton)
    free = convert_sketch(read_sketch_json(KEYS), skeleton)
    assert pinned.warnings == free.warnings
    height = np.ptp(skeleton.rest_positions()[:, 1])
    times = pinned.clip.times
    inside = (times >= 1.4 - 1e-9) & (times <= 1.8 + 1e-9)
    foot = skeleton.index("mixamorig:RightFoot")
    held = positions(skeleton, pinned)[inside, foot]
    assert np.abs(held - held[0]).max() < 1e-4 * height
    loose = positions(skeleton, free)[inside, foot]
    assert np.abs(loose - loose[0]).max() > 0.02 * height
    limb = {foot, int(skeleton.parents[foot]), int(skeleton.parents[skeleton.parents[foot]])}
    others = [j for j in range(skeleton.n_joints) if j not in limb]
    assert np.array_equal(pinned.clip.rotations[:, others], free.clip.rotations[:, others])
    q = pinned.clip.rotations
    steps = (
        (Rotation.from_quat(q[1:].reshape(-1, 4)) * Rotation.from_quat(q[:-1].reshape(-1, 4)).inv())
        .magnitude()
        .reshape(-1, q.shape[1])
    )
    assert np.degrees(steps).max() < 90.0


@pytest.mark.parametrize("stretch", ["scale", "off"])
def test_the_pin_holds_under_every_stretch_mode(skeleton, stretch) -> None:
    """Under ``scale`` a bone's world length follows its parent's scale as it turns; the
    IK's passes still land the foot on its pin."""
    result = convert_sketch(read_sketch_json(PLANTED), skeleton, ConvertOptions(stretch=stretch))
    assert result.warnings == ()
    height = np.ptp(skeleton.rest_positions()[:, 1])
    times = result.clip.times
    inside = (times >= 0.3 - 1e-9) & (times <= 1.6 + 1e-9)
    for foot in FEET:
        held = positions(skeleton, result)[inside, skeleton.index(foot)]
        assert np.abs(held - held[0]).max() < 1e-4 * height
