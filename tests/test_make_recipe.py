"""The Makefile of docs/batch.md works as it says: ``make -j2`` converts every shot with
``convert``, ``make batch`` writes the same bytes in one command and then skips what is up
to date by content, a touched shot is redone by make and not by batch, and the shards of
``make batch SHARD=I/N`` together convert every shot once."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys

import pytest
from batch_support import gltf_errors
from conftest import FIXTURES, ROOT

SHOTS = ("humanoid_keys.json", "humanoid_pose.json", "humanoid_5s.json")


def docs_makefile() -> str:
    text = (ROOT / "docs" / "batch.md").read_text(encoding="utf-8")
    (block,) = re.findall(r"```make\n(.*?)```", text, flags=re.S)
    return block


@pytest.mark.skipif(shutil.which("make") is None, reason="GNU make is not installed")
def test_the_batch_makefile_converts_with_make_j2_and_with_batch(tmp_path, gltf_validator):
    (tmp_path / "Makefile").write_text(docs_makefile(), encoding="utf-8")
    (tmp_path / "shots").mkdir()
    for name in SHOTS:
        shutil.copy(FIXTURES / "strokes" / name, tmp_path / "shots" / name)
    (tmp_path / "characters").mkdir()
    shutil.copy(FIXTURES / "characters" / "humanoid.glb", tmp_path / "characters" / "hero.glb")
    out = tmp_path / "out"
    outputs = sorted(out / name.replace(".json", ".glb") for name in SHOTS)

    def make(*args):
        done = subprocess.run(
            ["make", "-s", f"SKETCHANIM={sys.executable} -m sketchanim.cli.main", *args],
            cwd=tmp_path, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        return done

    made = make("-j2")
    assert made.returncode == 0, made.stdout + made.stderr
    assert sorted(out.glob("*.glb")) == outputs
    assert gltf_errors(gltf_validator, outputs) == {p: {} for p in outputs}
    by_make = {p.name: p.read_bytes() for p in outputs}
    assert make("-q").returncode == 0  # up to date

    batch = make("batch")
    assert batch.returncode == 0, batch.stderr
    assert batch.stderr.startswith("3 converted, 0 failed, 0 skipped in ")  # no sidecars yet
    assert {p.name: p.read_bytes() for p in outputs} == by_make  # convert's bytes
    again = make("batch")
    assert again.stderr.startswith("0 converted, 0 failed, 3 skipped in ")

    pose = tmp_path / "shots" / "humanoid_pose.json"
    stamps = {p.name: p.stat().st_mtime_ns for p in outputs}
    os.utime(pose, ns=(pose.stat().st_atime_ns, max(stamps.values()) + 10**9))
    assert make("-j2").returncode == 0
    changed = [p.name for p in outputs if p.stat().st_mtime_ns != stamps[p.name]]
    assert changed == ["humanoid_pose.glb"]  # make redoes the touched shot
    assert make("batch").stderr.startswith("0 converted, 0 failed, 3 skipped")  # batch: same

    assert make("clean").returncode == 0 and not out.exists()
    indices = []
    for shard in ("1/2", "2/2"):
        done = make("batch", f"SHARD={shard}")
        assert done.returncode == 0, done.stderr
        report = json.loads((out / "report.json").read_text())
        indices += [job["index"] for job in report["jobs"]]
    assert sorted(indices) == [0, 1, 2]
    assert {p.name: p.read_bytes() for p in outputs} == by_make
