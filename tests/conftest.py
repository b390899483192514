"""Shared test fixtures: paths, the external glTF validator, and character loading."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"
SHARED = Path(os.environ.get("SKETCHANIM_SHARED", ROOT.parent / "shared"))
VALIDATORS = ROOT / "tests" / "validators"

FIXTURE_CHARACTERS = sorted((FIXTURES / "characters").glob("*.glb"))

#: The third-party rigs and pen recordings the tests read from the shared folder (see its
#: PROVENANCE.md). A test that needs them skips, with the reason, where they are absent, and
#: fails when the environment variable ``CI`` is set: CI must never pass by running less.
SHARED_FILES = (
    "characters/CesiumMan.glb",
    "characters/CesiumMan.usdz",
    "characters/Fox.glb",
    "characters/RiggedFigure.glb",
    "characters/RiggedFigure.usdz",
    "characters/RiggedSimple.glb",
    "characters/RiggedSimple.usdz",
    "characters/RobotExpressive.glb",
    "characters/SimpleSkin.gltf",
    "characters/cmu_walk_cgspeed.bvh",
    "characters/openusd_bakeSkinning_lbs.usda",
    "characters/openusd_skinnedArm.usda",
    "characters/openusd_skinning_test_lbs.usda",
    "characters/openusd_twoBends.usda",
    "strokes/inkml/wacom_reference.inkml",
    "strokes/quickdraw/small_raw_airplane.json",
    "strokes/quickdraw/small_raw_bee.json",
    "strokes/svg/delfem2_shape0.svg",
    "strokes/svg/delfem2_shape2.svg",
    "strokes/tablet/html_pointer_signal.json",
    "strokes/tablet/jack_18-07-2014_M_0006_Doe_12-10-2020.svc",
    "strokes/tablet/signal.svc",
)


def shared_missing() -> list[str]:
    """The shared files the tests read that are not where ``SHARED`` points."""
    return [name for name in SHARED_FILES if not (SHARED / name).is_file()]


#: Whether every shared file is there; module-level parameter lists over shared files are
#: empty otherwise (and test_shared_data.py fails under CI, so an empty list cannot pass).
SHARED_PRESENT = not shared_missing()
SHARED_GLTF = sorted(SHARED.glob("characters/*.gl[tb]*")) if SHARED_PRESENT else []


def shared_absence() -> str:
    """Why the shared data cannot be used ("" when it can)."""
    missing = shared_missing()
    if not missing:
        return ""
    if not SHARED.is_dir():
        return f"the shared test data folder {SHARED} is absent (set SKETCHANIM_SHARED)"
    listed = ", ".join(missing[:3]) + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
    return (
        f"the shared test data folder {SHARED} lacks {len(missing)} of its "
        f"{len(SHARED_FILES)} files: {listed} (set SKETCHANIM_SHARED)"
    )


def shared_or_skip() -> Path:
    """The shared folder; skip the test (fail it under ``CI``) when its files are absent."""
    reason = shared_absence()
    if reason:
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)
    return SHARED


class GltfValidator:
    """The Khronos glTF-Validator (npm `gltf-validator`), run through node on written files."""

    def __init__(self, node: str, script: Path):
        self.node = node
        self.script = script

    def reports(self, *paths: Path) -> dict[str, dict]:
        out = subprocess.run(
            [self.node, str(self.script), *map(str, paths)],
            check=True,
            capture_output=True,
            text=True,
            timeout=300,
        )
        return json.loads(out.stdout)

    def error_codes(self, path: Path) -> dict[str, int]:
        """Error codes (and counts) the validator finds in one file."""
        report = self.reports(path)[str(path)]
        return {k[6:]: v for k, v in report["codes"].items() if k.startswith("error:")}


@pytest.fixture(scope="session")
def gltf_validator() -> GltfValidator:
    node = shutil.which("node")
    module = VALIDATORS / "node_modules" / "gltf-validator"
    if node is None or not module.is_dir():
        reason = (
            "the Khronos glTF-Validator is not installed (run `npm ci --prefix tests/validators`)"
        )
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)
    return GltfValidator(node, VALIDATORS / "validate_gltf.cjs")


class ThreeClient:
    """three.js (npm `three`): its GLTFLoader, AnimationMixer and skinning, run through node on
    a written file by ``tests/validators/three_eval.mjs`` (its header says what it reports)."""

    def __init__(self, node: str, script: Path):
        self.node = node
        self.script = script

    def evaluate(self, path: Path, times) -> dict:
        """What three.js shows of ``path`` at each of ``times`` (seconds)."""
        out = subprocess.run(
            [self.node, str(self.script), str(path), *(repr(float(t)) for t in times)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        if out.returncode != 0:
            pytest.fail(f"three_eval.mjs failed on {path}: {out.stderr.strip()}")
        return json.loads(out.stdout)


@pytest.fixture(scope="session")
def three_client() -> ThreeClient:
    node = shutil.which("node")
    module = VALIDATORS / "node_modules" / "three"
    if node is None or not module.is_dir():
        reason = "three.js is not installed (run `npm ci --prefix tests/validators`)"
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)
    return ThreeClient(node, VALIDATORS / "three_eval.mjs")
