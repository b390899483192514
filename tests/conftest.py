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
SHARED_GLTF = sorted(SHARED.glob("characters/*.gl[tb]*")) if SHARED.is_dir() else []


def shared_or_skip() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"the shared test data folder {SHARED} is absent (set SKETCHANIM_SHARED)")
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
