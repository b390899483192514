"""A USD file usd-core cannot survive (a fault in its crate reader, an allocation of what a
corrupted count declares) is refused with one line: usd-core opens and flattens it in a
child process first (formats/usd_isolation.py), and only a file it survived there is
opened by sketchanim's own process."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from click.testing import CliRunner
from conftest import ROOT, shared_or_skip
from test_fuzz import AUTO_STROKES

from sketchanim.cli.main import cli
from sketchanim.engine.limits import DEFAULT_LIMITS
from sketchanim.formats import usd_isolation
from sketchanim.formats.usd import read_character_usd

BAD = ROOT / "tests" / "data" / "bad"
CRASHING = [
    "fuzz_usdc_killed_by_SIGSEGV_usd_441.usdc",
    "fuzz_usdc_killed_by_SIGSEGV_usd_mesh_525.usdc",
]
#: A crate whose corrupted count makes usd-core allocate 1.1 GB for its 26 KB.
RUNAWAY = "fuzz_usdc_memory_runaway.usdc"


@pytest.fixture
def children(monkeypatch):
    """The files a child process was asked to open (the cache of survivors emptied)."""
    monkeypatch.setattr(usd_isolation, "_SURVIVED", set())
    asked: list[str] = []
    run = subprocess.run

    def counting(command, **kwargs):
        asked.append(command[3])
        return run(command, **kwargs)

    monkeypatch.setattr(usd_isolation.subprocess, "run", counting)
    return asked


def convert_onto(character, tmp_path):
    strokes = tmp_path / "auto.json"
    strokes.write_text(json.dumps(AUTO_STROKES))
    out = tmp_path / "out"
    out.mkdir()
    result = CliRunner().invoke(
        cli, ["convert", str(strokes), "-c", str(character), "-o", str(out / "a.usda")]
    )
    return result, out


@pytest.mark.parametrize("name", CRASHING)
def test_a_crate_that_crashes_usd_core_is_refused_naming_the_signal(name, children, tmp_path):
    result, out = convert_onto(BAD / name, tmp_path)
    assert result.exit_code == 3
    assert result.stderr == (
        f"sketchanim: error: {BAD / name}: usd-core crashed reading it (SIGSEGV): "
        "the file is corrupt\n"
    )
    assert children == [str(BAD / name)]
    assert not list(out.iterdir())


def test_a_crate_asking_for_more_memory_than_it_holds_is_refused(children, tmp_path):
    size = (BAD / RUNAWAY).stat().st_size
    result, out = convert_onto(BAD / RUNAWAY, tmp_path)
    assert result.exit_code == 3
    assert result.stderr == (
        f"sketchanim: error: {BAD / RUNAWAY}: usd-core runs out of memory reading it (more "
        f"than {usd_isolation.memory_budget(size) >> 20} MiB for a file of {size} bytes): "
        "a count in the file asks for more than it holds\n"
    )
    assert not list(out.iterdir())


def test_the_budget_grows_with_the_file():
    assert usd_isolation.memory_budget(0) == 512 << 20
    assert usd_isolation.memory_budget(10 << 20) == (512 << 20) + 160 * (1 << 20)


@pytest.mark.parametrize("name", ["CesiumMan.usdz", "RiggedFigure.usdz", "RiggedSimple.usdz"])
def test_a_real_character_survives_its_child_and_is_read_once(name, children, tmp_path):
    character = shared_or_skip() / "characters" / name
    result, out = convert_onto(character, tmp_path)
    assert result.exit_code == 0, result.stderr
    # The reader asked a child; the writer, flattening the same file, did not ask again.
    assert children == [str(character)]
    read_character_usd(character)
    assert children == [str(character)]


def test_the_child_exits_0_on_a_file_it_survives():
    character = shared_or_skip() / "characters" / "CesiumMan.usdz"
    command = [sys.executable, "-m", usd_isolation.__name__, str(character), str(512 << 20)]
    command.append(json.dumps(DEFAULT_LIMITS.__dict__))
    assert subprocess.run(command, capture_output=True, check=False).returncode == 0


def test_a_text_layer_composing_nothing_is_opened_without_a_child(children, tmp_path):
    layer = tmp_path / "skel.usda"
    layer.write_text(
        '#usda 1.0\n(\n    upAxis = "Y"\n)\n\ndef Skeleton "Skel"\n{\n'
        '    uniform token[] joints = ["a", "a/b"]\n'
        "    uniform matrix4d[] restTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1)),"
        " ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,1,0,1))]\n}\n"
    )
    assert read_character_usd(layer).skeleton.names == ("a", "b")
    assert children == []


def test_a_text_layer_with_a_sublayer_is_opened_in_a_child_first(children, tmp_path):
    (tmp_path / "skel.usda").write_text(
        '#usda 1.0\n\ndef Skeleton "Skel"\n{\n'
        '    uniform token[] joints = ["a", "a/b"]\n'
        "    uniform matrix4d[] restTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1)),"
        " ((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,1,0,1))]\n}\n"
    )
    root = tmp_path / "root.usda"
    root.write_text("#usda 1.0\n(\n    subLayers = [@./skel.usda@]\n)\n")
    assert read_character_usd(root).skeleton.names == ("a", "b")
    assert children == [str(root)]


def test_a_crate_sublayer_that_crashes_usd_core_refuses_the_text_root(children, tmp_path):
    crate = tmp_path / "bad.usdc"
    crate.write_bytes((BAD / CRASHING[0]).read_bytes())
    root = tmp_path / "root.usda"
    root.write_text("#usda 1.0\n(\n    subLayers = [@./bad.usdc@]\n)\n")
    result, out = convert_onto(root, tmp_path)
    assert result.exit_code == 3
    assert result.stderr == (
        f"sketchanim: error: {root}: usd-core crashed reading it (SIGSEGV): the file is corrupt\n"
    )
