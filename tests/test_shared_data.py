"""The shared test data: present, or its absence skips with the reason, except under CI,
where it fails (a parameter list over absent files is empty and would pass silently)."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
from conftest import ROOT, SHARED, SHARED_FILES, SHARED_GLTF, shared_or_skip


def test_the_shared_files_the_tests_read_are_present():
    shared = shared_or_skip()
    assert all((shared / name).is_file() for name in SHARED_FILES)
    assert {p.name for p in SHARED_GLTF} >= {"CesiumMan.glb", "Fox.glb", "SimpleSkin.gltf"}


# Tests that each need the shared data another way: this module's check, a reader of shared
# files through shared_or_skip, and a test parametrised over a module-level list of rigs.
NEEDING_SHARED = [
    "tests/test_shared_data.py::test_the_shared_files_the_tests_read_are_present",
    "tests/test_space_time.py::test_cursive_ls_on_a_tablet_are_five_loops_in_writing_order",
    "tests/test_space_time.py::test_every_behaviour_runs_on_the_shared_rigs",
]


def run_without_shared(tmp_path, ci):
    """pytest on NEEDING_SHARED with SKETCHANIM_SHARED at an empty folder, CI set or not."""
    empty = tmp_path / "empty-shared"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env.update(SKETCHANIM_SHARED=str(empty), PYTHONDONTWRITEBYTECODE="1")
    if ci:
        env["CI"] = "true"
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rsf", *NEEDING_SHARED],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    ), empty


def summary_counts(output):
    last = output.strip().splitlines()[-1]
    return {word: int(n) for n, word in re.findall(r"(\d+) (\w+)", last)}


def test_without_the_shared_data_a_developer_skips_with_the_reason(tmp_path):
    result, empty = run_without_shared(tmp_path, ci=False)
    assert result.returncode == 0, result.stdout + result.stderr
    assert summary_counts(result.stdout) == {"skipped": 3}
    reason = f"the shared test data folder {empty} lacks {len(SHARED_FILES)} of its"
    skipped = [line for line in result.stdout.splitlines() if line.startswith("SKIPPED")]
    # The two tests that read shared files say why (pytest groups the one reason)...
    assert any(line.startswith("SKIPPED [2]") and reason in line for line in skipped)
    # ...and the one parametrised over an empty list of rigs runs nothing.
    assert any("got empty parameter set" in line for line in skipped)


def test_without_the_shared_data_ci_fails(tmp_path):
    result, empty = run_without_shared(tmp_path, ci=True)
    assert result.returncode == 1, result.stdout + result.stderr
    assert summary_counts(result.stdout) == {"failed": 2, "skipped": 1}
    reason = f"the shared test data folder {empty} lacks {len(SHARED_FILES)} of its"
    failed = [line for line in result.stdout.splitlines() if line.startswith("FAILED")]
    assert len(failed) == 2 and all(reason in line for line in failed)


@pytest.mark.skipif(not SHARED.is_dir(), reason="needs a shared folder to hide")
def test_an_absent_folder_is_named_as_absent(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env.update(SKETCHANIM_SHARED=str(tmp_path / "nowhere"), PYTHONDONTWRITEBYTECODE="1")
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rs", NEEDING_SHARED[1]],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"the shared test data folder {tmp_path / 'nowhere'} is absent" in result.stdout
