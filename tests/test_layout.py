"""The layers of DESIGN.md: engine/ imports only the standard library, numpy and scipy."""

import ast
import subprocess
import sys

from conftest import ROOT

ALLOWED_ENGINE_IMPORTS = {"numpy", "scipy", "__future__"}


def test_engine_imports_only_numpy_scipy_and_the_standard_library():
    stdlib = set(sys.stdlib_module_names)
    offenders = []
    for path in sorted((ROOT / "engine").rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                top = name.split(".")[0]
                if top not in ALLOWED_ENGINE_IMPORTS and top not in stdlib:
                    offenders.append(f"{path.relative_to(ROOT)}: {name}")
    assert offenders == []


def test_formats_do_not_import_the_cli():
    for path in sorted((ROOT / "formats").rglob("*.py")):
        text = path.read_text()
        assert "sketchanim.cli" not in text, path


def test_help_does_not_import_heavy_modules():
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from sketchanim.cli.main import cli\n"
        "r = CliRunner().invoke(cli, ['--help'])\n"
        "assert r.exit_code == 0, r.output\n"
        "mods = ('numpy', 'scipy', 'pygltflib', 'pxr', 'svgelements')\n"
        "heavy = [m for m in mods if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
