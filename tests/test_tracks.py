"""Tracks (issue 13 item 2, thesis §4.3): keys whose body lines change, Ω(t) between keys.

The fixture ``humanoid_track.json`` puts five keys on one track: the head down the left
leg kicked out, down the right leg kicked out, the left again, then the raised left hand
down the left leg and the raised right hand down it (0.6 s apart, 30 fps).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES
from hypothesis import given, settings
from hypothesis import strategies as st
from support import joint_positions, matched_segment_errors

from sketchanim.cli.main import cli
from sketchanim.engine import tracks
from sketchanim.engine.body_line import joint_samples
from sketchanim.engine.errors import InputError
from sketchanim.engine.options import DEFAULT_LINE_SAMPLES, ConvertOptions
from sketchanim.engine.pipeline import (
    ConvertResult,
    convert_sketch,
    key_line_points,
    line_parameters,
    track_motion,
)
from sketchanim.engine.tracks import fast_turns, match_tracks, span_points, track_states
from sketchanim.formats.registry import read_character, read_sketch
from sketchanim.formats.strokes_json import decode_sketch_json, stroke_schema
from sketchanim.formats.strokes_svg import decode_sketch_svg

TRACK = FIXTURES / "strokes" / "humanoid_track.json"
HUMANOID = FIXTURES / "characters" / "humanoid.glb"
DRAGON = FIXTURES / "characters" / "dragon.glb"


@pytest.fixture(scope="module")
def skeleton():
    return read_character(HUMANOID).skeleton


@pytest.fixture(scope="module")
def result(skeleton) -> ConvertResult:
    return convert_sketch(read_sketch(TRACK), skeleton)


def _doc() -> dict:
    return json.loads(TRACK.read_text(encoding="utf-8"))


def _convert(doc: dict, skeleton, **options) -> ConvertResult:
    return convert_sketch(decode_sketch_json(json.dumps(doc)), skeleton, ConvertOptions(**options))


def _key_frame(result: ConvertResult, time: float) -> int:
    """The frame of a key: its time, or the grid frame within 0.1 ms of it."""
    frame = int(np.argmin(np.abs(result.clip.times - time)))
    assert abs(result.clip.times[frame] - time) <= 1e-4
    return frame


# At the keys and between them ---------------------------------------------------------


def test_each_key_matches_its_own_body_line_exactly(result, skeleton) -> None:
    """At its time each key's own line is matched as any key line is: every matched
    segment's projected direction and length are the drawn key's, the root on the stroke."""
    planned = result.lines[0]
    assert planned.track is not None and planned.track.name == "dance"
    assert planned.track.labels == (
        "mixamorig:Head:mixamorig:LeftFoot",
        "mixamorig:Head:mixamorig:RightFoot",
        "mixamorig:LeftHand:mixamorig:LeftFoot",
        "mixamorig:RightHand:mixamorig:LeftFoot",
    )
    positions = joint_positions(skeleton, result.clip)
    for key in planned.track.keys:
        line = key.line
        s = line_parameters(line, DEFAULT_LINE_SAMPLES)
        drawn = key_line_points(key.stroke, line, s)[joint_samples(line, s)]
        frame = _key_frame(result, key.time)
        pixels = planned.view.project(positions[frame][[g[0] for g in line.groups]])
        error = matched_segment_errors(line, pixels, drawn)
        assert error.angle_deg < 1e-9, key.stroke.id
        assert error.length_rel < 1e-12, key.stroke.id
        assert error.root_px < 1e-9, key.stroke.id


def test_shared_bones_follow_the_interpolated_line_between_keys(result, skeleton) -> None:
    """Strictly between two keys the bones both keys match (Ω(t_k) ∩ Ω(t_{k+1})) follow the
    interpolated shared line exactly; the hips, which the offset rule turns for the spine
    in one reaching key and for the thigh in the other, are eased instead."""
    planned = result.lines[0]
    motion = track_motion(planned, skeleton, DEFAULT_LINE_SAMPLES, (0.5, 2.0), None)
    positions = joint_positions(skeleton, result.clip)
    names = skeleton.names
    constrained = []
    for k, span in enumerate(motion.spans):
        t0, t1 = planned.track.keys[k].time, planned.track.keys[k + 1].time
        frames = np.flatnonzero((result.clip.times > t0 + 1e-3) & (result.clip.times < t1 - 1e-3))
        assert len(frames) >= 15
        targets = span_points(motion, k, result.clip.times[frames])
        for i, frame in enumerate(frames):
            pixels = planned.view.project(positions[frame][[g[0] for g in span.line.groups]])
            error = matched_segment_errors(span.line, pixels, targets[i])
            assert error.angle_deg < 1e-9 and error.length_rel < 1e-12 and error.root_px < 1e-9
        constrained.append({names[j].split(":")[1] for j in span.constrained})
    spine = {"Hips", "Spine", "Spine1", "Spine2", "Neck"}
    assert constrained[:3] == [spine, spine, {"Hips", "Spine", "Spine1", "LeftUpLeg", "LeftLeg"}]
    assert constrained[3] == {"Spine", "Spine1", "LeftUpLeg", "LeftLeg"}  # not the hips


def _gaps_at_keys(skeleton, motion, delta: float) -> np.ndarray:
    """How far (degrees, every joint's local rotation) the pose ``delta`` seconds before and
    after each key is from the key's pose: ``(2, M)``, inner keys only on the side with a
    span. ``delta`` is past the 0.1 ms within which a frame is the key's."""
    key_times = motion.track.times
    times = np.sort(np.concatenate([key_times - delta, key_times, key_times + delta]))
    pose = match_tracks(skeleton, [motion], times)
    at_keys = pose.rotations[1::3]
    gaps = []
    for side in (0, 2):
        dot = np.abs(np.sum(pose.rotations[side::3] * at_keys, axis=-1))
        gaps.append(np.degrees(2 * np.arccos(np.minimum(dot, 1.0))).max(axis=1))
    return np.array(gaps)


def test_continuous_at_every_key(result, skeleton) -> None:
    """Just past each key, into the span before or after it, the pose tends to the key's
    as the step shrinks (no switch pops): within 1000°/s times the step, and ten times
    closer for a step ten times shorter."""
    planned = result.lines[0]
    motion = track_motion(planned, skeleton, DEFAULT_LINE_SAMPLES, (0.5, 2.0), None)
    after = track_states(planned.track.times, planned.track.times + 2e-4)
    assert after.tolist() == [1, 3, 5, 7, 8]  # in the span after each key (the last holds)
    coarse, fine = _gaps_at_keys(skeleton, motion, 2e-3), _gaps_at_keys(skeleton, motion, 2e-4)
    assert coarse.max() < 2.0 and fine.max() < 0.2
    moving = coarse > 1e-3
    assert np.all(fine[moving] < 0.15 * coarse[moving])


def _largest_key_to_key_turn(result: ConvertResult) -> tuple[float, int]:
    """The largest turn of any joint's local rotation between two consecutive keys, degrees,
    and the fewest frames between two keys."""
    frames = [_key_frame(result, t) for t in result.lines[0].track.times]
    rotations = result.clip.rotations
    turns = [
        fast_turns(rotations[[a, b]], range(rotations.shape[1])).max()
        for a, b in zip(frames[:-1], frames[1:], strict=True)
    ]
    return max(turns), min(b - a for a, b in zip(frames[:-1], frames[1:], strict=True))


def test_no_joint_turns_fast_at_a_switch_and_the_naive_switch_would(
    result, skeleton, monkeypatch
) -> None:
    """The fastest turn the keys ask for: the largest change of a joint between two keys'
    poses (the raised arm's shoulder, 55°) along the smoothstep, whose steepest slope is 1.5,
    over the 18 frames between keys: 1.5 × 55° / 18 ≈ 4.6° a frame. No joint turns faster
    than twice that (9°, 280°/s) in any frame. The naive Ω(t) — the shared bones matched,
    the joints leaving the line dropped to their rest pose — turns a leg or an arm by its
    whole key pose (28° to 55°) in the frame after each key."""
    asked, between = _largest_key_to_key_turn(result)
    assert between == 18 and 50.0 < asked < 60.0
    bound = 2.0 * 1.5 * asked / between
    turns = fast_turns(result.clip.rotations, range(skeleton.n_joints))
    assert turns.max() <= bound, turns.max()
    assert turns.max() >= 1.5 * asked / between * 0.9  # the eased shoulder reaches it

    eased = tracks.eased_joints

    def dropped(*args, **kwargs):  # every eased joint held at rest instead
        e = eased(*args, **kwargs)
        return tracks.EasedJoints(e.axis, e.line, held=e.held | frozenset(e.angles))

    monkeypatch.setattr(tracks, "eased_joints", dropped)
    naive = convert_sketch(read_sketch(TRACK), skeleton)
    naive_turns = fast_turns(naive.clip.rotations, range(skeleton.n_joints))
    assert naive_turns.max() > 5 * bound
    assert np.count_nonzero(naive_turns > bound) >= 4  # at every switch but one


def test_a_joint_leaving_the_line_eases_to_its_rest_pose(result, skeleton) -> None:
    """The left thigh, kicked out at 0 s, is off the line at 0.6 s: its rest rotation
    there, half way at 0.3 s (the smoothstep's middle), and never beyond either."""
    thigh = skeleton.names.index("mixamorig:LeftUpLeg")
    rest = skeleton.rotations[thigh]
    times = result.clip.times
    rotations = result.clip.rotations[:, thigh]

    def from_rest(q: np.ndarray) -> np.ndarray:
        return np.degrees(2 * np.arccos(np.minimum(np.abs(q @ rest), 1.0)))

    kicked = from_rest(rotations[_key_frame(result, 0.0)])
    assert kicked > 20.0
    assert from_rest(rotations[_key_frame(result, 0.6)]) < 1e-6
    assert abs(from_rest(rotations[np.argmin(np.abs(times - 0.3))]) - kicked / 2) < 1e-6
    between = (times > 0.0) & (times < 0.6)
    assert np.all(np.diff(from_rest(rotations[between])) < 0)  # straight back, no swing
    # it sets off slowly (the smoothstep's zero slope): its first frame's turn is under a
    # quarter of its mean turn a frame, 3(1/18)² − 2(1/18)³ of the way, not 1/18
    assert kicked - from_rest(rotations[1]) < 0.25 * kicked / 18


def test_track_states() -> None:
    keys = np.array([0.0, 0.6, 1.2])
    times = np.array([-1.0, 0.0, 0.3, 0.6 - 5e-5, 0.6, 0.9, 1.2, 9.0])
    assert track_states(keys, times).tolist() == [0, 0, 1, 2, 2, 3, 4, 4]


LEG_LINES = (
    ("mixamorig:Head", "mixamorig:LeftFoot", "mixamorig:LeftUpLeg"),
    ("mixamorig:Head", "mixamorig:RightFoot", "mixamorig:RightUpLeg"),
    ("mixamorig:LeftHand", "mixamorig:LeftFoot", "mixamorig:LeftShoulder"),
)


def _kicked(skeleton, line: int, angle: float, lean: float, time: float, index: int) -> dict:
    """A key of line ``LEG_LINES[line]``: its rest projection with the limb beyond the
    joint turned by ``angle`` and the whole leaning by ``lean`` (radians), drawn in 0.2 s."""
    from sketchanim.engine.body_line import plan_body_line, resolve_path
    from sketchanim.engine.sketch import BodyLineRef
    from sketchanim.engine.view import framing_view

    start, end, joint = LEG_LINES[line]
    rest = skeleton.rest_positions()
    view = framing_view("front", rest, 1000, 1000)
    ref = BodyLineRef(from_joint=start, to_joint=end)
    body = plan_body_line(skeleton, resolve_path(skeleton, ref, {}), view, rest)
    px = view.project(rest[[g[0] for g in body.groups]])
    g = next(i for i, m in enumerate(body.groups) if skeleton.names[m[0]] == joint)
    part = slice(g + 1, None) if line < 2 else slice(0, g)  # a leg, or the arm
    for where, turn, about in ((part, angle, px[g].copy()), (slice(None), lean, px[-1].copy())):
        c, s = np.cos(turn), np.sin(turn)
        px[where] = (px[where] - about) @ np.array([[c, s], [-s, c]]) + about
    times = np.linspace(10.0 * index, 10.0 * index + 0.2, len(px))
    rows = [[float(x), float(y), float(t)] for (x, y), t in zip(px, times, strict=True)]
    return {
        "id": f"k{index}",
        "kind": "key",
        "track": "t",
        "key_time": time,
        "body_line": {"from": start, "to": end},
        "points": rows,
    }


@settings(max_examples=12, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 2),
            st.floats(-1.2, 1.2),
            st.floats(-0.4, 0.4),
            st.floats(0.1, 1.0),
        ),
        min_size=2,
        max_size=4,
    )
)
def test_any_track_meets_its_keys_and_is_continuous_at_them(keys) -> None:
    """Any keys on the three lines through the hips, in any order and spacing: each key's
    own line is matched exactly at its time, and the pose either side of a key is its."""
    skeleton = read_character(HUMANOID).skeleton
    times = np.cumsum([0.0, *(gap for *_, gap in keys[1:])])
    doc = {
        "format": "sketchanim.strokes",
        "version": 1,
        "strokes": [
            _kicked(skeleton, line, angle, lean, float(t), i)
            for i, ((line, angle, lean, _), t) in enumerate(zip(keys, times, strict=True))
        ],
    }
    result = _convert(doc, skeleton)
    planned = result.lines[0]
    positions = joint_positions(skeleton, result.clip)
    for key in planned.track.keys:
        s = line_parameters(key.line, DEFAULT_LINE_SAMPLES)
        drawn = key_line_points(key.stroke, key.line, s)[joint_samples(key.line, s)]
        frame = _key_frame(result, key.time)
        pixels = planned.view.project(positions[frame][[g[0] for g in key.line.groups]])
        error = matched_segment_errors(key.line, pixels, drawn)
        assert error.angle_deg < 1e-7 and error.length_rel < 1e-9 and error.root_px < 1e-7
    motion = track_motion(planned, skeleton, DEFAULT_LINE_SAMPLES, (0.5, 2.0), None)
    assert _gaps_at_keys(skeleton, motion, 1e-3).max() < 1.0  # degrees: under 1000°/s


# Other lines and options --------------------------------------------------------------


def _dragon_doc() -> dict:
    """The dragon seen from the side: a track from the head to the tail, then from the
    left front foot to the tail, then the head again; and its wing line from the front,
    rooted on the spine the track turns."""
    side = json.loads((FIXTURES / "strokes" / "dragon_side.json").read_text(encoding="utf-8"))
    doc = copy.deepcopy(side)
    doc["body_lines"]["leg"] = {"from": "LeftFrontFoot", "to": "Tail7"}
    body = [s for s in doc["strokes"] if s["body_line"] == "body"]
    for stroke in body:
        stroke["track"] = "flight"
    # the middle key from the foot: the drawn body line with its head end bent down
    middle = body[1]
    middle["body_line"] = "leg"
    points = np.array(middle["points"])
    head = points[:, 0] > np.median(points[:, 0])  # the front (head) half, seen from the side
    points[head, 1] += (points[head, 0] - np.median(points[:, 0])) * 0.9
    middle["points"] = points.round(1).tolist()
    return doc


def test_a_line_rooted_on_a_track_follows_it_at_every_frame() -> None:
    """The wing line, solved after the track and rooted on the spine it turns, matches its
    own keys' interpolation in every frame and never turns the spine: the track keeps its
    joints whichever key line is on."""
    from sketchanim.engine.pipeline import build_dynamic_lines

    dragon = read_character(DRAGON).skeleton
    result = _convert(_dragon_doc(), dragon, stretch_limits=None)
    track_line, wing = result.lines
    assert track_line.track is not None and wing.track is None
    spine3 = dragon.names.index("Spine3")
    assert result.pose.claimed[spine3] == 0
    assert set(result.pose.claimed.values()) == {0, 1}
    positions = joint_positions(dragon, result.clip)
    targets = build_dynamic_lines([wing], result.clip.times, line_samples=DEFAULT_LINE_SAMPLES)[
        0
    ].at(wing.line.s)
    rotated = {j for j, line in result.pose.claimed.items() if line == 1}
    for frame in range(result.clip.n_frames):
        pixels = wing.view.project(positions[frame][[g[0] for g in wing.line.groups]])
        error = matched_segment_errors(
            wing.line, pixels, targets[frame], primary=False, rotated=rotated
        )
        assert error.angle_deg < 1e-9 and error.length_rel < 1e-12
    turns = fast_turns(result.clip.rotations, range(dragon.n_joints))
    assert turns.max() < 10.0


@pytest.mark.parametrize("stretch", ["off", "scale"])
def test_other_stretch_modes_keep_the_keys(skeleton, stretch) -> None:
    result = _convert(_doc(), skeleton, stretch=stretch)
    assert np.all(np.isfinite(result.clip.rotations))
    turns = fast_turns(result.clip.rotations, range(skeleton.n_joints))
    assert turns.max() < 10.0
    if stretch == "off":  # rest lengths: every translation below the root as at rest
        moved = result.clip.translations[:, 1:] - skeleton.translations[1:]
        assert np.abs(moved).max() < 1e-12


def test_keys_close_together_get_samples_between(skeleton) -> None:
    """Keys 20 ms apart turn the legs by 28° and more between two of them: samples are added
    until no joint turns more than 45° from one to the next (as for lines of their own)."""
    doc = _doc()
    for stroke in doc["strokes"]:
        stroke["key_time"] = round(stroke["key_time"] / 30, 4)
    result = _convert(doc, skeleton)
    turns = fast_turns(result.clip.rotations, range(skeleton.n_joints))
    assert turns.max() <= 45.0
    frames = int(round(result.clip.duration * 30)) + 1
    assert result.clip.n_frames > frames  # samples were added between frames


def test_deterministic_and_a_file_without_track_never_takes_the_track_path(
    tmp_path, skeleton, monkeypatch
) -> None:
    first = _convert(_doc(), skeleton).clip
    again = _convert(_doc(), skeleton).clip
    assert first.rotations.tobytes() == again.rotations.tobytes()
    assert first.translations.tobytes() == again.translations.tobytes()

    from sketchanim.engine import pipeline

    plain = FIXTURES / "strokes" / "humanoid_keys.json"
    before = convert_sketch(read_sketch(plain), skeleton).clip

    def refuse(*args, **kwargs):
        raise AssertionError("a file without a track took the track path")

    monkeypatch.setattr(pipeline, "match_tracks", refuse)
    monkeypatch.setattr(pipeline, "track_motion", refuse)
    after = convert_sketch(read_sketch(plain), skeleton).clip
    assert after.rotations.tobytes() == before.rotations.tobytes()
    assert after.translations.tobytes() == before.translations.tobytes()


def test_a_track_of_one_key_holds_it(skeleton) -> None:
    doc = _doc()
    doc["strokes"] = doc["strokes"][1:2]
    result = _convert(doc, skeleton)
    assert result.clip.n_frames == 19  # 0 to its key time, 0.6 s, every frame its pose
    rotations = result.clip.rotations
    np.testing.assert_array_equal(rotations, np.broadcast_to(rotations[0], rotations.shape))
    plain = copy.deepcopy(doc)
    del plain["strokes"][0]["track"]  # the same key on no track: the same pose
    alone = _convert(plain, skeleton).clip
    np.testing.assert_allclose(result.clip.rotations, alone.rotations, atol=1e-12)
    np.testing.assert_allclose(result.clip.translations, alone.translations, atol=1e-12)


def test_a_key_stretched_too_far_is_held_with_a_warning(skeleton) -> None:
    """A key three times its body line's length is held within the stretch limits, as a
    dynamic line is, with a warning naming the key and its track."""
    doc = _doc()
    points = np.array(doc["strokes"][1]["points"])
    points[:, :2] = points[0, :2] + 3.0 * (points[:, :2] - points[0, :2])
    doc["strokes"][1]["points"] = points.tolist()
    result = _convert(doc, skeleton)
    (said,) = [w for w in result.warnings if "stretch-limits" in w]
    assert said.startswith("stroke 'right1' (strokes[1]) (track 'dance'): the stroke asks for ")
    assert said.endswith(
        "times the length of body line mixamorig:Head:mixamorig:RightFoot; held within 0.5 "
        "to 2 (--stretch-limits)"
    )
    from sketchanim.engine.pipeline import body_line_lengths

    key = result.lines[0].track.keys[1]
    lengths = body_line_lengths(skeleton, result.clip, list(key.line.joints))
    rest = skeleton.rest_positions()[list(key.line.joints)]
    assert (
        lengths[_key_frame(result, 0.6)] < 2.0 * np.linalg.norm(np.diff(rest, axis=0), axis=1).sum()
    )


def test_a_reference_maps_a_track_key_line(skeleton) -> None:
    """A reference drawn over the rest pose for one of a track's body lines (eq 3.4) maps
    that key's line: a reference running on 100 px above the head moves every joint's
    parameter down the line."""
    from sketchanim.engine.pipeline import classify_strokes
    from sketchanim.engine.view import framing_view

    doc = _doc()
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    chain = "HeadTop_End Head Neck Spine2 Spine1 Spine Hips RightUpLeg RightLeg RightFoot"
    right = [skeleton.names.index(f"mixamorig:{name}") for name in chain.split()]
    px = view.project(skeleton.rest_positions()[right])
    px[0] = px[1] + np.array([0.0, -100.0])  # beyond the head
    times = np.linspace(0.0, 0.4, len(px))
    rows = [[float(x), float(y), float(t)] for (x, y), t in zip(px, times, strict=True)]
    doc["strokes"].append({"id": "ref", "kind": "reference", "body_line": "right", "points": rows})
    plans, _ = classify_strokes(decode_sketch_json(json.dumps(doc)), skeleton)
    mapped = plans[-1].line
    assert plans[1].line is mapped  # the track's key takes the reference's mapping
    plain, _ = classify_strokes(read_sketch(TRACK), skeleton)
    assert plain[1].line.s[0] == 0.0 and mapped.s[0] > 0.05


# Files, messages and the command line -------------------------------------------------


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_convert_fixture_is_a_valid_glb_and_says_its_track(tmp_path, gltf_validator) -> None:
    out = tmp_path / "dance.glb"
    result = run("convert", TRACK, "-c", HUMANOID, "-o", out)
    assert result.exit_code == 0, result.output
    assert result.output.splitlines()[1] == (
        "  primary track 'dance' in view 'front': 5 keys on body lines "
        "mixamorig:Head:mixamorig:LeftFoot, mixamorig:Head:mixamorig:RightFoot, "
        "mixamorig:LeftHand:mixamorig:LeftFoot, mixamorig:RightHand:mixamorig:LeftFoot"
    )
    assert gltf_validator.error_codes(out) == {}
    dragon = tmp_path / "flight.json"
    dragon.write_text(json.dumps(_dragon_doc()), encoding="utf-8")
    for suffix, options in ((".glb", ["--stretch", "scale"]), (".gltf", [])):
        out = tmp_path / f"flight{suffix}"
        result = run("convert", dragon, "-c", DRAGON, "-o", out, *options)
        assert result.exit_code == 0, result.output
        assert gltf_validator.error_codes(out) == {}


def test_classify_shows_the_track_and_each_key_line(tmp_path) -> None:
    result = run("classify", TRACK, "-c", HUMANOID, "--json")
    assert result.exit_code == 0, result.output
    entries = json.loads(result.output)["strokes"]
    assert [(e["track"], e["key_time"], e["body_line"]) for e in entries] == [
        ("dance", 0.0, "mixamorig:Head:mixamorig:LeftFoot"),
        ("dance", 0.6, "mixamorig:Head:mixamorig:RightFoot"),
        ("dance", 1.2, "mixamorig:Head:mixamorig:LeftFoot"),
        ("dance", 1.8, "mixamorig:LeftHand:mixamorig:LeftFoot"),
        ("dance", 2.4, "mixamorig:RightHand:mixamorig:LeftFoot"),
    ]
    assert [e["body_line_named"] for e in entries] == [
        "left",
        "right",
        "left",
        "reach_left",
        "reach_right",
    ]
    text = run("classify", TRACK, "-c", HUMANOID).output.splitlines()
    assert text[1:3] == [
        "  stroke 'left0' (strokes[0]): key line",
        "    on track 'dance' at 0.000 s, body line mixamorig:Head:mixamorig:LeftFoot",
    ]
    alone = run("classify", TRACK).output.splitlines()  # without the character
    assert alone[4] == "    on track 'dance' at 0.600 s, body line right"


def test_json_and_svg_fields_agree_and_the_schema_knows_them() -> None:
    import jsonschema

    stroke = decode_sketch_json(TRACK.read_text(encoding="utf-8")).strokes[1]
    assert (stroke.track, stroke.kind, stroke.key_time) == ("dance", "key", 0.6)
    svg = (
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000">'
        '<path id="p" d="M 500 200 L 500 800" data-kind="key" data-key-time="0.6" '
        'data-body-line="mixamorig:Head:mixamorig:RightFoot" data-track=" dance "/></svg>'
    )
    from_svg = decode_sketch_svg(svg).strokes[0]
    assert (from_svg.track, from_svg.kind, from_svg.key_time) == ("dance", "key", 0.6)
    untracked = decode_sketch_svg(svg.replace(' data-track=" dance "', "")).strokes[0]
    assert untracked.track is None

    validator = jsonschema.Draft202012Validator(stroke_schema())
    doc = _doc()
    validator.validate(doc)
    for bad in ({"track": ""}, {"track": 3}, {"kind": "space-time"}, {"kind": None}):
        broken = copy.deepcopy(doc)
        broken["strokes"][0].update(bad)
        if bad.get("kind", "") is None:
            del broken["strokes"][0]["kind"]
        assert not validator.is_valid(broken), bad


@pytest.mark.parametrize(
    ("field", "message"),
    [
        ({"track": ""}, "'track' must be a track name (a non-empty string)"),
        ({"track": ["a"]}, "'track' must be a track name (a non-empty string)"),
        (
            {"kind": "auto"},
            'a track holds key strokes; this stroke is of kind \'auto\' (give it "kind": "key")',
        ),
    ],
)
def test_field_errors(field: dict, message: str) -> None:
    doc = _doc()
    doc["strokes"][0].update(field)
    with pytest.raises(InputError) as err:
        decode_sketch_json(json.dumps(doc))
    assert str(err.value) == f"stroke 'left0' (strokes[0].track): {message}"
    svg = (
        '<svg xmlns="http://www.w3.org/2000/svg"><path id="p" d="M 0 0 L 9 9" data-track=""/></svg>'
    )
    with pytest.raises(InputError) as err:
        decode_sketch_svg(svg)
    assert str(err.value).endswith("data-track): 'track' must be a track name (a non-empty string)")


def _errors() -> list[tuple[str, object, str]]:
    """(what, how the fixture is changed, the message after the file's name)."""
    legs = "mixamorig:Head:mixamorig:LeftFoot"

    def keys(doc: dict, *fields: dict) -> None:
        for stroke, extra in zip(doc["strokes"], fields, strict=False):
            stroke.update(extra)

    def extra(stroke: dict):
        return lambda doc: doc["strokes"].append(stroke)

    first = _doc()["strokes"][0]
    curve = {**first, "id": "c", "kind": "space-time", "key_time": None}
    curve.pop("track")
    curve.pop("key_time")
    own = {**first, "id": "own", "body_line": "right", "key_time": 3.0}
    own.pop("track")
    wave = {**first, "id": "w", "kind": "wave"}
    wave.pop("track")
    wave.pop("key_time")
    return [
        (
            "no shared bone",
            lambda d: keys(
                d,
                {"body_line": "mixamorig:Head:mixamorig:Hips"},
                {"body_line": "mixamorig:LeftFoot:mixamorig:RightFoot"},
            ),
            "stroke 'right1' (strokes[1]): track 'dance': its body line "
            "mixamorig:LeftFoot:mixamorig:RightFoot shares no bone with "
            "mixamorig:Head:mixamorig:Hips, the body line of the key before it "
            "(stroke 'left0' (strokes[0])); consecutive keys of a track share a bone",
        ),
        (
            "other root",
            lambda d: keys(d, {}, {"body_line": "mixamorig:Head:mixamorig:LeftHand"}),
            "stroke 'right1' (strokes[1]): track 'dance': its body line "
            "mixamorig:Head:mixamorig:LeftHand turns about mixamorig:Spine2, the first key's "
            f"{legs} (stroke 'left0' (strokes[0])) about mixamorig:Hips; the keys of a track "
            "share their root joint (the body line's joint nearest the skeleton root)",
        ),
        (
            "other view",
            lambda d: (
                d.update(
                    views={
                        "back": {
                            "eye": [0, 1, -4],
                            "target": [0, 1, 0],
                            "up": [0, 1, 0],
                            "ortho_height": 2.5,
                        }
                    }
                ),
                keys(d, {}, {"view": "back"}),
            ),
            "stroke 'right1' (strokes[1]): track 'dance' is drawn in view 'front' by stroke "
            "'left0' (strokes[0]) and in view 'back' here; the keys of a track share one view",
        ),
        (
            "same frame",
            lambda d: keys(d, {}, {"key_time": 0.00005}),
            "stroke 'right1' (strokes[1]): key_time 5e-05 s is within 0.0001 s of the key time "
            "of stroke 'left0' (strokes[0]) on track 'dance'; the keys of a track are at "
            "distinct times",
        ),
        (
            "no key_time",
            lambda d: d["strokes"][2].pop("key_time"),
            "stroke 'left2' (strokes[2]): a key stroke needs 'key_time' (seconds)",
        ),
        (
            "loop",
            lambda d: keys(d, {"loop": True}),
            "stroke 'left0' (strokes[0]): 'loop' repeats the keys of one body line; the keys "
            "of track 'dance' take no such field",
        ),
        (
            "elastic",
            lambda d: keys(d, {}, {"interpolation": "elastic"}),
            "stroke 'right1' (strokes[1]): interpolation 'elastic' simulates one body line's "
            "chain; the keys of track 'dance' take no such field",
        ),
        (
            "icp",
            lambda d: keys(d, {}, {"mapping": "icp"}),
            "stroke 'right1' (strokes[1]): mapping 'icp' re-maps one body line's joints; the "
            "keys of track 'dance' take no such field",
        ),
        (
            "twist",
            lambda d: keys(d, {"twist": [{"s": 0.5, "angle": 30}]}),
            "stroke 'left0' (strokes[0]): twist cans twist one body line; the keys of track "
            "'dance' take no such field",
        ),
        (
            "influence",
            lambda d: keys(d, {"influence": 0.2}),
            "stroke 'left0' (strokes[0]): 'influence' is for keys drawn over a space-time "
            "curve; the keys of track 'dance' take no such field",
        ),
        (
            "curve",
            extra(curve),
            f"stroke 'left0' (strokes[0]): track 'dance': its body line {legs} is driven by the "
            "space-time curve stroke 'c' (strokes[5]); keys on a track are not drawn over a "
            "curve (over-sketched keys take no track)",
        ),
        (
            "own keys",
            extra(own),
            "stroke 'right1' (strokes[1]): track 'dance': its body line "
            "mixamorig:Head:mixamorig:RightFoot has keys of its own (stroke 'own' (strokes[5])); "
            "give them the track too, or put this key on no track",
        ),
        (
            "wave",
            extra(wave),
            f"stroke 'left0' (strokes[0]): track 'dance': its body line {legs} carries a wave "
            "(stroke 'w' (strokes[5])); waves are not layered on tracks",
        ),
    ]


@pytest.mark.parametrize(
    ("change", "message"), [e[1:] for e in _errors()], ids=[e[0] for e in _errors()]
)
def test_refused_tracks_exit_3_with_one_line(tmp_path: Path, change, message: str) -> None:
    doc = _doc()
    change(doc)
    strokes = tmp_path / "s.json"
    strokes.write_text(json.dumps(doc), encoding="utf-8")
    out = tmp_path / "out.glb"
    result = run("convert", strokes, "-c", HUMANOID, "-o", out)
    assert result.exit_code == 3, result.output
    assert result.output.splitlines() == [f"sketchanim: error: {strokes}: {message}"]
    assert not list(tmp_path.glob("out*")) and not list(tmp_path.glob(".*part*"))


@pytest.mark.parametrize(
    ("option", "warning"),
    [
        (
            ("--interpolation", "elastic"),
            "--interpolation elastic: the keys of track 'dance' keep the polar interpolation (an "
            "elastic chain simulates one body line; a track's body lines change)",
        ),
        (
            ("--mapping", "icp"),
            "--mapping icp: the keys of track 'dance' keep the arc-length mapping (the ICP loop "
            "re-maps one body line; a track's body lines change)",
        ),
    ],
    ids=["elastic", "icp"],
)
def test_a_one_line_option_leaves_a_track_as_it_is_with_a_warning(
    tmp_path, option, warning
) -> None:
    out = tmp_path / "o.glb"
    result = run("convert", TRACK, "-c", HUMANOID, "-o", out, *option)
    assert result.exit_code == 0, result.output
    assert warning in result.output
    plain = tmp_path / "p.glb"
    assert run("convert", TRACK, "-c", HUMANOID, "-o", plain).exit_code == 0
    assert out.read_bytes() == plain.read_bytes()
