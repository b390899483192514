"""Hostile and huge BVH input through the real command line (issue 10): every malformed file
is exit status 3 with one line naming the file and its line, no traceback and no output;
a deep chain sketchanim itself writes reads back; the limits are checked before the motion
table is allocated; the writer streams its motion with the same bytes as in one piece."""

from __future__ import annotations

import json
import os
import stat
import threading
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from sketchanim.cli.main import cli
from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import Limits
from sketchanim.engine.skeleton import Skeleton
from sketchanim.formats import bvh as bvh_module
from sketchanim.formats.bvh import (
    FRAME_CHUNK,
    decode_character_bvh,
    encode_clip_bvh,
    motion_clip_bvh,
    read_character_bvh,
    write_clip_bvh,
)

BAD = Path(__file__).parent / "data" / "bad"

BASE = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 1 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 0.5 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 0.5 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 0.2 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 1 0 0 0 0 0 0 0 0 0 0
0 1 0 10 0 0 5 0 0 5 0 0
0 1 0 20 0 0 10 0 0 10 0 0
"""
ROW_2 = "0 1 0 10 0 0 5 0 0 5 0 0"  # line 25


def run_cli(*args):
    """The real command line, in process (its stderr apart from its stdout)."""
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def strokes_file(folder: Path, start: str = "Hips", end: str = "Head") -> Path:
    """Two key lines over the body line ``start`` to ``end``, one second apart."""
    line = {"from": start, "to": end}
    doc = {
        "format": "sketchanim.strokes",
        "version": 1,
        "fps": 10,
        "strokes": [
            {"id": "k1", "kind": "key", "body_line": line, "key_time": 0.0,
             "points": [[500, 700, 0], [500, 500, 0.1], [500, 300, 0.2]]},
            {"id": "k2", "kind": "key", "body_line": line, "key_time": 1.0,
             "points": [[500, 700, 0], [550, 500, 0.1], [650, 320, 0.2]]},
        ],
    }  # fmt: skip
    path = folder / "keys.json"
    path.write_text(json.dumps(doc))
    return path


def assert_refused(result, status: int, message: str) -> None:
    """Exit ``status`` with exactly ``sketchanim: error: <message>`` on stderr, nothing
    else (no traceback, no warning)."""
    assert result.exit_code == status, result.output
    assert result.stderr == f"sketchanim: error: {message}\n"
    assert "Traceback" not in result.output


def edit(old: str, new: str, text: str = BASE) -> str:
    assert old in text
    return text.replace(old, new, 1)


HOSTILE = {
    "more frames than rows": (
        edit("Frames: 3", "Frames: 4"),
        "line 26: the file is truncated: Frames: 4 but it ends after 3 motion rows",
    ),
    "more rows than frames": (
        edit("Frames: 3", "Frames: 2"),
        "line 26: a motion row past the 2 frames 'Frames:' declares (line 22)",
    ),
    "junk after the motion": (
        BASE + "garbage\n",
        "line 27: a motion row past the 3 frames 'Frames:' declares (line 22)",
    ),
    "10^12 frames": (
        edit("Frames: 3", "Frames: 1000000000000"),
        "line 22: the MOTION section asks for 1000000000000 frames; the limit is 1000000, "
        "set by --max-frames",
    ),
    "a 5000-digit frame count": (
        edit("Frames: 3", "Frames: " + "9" * 5000),
        "line 22: Frames: '" + "9" * 40 + "…' is not a whole number",
    ),
    "a frame time of 1e-320 s": (
        edit("Frame Time: 0.0333333", "Frame Time: 1e-320"),
        "line 23: Frame Time 1e-320 s is outside 0.0001 s to 1e+06 s "
        "(at most 10000 frames per second)",
    ),
    "a frame time of 1e300 s": (
        edit("Frame Time: 0.0333333", "Frame Time: 1e300"),
        "line 23: Frame Time '1e300' is beyond ±1e+09",
    ),
    "a channel count of 10^11": (
        edit("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 99999999999 Zrotation"),
        "line 9: CHANNELS says 99999999999 but 1 channel names follow it",
    ),
    "a row with a value too many": (
        edit(ROW_2, ROW_2 + " 7"),
        "line 25: 13 values, the hierarchy has 12 channels",
    ),
    "a NaN in the motion": (
        edit(ROW_2, "0 1 0 10 0 nan 5 0 0 5 0 0"),
        "line 25: motion value 'nan' is not a finite number",
    ),
    "1e308 degrees": (
        edit(ROW_2, "0 1 0 1e308 0 0 5 0 0 5 0 0"),
        "line 25: motion value '1e308' is beyond ±1e+09",
    ),
    "an underscore in a number": (
        edit(ROW_2, "0 1 0 1_0 0 0 5 0 0 5 0 0"),
        "line 25: motion value '1_0' is not a number",
    ),
    "Arabic-Indic digits": (
        edit(ROW_2, "0 1 0 \u0661\u0660 0 0 5 0 0 5 0 0"),
        "line 25: motion value '\u0661\u0660' is not a number",
    ),
    "a no-break space between values": (
        edit(ROW_2, "0 1 0 10 0 0 5 0 0 5 0\u00a00"),
        "line 25: '\\xa0' (U+00A0) separates motion values; BVH separates them with spaces or tabs",
    ),
    "an OFFSET of 1e308 m": (
        edit("OFFSET 0 0.5 0\n\t\tCHANNELS", "OFFSET 0 1e308 0\n\t\tCHANNELS"),
        "line 8: OFFSET value '1e308' is beyond ±1e+09",
    ),
    "an escape sequence in a joint name": (
        edit("JOINT Head", "JOINT He\x1b[2Jad"),
        "line 10: JOINT name 'He\\x1b[2Jad' holds a control character",
    ),
    "a right-to-left override in a joint name": (
        edit("JOINT Head", "JOINT He\u202ead"),
        "line 10: JOINT name 'He\\u202ead' holds a control character",
    ),
    "an End Site without its braces": (
        edit("\t\t\tEnd Site\n\t\t\t{\n\t\t\t\tOFFSET 0 0.2 0\n\t\t\t}\n", "\t\t\tEnd Site\n"),
        "line 15: expected '{' after End Site, found '}'",
    ),
}


@pytest.mark.parametrize("text, message", HOSTILE.values(), ids=HOSTILE.keys())
def test_a_hostile_bvh_is_one_located_line_and_no_output(text, message, tmp_path):
    character = tmp_path / "case.bvh"
    character.write_bytes(text.encode("utf-8"))
    out = tmp_path / "out.bvh"
    assert_refused(run_cli("inspect", character), 3, f"{character}: {message}")
    result = run_cli("convert", strokes_file(tmp_path), "-c", character, "-o", out)
    assert_refused(result, 3, f"{character}: {message}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["case.bvh", "keys.json"]


def assert_bad_fixtures_refused(prefix: str, expected: dict[str, str]) -> None:
    """Each ``tests/data/bad/<prefix>*`` file (a crash site found by fuzzing or by hand,
    kept) is in ``expected``, and ``diff`` of it with itself (which reads the character
    and its animation) is exit 3 with exactly its line."""
    assert sorted(p.name for p in BAD.glob(f"{prefix}*")) == sorted(expected)
    for name, message in expected.items():
        case = BAD / name
        assert_refused(run_cli("diff", case, case), 3, f"{case}: {message}")


def test_the_bad_fixtures_are_one_located_line_each():
    """What each was before: a MemoryError (89 GiB asked for), an internal error in
    ``diff`` (a NaN frame rate), numpy warnings, an assertion of the new reader."""
    assert_bad_fixtures_refused(
        "bvh_",
        {
            "bvh_frames_1e9_without_channels.bvh": "line 22: the MOTION section asks for "
            "1000000000 frames; the limit is 1000000, set by --max-frames",
            "bvh_frame_time_1e-320.bvh": "line 23: Frame Time 1e-320 s is outside 0.0001 s "
            "to 1e+06 s (at most 10000 frames per second)",
            "bvh_offset_minus_1e308.bvh": "line 8: OFFSET value '-1e308' is beyond ±1e+09",
            "bvh_no_break_space_between_values.bvh": "line 25: '\\xa0' (U+00A0) separates "
            "motion values; BVH separates them with spaces or tabs",
        },
    )


def chain(n_joints: int) -> Character:
    """A chain of ``n_joints`` joints, 1 cm apart."""
    skeleton = Skeleton(
        tuple(f"j{i}" for i in range(n_joints)),
        np.arange(n_joints) - 1,
        np.tile([0.0, 0.01, 0.0], (n_joints, 1)),
        np.tile([0.0, 0.0, 0.0, 1.0], (n_joints, 1)),
        np.ones((n_joints, 3)),
    )
    return Character(skeleton, "chain", "synthetic")


def bent_clip(character: Character, n_frames: int, seed: int = 0) -> Clip:
    """Every joint turning about y faster than half a turn per frame now and then (so
    the Euler angles wrap and are unwrapped across frames), one bone stretching."""
    skeleton = character.skeleton
    rng = np.random.default_rng(seed)
    angles = np.cumsum(rng.normal(scale=1.2, size=(n_frames, skeleton.n_joints)), axis=0)
    rotations = Rotation.from_euler("y", angles.reshape(-1, 1)).as_quat()
    translations = np.tile(skeleton.translations, (n_frames, 1, 1))
    translations[:, 1, 1] *= 1 + 0.5 * np.sin(np.arange(n_frames) / 7)
    return Clip(
        fps=30.0,
        times=np.arange(n_frames) / 30.0,
        rotations=rotations.reshape(n_frames, skeleton.n_joints, 4),
        translations=translations,
        scales=np.ones((n_frames, skeleton.n_joints, 3)),
        joint_names=skeleton.names,
    )


def test_a_1000_joint_chain_sketchanim_writes_reads_back(tmp_path):
    character = chain(1000)
    out = tmp_path / "chain.bvh"
    write_clip_bvh(out, character, bent_clip(character, 3))
    result = run_cli("inspect", out)
    assert result.exit_code == 0, result.output
    back = read_character_bvh(out)
    assert back.skeleton.parents.tolist() == list(range(-1, 999))
    assert run_cli("diff", out, out).exit_code == 0


def assert_limits_refuse(read, path, cases) -> None:
    """``read(path, limits=...)`` refuses each ``(limits, message)`` with exactly
    ``message``."""
    for limits, message in cases:
        with pytest.raises(InputError) as caught:
            read(path, limits=limits)
        assert str(caught.value) == message


def test_joints_frames_and_bytes_are_checked_against_the_limits(tmp_path):
    path = tmp_path / "case.bvh"
    path.write_text(BASE)
    assert_limits_refuse(
        read_character_bvh,
        path,
        [
            (
                Limits(max_joints=2),
                f"{path}: line 10: the hierarchy asks for 3 joints; the limit is 2, "
                "set by --max-joints",
            ),
            (
                Limits(max_frames=2),
                f"{path}: line 22: the MOTION section asks for 3 frames; the limit is 2, "
                "set by --max-frames",
            ),
            (
                Limits(max_file_bytes=100),
                f"{path}: the file asks for {len(BASE)} bytes; the limit is 100, "
                "set by --max-file-size",
            ),
        ],
    )
    character = read_character_bvh(path)
    with pytest.raises(InputError, match=r"^the MOTION section asks for 3 frames; the limit"):
        motion_clip_bvh(character, limits=Limits(max_frames=2))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
def test_a_pipe_is_read_and_cut_off_at_the_size_limit(tmp_path):
    fifo = tmp_path / "piped.bvh"
    for limit, data in ((10_000, BASE), (100, BASE * 3)):
        os.mkfifo(fifo)
        feeder = threading.Thread(target=fifo.write_text, args=(data,), daemon=True)
        feeder.start()
        try:
            if limit > len(data):
                character = read_character_bvh(fifo, limits=Limits(max_file_bytes=limit))
                assert character.skeleton.names == ("Hips", "Spine", "Head", "Head_End")
            else:
                with pytest.raises(InputError) as caught:
                    read_character_bvh(fifo, limits=Limits(max_file_bytes=limit))
                assert str(caught.value) == (
                    f"{fifo}: the input asks for {len(data)} bytes; the limit is {limit}, "
                    "set by --max-file-size"
                )
        finally:
            feeder.join(timeout=30)
            fifo.unlink()


def test_a_character_device_is_refused_before_it_is_read(tmp_path):
    """``/dev/zero`` given as a character read until memory ran out (5.3 GB)."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("making a device node needs root")
    zero = tmp_path / "zero.bvh"
    try:
        os.mknod(zero, stat.S_IFCHR | 0o666, os.makedev(1, 5))
    except PermissionError:
        pytest.skip("this container may not make device nodes")
    assert_refused(run_cli("inspect", zero), 3, f"{zero}: is a device, not a file")


def test_utf16_text_with_its_byte_order_mark_reads():
    character = decode_character_bvh(BASE.encode("utf-16"))
    assert character.skeleton.names == ("Hips", "Spine", "Head", "Head_End")
    assert motion_clip_bvh(character).n_frames == 3


def test_the_streamed_motion_is_the_motion_written_in_one_piece(tmp_path, monkeypatch):
    """Chunks of FRAME_CHUNK frames (unwrapping the angles across their seams) give the
    bytes one chunk over the whole clip gives, and the file holds exactly those bytes."""
    character = chain(12)
    clip = bent_clip(character, 2 * FRAME_CHUNK + 300)
    out = tmp_path / "out.bvh"
    write_clip_bvh(out, character, clip)
    streamed, _ = encode_clip_bvh(character, clip)
    monkeypatch.setattr(bvh_module, "FRAME_CHUNK", clip.n_frames)
    whole, _ = encode_clip_bvh(character, clip)
    assert streamed == whole == out.read_bytes()
    back = read_character_bvh(out)
    assert motion_clip_bvh(back).n_frames == clip.n_frames
    assert back.source.channels[1][0] == "Xposition"  # the stretched bone moves its joint


def test_a_non_finite_value_reaching_the_writer_is_an_internal_error_and_writes_nothing(
    tmp_path, monkeypatch
):
    """The readers and the clip keep NaN out; should one arise in the writer's own
    arithmetic (a bug), the writer refuses (exit 1, "internal error") in whichever chunk it
    appears, and nothing is written: the old output stays."""
    character = chain(4)
    clip = bent_clip(character, 2 * FRAME_CHUNK)
    real = bvh_module._snap
    calls = []

    def poisoned(values, tiny):
        snapped = real(values, tiny)
        calls.append(snapped.shape)
        if len(calls) == 3:  # the OFFSETs, the first chunk's motion, then the second's
            snapped[5, 2] = np.nan
        return snapped

    monkeypatch.setattr(bvh_module, "_snap", poisoned)
    out = tmp_path / "out.bvh"
    out.write_bytes(b"old")
    with pytest.raises(FloatingPointError, match="non-finite"):
        write_clip_bvh(out, character, clip)
    assert len(calls) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]
    assert out.read_bytes() == b"old"
