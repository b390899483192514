"""``sketchanim batch`` end to end: manifests and globs, outputs byte-identical to
``convert`` whatever ``--jobs``, failures kept to their jobs, the report and the exit
status, ``--skip-up-to-date``, ``--shard``, ``--fail-fast``, a killed worker's job retried,
interruptions, the progress bar; and the pure planning in ``engine/batch.py``."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from batch_support import (
    SKETCHANIM,
    blocked_opening,
    feed_fifo,
    fifo_rows,
    gltf_errors,
    quickdraw_lines,
    run_batch,
    wait_until_gone,
    write_manifest,
)
from click.testing import CliRunner
from conftest import FIXTURES, shared_or_skip
from hypothesis import given
from hypothesis import strategies as st

from sketchanim.cli.main import cli
from sketchanim.engine.batch import (
    INPUT_ERROR,
    INTERNAL_ERROR,
    OK,
    OUTPUT_ERROR,
    BatchSummary,
    Job,
    JobResult,
    drawing_numbers,
    parse_drawings,
    parse_shard,
    shard_jobs,
    worst_exit_status,
)
from sketchanim.engine.errors import InputError

CHARACTERS = FIXTURES / "characters"
STROKES = FIXTURES / "strokes"
HUMANOID = CHARACTERS / "humanoid.glb"
#: Stroke files and the fixture character each is drawn for.
PAIRS = [
    ("humanoid_keys.json", "humanoid.glb"),
    ("humanoid_pose.json", "humanoid.glb"),
    ("lamp_hops.json", "lamp.glb"),
    ("worm_roll.json", "worm.glb"),
    ("inkscape_walk.svg", "humanoid.glb"),
]
ON_LINUX = sys.platform.startswith("linux")


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def batch(*args):
    """``sketchanim batch ARGS`` in this process (its workers are processes all the same):
    its ``returncode`` and ``stderr``."""
    result = CliRunner().invoke(cli, ["batch", *map(str, args)], catch_exceptions=False)
    return SimpleNamespace(returncode=result.exit_code, stderr=result.stderr)


def convert_reference(tmp_path, strokes, character, name, *extra):
    """The output ``convert`` writes for the same job (in this process)."""
    out = tmp_path / "reference" / name
    out.parent.mkdir(exist_ok=True)
    result = invoke("convert", strokes, "-c", character, "-o", out, "-q", *extra)
    assert result.exit_code == 0, result.output
    return out.read_bytes()


def valid_gltf(validator, paths):
    """Every glTF among ``paths`` passes the Khronos validator."""
    errors = gltf_errors(validator, paths)
    assert errors == {p: {} for p in errors}


def read_report(path):
    document = json.loads(path.read_text())
    assert document["format"] == "sketchanim.batch-report" and document["version"] == 1
    return document


def leftovers(folder):
    """Temporary files (anything but outputs and their sidecars) below ``folder``."""
    return [p for p in folder.rglob(".*") if not p.name.endswith(".sketchanim.json")]


# planning (engine/batch.py) ---------------------------------------------------------------


@given(st.integers(0, 60), st.integers(1, 9))
def test_shards_partition_the_job_list_in_balanced_slices(n_jobs, count):
    jobs = [Job(strokes=f"s{k}", character="c", output=f"o{k}") for k in range(n_jobs)]
    shards = [shard_jobs(jobs, index, count) for index in range(1, count + 1)]
    assert sorted((j for s in shards for j in s), key=jobs.index) == jobs
    assert sum(len(s) for s in shards) == n_jobs  # exactly once
    assert max(map(len, shards)) - min(map(len, shards)) <= 1
    assert shards == [shard_jobs(jobs, index, count) for index in range(1, count + 1)]


def test_shard_and_drawing_options_parse_or_say_why():
    assert parse_shard("2/5") == (2, 5)
    for bad, why in [("0/3", "I must be 1 to N"), ("4/3", "I must be 1 to N"), ("a/b", "not I/N")]:
        with pytest.raises(ValueError, match=why):
            parse_shard(bad)
    assert parse_drawings("all") == (0, None)
    assert parse_drawings("3") == (3, 3)
    assert parse_drawings("2-5") == (2, 5)
    with pytest.raises(ValueError, match="B must not be less than A"):
        parse_drawings("5-2")
    assert drawing_numbers((0, None), 3) == range(3)
    assert drawing_numbers((2, 9), 5) == range(2, 5)
    assert list(drawing_numbers((7, 9), 5)) == []


def test_the_worst_exit_status_wins_and_the_summary_counts_each_kind():
    assert worst_exit_status([]) == 0
    assert worst_exit_status([0, 3, 0]) == 3
    assert worst_exit_status([3, 4, 3]) == 4
    assert worst_exit_status([4, 1, 3]) == 1
    results = [JobResult(OK)] * 3 + [JobResult(INPUT_ERROR)] * 2 + [JobResult(OUTPUT_ERROR)]
    summary = BatchSummary.of(results, n_jobs=8, seconds=41.23)
    assert summary.line() == (
        "3 converted, 3 failed (2 input, 1 output), 0 skipped, 2 not run in 41.2 s"
    )
    assert summary.exit_status == 4
    only_input = BatchSummary.of([JobResult(OK), JobResult(INPUT_ERROR)], n_jobs=2, seconds=1)
    assert only_input.line() == "1 converted, 1 failed (input), 0 skipped in 1.0 s"
    assert BatchSummary.of([JobResult(INTERNAL_ERROR)], n_jobs=1, seconds=0).exit_status == 1


# the real command -----------------------------------------------------------------------------


def test_a_manifest_gives_convert_bytes_whatever_the_number_of_workers(tmp_path, gltf_validator):
    rows = [
        (STROKES / "humanoid_keys.json", HUMANOID, "out/keys.glb", ""),
        (STROKES / "humanoid_pose.json", HUMANOID, "out/pose.gltf", "24"),
        (STROKES / "lamp_hops.json", CHARACTERS / "lamp.glb", "out/hops.usda", ""),
        (STROKES / "worm_roll.json", CHARACTERS / "worm.glb", "out/roll.bvh", ""),
        (STROKES / "inkscape_walk.svg", HUMANOID, "out/sub/walk.glb", ""),
        (STROKES / "humanoid_5s.json", HUMANOID, "out/five.glb", ""),
    ]
    columns = ("strokes", "character", "output", "fps")
    made = {}
    for n_jobs in (1, 2):
        folder = tmp_path / f"jobs{n_jobs}"
        folder.mkdir()
        manifest = write_manifest(folder / "jobs.csv", rows, columns)
        report = folder / "report.json"
        done = batch("--manifest", manifest, "--jobs", n_jobs, "--report", report)
        assert done.returncode == 0, done.stderr
        assert done.stderr == f"{read_report(report)['summary']['line']}\n"
        assert done.stderr.startswith("6 converted, 0 failed, 0 skipped in ")
        made[n_jobs] = {row[2]: (folder / row[2]).read_bytes() for row in rows}
        jobs = read_report(report)["jobs"]
        assert [j["index"] for j in jobs] == list(range(6))
        assert [j["status"] for j in jobs] == [OK] * 6
        assert [j["output"] for j in jobs] == [str(folder / row[2]) for row in rows]
        assert jobs[1]["options"]["fps"] == 24.0 and jobs[0]["options"]["fps"] is None
        assert all(set(j["timings"]) == {"read", "engine", "write", "total"} for j in jobs)
    assert made[1] == made[2]
    for strokes, character, output, fps in rows:
        extra = ("--fps", fps) if fps else ()
        reference = convert_reference(tmp_path, strokes, character, Path(output).name, *extra)
        assert made[1][output] == reference, output
    valid_gltf(gltf_validator, [tmp_path / "jobs2" / row[2] for row in rows])
    assert leftovers(tmp_path) == []


def test_globs_on_several_characters_and_quickdraw_drawings(tmp_path, gltf_validator):
    drawings = tmp_path / "doodles.ndjson"
    drawings.write_text(quickdraw_lines(3))
    characters = (HUMANOID, CHARACTERS / "lamp.glb")
    report = tmp_path / "report.jsonl"
    done = batch(
        drawings, "-c", characters[0], "-c", characters[1], "--out-dir", tmp_path / "out",
        "--drawings", "1-9", "--report", report, "-j", "2",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in report.read_text().splitlines()]
    assert lines[-1]["summary"]["converted"] == 4
    jobs = lines[:-1]
    assert [(j["drawing"], Path(j["output"]).relative_to(tmp_path / "out")) for j in jobs] == [
        (1, Path("humanoid/doodles.d1.glb")),
        (2, Path("humanoid/doodles.d2.glb")),
        (1, Path("lamp/doodles.d1.glb")),
        (2, Path("lamp/doodles.d2.glb")),
    ]
    for job in jobs:
        out = Path(job["output"])
        reference = convert_reference(
            tmp_path, drawings, job["character"], out.name, "--drawing", job["drawing"]
        )
        assert out.read_bytes() == reference
    valid_gltf(gltf_validator, [Path(j["output"]) for j in jobs])

    # A glob of stroke files, one character: OUT_DIR/<stem>.<format>, in sorted order.
    done = batch(STROKES / "humanoid_*.json", "-c", HUMANOID, "--out-dir",
                     tmp_path / "flat", "--format", "usda", "-q", "-j", "1")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / "flat").iterdir()) == [
        ".humanoid_5s.usda.sketchanim.json", ".humanoid_ground.usda.sketchanim.json",
        ".humanoid_keys.usda.sketchanim.json", ".humanoid_planted.usda.sketchanim.json",
        ".humanoid_pose.usda.sketchanim.json", ".humanoid_track.usda.sketchanim.json",
        "humanoid_5s.usda", "humanoid_ground.usda", "humanoid_keys.usda",
        "humanoid_planted.usda", "humanoid_pose.usda", "humanoid_track.usda",
    ]  # fmt: skip


def test_a_quickdraw_file_without_a_drawing_in_the_range_is_one_failed_job(tmp_path):
    drawings = tmp_path / "doodles.ndjson"
    drawings.write_text(quickdraw_lines(3))
    report = tmp_path / "report.json"
    done = batch(drawings, "-c", HUMANOID, "--out-dir", tmp_path / "out", "--drawings", "5-9",
                 "--report", report, "-j", "1")  # fmt: skip
    assert done.returncode == 3, done.stderr
    message = f"{drawings}: there is no drawing 5: the file has 3 drawings (0 to 2)"
    assert done.stderr.splitlines()[0] == f"sketchanim: error: {message}"
    (job,) = json.loads(report.read_text())["jobs"]
    assert (job["status"], job["drawing"], job["message"]) == ("input-error", 5, message)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_bad_jobs_fail_alone_and_the_worst_exit_status_wins(tmp_path, gltf_validator):
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "sketchanim.strokes", "version": 1, "strokes": [')
    (tmp_path / "blocker").write_text("a file where a folder should be")
    rows = [
        (STROKES / "humanoid_keys.json", HUMANOID, "out/good1.glb"),
        (broken, HUMANOID, "out/broken.glb"),
        (STROKES / "lamp_hops.json", HUMANOID, "out/wrong_rig.glb"),
        (STROKES / "humanoid_pose.json", HUMANOID, "blocker/unwritable.glb"),
        (STROKES / "humanoid_pose.json", HUMANOID, "out/bad.xyz"),
        (STROKES / "humanoid_5s.json", HUMANOID, "out/good2.glb"),
    ]
    manifest = write_manifest(tmp_path / "jobs.csv", rows)
    report = tmp_path / "report.json"
    done = batch("--manifest", manifest, "-j", "2", "--report", report)
    assert done.returncode == 4  # output errors are worse than input errors
    summary = "2 converted, 4 failed (2 input, 2 output), 0 skipped in "
    assert done.stderr.splitlines()[-1].startswith(summary)
    jobs = read_report(report)["jobs"]
    got = [(j["status"], j["exit_status"], j["message"]) for j in jobs]
    assert got == [
        (OK, 0, None),
        (INPUT_ERROR, 3, f"{broken}: is not valid JSON: Expecting value at line 1 column 60"),
        (INPUT_ERROR, 3, f"{STROKES / 'lamp_hops.json'}: stroke 'hops' (strokes[0]): unknown "
         "joint 'Base'; closest: mixamorig:LeftToeBase, mixamorig:RightToeBase"),
        (OUTPUT_ERROR, 4, f"{tmp_path / 'blocker/unwritable.glb'}: cannot write output: folder "
         f"'{tmp_path / 'blocker'}' is not a folder"),
        (OUTPUT_ERROR, 4, f"{tmp_path / 'out/bad.xyz'}: cannot tell the output format from "
         "'.xyz'; use one of .glb, .gltf, .usda, .usdc, .usd, .usdz, .bvh"),
        (OK, 0, None),
    ]  # fmt: skip
    for _, _, message in got[1:5]:
        assert f"sketchanim: error: {message}" in done.stderr.splitlines()
    assert "Traceback" not in done.stderr
    good = [tmp_path / "out/good1.glb", tmp_path / "out/good2.glb"]
    valid_gltf(gltf_validator, good)
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith(".")) == [
        "good1.glb",
        "good2.glb",
    ]
    assert leftovers(tmp_path) == []

    # --fail-fast: no job starts after the first failure (one worker: in order).
    done = batch("--manifest", manifest, "-j", "1", "--fail-fast", "--report", report, "-q")
    assert done.returncode == 3
    assert done.stderr.startswith("1 converted, 1 failed (input), 0 skipped, 4 not run in ")
    assert [j["status"] for j in read_report(report)["jobs"]] == [OK, INPUT_ERROR]


def test_the_limits_bound_every_job_and_the_manifest(tmp_path):
    rows = [
        (STROKES / "humanoid_keys.json", HUMANOID, "out/keys.glb"),
        (STROKES / "lamp_hops.json", CHARACTERS / "lamp.glb", "out/hops.glb"),
    ]
    manifest = write_manifest(tmp_path / "jobs.csv", rows)
    report = tmp_path / "report.json"
    done = batch("--manifest", manifest, "-j", "1", "--max-joints", "7", "--report", report)
    assert done.returncode == 3
    # The humanoid has 28 nodes, the lamp 7: one job refused by the limit, one written.
    jobs = read_report(report)["jobs"]
    assert [(j["status"], j["message"]) for j in jobs] == [
        (INPUT_ERROR, f"{HUMANOID}: nodes: the node array (every node can be a joint) asks for "
         "28 joints; the limit is 7, set by --max-joints"),
        (OK, None),
    ]  # fmt: skip
    assert (tmp_path / "out/hops.glb").is_file() and not (tmp_path / "out/keys.glb").exists()

    # The same batch within the default limits reads the humanoid (its worker's cache
    # holds no character read under other limits).
    assert batch("--manifest", manifest, "-j", "1", "-q").returncode == 0

    # The manifest is an input like the others: its size is bounded before it is read.
    size = manifest.stat().st_size
    done = batch("--manifest", manifest, "--max-file-size", str(size - 1))
    assert done.returncode == 3
    assert done.stderr == (
        f"sketchanim: error: {manifest}: the file asks for {size} bytes; the limit is "
        f"{size - 1}, set by --max-file-size\n"
    )


def test_a_character_read_within_other_limits_is_read_again():
    from sketchanim.cli.batch_runner import CharacterCache
    from sketchanim.engine.limits import DEFAULT_LIMITS, Limits

    cache = CharacterCache()
    first, cached = cache.load(HUMANOID, DEFAULT_LIMITS)
    assert not cached
    assert cache.load(HUMANOID, DEFAULT_LIMITS) == (first, True)
    assert cache.load(HUMANOID, Limits(max_joints=28))[1] is False
    with pytest.raises(InputError, match="asks for 28 joints; the limit is 27"):
        cache.load(HUMANOID, Limits(max_joints=27))


def test_skip_up_to_date_redoes_exactly_the_jobs_whose_inputs_changed(tmp_path):
    shots = tmp_path / "shots"
    shots.mkdir()
    for name in ("humanoid_keys.json", "humanoid_pose.json", "humanoid_5s.json"):
        (shots / name).write_bytes((STROKES / name).read_bytes())
    out = tmp_path / "out"
    report = tmp_path / "report.json"

    def run(*extra):
        done = batch(shots / "*.json", "-c", HUMANOID, "--out-dir", out, "-j", "1",
                         "--skip-up-to-date", "--report", report, *extra)  # fmt: skip
        assert done.returncode == 0, done.stderr
        return {Path(j["output"]).stem: j["status"] for j in read_report(report)["jobs"]}

    assert run() == {"humanoid_5s": OK, "humanoid_keys": OK, "humanoid_pose": OK}
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    os.utime(shots / "humanoid_pose.json", ns=(1, 1))  # touched, not changed
    assert set(run().values()) == {"skipped-up-to-date"}
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps  # nothing written
    edited = json.loads((shots / "humanoid_keys.json").read_text())
    edited["fps"] = 24
    (shots / "humanoid_keys.json").write_text(json.dumps(edited))
    assert run() == {
        "humanoid_5s": "skipped-up-to-date",
        "humanoid_keys": OK,
        "humanoid_pose": "skipped-up-to-date",
    }
    (out / "humanoid_5s.glb").write_bytes(b"edited by hand")
    (out / ".humanoid_pose.glb.sketchanim.json").unlink()
    assert run() == {
        "humanoid_5s": OK,
        "humanoid_keys": "skipped-up-to-date",
        "humanoid_pose": OK,
    }
    assert set(run("--fps", "25").values()) == {OK}  # other options: another output


def test_skip_up_to_date_redoes_a_usd_output_whose_textures_changed(tmp_path):
    shared = shared_or_skip()
    character = shared / "characters" / "CesiumMan.glb"  # (one texture)
    strokes = shared / "strokes" / "svg" / "delfem2_shape0.svg"  # (on the nearest chain)
    out = tmp_path / "out"
    texture = out / "delfem2_shape0_textures" / "image0.jpg"

    def run():
        done = batch(strokes, "-c", character, "--out-dir", out,
                     "--format", "usda", "--skip-up-to-date", "-q", "-j", "1")  # fmt: skip
        assert done.returncode == 0, done.stderr
        return done.stderr.split(" in ")[0]

    assert run() == "1 converted, 0 failed, 0 skipped"
    sidecar = json.loads((out / ".delfem2_shape0.usda.sketchanim.json").read_text())
    assert list(sidecar["assets"]) == ["delfem2_shape0_textures/image0.jpg"]
    written = texture.read_bytes()
    assert run() == "0 converted, 0 failed, 1 skipped"
    texture.unlink()
    assert run() == "1 converted, 0 failed, 0 skipped"  # a texture gone: redone
    assert texture.read_bytes() == written
    texture.write_bytes(written + b"edited")
    assert run() == "1 converted, 0 failed, 0 skipped"  # a texture edited: redone
    assert texture.read_bytes() == written
    assert run() == "0 converted, 0 failed, 1 skipped"


def test_shards_of_a_batch_run_every_job_once(tmp_path):
    rows = [(STROKES / s, CHARACTERS / c, f"out/{Path(s).stem}.glb") for s, c in PAIRS]
    manifest = write_manifest(tmp_path / "jobs.csv", rows)
    indices = []
    for index in (1, 2):
        report = tmp_path / f"shard{index}.json"
        done = batch("--manifest", manifest, "--shard", f"{index}/2", "-j", "1",
                         "--report", report)  # fmt: skip
        assert done.returncode == 0, done.stderr
        jobs = read_report(report)["jobs"]
        assert all(j["status"] == OK for j in jobs)
        indices.append([j["index"] for j in jobs])
    assert indices == [[0, 2, 4], [1, 3]]
    assert sorted(p.name for p in (tmp_path / "out").glob("*.glb")) == sorted(
        f"{Path(s).stem}.glb" for s, _ in PAIRS
    )


# the manifest itself ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("jobs.csv", "strokes,character,output,fsp\n",
         "jobs.csv: line 1: unknown column 'fsp'; closest: fps"),
        ("jobs.csv", "strokes;character;output;fps\n{s};{c};a.glb;24\n",
         "jobs.csv: line 1: the header is separated by semicolons; a CSV manifest's cells "
         "are separated by commas (strokes,character,output,fps)"),
        ("jobs.csv", "strokes,character\n",
         "jobs.csv: line 1: no 'output' column; a manifest's columns include strokes, "
         "character and output"),
        ("jobs.csv", "strokes,character,output\n{s},{c},a.glb\n{s},{c},b.glb,extra\n",
         "jobs.csv: row 2 (line 3): 4 cells, but the header has 3 columns"),
        ("jobs.csv", "strokes,character,output,fps\n{s},{c},a.glb,fast\n",
         "jobs.csv: row 1 (line 2): fps must be a number, not 'fast'"),
        ("jobs.csv", "strokes,character,output\n{s},{c},a.glb\nmissing.json,{c},b.glb\n",
         "jobs.csv: row 2 (line 3): strokes '{d}/missing.json': no such file"),
        ("jobs.json", '{{"jobs": [{{"strokes": "{s}", "character": "{c}", "output": "a.glb", '
         '"strech": "off"}}]}}',
         "jobs.json: row 1 (jobs[0]): unknown field 'strech'; closest: stretch"),
        ("jobs.json", '[{{"strokes": "{s}", "character": "{c}", "output": "a.glb"}}, '
         '{{"strokes": "{s}", "character": "{c}", "output": "./a.glb"}}]',
         "jobs.json: row 2 ([1]): output '{d}/a.glb' is also the output of {d}/jobs.json: "
         "row 1 ([0])"),
        ("jobs.csv", "strokes,character,output\n{s},{l},{c}\n{s},{c},b.glb\n",
         "jobs.csv: row 1 (line 2): output '{c}' is the character of {d}/jobs.csv: row 2 "
         "(line 3): jobs run in no set order (convert it in a batch of its own, first)"),
        ("jobs.json", '[{{"strokes": "{s}", "character": "{c}", "output": "a.glb", '
         '"preserve_volume": true}}]',
         "jobs.json: row 1 ([0]): preserve_volume needs stretch scale"),
        ("jobs.jsonl", '{{"strokes": "{s}", "character": "{c}", "output": "a.glb", '
         '"stretch": "squash"}}\n',
         "jobs.jsonl: row 1 (line 1): stretch must be one of translate, scale, off, "
         "not 'squash'"),
        ("jobs.jsonl", '\n{{"strokes": "{s}", "output": "a.glb"}}\n',
         "jobs.jsonl: row 1 (line 2): no 'character'; a row needs strokes, character and "
         "output"),
        ("jobs.csv", "strokes,character,output\n{s},{c},-\n",
         "jobs.csv: row 1 (line 2): output '-' (standard output) is for convert; a batch "
         "writes files"),
        ("jobs.txt", "", "jobs.txt: unknown manifest format '.txt'; a manifest is .json, "
         ".jsonl, .csv"),
    ],
)  # fmt: skip
def test_a_manifest_that_is_wrong_is_refused_before_any_job(tmp_path, name, text, message):
    fill = {"s": STROKES / "humanoid_keys.json", "c": HUMANOID, "d": tmp_path,
            "l": CHARACTERS / "lamp.glb"}  # fmt: skip
    manifest = tmp_path / name
    manifest.write_text(text.format(**fill))
    result = invoke("batch", "--manifest", manifest)
    assert result.exit_code == 3
    assert result.output == f"sketchanim: error: {tmp_path}/{message.format(**fill)}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_solver_interpolation_and_mapping_per_row_or_for_the_batch_give_convert_bytes(tmp_path):
    """``solver``, ``interpolation`` and ``mapping`` are job options like the others: a
    manifest row's, or the batch's ``--solver``/``--interpolation``/``--mapping``, give the
    bytes ``convert`` gives with the same options, and go into the report."""
    worm = CHARACTERS / "worm.glb"
    rows = [
        (STROKES / "worm_stretch.json", worm, "out/elastic.glb", "", "elastic", ""),
        (STROKES / "worm_zigzag.json", worm, "out/icp.glb", "", "", "icp"),
        (STROKES / "humanoid_keys.json", HUMANOID, "out/opt.glb", "optimize", "", ""),
    ]
    columns = ("strokes", "character", "output", "solver", "interpolation", "mapping")
    manifest = write_manifest(tmp_path / "jobs.csv", rows, columns)
    report = tmp_path / "report.json"
    done = batch("--manifest", manifest, "--jobs", 1, "--report", report)
    assert done.returncode == 0, done.stderr
    jobs = read_report(report)["jobs"]
    assert [(j["options"]["solver"], j["options"]["interpolation"], j["options"]["mapping"])
            for j in jobs] == [("exact", "elastic", None), ("exact", None, "icp"),
                               ("optimize", None, None)]  # fmt: skip
    for strokes, character, output, solver, interpolation, mapping in rows:
        extra = [("--solver", solver), ("--interpolation", interpolation), ("--mapping", mapping)]
        options = [word for pair in extra if pair[1] for word in pair]
        reference = convert_reference(tmp_path, strokes, character, Path(output).name, *options)
        assert (tmp_path / output).read_bytes() == reference, output
    assert (tmp_path / "out/elastic.glb").read_bytes() != convert_reference(
        tmp_path, STROKES / "worm_stretch.json", worm, "plain.glb"
    )  # the row's elastic moves the line
    glob = batch(STROKES / "worm_zigzag.json", "-c", worm, "--out-dir", tmp_path / "g",
                 "--mapping", "icp", "--solver", "optimize")  # fmt: skip
    assert glob.returncode == 0, glob.stderr
    assert (tmp_path / "g" / "worm_zigzag.glb").read_bytes() == convert_reference(
        tmp_path, STROKES / "worm_zigzag.json", worm, "zz.glb", "--mapping", "icp",
        "--solver", "optimize",
    )  # fmt: skip
    assert leftovers(tmp_path) == []


def test_the_manifest_schema_accepts_what_the_reader_accepts(tmp_path):
    import jsonschema

    schema = json.loads(invoke("schema", "--manifest").output)
    jsonschema.Draft202012Validator.check_schema(schema)
    row = {"strokes": "a.json", "character": "c.glb", "output": "o.usda"}
    good = [
        {"format": "sketchanim.batch", "version": 1, "jobs": [row]},
        [row, {**row, "fps": 24, "stretch": "scale", "preserve_volume": True,
               "stretch_limits": [0.6, 1.8], "drawing": 2, "format": "usdc",
               "view": "side", "body_line": "Hips:Head", "bvh_order": "XYZ",
               "keep_animations": False, "interpolation": "elastic", "mapping": "icp",
               "solver": "optimize"}],
        [{**row, "stretch_limits": "none"}],
    ]  # fmt: skip
    for document in good:
        jsonschema.validate(document, schema)
    bad = [[{**row, "fsp": 24}], [{"strokes": "a.json"}], [{**row, "fps": 0}],
           [{**row, "format": "fbx"}], {"jobs": [row], "extra": 1},
           [{**row, "solver": "gradient"}], [{**row, "mapping": "closest"}]]  # fmt: skip
    for document in bad:
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(document, schema)
    assert sorted(schema["$defs"]["row"]["properties"]) == sorted(
        ["strokes", "character", "output", "fps", "stretch", "stretch_limits",
         "preserve_volume", "view", "body_line", "drawing", "format", "bvh_order",
         "keep_animations", "interpolation", "mapping", "solver"]
    )  # fmt: skip


@pytest.mark.parametrize(
    "args, message",
    [
        (["--manifest", "m.csv", "x.json"], "STROKES: the manifest says"),
        ([], "give a --manifest, or STROKES files with --character and --out-dir"),
        (["x.json", "-c", "c.glb"], "STROKES files need --character and --out-dir"),
        (["x.json", "-c", "c.glb", "--out-dir", "o", "--preserve-volume"],
         "--preserve-volume needs --stretch scale"),
        (["--manifest", "m.csv", "--dask", "--scheduler", "tcp://127.0.0.1:1"],
         "--dask starts a cluster, --scheduler uses one: not both"),
    ],
)  # fmt: skip
def test_options_that_do_not_go_together_are_usage_errors(args, message):
    result = invoke("batch", *args)
    assert result.exit_code == 2
    assert message in result.output


def _one_job_manifest(tmp_path: Path) -> Path:
    return write_manifest(
        tmp_path / "jobs.csv", [(STROKES / "humanoid_keys.json", HUMANOID, "a.glb")]
    )


@pytest.mark.parametrize("option", [["--dask"], ["--scheduler", "tcp://127.0.0.1:1"]])
def test_dask_options_without_dask_installed_say_how_to_install_it(tmp_path, option):
    jobs = _one_job_manifest(tmp_path)
    code = (
        "import sys\n"
        "sys.modules['dask'] = sys.modules['distributed'] = None  # not installed\n"
        "from sketchanim.cli.main import main\n"
        "main()\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, "batch", "--manifest", str(jobs), *option],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines()[-1] == (
        "sketchanim: error: --dask and --scheduler need Dask: pip install 'sketchanim[dask]'"
    )
    assert not (tmp_path / "a.glb").exists()


def test_globs_that_find_nothing_and_unwritable_reports(tmp_path):
    result = invoke("batch", tmp_path / "*.json", "-c", HUMANOID, "--out-dir", tmp_path)
    assert (result.exit_code, result.output) == (
        3,
        f"sketchanim: error: no stroke file matches '{tmp_path}/*.json'\n",
    )
    result = invoke("batch", STROKES / "humanoid_keys.json", "-c", tmp_path / "rig.glb",
                    "--out-dir", tmp_path)  # fmt: skip
    assert result.output == f"sketchanim: error: {tmp_path}/rig.glb: no such file\n"
    args = ("batch", STROKES / "humanoid_keys.json", "-c", HUMANOID, "--out-dir", tmp_path)
    result = invoke(*args, "--report", tmp_path / "report.txt")
    assert (result.exit_code, result.output) == (
        4,
        f"sketchanim: error: {tmp_path}/report.txt: a report is .json or .jsonl, not .txt\n",
    )
    (tmp_path / "file").write_text("")
    result = invoke(*args, "--report", tmp_path / "file" / "report.json")
    assert (result.exit_code, result.output) == (
        4,
        f"sketchanim: error: {tmp_path}/file/report.json: cannot write output: cannot make "
        f"folder '{tmp_path}/file': File exists\n",
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_characters_with_one_stem_are_refused_and_one_given_twice_counts_once(
    tmp_path, monkeypatch
):
    for folder in ("v1", "v2"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "hero.glb").write_bytes(HUMANOID.read_bytes())
    monkeypatch.chdir(tmp_path)
    strokes = STROKES / "humanoid_keys.json"
    result = invoke("batch", strokes, "-c", "v1/hero.glb", "-c", "v2/hero.glb", "--out-dir", "out")
    assert (result.exit_code, result.output) == (
        3,
        "sketchanim: error: v2/hero.glb: has the stem of the character v1/hero.glb: the "
        "outputs of both would be in out/hero (rename one, or list the jobs in a manifest)\n",
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v1", "v2"]  # nothing made
    # One file under two spellings, as a character and as a stroke file: one job.
    result = invoke("batch", strokes, f"{STROKES}/./humanoid_keys.json", "-c", "v1/hero.glb",
                    "-c", "./v1/hero.glb", "--out-dir", "out", "-j", "1")  # fmt: skip
    assert result.exit_code == 0, result.output
    assert result.output.startswith("1 converted, 0 failed, 0 skipped in ")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        ".humanoid_keys.glb.sketchanim.json", "humanoid_keys.glb"]  # fmt: skip


def test_a_report_never_overwrites_an_input_nor_a_sidecar(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "shot.json").write_bytes((STROKES / "humanoid_keys.json").read_bytes())
    (tmp_path / "rigs").mkdir()
    (tmp_path / "rigs" / "hero.glb").write_bytes(HUMANOID.read_bytes())
    os.link(tmp_path / "shot.json", tmp_path / "linked.json")
    write_manifest(tmp_path / "jobs.csv", [("shot.json", "rigs/hero.glb", "out/a.glb")])
    inputs = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    never = "; sketchanim never overwrites its inputs"
    for report, says in [
        ("shot.json", "the report shot.json is the stroke file of jobs.csv: row 1 (line 2)"
         + never),
        ("linked.json", "the report linked.json is the stroke file of jobs.csv: row 1 (line 2)"
         + never),  # a hard link to it
        ("out/.a.glb.sketchanim.json",
         "the report out/.a.glb.sketchanim.json is the sidecar of out/a.glb (jobs.csv: row 1 "
         "(line 2))"),
    ]:  # fmt: skip
        result = invoke("batch", "--manifest", "jobs.csv", "--report", report)
        assert (result.exit_code, result.output) == (2, f"sketchanim: error: {says}\n")
    manifest = tmp_path / "jobs.json"
    manifest.write_text(
        '[{"strokes": "shot.json", "character": "rigs/hero.glb", "output": "b.glb"}]'
    )
    result = invoke("batch", "--manifest", "jobs.json", "--report", "jobs.json")
    assert (result.exit_code, result.output) == (
        2, f"sketchanim: error: the report jobs.json is the manifest{never}\n")  # fmt: skip
    assert {p: p.read_bytes() for p in inputs} == inputs  # nothing overwritten
    assert not (tmp_path / "out" / "a.glb").exists() and not (tmp_path / "b.glb").exists()
    # A report of its own: each job named by the manifest and the row.
    result = invoke("batch", "--manifest", "jobs.csv", "--report", "out/report.json", "-j", "1")
    assert result.exit_code == 0, result.output
    (job,) = json.loads((tmp_path / "out" / "report.json").read_text())["jobs"]
    assert job["origin"] == "jobs.csv: row 1 (line 2)"


def test_a_job_that_raises_is_an_internal_error_and_the_worker_goes_on(tmp_path, monkeypatch):
    from sketchanim.cli import batch_runner

    job = Job(strokes=str(STROKES / "humanoid_keys.json"), character=str(HUMANOID),
              output=str(tmp_path / "o.glb"))  # fmt: skip

    def broken(*args, **kwargs):
        raise ZeroDivisionError("division by zero\nin the engine")

    monkeypatch.setattr("sketchanim.cli.convert.run_convert", broken)
    monkeypatch.delenv("SKETCHANIM_DEBUG", raising=False)
    result = batch_runner.run_job(job)
    assert (result.status, result.message, result.traceback) == (
        INTERNAL_ERROR,
        "ZeroDivisionError: division by zero in the engine",
        None,
    )
    monkeypatch.setenv("SKETCHANIM_DEBUG", "1")
    trace = batch_runner.run_job(job).traceback
    assert trace.startswith("Traceback") and "ZeroDivisionError" in trace

    # In worker processes: a task raising anything is that job's internal error.
    jobs = [job, Job(strokes="s", character="c", output="o"), job]
    results = batch_runner.run_local(jobs, n_workers=2, task=_raise_for_odd_jobs)
    assert [(r.status, r.message) for _, r in sorted(results.items())] == [
        (OK, None),
        (INTERNAL_ERROR, "KeyError: 's'"),
        (OK, None),
    ]


def _raise_for_odd_jobs(job: Job, skip_up_to_date: bool) -> JobResult:
    if job.strokes == "s":
        raise KeyError("s")
    return JobResult(OK)


# lost workers, interruptions, the terminal ----------------------------------------------------


def _blocking_manifest(tmp_path):
    rows, fifo = fifo_rows(tmp_path)
    return write_manifest(tmp_path / "jobs.csv", rows), fifo


def _start(args, cwd):
    """``sketchanim batch`` as a process in its own session (so that the test can end it
    and its workers, whatever happened)."""
    return subprocess.Popen([*SKETCHANIM, "batch", *map(str, args)], cwd=cwd, text=True,
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                            start_new_session=True)  # fmt: skip


def _end(batch):
    with contextlib.suppress(ProcessLookupError):
        os.killpg(batch.pid, signal.SIGKILL)
    batch.communicate()


@pytest.mark.skipif(not ON_LINUX, reason="finds the worker by /proc")
def test_a_worker_killed_mid_job_has_its_job_retried(tmp_path, gltf_validator):
    manifest, fifo = _blocking_manifest(tmp_path)
    (tmp_path / "out").mkdir()
    # What a writer killed outright would leave beside the output (never a whole file).
    stale = tmp_path / "out" / ".walk.glb.k1ll3d_x.part"
    stale.write_bytes(b"half a file")
    batch = _start(["--manifest", manifest, "-j", "2", "--report", "report.json"], tmp_path)
    try:
        worker = blocked_opening(batch.pid)
        os.kill(worker, signal.SIGKILL)
        wait_until_gone(worker)
        retry = blocked_opening(batch.pid)  # the job again, in another worker
        assert retry != worker
        feed_fifo(fifo, (STROKES / "inkscape_walk.svg").read_bytes())
        _, stderr = batch.communicate(timeout=120)
    finally:
        _end(batch)
    assert batch.returncode == 0, stderr
    jobs = read_report(tmp_path / "report.json")["jobs"]
    assert [(j["status"], j["attempts"]) for j in jobs] == [(OK, 1), (OK, 2), (OK, 1)]
    outputs = [tmp_path / "out" / n for n in ("a.glb", "walk.glb", "b.glb")]
    valid_gltf(gltf_validator, outputs)
    same = tmp_path / "same" / "walk.svg"
    same.parent.mkdir()
    same.write_bytes((STROKES / "inkscape_walk.svg").read_bytes())
    assert outputs[1].read_bytes() == convert_reference(tmp_path, same, HUMANOID, "walk.glb")
    assert leftovers(tmp_path / "out") == []


@pytest.mark.skipif(not ON_LINUX, reason="finds the workers by /proc")
@pytest.mark.parametrize("signum, status, word", [(signal.SIGINT, 130, "interrupted"),
                                                  (signal.SIGTERM, 143, "terminated")])  # fmt: skip
def test_an_interrupted_batch_stops_its_workers_and_leaves_no_temporary_file(
    tmp_path, signum, status, word
):
    manifest, fifo = _blocking_manifest(tmp_path)
    batch = _start(["--manifest", manifest, "-j", "2", "--report", "report.json"], tmp_path)
    try:
        worker = blocked_opening(batch.pid)
        os.kill(batch.pid, signum)
        _, stderr = batch.communicate(timeout=60)
    finally:
        _end(batch)
    assert batch.returncode == status
    summary_line, last = stderr.splitlines()
    assert last == f"sketchanim: {word}"
    report = read_report(tmp_path / "report.json")
    summary = report["summary"]
    assert summary["interrupted"] is True and summary["line"] == summary_line
    # The other worker's jobs may have finished; the FIFO's never did.
    assert summary["not_run"] >= 1 and summary["converted"] + summary["not_run"] == 3
    assert "walk.glb" not in {Path(j["output"]).name for j in report["jobs"]}
    assert not Path(f"/proc/{worker}").exists()  # stopped and reaped
    written = (
        {p.name for p in (tmp_path / "out").iterdir()} if (tmp_path / "out").exists() else set()
    )
    assert written <= {".a.glb.sketchanim.json", ".b.glb.sketchanim.json", "a.glb", "b.glb"}


@pytest.mark.skipif(not ON_LINUX, reason="needs a pseudo-terminal")
def test_a_terminal_gets_a_progress_bar_and_a_pipe_only_the_summary(tmp_path):
    import pty

    args = [*SKETCHANIM, "batch", STROKES / "humanoid_keys.json", STROKES / "humanoid_pose.json",
            "-c", HUMANOID, "--out-dir", tmp_path / "out", "-j", "1"]  # fmt: skip
    leader, follower = pty.openpty()
    env = {**os.environ, "COLUMNS": "100"}
    proc = subprocess.Popen(
        list(map(str, args)), stderr=follower, stdout=subprocess.DEVNULL, env=env
    )
    os.close(follower)
    shown = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the terminal closed
            break
        if not chunk:
            break
        shown += chunk
    os.close(leader)
    assert proc.wait(timeout=60) == 0
    text = shown.decode()
    assert "[" + "." * 40 + "] 0/2, 0 failed, 0.0 files/s, ETA --:--" in text
    assert "2/2, 0 failed" in text and "files/s, ETA 0:00" in text
    assert text.rstrip().splitlines()[-1].lstrip("\r ").startswith("2 converted, 0 failed")
    piped = run_batch(STROKES / "humanoid_keys.json", "-c", HUMANOID, "--out-dir",
                      tmp_path / "out2")  # fmt: skip
    assert piped.stderr.startswith("1 converted, 0 failed, 0 skipped in ")
    assert piped.stderr.count("\n") == 1 and "\r" not in piped.stderr


def test_batch_help_imports_nothing_heavy():
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from sketchanim.cli.main import cli\n"
        "r = CliRunner().invoke(cli, ['batch', '--help'])\n"
        "assert r.exit_code == 0, r.output\n"
        "mods = ('numpy', 'scipy', 'pygltflib', 'pxr', 'dask', 'distributed')\n"
        "print([m for m in mods if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.skipif(not ON_LINUX, reason="forks only on Linux")
def test_the_batch_process_plans_without_numpy_and_forks_while_it_runs_one_thread(tmp_path):
    jobs = _one_job_manifest(tmp_path)
    drawing = {"word": "cat", "drawing": [[[0, 10], [0, 5], [0, 40]]]}
    dataset = tmp_path / "cats.ndjson"  # its drawings are counted to plan one job each
    dataset.write_text(json.dumps(drawing) + "\n" + json.dumps(drawing) + "\n")
    code = (
        "import sys, threading\n"
        "from sketchanim.cli.batch_runner import worker_start_method\n"
        "from sketchanim.formats.manifest import jobs_from_globs, read_manifest\n"
        "from sketchanim.engine.batch import JobOptions\n"
        f"assert len(read_manifest({str(jobs)!r}, JobOptions())) == 1\n"
        f"globbed = jobs_from_globs(({str(dataset)!r},), ({str(HUMANOID)!r},),\n"
        f"                          {str(tmp_path)!r}, 'glb', JobOptions(), (0, None))\n"
        "assert len(globbed) == 2, globbed\n"
        "print('numpy' in sys.modules, worker_start_method())\n"
        "done = threading.Event()\n"
        "threading.Thread(target=done.wait).start()\n"
        "print(worker_start_method())\n"
        "done.set()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "fork", "spawn"]


@pytest.mark.parametrize("n_workers", [1, 2])
def test_workers_run_native_thread_pools_of_their_share_of_the_cores(monkeypatch, n_workers):
    from sketchanim.cli import batch_runner

    for name in batch_runner.THREAD_LIMITS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # the user's own setting is kept
    jobs = [Job(strokes="s", character="c", output=f"o{k}") for k in range(2)]
    results = batch_runner.run_local(jobs, n_workers=n_workers, task=_thread_limits)
    share = str(max(1, batch_runner.default_jobs() // n_workers))
    expected = {name: share for name in batch_runner.THREAD_LIMITS} | {"OMP_NUM_THREADS": "3"}
    assert [json.loads(r.message) for r in results.values()] == [expected] * 2


@pytest.mark.parametrize("users_limit", [None, "1"])
def test_a_batch_writing_usd_prints_no_banner_for_its_own_thread_limit(tmp_path, users_limit):
    rows = [
        (STROKES / "humanoid_keys.json", HUMANOID, "out/keys.usda"),
        (STROKES / "lamp_hops.json", FIXTURES / "characters" / "lamp.glb", "out/hops.usdc"),
    ]
    manifest = write_manifest(tmp_path / "jobs.csv", rows)
    environment = {k: v for k, v in os.environ.items() if k != "PXR_WORK_THREAD_LIMIT"}
    if users_limit is not None:
        environment["PXR_WORK_THREAD_LIMIT"] = users_limit
    done = run_batch("--manifest", manifest, "-j", "2", env=environment)
    assert done.returncode == 0, done.stderr
    *before, summary = done.stderr.splitlines()
    assert summary.startswith("2 converted, 0 failed, 0 skipped in "), done.stderr
    # usd-core announces each setting the environment overrides: the user's, not the batch's
    if users_limit is None:
        assert before == [], done.stderr
    else:
        assert any("PXR_WORK_THREAD_LIMIT is overridden to '1'" in line for line in before)


def _thread_limits(job: Job, skip_up_to_date: bool) -> JobResult:
    from sketchanim.cli.batch_runner import THREAD_LIMITS

    return JobResult(OK, message=json.dumps({name: os.environ[name] for name in THREAD_LIMITS}))


def test_a_free_worker_takes_a_job_on_a_character_it_has_read():
    import collections

    from sketchanim.cli.batch_runner import _next_job

    jobs = [Job(f"s{k}.json", rig, f"o{k}.glb") for k, rig in enumerate("AABBABC")]
    first, second = SimpleNamespace(characters=set()), SimpleNamespace(characters=set())
    pending = collections.deque(range(len(jobs)))

    def take(worker):
        index = _next_job(pending, jobs, worker, [first, second])
        worker.characters.add(jobs[index].character)
        return index

    assert take(first) == 0  # the head
    assert take(second) == 2  # the first job on a character the other has not read
    assert take(second) == 3  # B again
    assert take(first) == 1  # A again
    assert take(first) == 4
    assert take(first) == 6  # no A left: C, which nobody has read
    assert take(second) == 5
    assert not pending
    # One worker keeps the list's order (--fail-fast stops where the list fails).
    pending = collections.deque(range(len(jobs)))
    assert [_next_job(pending, jobs, first, [first]) for _ in jobs] == list(range(len(jobs)))


def test_dask_tasks_are_shrinking_chunks_taken_by_character_in_list_order():
    from sketchanim.cli.batch_runner import MAX_CHUNK, dask_chunks, run_jobs

    jobs = [Job(f"s{k}.json", rig, f"o{k}.glb") for k, rig in enumerate("ABABABCA")]
    # 8 jobs, 1 worker: half of what is left each time, A's jobs, then B's, then C's.
    assert dask_chunks(jobs, 1) == [[0, 2, 4, 7], [1, 3], [5], [6]]
    assert dask_chunks(jobs, 4) == [[k] for k in (0, 2, 4, 7, 1, 3, 5, 6)]
    many = [Job(f"s{k}.json", "AB"[k % 2], f"o{k}.glb") for k in range(1000)]
    chunks = dask_chunks(many, 2)
    sizes = [len(c) for c in chunks]
    # Long tasks first (a task's round trip costs a small job), single jobs last (no
    # worker waits long on the other's last task).
    assert sizes[:12] == [MAX_CHUNK] * 12 and sizes[-3:] == [1, 1, 1]
    assert sizes == sorted(sizes, reverse=True)
    assert [i for c in chunks for i in c] == list(range(0, 1000, 2)) + list(range(1, 1000, 2))
    # A chunk with --fail-fast runs no job after its first failure.
    missing = [Job(str(FIXTURES / "none.json"), str(HUMANOID), "o.glb")] * 3
    assert [r.status for r in run_jobs(missing, fail_fast=True)] == [INPUT_ERROR]
    assert [r.status for r in run_jobs(missing)] == [INPUT_ERROR] * 3
