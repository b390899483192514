"""The resource limits end to end (issue 10, item 3): the ``--max-*`` options of every
command that reads input, their values, and each limit refusing an input that asks for more
— before anything is made — with one line naming the file, the element, the size asked
for, the limit and the option that raises it (exit status 3; a bad option value is a usage
error, 2)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import FIXTURES

from sketchanim.cli.main import cli
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.formats import registry

HUMANOID = FIXTURES / "characters" / "humanoid.glb"
COMMANDS_READING_INPUT = ("convert", "classify", "inspect", "render", "diff")
LIMIT_FLAGS = ("--max-samples", "--max-strokes", "--max-frames", "--max-joints", "--max-file-size")


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def key(stroke_id: str, key_time: float, n: int = 3, **extra):
    points = [[500 + 10 * i, 236 + 280 * i, 0.05 * i] for i in range(n)]
    return {
        "id": stroke_id,
        "kind": "key",
        "body_line": {"from": "Head", "to": "LeftFoot"},
        "key_time": key_time,
        "points": points,
        **extra,
    }


def stroke_file(folder: Path, *strokes, **top) -> Path:
    path = folder / "s.json"
    doc = {"format": "sketchanim.strokes", "version": 1, "strokes": list(strokes), **top}
    path.write_text(json.dumps(doc))
    return path


def assert_refused(result, path: Path, located: str, folder: Path) -> None:
    """Exit 3 with exactly ``sketchanim: error: <file>: <located>``, no traceback, and no
    output (nor temporary) file in ``folder``."""
    assert result.exit_code == 3, result.output
    assert result.stderr == f"sketchanim: error: {path}: {located}\n"
    assert "Traceback" not in result.output
    assert not [p for p in folder.iterdir() if p.name.startswith(("out", ".out"))]


def convert(strokes: Path, folder: Path, *extra):
    return run("convert", strokes, "-c", HUMANOID, "-o", folder / "out.glb", *extra)


# The options ----------------------------------------------------------------------------


@pytest.mark.parametrize("command", COMMANDS_READING_INPUT)
def test_every_command_that_reads_input_takes_every_limit(command):
    result = run(command, "--help")
    assert result.exit_code == 0
    for flag in LIMIT_FLAGS:
        assert flag in result.stdout


def test_the_defaults_are_the_documented_ones():
    assert DEFAULT_LIMITS == Limits(
        max_samples=1_000_000,
        max_strokes=100_000,
        max_frames=1_000_000,
        max_joints=10_000,
        max_file_bytes=2 * 1024**3,
    )


@pytest.mark.parametrize(
    "size, limit",
    [
        ("100", 100),
        ("1K", 1024),
        ("1.5k", 1536),
        ("2KiB", 2048),
        ("500M", 500 * 1024**2),
        ("2G", 2 * 1024**3),
        ("3GB", 3 * 1024**3),
        ("1T", 1024**4),
    ],
)
def test_a_file_size_is_bytes_or_a_number_with_k_m_g_or_t(size, limit, tmp_path):
    path = tmp_path / "s.svg"
    body = '<svg xmlns="http://www.w3.org/2000/svg"><line x2="10"/></svg>'
    path.write_text(body + " " * (limit + 1 - len(body)) if limit < 10_000 else body)
    result = run("classify", path, "--max-file-size", size)
    if limit < 10_000:  # a file one byte over the limit
        assert_refused(
            result,
            path,
            f"the file asks for {limit + 1} bytes; the limit is {limit}, set by --max-file-size",
            tmp_path,
        )
    else:
        assert result.exit_code == 0, result.output


def test_a_file_exactly_at_the_size_limit_is_read(tmp_path):
    path = tmp_path / "s.svg"
    path.write_text('<svg xmlns="http://www.w3.org/2000/svg"><line x2="10"/></svg>')
    size = path.stat().st_size
    assert run("classify", path, "--max-file-size", size).exit_code == 0
    assert run("classify", path, "--max-file-size", size - 1).exit_code == 3


@pytest.mark.parametrize("value", ["10X", "0", "-1", "", "G", "1.5.5", "0.0001K", "two"])
@pytest.mark.parametrize("command", COMMANDS_READING_INPUT)
def test_a_bad_file_size_is_a_usage_error(command, value):
    result = run(command, "x.json", "--max-file-size", value)
    assert result.exit_code == 2, result.output
    assert "Invalid value for '--max-file-size'" in result.stderr
    assert "Traceback" not in result.output


@pytest.mark.parametrize("value", ["0", "-3", "abc", "1e6", "2.5"])
@pytest.mark.parametrize("flag", LIMIT_FLAGS[:4])
def test_a_bad_count_is_a_usage_error(flag, value):
    result = run("classify", "x.json", flag, value)
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{flag}'" in result.stderr
    assert "Traceback" not in result.output


# Strokes ----------------------------------------------------------------------------------


def test_strokes_past_the_limit_are_refused_before_they_are_read(tmp_path):
    path = stroke_file(tmp_path, key("a", 0), key("b", 1), key("c", 2))
    assert_refused(
        convert(path, tmp_path, "--max-strokes", 2),
        path,
        "strokes: the file asks for 3 strokes; the limit is 2, set by --max-strokes",
        tmp_path,
    )
    assert convert(path, tmp_path, "--max-strokes", 3).exit_code == 0


@pytest.mark.parametrize(
    "name, text, located",
    [
        (
            "s.svg",
            '<svg xmlns="http://www.w3.org/2000/svg"><line x2="9"/><line x2="8"/>'
            '<line x2="7"/></svg>',
            "<line> 2: the file asks for 3 strokes; the limit is 2, set by --max-strokes",
        ),
        (
            "s.svg",
            '<svg xmlns="http://www.w3.org/2000/svg"><defs><line id="l" x2="9"/></defs>'
            '<use href="#l"/><use href="#l"/><use href="#l"/></svg>',
            "<line id='l'>: <use> elements draw it 3 times and make 3 copies of elements in "
            "all; the limit is 2, set by --max-strokes",
        ),
        (
            "s.inkml",
            '<ink xmlns="http://www.w3.org/2003/InkML"><trace>0 0, 1 1</trace>'
            "<trace>0 0, 1 1</trace><trace>0 0, 1 1</trace></ink>",
            "the file asks for 3 strokes; the limit is 2, set by --max-strokes",
        ),
        (
            "s.ndjson",
            json.dumps({"drawing": [[[0, 1], [0, 1], [0, 9]]] * 3}),
            "drawing 0: the file asks for 3 strokes; the limit is 2, set by --max-strokes",
        ),
    ],
    ids=["svg", "svg <use>", "inkml", "quickdraw"],
)
def test_every_stroke_format_counts_its_strokes(name, text, located, tmp_path):
    path = tmp_path / name
    path.write_text(text)
    assert_refused(run("classify", path, "--max-strokes", 2), path, located, tmp_path)


def test_samples_past_the_limit_are_refused_for_a_stroke_and_for_the_file(tmp_path):
    path = stroke_file(tmp_path, key("a", 0, n=5))
    assert_refused(
        convert(path, tmp_path, "--max-samples", 4),
        path,
        "stroke 'a' (strokes[0].points): the stroke asks for 5 samples; the limit is 4, set "
        "by --max-samples",
        tmp_path,
    )
    path = stroke_file(tmp_path, key("a", 0), key("b", 1))
    assert_refused(
        convert(path, tmp_path, "--max-samples", 5),
        path,
        "stroke 'b' (strokes[1].points): with the strokes before it, the file asks for 6 "
        "samples; the limit is 5, set by --max-samples",
        tmp_path,
    )
    assert convert(path, tmp_path, "--max-samples", 6).exit_code == 0


@pytest.mark.parametrize(
    "name, text, located",
    [
        (
            # A half circle of radius 100: ⌈100 π / 2⌉ = 158 samples 2 px apart, and its start.
            "s.svg",
            '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000">'
            '<path id="arc" d="M 100 500 A 100 100 0 0 1 300 500"/></svg>',
            "stroke 'arc' (<path id='arc'>): the stroke asks for 159 samples; the limit is "
            "100, set by --max-samples",
        ),
        (
            "s.inkml",
            '<ink xmlns="http://www.w3.org/2003/InkML"><trace>'
            + ", ".join(["0 0"] * 101)
            + "</trace></ink>",
            "stroke 'trace0' (<trace> 0): the stroke asks for 101 samples; the limit is 100, "
            "set by --max-samples",
        ),
        (
            "s.ndjson",
            json.dumps({"drawing": [[list(range(101)), list(range(101)), list(range(101))]]}),
            "stroke 'd0.s0' (drawing 0, stroke 0): the stroke asks for 101 samples; the limit "
            "is 100, set by --max-samples",
        ),
    ],
    ids=["svg arc", "inkml", "quickdraw"],
)
def test_every_stroke_format_counts_its_samples_before_making_them(name, text, located, tmp_path):
    path = tmp_path / name
    path.write_text(text)
    assert_refused(run("classify", path, "--max-samples", 100), path, located, tmp_path)


def test_a_curve_asking_for_millions_of_samples_is_refused_before_it_is_sampled(tmp_path):
    # A cubic reaching 1e9 px: its control polygon bounds its length, and the count is
    # measured only once the bound is over the limit.
    path = tmp_path / "s.svg"
    path.write_text(
        '<svg xmlns="http://www.w3.org/2000/svg"><path id="far" d="M 0 0 C 0 0 1e8 1e8 0 1"/></svg>'
    )
    result = run("classify", path)
    assert result.exit_code == 3, result.output
    assert result.stderr.startswith(
        f"sketchanim: error: {path}: stroke 'far' (<path id='far'>): the stroke asks for "
    )
    assert result.stderr.endswith(" samples; the limit is 1000000, set by --max-samples\n")
    asked = float(result.stderr.split("asks for ")[1].split(" ")[0])
    assert 5e7 < asked < 1.5e8  # about 0.9e8 px drawn out and back, at 2 px a sample


# Frames -----------------------------------------------------------------------------------


def test_frames_past_the_limit_are_refused_before_they_are_made(tmp_path):
    path = stroke_file(tmp_path, key("a", 0), key("b", 1))
    assert_refused(
        convert(path, tmp_path, "--max-frames", 30),
        path,
        "stroke 'b' (strokes[1]): the clip, 1 s at 30 fps, asks for 31 frames; the limit is "
        "30, set by --max-frames",
        tmp_path,
    )
    result = convert(path, tmp_path, "--max-frames", 31)
    assert result.exit_code == 0, result.output
    assert "31 frames" in result.stderr


@pytest.mark.parametrize(
    "top, extra, located",
    [
        (
            {},
            ("--fps", "10000"),
            "stroke 'b' (strokes[1]): the clip, 1000 s at 10000 fps, asks for 10000001 "
            "frames; the limit is 1000000, set by --max-frames",
        ),
        (
            {"fps": 10000},
            (),
            "stroke 'b' (strokes[1]): the clip, 1000 s at 10000 fps, asks for 10000001 "
            "frames; the limit is 1000000, set by --max-frames",
        ),
    ],
    ids=["--fps", "the file's fps"],
)
def test_a_frame_rate_asking_for_millions_of_frames_is_refused(top, extra, located, tmp_path):
    path = stroke_file(tmp_path, key("a", 0), key("b", 1000), **top)
    assert_refused(convert(path, tmp_path, *extra), path, located, tmp_path)


def test_a_space_time_curve_played_for_years_is_refused(tmp_path):
    curve = {
        "id": "c",
        "kind": "space-time",
        "body_line": {"from": "Hips", "to": "Head"},
        "time_scale": 1e6,
        "points": [[100 + 8 * i, 500 + (i % 7), 0.01 * i] for i in range(100)],
    }
    path = stroke_file(tmp_path, curve)
    result = convert(path, tmp_path)
    assert_refused(
        result,
        path,
        "stroke 'c' (strokes[0]): the clip, 990000 s at 30 fps, asks for 29700001 frames; "
        "the limit is 1000000, set by --max-frames",
        tmp_path,
    )


# The limits reach every reader ------------------------------------------------------------


def test_render_and_classify_read_their_strokes_within_the_limits(tmp_path):
    path = stroke_file(tmp_path, key("a", 0), key("b", 1))
    animation = tmp_path / "anim.glb"
    assert run("convert", path, "-c", HUMANOID, "-o", animation).exit_code == 0
    located = "strokes: the file asks for 2 strokes; the limit is 1, set by --max-strokes"
    assert_refused(run("classify", path, "--max-strokes", 1), path, located, tmp_path)
    result = run(
        "render", animation, "--strokes", path, "-o", tmp_path / "out.png", "--max-strokes", 1
    )
    if result.exit_code == 2:  # the render extra is absent: nothing was read
        pytest.skip(result.stderr.strip())
    assert_refused(result, path, located, tmp_path)


@pytest.mark.parametrize("command", ["inspect", "diff"])
def test_inspect_and_diff_take_the_limits(command, tmp_path):
    args = [HUMANOID] if command == "inspect" else [HUMANOID, HUMANOID]
    flags = ["--max-joints", 10_000, "--max-frames", 5, "--max-file-size", "2G"]
    result = run(command, *args, *flags)
    # The rig's rest pose has no animation to diff: that is exit 3, read within the limits.
    assert result.exit_code == (0 if command == "inspect" else 3), result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    "rig", ["humanoid.glb", "humanoid.usda", "humanoid.bvh"], ids=["gltf", "usd", "bvh"]
)
def test_read_character_hands_the_limits_to_every_reader(rig, tmp_path):
    """Each character reader checks the joint limit it is handed (the humanoid has 65)."""
    path = FIXTURES / "characters" / rig
    if not path.exists():
        result = run(
            "convert",
            FIXTURES / "strokes" / "humanoid_keys.json",
            "-c",
            FIXTURES / "characters" / "humanoid.glb",
            "-o",
            tmp_path / rig,
        )
        assert result.exit_code == 0, result.output
        path = tmp_path / rig
    assert registry.read_character(path, limits=Limits(max_joints=200)).skeleton.n_joints
    with pytest.raises(InputError, match=r"joints; the limit is 7, set by --max-joints$"):
        registry.read_character(path, limits=Limits(max_joints=7))
