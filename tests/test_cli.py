"""The command line end to end: conversions of the fixtures, exit statuses and messages."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES, ROOT, SHARED, SHARED_GLTF, SHARED_PRESENT, shared_or_skip
from gltf_eval import GltfFile

from sketchanim.cli.main import cli

CHARACTERS = FIXTURES / "characters"
STROKES = FIXTURES / "strokes"
FIXTURE_RUNS = [
    (p, CHARACTERS / f"{p.stem.split('_')[0]}.glb") for p in sorted(STROKES.glob("*.json"))
]


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def write(tmp_path, name, doc):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return path


def key_doc(**stroke):
    base = {
        "id": "k1",
        "kind": "key",
        "body_line": {"from": "Head", "to": "LeftFoot"},
        "key_time": 0.0,
        "points": [[500, 236, 0.0], [530, 500, 0.1], [520, 808, 0.2]],
    }
    base.update(stroke)
    return {"format": "sketchanim.strokes", "version": 1, "strokes": [base]}


@pytest.mark.parametrize("strokes, character", FIXTURE_RUNS, ids=[s.name for s, _ in FIXTURE_RUNS])
def test_every_fixture_converts_to_a_valid_animated_glb(
    strokes, character, tmp_path, gltf_validator
):
    out = tmp_path / "out.glb"
    result = run("convert", strokes, "--character", character, "-o", out)
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output
    assert gltf_validator.error_codes(out) == {}
    g = GltfFile(out)
    (anim,) = g.json["animations"]
    assert anim["name"] == strokes.stem and anim["channels"]


@pytest.mark.parametrize("rig", SHARED_GLTF, ids=[p.name for p in SHARED_GLTF])
def test_inspect_reads_every_shared_rig(rig):
    result = run("inspect", rig, "--json")
    assert result.exit_code == 0, result.output
    d = json.loads(result.output)
    assert d["joint_count"] == len(d["joints"]) > 0
    assert d["view"]["projection"] == "orthographic"
    text = run("inspect", rig)
    assert text.exit_code == 0 and "maximal linear chains" in text.output


def test_inspect_lists_tree_chains_box_and_view():
    result = run("inspect", CHARACTERS / "humanoid.glb", "--json")
    d = json.loads(result.output)
    assert d["joint_count"] == 27
    assert len(d["chains"]) == 10  # 5 extremities: C(5, 2) chains, as the thesis counts
    names = {(c["from"], c["to"]) for c in d["chains"]}
    assert ("mixamorig:HeadTop_End", "mixamorig:LeftToe_End") in names
    assert d["rest_bounds"]["max"][1] == pytest.approx(1.75)
    view = d["view"]
    assert view["name"] == "front"
    assert view["ortho_height"] == pytest.approx(1.5 * (1.75 - 0.025))
    side = json.loads(
        run("inspect", CHARACTERS / "humanoid.glb", "--json", "--view", "left").output
    )
    assert side["view"]["name"] == "left" and side["view"]["eye"][0] < 0


def test_the_cli_knows_every_builtin_view():
    from sketchanim.cli.main import VIEW_CHOICES
    from sketchanim.engine.view import BUILTIN_VIEWS

    assert tuple(BUILTIN_VIEWS) == VIEW_CHOICES


def test_schema_prints_the_json_schema():
    result = run("schema")
    assert result.exit_code == 0
    assert json.loads(result.output)["title"].startswith("sketchanim stroke file")


def test_fps_and_stretch_options(tmp_path, gltf_validator):
    out = tmp_path / "o.gltf"
    strokes = STROKES / "humanoid_keys.json"
    result = run(
        "convert",
        strokes,
        "-c",
        CHARACTERS / "humanoid.glb",
        "-o",
        out,
        "--fps",
        "12",
        "--stretch",
        "scale",
        "--preserve-volume",
    )
    assert result.exit_code == 0, result.output
    assert "largest shear" in result.output
    assert gltf_validator.error_codes(out) == {}
    g = GltfFile(out)
    times = g.accessor(g.json["animations"][0]["samplers"][0]["input"])[:, 0]
    # The 12 fps grid over the 2 s of keys, plus the key times 0.6 s and 1.2 s that are off it.
    assert np.allclose(times, np.sort(np.concatenate([np.arange(25) / 12, [0.6, 1.2]])), atol=1e-6)
    assert any(c["target"]["path"] == "scale" for c in g.json["animations"][0]["channels"])


def test_same_inputs_give_byte_identical_outputs(tmp_path, gltf_validator):
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    for out in (a, b):
        assert (
            run(
                "convert", STROKES / "dragon_side.json", "-c", CHARACTERS / "dragon.glb", "-o", out
            ).exit_code
            == 0
        )
    assert a.read_bytes() == b.read_bytes()
    assert gltf_validator.error_codes(a) == {}


def assert_error(result, status, message, tmp_path=None):
    assert result.exit_code == status, result.output
    lines = [line for line in result.output.splitlines() if line]
    assert len(lines) == 1, result.output
    assert (
        lines[0].startswith("sketchanim: error: ")
        or lines[0].startswith("Usage:")
        or "Error" in lines[0]
    )
    assert message in lines[0], lines[0]
    assert "Traceback" not in result.output
    if tmp_path is not None:
        assert not [p for p in tmp_path.iterdir() if p.stem in ("o", "out") or p.suffix == ".part"]


HUMANOID = CHARACTERS / "humanoid.glb"
SKETCHANIM = (sys.executable, "-m", "sketchanim.cli.main")  # the console script, as a process


@pytest.mark.parametrize(
    "doc, message",
    [
        ("{oops", "is not valid JSON"),
        ({**key_doc(), "version": 3}, "version 3 is not supported"),
        (key_doc(kind="zigzag"), "stroke 'k1' (strokes[0].kind): unknown kind 'zigzag'"),
        (
            key_doc(body_line={"from": "Haed", "to": "LeftFoot"}),
            "stroke 'k1' (strokes[0]): unknown joint 'Haed'; closest: mixamorig:Head",
        ),
        (key_doc(points=[]), "stroke 'k1' (strokes[0].points): the stroke has no samples"),
        (key_doc(points=[[1, 2, 0]]), "the stroke has a single sample"),
        (key_doc(points=[[1, 2, 0], [3, 4, -1]]), "times decrease"),
        (key_doc(points=[[5, 5, 0], [5, 5, 1]]), "no length"),
        (key_doc(kind="twist"), "kind 'twist' is not supported by this version"),
        (key_doc(view="diagonal"), "unknown view 'diagonal'"),
    ],
)
def test_bad_stroke_files_exit_3_with_one_line(tmp_path, doc, message):
    strokes = write(tmp_path, "s.json", doc)
    result = run("convert", strokes, "-c", HUMANOID, "-o", tmp_path / "out.glb")
    assert_error(result, 3, message, tmp_path)
    assert str(strokes) in result.output


def test_nan_coordinate_exits_3(tmp_path):
    text = json.dumps(key_doc()).replace("[530, 500, 0.1]", "[530, NaN, 0.1]")
    result = run(
        "convert", write(tmp_path, "s.json", text), "-c", HUMANOID, "-o", tmp_path / "o.glb"
    )
    assert_error(result, 3, "strokes[0].points[1]): not a finite number", tmp_path)


def test_missing_files_exit_3(tmp_path):
    result = run("convert", tmp_path / "none.json", "-c", HUMANOID, "-o", tmp_path / "o.glb")
    assert_error(result, 3, f"{tmp_path / 'none.json'}: no such file", tmp_path)
    strokes = write(tmp_path, "s.json", key_doc())
    result = run("convert", strokes, "-c", tmp_path / "none.glb", "-o", tmp_path / "o.glb")
    assert_error(result, 3, "none.glb: no such file", tmp_path)


def test_gltf_without_skin_exits_3(tmp_path):
    rig = write(
        tmp_path,
        "static.gltf",
        {"asset": {"version": "2.0"}, "nodes": [{"name": "n"}], "scenes": [{"nodes": [0]}]},
    )
    strokes = write(tmp_path, "s.json", key_doc())
    result = run("convert", strokes, "-c", rig, "-o", tmp_path / "o.glb")
    assert_error(result, 3, f"{rig}: has no skin", tmp_path)


def test_unwritable_output_exits_4_and_leaves_nothing(tmp_path):
    strokes = write(tmp_path, "s.json", key_doc())
    result = run("convert", strokes, "-c", HUMANOID, "-o", tmp_path / "missing" / "o.glb")
    assert_error(result, 4, "does not exist", tmp_path)
    result = CliRunner().invoke(
        cli, ["convert", str(strokes), "-c", str(HUMANOID), "-o", str(tmp_path)]
    )
    assert result.exit_code == 2 and "is a directory" in result.output  # click: a usage error


def test_an_output_that_cannot_be_written_exits_4_and_leaves_nothing(tmp_path):
    """A folder nobody may write to; as root, who may write into any folder, a full device
    made under tmp_path (no test writes outside it)."""
    strokes = write(tmp_path, "s.json", key_doc())
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        try:
            result = run("convert", strokes, "-c", HUMANOID, "-o", locked / "o.glb")
            assert_error(result, 4, f"{locked / 'o.glb'}: cannot write output: Permission denied")
            assert list(locked.iterdir()) == []
        finally:
            locked.chmod(0o700)
        return
    full = tmp_path / "full"
    try:
        os.mknod(full, stat.S_IFCHR | 0o666, os.makedev(1, 7))
    except PermissionError:
        pytest.skip("this container may not make device nodes")
    result = run("convert", strokes, "-c", HUMANOID, "-o", full, "--format", "glb")
    assert_error(result, 4, f"{full}: cannot write output: No space left on device")
    assert stat.S_ISCHR(os.lstat(full).st_mode) and sorted(tmp_path.iterdir()) == [full, strokes]


def test_unknown_output_suffix_exits_4(tmp_path):
    strokes = write(tmp_path, "s.json", key_doc())
    result = run("convert", strokes, "-c", HUMANOID, "-o", tmp_path / "o.fbx")
    assert_error(result, 4, "cannot tell the output format from '.fbx'", tmp_path)


def test_a_failed_conversion_keeps_an_existing_output(tmp_path):
    out = tmp_path / "o.glb"
    out.write_bytes(b"previous")
    strokes = write(tmp_path, "s.json", key_doc(kind="zigzag"))
    assert run("convert", strokes, "-c", HUMANOID, "-o", out).exit_code == 3
    assert out.read_bytes() == b"previous"


def test_usage_errors_exit_2(tmp_path):
    result = CliRunner().invoke(cli, ["convert", "x.json"])
    assert result.exit_code == 2 and "Missing option" in result.output
    result = CliRunner().invoke(
        cli, ["convert", "x.json", "-c", "a.glb", "-o", "b.glb", "--stretch", "rubber"]
    )
    assert result.exit_code == 2
    result = CliRunner().invoke(
        cli, ["convert", "x.json", "-c", "a.glb", "-o", "b.glb", "--preserve-volume"]
    )
    assert result.exit_code == 2 and "--preserve-volume needs --stretch scale" in result.output


def test_the_console_script_runs_as_a_process(tmp_path, gltf_validator):
    out = tmp_path / "o.glb"
    proc = subprocess.run(
        [
            *SKETCHANIM,
            "convert",
            str(STROKES / "humanoid_pose.json"),
            "-c",
            str(HUMANOID),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    assert gltf_validator.error_codes(out) == {}
    proc = subprocess.run(
        [
            *SKETCHANIM,
            "convert",
            "nope.json",
            "-c",
            str(HUMANOID),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 3
    assert proc.stderr.strip() == "sketchanim: error: nope.json: no such file"


SPACE_TIME_RUNS = [
    ("dragon_path.json", "dragon.glb", "path", 1),
    ("lamp_hops.json", "lamp.glb", "bounce", 3),
    ("worm_roll.json", "worm.glb", "roll", 1),
    ("worm_bounce_roll_bounce.json", "worm.glb", "bounce+roll+bounce", 3),
]


@pytest.mark.parametrize(
    "strokes, character, behaviour, hops", SPACE_TIME_RUNS, ids=[r[0] for r in SPACE_TIME_RUNS]
)
def test_classify_explains_each_behaviour(strokes, character, behaviour, hops, tmp_path):
    result = run("classify", STROKES / strokes, "-c", CHARACTERS / character, "--json")
    assert result.exit_code == 0, result.output
    (entry,) = json.loads(result.output)["strokes"]
    assert entry["kind"] == "space-time" and entry["behaviour"] == behaviour
    assert len(entry["hops"]) == hops and len(entry["cusps"]) == hops - 1
    for cusp in entry["cusps"]:
        assert cusp["t_in"] <= cusp["time"] <= cusp["t_out"]
        assert cusp["dwell_s"] == pytest.approx(cusp["t_out"] - cusp["t_in"], abs=2e-4)
    assert ("roll" in behaviour) == bool(entry["loops"])
    text = run("classify", STROKES / strokes, "-c", CHARACTERS / character)
    assert text.exit_code == 0 and f"space-time {behaviour}" in text.output
    if hops > 1:
        assert "cusp at u" in text.output and "dwell" in text.output
    converted = run(
        "convert",
        STROKES / strokes,
        "-c",
        CHARACTERS / character,
        "-o",
        tmp_path / "out.glb",
    )
    assert f"space-time {behaviour}" in converted.output


def test_classify_without_a_character_and_for_keys():
    result = run("classify", STROKES / "humanoid_keys.json", "--json")
    assert result.exit_code == 0
    entries = json.loads(result.output)["strokes"]
    assert {e["kind"] for e in entries} == {"key"}


def curve_doc(points, **stroke):
    base = {
        "id": "c",
        "kind": "space-time",
        "body_line": {"from": "Head", "to": "LeftFoot"},
        "points": points,
    }
    base.update(stroke)
    return {"format": "sketchanim.strokes", "version": 1, "strokes": [base]}


@pytest.mark.parametrize(
    "doc, message",
    [
        (
            curve_doc([[500, 500, 0.0], [520, 500, 0.1], [540, 500, 0.2]]),
            "the space-time curve is shorter than its body line",
        ),
        (curve_doc([[100, 500, 0.0], [500, 500, 0.0], [900, 500, 0.0]]), "times do not increase"),
        (
            curve_doc([[100, 500, 0.0], [500, 500, 0.1]], behaviour="hop"),
            "behaviour must be one of",
        ),
        (
            curve_doc([[100, 500, 0.0], [900, 500, 1.0]], time_scale=0),
            "(strokes[0].time_scale): must be positive",
        ),
        (curve_doc([[100, 500, 0.0], [900, 500, 1.0]], start=-1), "start must not be negative"),
    ],
)
def test_bad_space_time_curves_exit_3(tmp_path, doc, message):
    result = run(
        "convert", write(tmp_path, "s.json", doc), "-c", HUMANOID, "-o", tmp_path / "o.glb"
    )
    assert_error(result, 3, message, tmp_path)


def test_a_body_line_takes_one_curve_and_keys_drawn_over_it(tmp_path):
    doc = curve_doc([[100 + 8 * i, 500 + 30 * np.sin(i / 9), i / 60] for i in range(100)])
    doc["strokes"].append(key_doc()["strokes"][0])  # a key over-sketched on it (§5.3.1)
    made = tmp_path / "made"
    made.mkdir()
    result = run("convert", write(made, "s.json", doc), "-c", HUMANOID, "-o", made / "o.glb")
    assert result.exit_code == 0, result.output
    assert "space-time path, 1 key drawn over it" in result.stderr
    doc["strokes"].append({**doc["strokes"][0], "id": "c2"})
    result = run(
        "convert", write(tmp_path, "s.json", doc), "-c", HUMANOID, "-o", tmp_path / "o.glb"
    )
    assert_error(result, 3, "stroke 'c2' (strokes[2]): its body line is already driven", tmp_path)


def test_an_auto_stroke_that_looks_like_a_key_needs_a_key_time(tmp_path):
    doc = key_doc(kind="auto")
    del doc["strokes"][0]["key_time"]
    result = run(
        "convert", write(tmp_path, "s.json", doc), "-c", HUMANOID, "-o", tmp_path / "o.glb"
    )
    assert_error(result, 3, "is a key line (it is 1.0 times its body line's length", tmp_path)


OTHER_STROKES = sorted(STROKES.glob("*.svg")) + sorted(STROKES.glob("*.inkml"))
RECORDINGS = (
    [
        (SHARED / "strokes" / "quickdraw" / "small_raw_airplane.json", ["--drawing", "0"]),
        (SHARED / "strokes" / "quickdraw" / "small_raw_bee.json", ["--drawing", "3"]),
        (SHARED / "strokes" / "inkml" / "wacom_reference.inkml", []),
        (SHARED / "strokes" / "svg" / "delfem2_shape0.svg", []),
        (SHARED / "strokes" / "svg" / "delfem2_shape2.svg", []),
    ]
    if SHARED_PRESENT
    else []
)


@pytest.mark.parametrize("strokes", OTHER_STROKES, ids=[p.name for p in OTHER_STROKES])
def test_svg_and_inkml_fixtures_convert(strokes, tmp_path, gltf_validator):
    out = tmp_path / "out.glb"
    result = run("convert", strokes, "-c", HUMANOID, "-o", out, "--verbose")
    assert result.exit_code == 0, result.output
    assert gltf_validator.error_codes(out) == {}


@pytest.mark.parametrize("strokes, extra", RECORDINGS, ids=[p.name for p, _ in RECORDINGS])
def test_real_recordings_convert_with_automatic_body_lines(
    strokes, extra, tmp_path, gltf_validator
):
    out = tmp_path / "out.glb"
    result = run("convert", strokes, "-c", HUMANOID, "-o", out, *extra)
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output
    assert gltf_validator.error_codes(out) == {}


def test_body_line_option_drives_strokes_that_name_none(tmp_path):
    svg = tmp_path / "s.svg"
    svg.write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000">'
        '<path d="M 500 240 C 560 400 560 600 540 810" data-kind="key" data-key-time="0"/></svg>'
    )
    result = run(
        "convert", svg, "-c", HUMANOID, "-o", tmp_path / "o.glb", "--body-line", "Head:LeftFoot"
    )
    assert result.exit_code == 0, result.output
    assert "primary line mixamorig:Head:mixamorig:LeftFoot" in result.output
    result = run(
        "convert", svg, "-c", HUMANOID, "-o", tmp_path / "o.glb", "--body-line", "Hed:LeftFoot"
    )
    assert_error(result, 3, "unknown joint 'Hed'")
    result = run(
        "convert",
        STROKES / "humanoid_pose.json",
        "-c",
        HUMANOID,
        "-o",
        tmp_path / "o.glb",
        "--drawing",
        "2",
    )
    assert_error(result, 3, "--drawing picks a drawing of a Quick, Draw! file")


@pytest.mark.parametrize(
    "suffix, fmt", [(".usda", None), (".usdc", None), (".bvh", None), (".out", "bvh")]
)
def test_convert_writes_every_output_format(suffix, fmt, tmp_path):
    out = tmp_path / f"o{suffix}"
    args = ["convert", STROKES / "humanoid_keys.json", "-c", HUMANOID, "-o", out]
    result = run(*args, *(["--format", fmt] if fmt else []))
    assert result.exit_code == 0, result.output
    head = out.read_bytes()[:16]
    assert (
        head.startswith(b"HIERARCHY")
        if suffix in (".bvh", ".out")
        else head.startswith(b"#usda") or head.startswith(b"PXR-USDC")
    )


def test_bvh_order_option(tmp_path):
    out = tmp_path / "o.bvh"
    result = run(
        "convert", STROKES / "humanoid_pose.json", "-c", HUMANOID, "-o", out, "--bvh-order", "XYZ"
    )
    assert result.exit_code == 0
    assert "Xrotation Yrotation Zrotation" in out.read_text()


def test_usd_and_bvh_characters_are_inspected_and_animated(tmp_path):
    shared_or_skip()
    for rig in ("CesiumMan.usdz", "cmu_walk_cgspeed.bvh", "openusd_twoBends.usda"):
        result = run("inspect", SHARED / "characters" / rig, "--json")
        assert result.exit_code == 0, result.output
        assert json.loads(result.output)["joint_count"] > 0
    doc = key_doc(body_line={"from": "Head", "to": "LeftFoot"})
    strokes = write(tmp_path, "s.json", doc)
    result = run(
        "convert",
        strokes,
        "-c",
        SHARED / "characters" / "cmu_walk_cgspeed.bvh",
        "-o",
        tmp_path / "w.glb",
    )
    assert result.exit_code == 0, result.output
    assert "warning" not in result.output  # a BVH has no mesh to lose
    written = GltfFile(tmp_path / "w.glb").json
    (skin,) = written["skins"]
    assert len(skin["joints"]) == len(written["nodes"])  # clients see every joint as a bone


def recording_strokes(kind):
    """Tablet logs as stroke files (a test helper, as the issue asks): the .svc columns x y
    time pen_status …, split into pen-down strokes; the browser pointer log's x/y/time."""
    base = SHARED / "strokes" / "tablet"
    if kind == "pointer":
        log = json.loads((base / "html_pointer_signal.json").read_text())
        rows = [[x, y, t / 1000.0] for x, y, t in zip(log["x"], log["y"], log["time"], strict=True)]
        return [rows]
    name = "signal.svc" if kind == "svc-seconds" else "jack_18-07-2014_M_0006_Doe_12-10-2020.svc"
    table = np.loadtxt(base / name, skiprows=1)
    seconds = table[:, 2] if kind == "svc-seconds" else (table[:, 2] - table[0, 2]) / 1000.0
    down = table[:, 3] > 0
    strokes, current = [], []
    for (x, y), t, d in zip(table[:, :2], seconds, down, strict=True):
        if d:
            current.append([float(x), float(-y), float(t)])  # tablet y points up
        elif current:
            strokes.append(current)
            current = []
    if current:
        strokes.append(current)
    return [s for s in strokes if len(s) > 20]


@pytest.mark.parametrize("kind", ["pointer", "svc-seconds", "svc-ms"])
def test_tablet_recordings_convert_as_space_time_curves(kind, tmp_path, gltf_validator):
    shared_or_skip()
    strokes = recording_strokes(kind)
    longest = max(strokes, key=len)
    pts = np.array(longest)
    # Fit the recording to the canvas the humanoid is framed in.
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    pts[:, :2] = (pts[:, :2] - lo) / max(hi - lo) * 900 + 50
    doc = {
        "format": "sketchanim.strokes",
        "version": 1,
        "strokes": [
            {
                "id": kind,
                "kind": "space-time",
                "body_line": {"from": "Head", "to": "LeftFoot"},
                "behaviour": "path",
                "points": pts.round(3).tolist(),
            }
        ],
    }
    out = tmp_path / "out.glb"
    result = run("convert", write(tmp_path, "s.json", doc), "-c", HUMANOID, "-o", out)
    assert result.exit_code == 0, result.output
    assert gltf_validator.error_codes(out) == {}
    times = np.array(longest)[:, 2]
    assert np.all(np.diff(times) >= 0)


BAD_FILES = [
    (
        "strokes",
        "empty.svg",
        '<svg xmlns="http://www.w3.org/2000/svg"><rect width="5" height="5"/></svg>',
        "has no <path>, <polyline>, <polygon> or <line> to read as a stroke",
    ),
    ("strokes", "none.inkml", '<ink xmlns="http://www.w3.org/2003/InkML"></ink>', "has no <trace>"),
    (
        "strokes",
        "bad.inkml",
        '<ink xmlns="http://www.w3.org/2003/InkML"><traceFormat><channel name="X"/>'
        '<channel name="Y"/><channel name="T"/></traceFormat>'
        '<trace xml:id="t7">1 2 0, 3 4</trace></ink>',
        "a point has 2 values but the traceFormat has 3 channels",
    ),
    (
        "strokes",
        "cut.svg",
        '<svg xmlns="http://www.w3.org/2000/svg"><path d="M0 0 L5',
        "is not valid XML",
    ),
    ("character", "noskel.usda", '#usda 1.0\ndef Xform "W" {}\n', "has no UsdSkel Skeleton"),
    ("character", "cut.usda", '#usda 1.0\ndef Xform "W" {\n def Sk', "is not a valid USD file"),
    (
        "character",
        "bad.bvh",
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition\n}\n"
        "MOTION\nFrames: 1\nFrame Time: 0.1\n0 0\n",
        "line 5:",
    ),
    (
        "character",
        "cut.bvh",
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation "
        "Zrotation\n}\nMOTION\nFrames: 3\nFrame Time: 0.1\n0 0 0\n",
        "truncated",
    ),
    ("character", "cut.glb", b"glTF\x02\x00\x00\x00\x00\x10\x00\x00" + b"\x00" * 8, "truncated"),
]


@pytest.mark.parametrize("role, name, content, message", BAD_FILES, ids=[b[1] for b in BAD_FILES])
def test_bad_files_of_every_format_exit_3_naming_the_file(role, name, content, message, tmp_path):
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    if role == "strokes":
        result = run("convert", path, "-c", HUMANOID, "-o", tmp_path / "o.glb")
    else:
        result = run(
            "convert", STROKES / "humanoid_pose.json", "-c", path, "-o", tmp_path / "o.glb"
        )
    assert_error(result, 3, message, tmp_path)
    assert str(path) in result.output


def test_usd_is_imported_only_for_usd_files(tmp_path):
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from sketchanim.cli.main import cli\n"
        f"r = CliRunner().invoke(cli, ['convert', {str(STROKES / 'humanoid_pose.json')!r}, '-c', "
        f"{str(HUMANOID)!r}, '-o', {str(tmp_path / 'o.glb')!r}])\n"
        "assert r.exit_code == 0, r.output\n"
        "print('pxr' in sys.modules, 'svgelements' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False False"


# Where outputs go, and never over an input (issue 7, items 1 and 2) ----------------------

STDOUT_FORMATS = ("glb", "gltf", "usda", "usdc", "usdz", "bvh")


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """The folder tempfile makes its private folders in, to see that none stays."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(folder))
    return folder


@pytest.mark.parametrize("fmt", STDOUT_FORMATS)
def test_dash_writes_the_same_bytes_as_a_file_to_stdout_and_nothing_else(
    fmt, tmp_path, private_tmp
):
    args = ("convert", STROKES / "humanoid_keys.json", "-c", HUMANOID)
    out = tmp_path / f"o.{fmt}"
    assert run(*args, "-o", out).exit_code == 0
    result = run(*args, "-o", "-", "--format", fmt)
    assert result.exit_code == 0, result.stderr
    assert result.stdout_bytes == out.read_bytes()
    assert result.stderr.startswith("wrote <stdout>: 61 frames, 2.000 s at 30 fps\n")
    assert list(private_tmp.iterdir()) == []


def test_a_textured_usd_on_stdout_leaves_its_textures_out_and_says_so(private_tmp):
    """Nothing can go beside standard output: a .usda there keeps the base colour factors,
    references no texture file (none would exist), and says to use .usdz."""
    rig = shared_or_skip() / "characters" / "CesiumMan.glb"
    result = run("convert", STROKES / "tablet_xytf.inkml", "-c", rig, "-o", "-", "--format", "usda")
    assert result.exit_code == 0, result.stderr
    assert (
        "sketchanim: warning: textures are not written: a USD text or crate file on standard "
        "output or a device cannot have its 1 texture files beside it; use .usdz for a "
        "self-contained file"
    ) in result.stderr
    text = result.stdout_bytes.decode()
    assert "UsdPreviewSurface" in text and "@" not in text  # no asset path at all
    assert list(private_tmp.iterdir()) == []


def test_dash_without_format_is_a_usage_error():
    result = run("convert", STROKES / "humanoid_pose.json", "-c", HUMANOID, "-o", "-")
    assert result.exit_code == 2 and result.stdout_bytes == b""
    assert result.stderr.splitlines()[-1] == "Error: -o - (standard output) needs --format"


@pytest.fixture
def rigs(tmp_path):
    """The humanoid as a GLB, a BVH and a USDA character under tmp_path."""
    paths = {"glb": tmp_path / "rig.glb"}
    paths["glb"].write_bytes(HUMANOID.read_bytes())
    for fmt in ("bvh", "usda"):
        paths[fmt] = tmp_path / f"rig.{fmt}"
        result = run("convert", STROKES / "humanoid_pose.json", "-c", HUMANOID, "-o", paths[fmt])
        assert result.exit_code == 0, result.output
    return paths


def assert_refused(result, output, description):
    assert result.exit_code == 2, result.output
    assert result.stderr.splitlines()[-1] == (
        f"Error: the output {output} is {description}; sketchanim never overwrites its inputs"
    )


@pytest.mark.parametrize("fmt", ("glb", "bvh", "usda"))
def test_an_output_naming_the_character_is_refused_before_any_work(fmt, rigs, tmp_path):
    rig = rigs[fmt]
    before = rig.read_bytes()
    broken = write(tmp_path, "broken.json", "{oops")  # not even read: exit 2, not 3
    result = run("convert", broken, "-c", rig, "-o", rig)
    assert_refused(result, rig, f"the character {rig}")
    assert rig.read_bytes() == before


def test_an_output_naming_the_stroke_file_is_refused(tmp_path):
    strokes = write(tmp_path, "strokes.json", key_doc())
    before = strokes.read_bytes()
    result = run("convert", strokes, "-c", HUMANOID, "-o", strokes, "--format", "glb")
    assert_refused(result, strokes, f"the stroke file {strokes}")
    assert strokes.read_bytes() == before


def test_a_symlink_or_a_hard_link_to_the_character_is_the_character(rigs, tmp_path):
    rig = rigs["glb"]
    before = rig.read_bytes()
    link = tmp_path / "link.glb"
    link.symlink_to(rig)
    hard = tmp_path / "hard.glb"
    os.link(rig, hard)
    for output in (link, hard):
        result = run("convert", STROKES / "humanoid_pose.json", "-c", rig, "-o", output)
        assert_refused(result, output, f"the character {rig}")
    assert rig.read_bytes() == before and link.is_symlink()


def test_an_output_naming_a_layer_of_the_usd_character_is_refused(rigs, tmp_path):
    layer = rigs["usda"]
    before = layer.read_bytes()
    top = write(tmp_path, "top.usda", f"#usda 1.0\n(\n    subLayers = [@{layer}@]\n)\n")
    result = run("convert", STROKES / "humanoid_pose.json", "-c", top, "-o", layer)
    assert_refused(result, layer, f"{layer}, which the character was read from")
    assert layer.read_bytes() == before


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
def test_sigterm_while_convert_waits_on_its_output_leaves_no_temporary_file(tmp_path):
    """A USD output to a FIFO is exported in a private folder, then copied into the FIFO,
    whose opening waits for a reader: SIGTERM then must remove the private folder."""
    private = tmp_path / "tmp"
    private.mkdir()
    fifo = tmp_path / "out.usda"
    os.mkfifo(fifo)
    proc = subprocess.Popen(
        [
            *SKETCHANIM,
            "convert",
            str(STROKES / "humanoid_pose.json"),
            "-c",
            str(HUMANOID),
            "-o",
            str(fifo),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "TMPDIR": str(private)},
    )
    try:
        deadline = time.monotonic() + 120
        while not list(private.glob("sketchanim-*/output.usda")):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143
    assert (stdout, stderr) == ("", "sketchanim: terminated\n")
    assert list(private.iterdir()) == [] and stat.S_ISFIFO(os.lstat(fifo).st_mode)


# classify matches convert; one body-line syntax (issue 7, items 9 and 10) ---------------

QUICKDRAW = SHARED / "strokes" / "quickdraw"
HEAD_TO_FOOT = "mixamorig:Head:mixamorig:LeftFoot"
#: Drawings with pen taps (airplane 40 and 46, bee 0, 9, 11, 13), a first stroke that is a
#: curve (airplane 0, bee 0), and many strokes landing on one line.
QUICKDRAW_RUNS = [
    (name, drawing, extra)
    for name, drawings in (
        ("small_raw_airplane.json", (0, 1, 11, 40, 46)),
        ("small_raw_bee.json", (0, 3, 9, 11, 13)),
    )
    for drawing in drawings
    for extra in ((), ("--body-line", HEAD_TO_FOOT))
]
#: A body line of each fixture character, for the strokes that name none.
FIXTURE_LINES = {
    "humanoid": HEAD_TO_FOOT,
    "dragon": "HeadTip:Tail7",
    "lamp": "Base:HeadTip",
    "worm": "Worm0:Worm9",
}
FIXTURE_PARITY = [
    (strokes, character, extra)
    for strokes, character in [
        *FIXTURE_RUNS,
        *((p, HUMANOID) for p in OTHER_STROKES),
    ]
    for extra in ((), ("--body-line", FIXTURE_LINES[character.stem]))
]


def warnings_of(result):
    return [line for line in result.stderr.splitlines() if line.startswith("sketchanim: warning")]


def assert_classify_matches_convert(strokes, character, extra, tmp_path):
    """classify and convert agree on the exit status, the error, and every warning about
    the strokes (convert's others come after them: matching and writing)."""
    converted = run("convert", strokes, "-c", character, "-o", tmp_path / "o.glb", *extra)
    classified = run("classify", strokes, "-c", character, "--json", *extra)
    assert classified.exit_code == converted.exit_code, (converted.output, classified.output)
    if converted.exit_code:
        assert classified.stderr == converted.stderr
        return None
    said, told = warnings_of(classified), warnings_of(converted)
    assert told[: len(said)] == said
    assert not any("is skipped" in w for w in told[len(said) :])
    description = json.loads(classified.stdout)
    assert description["warnings"] == [w.removeprefix("sketchanim: warning: ") for w in said]
    return description, converted


@pytest.mark.parametrize(
    "name, drawing, extra",
    QUICKDRAW_RUNS,
    ids=[f"{n[10:-5]}-{d}{'-body-line' if e else ''}" for n, d, e in QUICKDRAW_RUNS],
)
def test_classify_matches_convert_on_quickdraw_recordings(name, drawing, extra, tmp_path):
    path = shared_or_skip() / "strokes" / "quickdraw" / name
    got = assert_classify_matches_convert(
        path, HUMANOID, ("--drawing", str(drawing), *extra), tmp_path
    )
    assert got is not None  # a recording names no line: what cannot join is passed over
    description, converted = got
    entries = description["strokes"]
    assert all(e["id"].startswith(f"d{drawing}.") for e in entries)
    skipped = [e for e in entries if "skipped" in e]
    assert len(skipped) == sum("is skipped" in w for w in description["warnings"])
    if extra:
        # Every stroke lands on the one line --body-line gives; the first decides its use.
        assert {e["body_line"] for e in entries if "body_line" in e} == {HEAD_TO_FOOT}
        assert all(
            "is the default for strokes that name none" in e["skipped"] or "(a tap)" in e["skipped"]
            for e in skipped
        )
        assert f"primary line {HEAD_TO_FOOT} in view 'front'" in converted.stderr
        assert "secondary line" not in converted.stderr


def test_a_first_stroke_that_is_a_curve_no_longer_fails_with_a_body_line(tmp_path):
    path = shared_or_skip() / "strokes" / "quickdraw" / "small_raw_airplane.json"
    entries = json.loads(
        run("classify", path, "-c", HUMANOID, "--json", "--body-line", HEAD_TO_FOOT).stdout
    )["strokes"]
    assert entries[0]["kind"] == "space-time" and "skipped" not in entries[0]
    assert entries[1]["skipped"] == (
        "its body line is already driven by the space-time curve stroke 'd0.s0' (drawing 0, "
        "stroke 0); an 'auto' stroke on a body line it took by default does not over-sketch "
        'a curve (make it "kind": "key" or name its body line); the stroke is skipped (its '
        f"body line {HEAD_TO_FOOT} is the default for strokes that name none)"
    )


@pytest.mark.parametrize(
    "strokes, character, extra",
    FIXTURE_PARITY,
    ids=[f"{s.name}{'-body-line' if e else ''}" for s, _, e in FIXTURE_PARITY],
)
def test_classify_matches_convert_on_the_fixtures(strokes, character, extra, tmp_path):
    assert assert_classify_matches_convert(strokes, character, extra, tmp_path) is not None


def test_a_tap_is_listed_with_its_warning_not_an_abort(tmp_path):
    path = shared_or_skip() / "strokes" / "quickdraw" / "small_raw_bee.json"
    for extra in ((), ("--body-line", HEAD_TO_FOOT)):
        result = run("classify", path, "-c", HUMANOID, "--drawing", "9", *extra)
        assert result.exit_code == 0, result.output
        tap = (
            "stroke 'd9.s0' (drawing 9, stroke 0): the stroke has no length (all its samples "
            "are at one point); the stroke (a tap) is skipped"
        )
        assert f"  {tap}" in result.stdout.splitlines()
        assert f"sketchanim: warning: {tap}" in result.stderr.splitlines()
    # Without a character there is no line to join, but a tap is still no reason to stop.
    result = run("classify", path, "--drawing", "9", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["strokes"][0]["skipped"].endswith("(a tap) is skipped")


def two_curves_doc(body_line):
    curve = [[100 + 8 * i, 500 + 30 * np.sin(i / 9), i / 60] for i in range(100)]
    doc = curve_doc(curve, body_line=body_line)
    doc["strokes"].append({**doc["strokes"][0], "id": "c2"})
    return doc


@pytest.mark.parametrize(
    "body_line, status",
    [({"from": "Head", "to": "LeftFoot"}, 3), ("Head:LeftFoot", 3), ("auto", 0)],
)
def test_a_line_named_in_the_file_stays_an_error_in_both_commands(body_line, status, tmp_path):
    # Two curves on one line: an error where the file names the line, a warning where the
    # engine chose it ("auto").
    path = write(tmp_path, "s.json", two_curves_doc(body_line))
    for command in (
        ["convert", path, "-c", HUMANOID, "-o", tmp_path / "o.glb"],
        ["classify", path, "-c", HUMANOID],
    ):
        result = run(*command)
        assert result.exit_code == status, result.output
        if status:
            assert_error(result, 3, "stroke 'c2' (strokes[1]): its body line is already driven")
        else:
            assert "stroke 'c2' (strokes[1]): its body line is already driven" in result.stderr


def test_a_printed_label_pastes_back_as_body_line_and_data_body_line(tmp_path):
    drawn = tmp_path / "auto.svg"
    drawn.write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000">'
        '<path d="M 500 200 C 560 400 560 600 540 840" data-kind="key" data-key-time="0"/>'
        "</svg>"
    )

    def line_reports(*args):
        result = run("convert", *args, "-c", HUMANOID, "-o", tmp_path / "o.glb")
        assert result.exit_code == 0, result.output
        return [line for line in result.stderr.splitlines() if " line " in line]

    (auto,) = line_reports(drawn)
    label = auto.split(" line ", 1)[1].split(" in view ", 1)[0]
    assert label.count(":") == 3  # both ends keep the mixamorig: namespace
    assert line_reports(drawn, "--body-line", label) == [auto]
    named = tmp_path / "named.svg"
    named.write_text(drawn.read_text().replace("<path ", f'<path data-body-line="{label}" '))
    assert line_reports(named) == [auto]
    for args in ((drawn, "--body-line", label), (named,)):
        (entry,) = json.loads(run("classify", *args, "-c", HUMANOID, "--json").stdout)["strokes"]
        assert entry["body_line"] == label


@pytest.mark.parametrize("command", ["convert", "classify"])
def test_a_bad_body_line_option_is_reported_at_the_option(command, tmp_path):
    args = [command, STROKES / "inkscape_walk.svg", "-c", HUMANOID, "--body-line", "Hed:LeftFoot"]
    result = run(*args, *(["-o", tmp_path / "o.glb"] if command == "convert" else []))
    assert_error(result, 3, "")
    assert result.stderr.splitlines() == [
        "sketchanim: error: --body-line: unknown joint 'Hed'; closest: mixamorig:Head"
    ]


def test_classify_options_need_what_they_act_on(tmp_path):
    result = run("classify", STROKES / "humanoid_keys.json", "--body-line", HEAD_TO_FOOT)
    assert result.exit_code == 2
    assert result.stderr.splitlines()[-1] == (
        "Error: --body-line needs --character (body lines are its joints)"
    )
    result = run("classify", STROKES / "humanoid_keys.json", "--drawing", "1")
    assert_error(result, 3, "--drawing picks a drawing of a Quick, Draw! file")


def test_the_cli_offers_the_engines_solvers_interpolations_and_mappings():
    """The choices convert and batch offer (kept in cli/main.py so --help imports no numpy)
    are the engine's, in its order."""
    from sketchanim.cli.main import INTERPOLATION_CHOICES, MAPPING_CHOICES, SOLVER_CHOICES
    from sketchanim.engine.options import SOLVERS
    from sketchanim.engine.sketch import INTERPOLATIONS, MAPPINGS

    assert (SOLVER_CHOICES, INTERPOLATION_CHOICES, MAPPING_CHOICES) == (
        SOLVERS,
        INTERPOLATIONS,
        MAPPINGS,
    )
