"""BVH characters in, BVH motion out: reading the CMU rig, writing by the rules of DESIGN.md
("Writers"), and reading every written file back with our parser and the independent
``bvhio`` parser."""

from __future__ import annotations

import os
import re
import warnings

import numpy as np
import pytest
import scipy.linalg
from conftest import FIXTURE_CHARACTERS, SHARED_GLTF, shared_or_skip
from scipy.spatial.transform import Rotation
from support import bend_polyline, key_stroke, rest_line_pixels, skeleton_from_positions, sketch_of

from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError, OutputError
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.engine.skeleton import Skeleton, maximal_chains, world_matrices
from sketchanim.engine.view import framing_view
from sketchanim.formats.bvh import (
    ROTATION_ORDERS,
    SCALE_WARNING,
    BvhSource,
    decode_character_bvh,
    encode_clip_bvh,
    motion_clip_bvh,
    read_character_bvh,
    write_clip_bvh,
)
from sketchanim.formats.gltf import read_character_gltf

try:
    with warnings.catch_warnings():
        # bvhio imports PyGLM as `glm`, which PyGLM 2.8 announces it will deprecate
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        import bvhio
except ImportError:  # pragma: no cover - bvhio is a dev dependency
    bvhio = None

GLTF_RIGS = FIXTURE_CHARACTERS + SHARED_GLTF
GLTF_IDS = [p.name for p in GLTF_RIGS]


def need_bvhio():
    """The independent parser, or a skip (a failure when CI is set)."""
    if bvhio is None:
        reason = "the independent BVH parser bvhio is not installed (pip install bvhio)"
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)
    return bvhio


def cmu_path():
    return shared_or_skip() / "characters" / "cmu_walk_cgspeed.bvh"


def size_of(skeleton: Skeleton) -> float:
    return float(np.ptp(skeleton.rest_positions(), axis=0).max()) or 1.0


def positions(skeleton: Skeleton, clip: Clip) -> np.ndarray:
    return world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[..., :3, 3]


def sanitised(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", name)


def parent_names(skeleton: Skeleton) -> dict[str, str | None]:
    return {
        n: (skeleton.names[p] if p >= 0 else None)
        for n, p in zip(skeleton.names, skeleton.parents, strict=True)
    }


def significant_digits(text: str) -> int:
    return len(text.replace(".", "").lstrip("0"))


def frame_time_text(data: bytes) -> str:
    match = re.search(rb"^Frame Time: (\S+)$", data, re.MULTILINE)
    assert match is not None
    return match.group(1).decode()


def rigid_clip(skeleton: Skeleton, rotations: np.ndarray, fps: float = 30.0, times=None) -> Clip:
    n_frames = rotations.shape[0]
    translations = np.broadcast_to(skeleton.translations, (n_frames, skeleton.n_joints, 3))
    return Clip(
        fps=fps,
        times=np.arange(n_frames) / fps if times is None else times,
        rotations=rotations,
        translations=translations,
        scales=np.ones((n_frames, skeleton.n_joints, 3)),
        joint_names=skeleton.names,
    )


def character_of(skeleton: Skeleton) -> Character:
    return Character(skeleton=skeleton, name="test", source_format="test")


# reading ------------------------------------------------------------------------------------


def independent_hierarchy(text: str):
    """(name, parent name, offset) of every ROOT/JOINT and End Site, by a line scan."""
    out = []
    stack: list[str | None] = []
    pending = None
    for raw in text.splitlines():
        words = raw.split()
        if not words:
            continue
        if words[0] == "MOTION":
            break
        if words[0] in ("ROOT", "JOINT"):
            pending = words[1]
        elif words[0] == "End":
            pending = f"{stack[-1]}_End"
        elif words[0] == "{":
            stack.append(pending)
        elif words[0] == "}":
            stack.pop()
        elif words[0] == "OFFSET":
            parent = stack[-2] if len(stack) > 1 else None
            out.append((stack[-1], parent, np.array([float(v) for v in words[1:4]])))
    return out


def test_the_cmu_walk_reads_with_its_rest_pose_and_motion():
    path = cmu_path()
    text = path.read_text()
    character = read_character_bvh(path)
    skeleton = character.skeleton
    entries = independent_hierarchy(text)
    joints = [e for e in entries if not e[0].endswith("_End")]
    sites = [e for e in entries if e[0].endswith("_End") and np.any(e[2] != 0)]
    assert len(joints) == 31
    assert skeleton.n_joints == 31 + len(sites) == 38
    assert character.source_format == "bvh" and character.name == "cmu_walk_cgspeed"
    assert isinstance(character.source, BvhSource)

    world: dict[str, np.ndarray] = {}
    for name, parent, offset in joints + sites:
        world[name] = offset + (world[parent] if parent else 0.0)
        j = skeleton.index(name)
        assert (skeleton.names[skeleton.parents[j]] if skeleton.parents[j] >= 0 else None) == parent
    rest = skeleton.rest_positions()
    for name, p in world.items():
        assert np.allclose(rest[skeleton.index(name)], p, atol=1e-12)
    assert np.allclose(skeleton.rotations, [0, 0, 0, 1]) and np.all(skeleton.scales == 1)

    source = character.source
    assert source.frames.shape == (344, 96)
    assert source.frame_time == pytest.approx(0.0083333)
    assert source.channels[0] == (
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Yrotation",
        "Xrotation",
    )
    clip = motion_clip_bvh(character)
    assert clip.n_frames == 344
    assert clip.fps == pytest.approx(120.0, rel=1e-5)
    assert clip.joint_names == skeleton.names
    first_row = [float(v) for v in text.split("Frame Time:")[1].splitlines()[1].split()]
    assert np.allclose(clip.translations[0, 0], first_row[:3])


def test_the_cmu_walk_world_positions_agree_with_bvhio():
    path = cmu_path()
    skeleton = read_character_bvh(path).skeleton
    ours = positions(skeleton, motion_clip_bvh(read_character_bvh(path)))
    root = need_bvhio().readAsHierarchy(str(path))
    layout = [joint for joint, _, _ in root.layout()]
    columns = [skeleton.index(j.Name) for j in layout]
    for frame in (0, 57, 343):
        root.loadPose(frame, recursive=True)
        got = np.array([list(j.PositionWorld) for j in layout])
        assert np.abs(got - ours[frame, columns]).max() < 1e-4 * size_of(skeleton)


MESSY = (
    "HIERARCHY\r\n"
    "ROOT  Hips {\r\n"
    "\t OFFSET   0.0\t1.0  0.0 \r\n"
    "   CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\r\n"
    "\r\n"
    "\tJOINT Spine\r\n"
    "\t{\r\n"
    "\t\tOFFSET 0 0.5 0\r\n"
    "\t\tCHANNELS 3 zrotation xrotation yrotation\r\n"
    "\t\tJOINT Head\r\n"
    "\t\t{\r\n"
    "\t\t\tOFFSET 0 0.3 0.05\r\n"
    "\t\t\tCHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation\r\n"
    "\t\t\tEnd Site\r\n"
    "\t\t\t{\r\n"
    "\t\t\t\tOFFSET 0 0.1 0\r\n"
    "\t\t\t}\r\n"
    "\t\t}\r\n"
    "\t}\r\n"
    "\tJOINT Leg\r\n"
    "\t{\r\n"
    "\t\tOFFSET 0.1 -0.5 0\r\n"
    "\t\tCHANNELS 1 Xrotation\r\n"
    "\t\tEnd Site\r\n"
    "\t\t{\r\n"
    "\t\t\tOFFSET 0 0 0\r\n"
    "\t\t}\r\n"
    "\t}\r\n"
    "}\r\n"
    "MOTION\r\n"
    "Frames:   3\r\n"
    "Frame Time:\t0.0333333\r\n"
    "0 1 0 0 0 0   10 20 30   0 0.3 0.05 5 6 7   45 \r\n"
    "0.1 1.1 0 90 10 -20   -10 20 30   0 0.35 0.05 5 6 7   -45\r\n"
    "\r\n"
    "0.2 1.2 0 179 10 -20   -10 20 30   0 0.25 0.05 5 6 7   30\r\n"
    "\r\n"
)


def test_a_messy_file_reads_and_zero_end_sites_add_nothing():
    character = decode_character_bvh(MESSY)
    skeleton = character.skeleton
    assert skeleton.names == ("Hips", "Spine", "Head", "Head_End", "Leg")
    assert skeleton.parents.tolist() == [-1, 0, 1, 2, 0]
    assert np.allclose(skeleton.translations[3], [0, 0.1, 0])
    assert character.source.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    assert character.source.channels[3] == ()
    assert character.source.channels[4] == ("Xrotation",)
    clip = motion_clip_bvh(character)
    assert clip.n_frames == 3
    # position channels replace the OFFSET for that frame
    assert np.allclose(clip.translations[:, 2], [[0, 0.3, 0.05], [0, 0.35, 0.05], [0, 0.25, 0.05]])
    assert np.allclose(clip.translations[:, 1], [0, 0.5, 0])


def rx(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@pytest.mark.parametrize(
    "channels, product",
    [
        ("Zrotation Xrotation Yrotation", lambda z, x, y: rz(z) @ rx(x) @ ry(y)),
        ("Zrotation Yrotation Xrotation", lambda z, x, y: rz(z) @ ry(y) @ rx(x)),
        ("Xrotation Yrotation Zrotation", lambda z, x, y: rx(x) @ ry(y) @ rz(z)),
    ],
)
def test_rotation_channels_compose_in_their_listed_order(channels, product):
    values = {"X": 20.0, "Y": 50.0, "Z": 30.0}
    row = " ".join(str(values[c[0]]) for c in channels.split())
    text = (
        "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n"
        f"CHANNELS 3 {channels}\n"
        "JOINT B\n{\nOFFSET 0.3 1.0 -0.2\nCHANNELS 0\n"
        "End Site\n{\nOFFSET 0 0 0\n}\n}\n}\n"
        f"MOTION\nFrames: 1\nFrame Time: 0.04\n{row}\n"
    )
    character = decode_character_bvh(text)
    got = positions(character.skeleton, motion_clip_bvh(character))[0, 1]
    expected = product(values["Z"], values["X"], values["Y"]) @ np.array([0.3, 1.0, -0.2])
    assert np.allclose(got, expected, atol=1e-12)


def test_a_file_without_frames_gives_one_frame_at_rest():
    text = MESSY.split("MOTION")[0] + "MOTION\nFrames: 0\nFrame Time: 0.04\n"
    character = decode_character_bvh(text)
    clip = motion_clip_bvh(character)
    assert clip.n_frames == 1
    assert np.allclose(positions(character.skeleton, clip)[0], character.skeleton.rest_positions())


def cmu_with(old: str, new: str, count: int = 1) -> str:
    text = cmu_path().read_text()
    assert old in text
    return text.replace(old, new, count)


def line_of(text: str, fragment: str) -> int:
    return next(n for n, line in enumerate(text.splitlines(), start=1) if fragment in line)


def test_bad_files_are_input_errors_naming_the_line():
    # a CHANNELS count that disagrees with the names that follow
    text = cmu_with("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 2 Zrotation Yrotation X")
    with pytest.raises(InputError, match=r"^line 9: CHANNELS says 2 but 3 channel names"):
        decode_character_bvh(text)

    # an unknown channel name
    text = cmu_with("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Y Xrotation")
    with pytest.raises(InputError, match=r"^line 9: unknown channel 'Y'"):
        decode_character_bvh(text)

    # a motion row with a value missing
    text = cmu_path().read_text()
    lines = text.splitlines()
    lines[411] = " ".join(lines[411].split()[:93])
    with pytest.raises(InputError, match=r"^line 412: 93 values, the hierarchy has 96 channels$"):
        decode_character_bvh("\n".join(lines))

    # a truncated file
    lines = text.splitlines()
    with pytest.raises(InputError, match=r"^line 500: the file is truncated: Frames: 344 but"):
        decode_character_bvh("\n".join(lines[:500]))

    # non-numeric values
    bad = lines.copy()
    values = bad[199].split()
    bad[199] = " ".join([*values[:10], "zero", *values[11:]])
    with pytest.raises(InputError, match=r"^line 200: motion value 'zero' is not a number"):
        decode_character_bvh("\n".join(bad))
    bad = lines.copy()
    bad[199] = "nan " + " ".join(bad[199].split()[1:])
    with pytest.raises(InputError, match=r"^line 200: motion value 'nan' is not a finite"):
        decode_character_bvh("\n".join(bad))
    with pytest.raises(InputError, match=r"^line 4: OFFSET value '0.0o000' is not a number"):
        decode_character_bvh(cmu_with("OFFSET 0.00000 0.00000", "OFFSET 0.0o000 0.00000"))


@pytest.mark.parametrize(
    "text, message",
    [
        ("", r"^line 1: is empty"),
        ("ROOT A\n{\n}\n", r"^line 1: expected HIERARCHY, found 'ROOT'"),
        ("HIERARCHY\nMOTION\nFrames: 0\nFrame Time: 1\n", r"^line 2: the hierarchy has no ROOT"),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\n",
            r"^line 6: the file has no MOTION section",
        ),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n}\nROOT B\n{\nOFFSET 0 0 0\n}\n"
            "MOTION\nFrames: 0\nFrame Time: 1\n",
            r"^line 6: a second ROOT 'B' \(the first, 'A', is on line 2\); .* exactly one ROOT",
        ),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nJOINT B\n{\nOFFSET 0 1 0\n}\n"
            "MOTION\nFrames: 0\nFrame Time: 1\n",
            r"^line 9: the hierarchy ends where '}' closing ROOT 'A' \(line 2\) was expected "
            r"\(the hierarchy's braces do not balance\)",
        ),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n}\n}\nMOTION\nFrames: 0\nFrame Time: 1\n",
            r"^line 6: '}' closes nothing",
        ),
        (
            "HIERARCHY\nROOT A\n{\nCHANNELS 0\n}\nMOTION\nFrames: 0\nFrame Time: 1\n",
            r"^line 2: ROOT 'A' \(line 2\) has no OFFSET",
        ),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrame Time: 1\n",
            r"^line 8: expected 'Frames: <count>'",
        ),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\n1\n",
            r"^line 9: expected 'Frame Time: <seconds>'",
        ),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\n",
            r"^line 4: OFFSET needs 3 numbers, found 2",
        ),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Xrotation\n}\nMOTION\n",
            r"^line 5: channel Xrotation is listed twice",
        ),
        (
            "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\n"
            "MOTION\nFrames: 1\nFrame Time: 0\n1\n",
            r"^line 9: Frame Time 0 is not positive",
        ),
    ],
)
def test_malformed_files_are_one_line_input_errors(text, message):
    with pytest.raises(InputError, match=message) as info:
        decode_character_bvh(text)
    assert "\n" not in str(info.value)


def test_reading_names_the_file(tmp_path):
    path = tmp_path / "broken.bvh"
    path.write_text(MESSY.replace("CHANNELS 1 Xrotation", "CHANNELS 1 Wrotation"))
    with pytest.raises(InputError) as info:
        read_character_bvh(path)
    assert str(info.value).startswith(f"{path}: line 23: unknown channel 'Wrotation'")
    with pytest.raises(InputError, match="no such file"):
        read_character_bvh(tmp_path / "missing.bvh")


def test_motion_clip_needs_a_bvh_character():
    with pytest.raises(InputError, match="has no BVH motion"):
        motion_clip_bvh(read_character_gltf(FIXTURE_CHARACTERS[0]))


# round trips --------------------------------------------------------------------------------


def assert_same_motion(first: Character, second: Character, tolerance: float):
    a, b = first.skeleton, second.skeleton
    order = [b.index(n) for n in a.names]
    assert (
        np.abs(
            positions(b, motion_clip_bvh(second))[:, order] - positions(a, motion_clip_bvh(first))
        ).max()
        < tolerance
    )


@pytest.mark.parametrize("order", ROTATION_ORDERS)
def test_bvh_round_trips_keep_skeleton_and_joint_positions(order):
    character = read_character_bvh(cmu_path())
    skeleton = character.skeleton
    data, notes = encode_clip_bvh(character, motion_clip_bvh(character), rotation_order=order)
    assert notes == ()
    back = decode_character_bvh(data)
    assert back.skeleton.names == skeleton.names
    assert np.array_equal(back.skeleton.parents, skeleton.parents)
    assert np.abs(back.skeleton.rest_positions() - skeleton.rest_positions()).max() < 1e-9
    assert back.source.n_frames == 344
    assert frame_time_text(data) == "0.008333300000"
    assert_same_motion(character, back, 1e-6 * size_of(skeleton))
    channels = " ".join(f"{axis}rotation" for axis in order)
    assert f"CHANNELS 6 Xposition Yposition Zposition {channels}\n" in data.decode()
    # once written, a file writes back to itself
    again, _ = encode_clip_bvh(back, motion_clip_bvh(back), rotation_order=order)
    assert decode_character_bvh(again).skeleton.names == skeleton.names


def test_a_messy_file_round_trips_with_its_translating_joint():
    character = decode_character_bvh(MESSY)
    data, _ = encode_clip_bvh(character, motion_clip_bvh(character))
    back = decode_character_bvh(data)
    assert back.skeleton.names == character.skeleton.names
    assert np.abs(back.skeleton.rest_positions() - character.skeleton.rest_positions()).max() < 1e-9
    assert_same_motion(character, back, 1e-6 * size_of(character.skeleton))
    with_position = {
        n
        for n, ch in zip(back.skeleton.names, back.source.channels, strict=True)
        if ch[:1] == ("Xposition",)
    }
    assert with_position == {"Hips", "Head"}


# glTF rigs with engine clips -----------------------------------------------------------------


def clip_for(character, fps=15.0, stretch="translate", preserve_volume=False):
    """A two-key conversion along the rig's longest chain (front view), as test_gltf does."""
    skeleton = character.skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    chains = sorted(maximal_chains(skeleton), key=len, reverse=True)
    for chain in chains:
        line, px = rest_line_pixels(skeleton, chain, view)
        if line.projected_length > 5:
            break
    a, b = skeleton.names[chain[0]], skeleton.names[chain[-1]]
    strokes = [
        key_stroke("k0", bend_polyline(px, curl=0.8, stretch=1.25), 0.0, start=a, end=b),
        key_stroke(
            "k1", bend_polyline(px, wave=-0.7, stretch=0.7, shift=(30, 10)), 1.0, start=a, end=b
        ),
    ]
    options = ConvertOptions(fps=fps, stretch=stretch, preserve_volume=preserve_volume)
    return convert_sketch(sketch_of(*strokes), skeleton, options)


def expected_translating(skeleton: Skeleton, clip: Clip) -> set[str]:
    """The root and every joint whose offset in its parent's orthonormal frame (polar
    factor) leaves its rest value by more than 1e-6 of the rig's size."""
    worlds = np.concatenate(
        [
            skeleton.rest_world_matrices()[None],
            world_matrices(skeleton, clip.rotations, clip.translations, clip.scales),
        ]
    )
    out = set()
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            out.add(skeleton.names[j])
            continue
        local = np.array(
            [scipy.linalg.polar(w[p, :3, :3])[0].T @ (w[j, :3, 3] - w[p, :3, 3]) for w in worlds]
        )
        if np.abs(local[1:] - local[0]).max() > 1e-6 * size_of(skeleton):
            out.add(skeleton.names[j])
    return out


@pytest.mark.parametrize("stretch", ["translate", "scale", "off"])
@pytest.mark.parametrize("rig", GLTF_RIGS, ids=GLTF_IDS)
def test_gltf_characters_write_bvh_that_both_parsers_read_back(rig, stretch, tmp_path):
    character = read_character_gltf(rig)
    skeleton = character.skeleton
    clip = clip_for(character, stretch=stretch, preserve_volume=stretch == "scale").clip
    expected = positions(skeleton, clip)
    size = size_of(skeleton)
    path = tmp_path / "out.bvh"
    notes = write_clip_bvh(path, character, clip)
    data = path.read_bytes()
    assert b"nan" not in data.lower() and b"inf" not in data.lower()
    scaled = np.abs(clip.scales - 1).max() > 1e-6 or np.abs(skeleton.scales - 1).max() > 1e-6
    assert notes == ((SCALE_WARNING,) if scaled else ())
    assert significant_digits(frame_time_text(data)) == 10
    names = [sanitised(n) for n in skeleton.names]
    assert len(set(names)) == len(names)
    file_name = dict(zip(skeleton.names, names, strict=True))
    want_parents = {file_name[n]: file_name.get(p) for n, p in parent_names(skeleton).items()}

    # our parser
    back = read_character_bvh(path)
    assert set(back.skeleton.names) == set(names)
    assert parent_names(back.skeleton) == want_parents
    motion = motion_clip_bvh(back)
    assert motion.n_frames == clip.n_frames
    assert motion.fps == pytest.approx(clip.fps, rel=1e-6)
    columns = [back.skeleton.index(n) for n in names]
    got = positions(back.skeleton, motion)[:, columns]
    assert np.abs(got - expected).max() < 1e-6 * size
    translating = {
        n
        for n, ch in zip(back.skeleton.names, back.source.channels, strict=True)
        if "Xposition" in ch
    }
    assert translating == {file_name[n] for n in expected_translating(skeleton, clip)}
    if stretch == "off":
        assert translating == {names[0]}

    # bvhio
    container = need_bvhio().readAsBvh(str(path))
    assert container.FrameCount == clip.n_frames
    assert container.FrameTime == pytest.approx(1 / clip.fps, rel=1e-7)
    assert {j.Name for j, _, _ in container.Root.layout() if "Xposition" in j.Channels} == (
        translating
    )
    root = bvhio.readAsHierarchy(str(path))
    layout = [joint for joint, _, _ in root.layout()]
    assert len(layout) == skeleton.n_joints
    assert {j.Name: (j.Parent.Name if j.Parent else None) for j in layout} == want_parents
    order = [names.index(j.Name) for j in layout]
    for frame in range(clip.n_frames):
        root.loadPose(frame, recursive=True)
        got = np.array([list(j.PositionWorld) for j in layout])
        assert np.abs(got - expected[frame, order]).max() < 1e-4 * size


def test_mixamo_names_are_sanitised():
    humanoid = next(p for p in FIXTURE_CHARACTERS if p.name == "humanoid.glb")
    character = read_character_gltf(humanoid)
    assert "mixamorig:Hips" in character.skeleton.names
    data, _ = encode_clip_bvh(character, clip_for(character).clip)
    text = data.decode()
    assert "ROOT mixamorig_Hips\n" in text
    assert ":" not in text.split("MOTION")[0]


def chain_skeleton(names, parents=None, seed=0):
    n = len(names)
    parents = list(range(-1, n - 1)) if parents is None else parents
    rest = np.array([[0.1 * j, 0.2 * j, 0.05 * (j % 2)] for j in range(n)])
    for j, p in enumerate(parents):
        if p < 0:
            rest[j] += [0.5 * j, 0, 0]
    return skeleton_from_positions(list(names), parents, rest, seed=seed)


def test_names_outside_the_safe_set_are_replaced_and_collisions_numbered():
    skeleton = chain_skeleton(["mixamorig:Hips", "a b", "a_b", "a:b", "a_b_2", "é", "x.y-z"])
    character = character_of(skeleton)
    clip = rigid_clip(skeleton, np.tile(skeleton.rotations, (3, 1, 1)))
    data, _ = encode_clip_bvh(character, clip)
    back = decode_character_bvh(data)
    assert back.skeleton.names == ("mixamorig_Hips", "a_b", "a_b_3", "a_b_4", "a_b_2", "_", "x.y-z")
    got = positions(back.skeleton, motion_clip_bvh(back))
    assert np.abs(got - positions(skeleton, clip)).max() < 1e-6 * size_of(skeleton)


def test_a_forest_goes_under_a_synthetic_root():
    skeleton = chain_skeleton(["a", "b", "c", "d"], parents=[-1, 0, -1, 2])
    rng = np.random.default_rng(3)
    rotations = Rotation.random(5 * 4, random_state=rng).as_quat().reshape(5, 4, 4)
    clip = rigid_clip(skeleton, rotations)
    translations = np.array(clip.translations)
    translations[:, 2] += np.linspace(0, 1, 5)[:, None]  # the second tree's root moves
    clip = Clip(clip.fps, clip.times, rotations, translations, clip.scales, clip.joint_names)
    data, notes = encode_clip_bvh(character_of(skeleton), clip)
    assert len(notes) == 1 and "2 roots" in notes[0] and "'Root'" in notes[0]
    back = decode_character_bvh(data)
    assert back.skeleton.names == ("Root", "a", "b", "c", "d")
    assert back.skeleton.parents.tolist() == [-1, 0, 1, 0, 3]
    assert back.source.channels[0][:3] == ("Xposition", "Yposition", "Zposition")
    assert np.all(back.source.frames[:, :6] == 0)
    got = positions(back.skeleton, motion_clip_bvh(back))[:, 1:]
    assert np.abs(got - positions(skeleton, clip)).max() < 1e-6 * size_of(skeleton)


def test_scale_is_written_as_positions_with_a_warning():
    skeleton = chain_skeleton(["a", "b", "c", "d"])
    rotations = Rotation.random(4 * 4, random_state=5).as_quat().reshape(4, 4, 4)
    clip = rigid_clip(skeleton, rotations)
    scales = np.ones((4, 4, 3))
    scales[:, 1] = [2.0, 0.5, 1.0]  # non-uniform: shears the rotated child
    clip = Clip(clip.fps, clip.times, rotations, clip.translations, scales, clip.joint_names)
    data, notes = encode_clip_bvh(character_of(skeleton), clip)
    assert notes == (SCALE_WARNING,)
    back = decode_character_bvh(data)
    got = positions(back.skeleton, motion_clip_bvh(back))
    assert np.abs(got - positions(skeleton, clip)).max() < 1e-6 * size_of(skeleton)

    unit = rigid_clip(skeleton, rotations)
    assert encode_clip_bvh(character_of(skeleton), unit)[1] == ()
    forced = encode_clip_bvh(character_of(skeleton), unit, stretch_scale_warning=True)
    assert forced[1] == (SCALE_WARNING,)


def test_rotation_channels_are_unwrapped_over_frames():
    skeleton = chain_skeleton(["a", "b"], seed=None)
    angles = np.radians(np.linspace(0.0, 720.0, 61))
    spin = Rotation.from_euler("Y", angles[:, None]).as_quat()
    rotations = np.stack([spin, np.tile([0, 0, 0, 1.0], (61, 1))], axis=1)
    data, _ = encode_clip_bvh(character_of(skeleton), rigid_clip(skeleton, rotations))
    frames = decode_character_bvh(data).source.frames
    yaw = frames[:, 5]  # Xposition Yposition Zposition Zrotation Xrotation Yrotation
    assert np.abs(np.diff(yaw)).max() < 90
    assert yaw[-1] - yaw[0] == pytest.approx(720.0)


@pytest.mark.parametrize(
    "fps, text",
    [(24, "0.04166666667"), (30, "0.03333333333"), (25, "0.04000000000"), (120, "0.008333333333")],
)
def test_frame_time_has_ten_significant_digits(fps, text):
    skeleton = chain_skeleton(["a", "b"])
    clip = rigid_clip(skeleton, np.tile(skeleton.rotations, (2, 1, 1)), fps=fps)
    data, _ = encode_clip_bvh(character_of(skeleton), clip)
    assert frame_time_text(data) == text
    assert significant_digits(text) == 10
    # Blender takes the scene rate as 1 / Frame Time: it must read back as the rate itself
    # (with 7 digits 30 fps came back as 30.000004).
    assert abs(1.0 / float(text) - fps) < 1e-6


def test_only_frames_on_the_grid_are_written():
    skeleton = chain_skeleton(["a", "b", "c"])
    times = np.array([0.0, 1 / 30, 0.05, 2 / 30, 3 / 30 + 5e-7])
    rotations = Rotation.random(5 * 3, random_state=7).as_quat().reshape(5, 3, 4)
    clip = rigid_clip(skeleton, rotations, times=times)
    data, notes = encode_clip_bvh(character_of(skeleton), clip)
    assert notes == (
        "BVH holds one frame every 1/30 s: 1 key or added time off that grid (0.05 s) "
        "is not written",
    )
    back = decode_character_bvh(data)
    assert back.source.n_frames == 4
    got = positions(back.skeleton, motion_clip_bvh(back))
    assert np.abs(got - positions(skeleton, clip)[[0, 1, 3, 4]]).max() < 1e-6 * size_of(skeleton)

    gap = rigid_clip(skeleton, rotations[:2], times=np.array([0.0, 2 / 30]))
    with pytest.raises(OutputError, match="not consecutive"):
        encode_clip_bvh(character_of(skeleton), gap)


def test_bad_writer_arguments():
    skeleton = chain_skeleton(["a", "b"])
    clip = rigid_clip(skeleton, np.tile(skeleton.rotations, (2, 1, 1)))
    with pytest.raises(ValueError, match="rotation_order"):
        encode_clip_bvh(character_of(skeleton), clip, rotation_order="XXY")
    other = chain_skeleton(["a", "c"])
    with pytest.raises(ValueError, match="not for this character"):
        encode_clip_bvh(character_of(other), clip)


def test_output_is_deterministic_and_written_whole(tmp_path):
    humanoid = next(p for p in FIXTURE_CHARACTERS if p.name == "humanoid.glb")
    first, _ = encode_clip_bvh(
        read_character_gltf(humanoid), clip_for(read_character_gltf(humanoid)).clip
    )
    character = read_character_gltf(humanoid)
    second, _ = encode_clip_bvh(character, clip_for(character).clip)
    assert first == second
    path = tmp_path / "out.bvh"
    write_clip_bvh(path, character, clip_for(character).clip)
    assert path.read_bytes() == first
    with pytest.raises(OutputError, match="does not exist"):
        write_clip_bvh(tmp_path / "missing" / "out.bvh", character, clip_for(character).clip)


@pytest.mark.parametrize("rig", FIXTURE_CHARACTERS, ids=[p.name for p in FIXTURE_CHARACTERS])
def test_a_written_bvh_rests_in_the_characters_rest_pose(rig):
    """BVH frames are world-aligned at rest (Blender's convention): all channels zero is
    the rest pose, so the file read back as a character has the same rest positions."""
    from test_gltf import clip_for

    from sketchanim.formats.gltf import read_character_gltf

    character = read_character_gltf(rig)
    data, _ = encode_clip_bvh(character, clip_for(character).clip)
    back = decode_character_bvh(data)
    assert back.skeleton.n_joints == character.skeleton.n_joints
    assert np.allclose(back.skeleton.rotations, [0, 0, 0, 1])
    assert np.allclose(
        back.skeleton.rest_positions(), character.skeleton.rest_positions(), atol=1e-9
    )
