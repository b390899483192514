"""Every crashing input the fuzz (tests/test_fuzz.py) found, kept: run through the real
command line, each is refused with exit status 3 and one line naming the file, no
traceback, nothing left in the output folder.

Each ``tests/data/bad/fuzz_*`` file has an entry in :data:`CASES` saying which reader it
crashes, what it was converted with and where it crashed when it was found. The entries
still crashing are marked ``xfail(strict=True)`` with that crash site; the lead removes
the mark (``crash=""``) when the fix lands, and a strict xfail that passes fails, so a fix
cannot go unnoticed. A finding about an output (a NaN or infinity written) or the memory a run
takes may also be fixed by converting well: those entries pass with exit 0 when the
output is finite and reads back.
"""

from __future__ import annotations

import dataclasses
import json
import os
import resource
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import FIXTURES, ROOT, shared_or_skip
from test_fuzz import AUTO_STROKES, alarm, memory_cap, nonfinite_in, written_files

from sketchanim.cli.main import cli

BAD = ROOT / "tests" / "data" / "bad"
CHARACTERS = FIXTURES / "characters"
#: The address space of an isolated run: room for Python, numpy and usd-core, not for the
#: tens of gigabytes a hostile USD crate file asks for.
CHILD_ADDRESS_SPACE = 6 << 30
#: How long one of these files may take to answer: the issue's hang, as for the fuzz
#: (test_fuzz.HANG_SECONDS). Most are refused well under a second, but a few kilobytes can
#: ask for real work: the SVG runaway's cubic ends 10^6 px out and is sampled in linear
#: time, about 5 s here, twice that while the suite shares the machine's two cores.
ANSWER_SECONDS = 20.0
#: The most memory an isolated run may take (issue 10: under 1 GiB for inputs far larger).
PEAK_BYTES = 1 << 30


@dataclasses.dataclass(frozen=True)
class Case:
    """One saved crashing input.

    Attributes
    ----------
    role : str
        ``character`` (converted from :data:`AUTO_STROKES` or ``partner``), ``sketch``
        (converted onto ``partner``) or ``animation`` (``diff`` against ``partner``).
    partner : str
        ``fixtures/NAME`` (a fixture character), ``written/NAME`` (what ``convert`` writes
        from a fixture, as the fuzz's seeds), ``shared/NAME`` (a shared character), ""
        (:data:`AUTO_STROKES`) or, for an animation, ``self`` (compared with itself).
    output : str
        The suffix of the conversion's output (the format the crash was found writing).
    crash : str
        Where it crashes today (exception type and the raising frame, with sketchanim's own
        innermost frame first); "" once fixed.
    status : int
        The exit status that refuses it: 3 (an input error), or 4 when the input is valid
        but the output's format cannot hold a value the conversion makes
        (:class:`~sketchanim.engine.errors.UnrepresentableValue`; the one line names the
        output).
    may_convert : bool
        The finding is about the output or the memory a run takes (a NaN written, a
        runaway): a fix may make the input convert rather than refuse it, so exit 0 with
        a finite output that reads back passes too (within :data:`PEAK_BYTES` when
        isolated).
    isolate : bool
        Run the command in a child process (with its address space capped): the input
        kills the process (a segmentation fault in usd-core) or asks for gigabytes.
    """

    role: str
    partner: str
    output: str
    crash: str
    status: int = 3
    may_convert: bool = False
    isolate: bool = False


#: Every file of tests/data/bad/fuzz_*, by name.
CASES: dict[str, Case] = {
    "fuzz_animation_ErrorException_usd_161.usdc": Case(
        "animation",
        "written/lamp.usdc",
        ".usda",
        "",  # was ErrorException at formats/usd.py:161
    ),
    "fuzz_animation_ErrorException_usd_172.usdc": Case(
        "animation",
        "written/lamp.usdc",
        ".usda",
        "",  # was ErrorException at formats/usd.py:172
    ),
    "fuzz_animation_ErrorException_usd_173.usdc": Case(
        "animation",
        "written/lamp.usdc",
        ".usda",
        "",  # was ErrorException at formats/usd.py:173
    ),
    "fuzz_animation_ErrorException_usd_189.usda": Case(
        "animation",
        "shared/openusd_skinning_test_lbs.usda",
        ".usda",
        "",  # was ErrorException at formats/usd.py:189
    ),
    "fuzz_animation_RuntimeWarning_comparison_172.bvh": Case(
        "animation",
        "self",
        ".gltf",
        "",  # was RuntimeWarning at engine/comparison.py:172 -> numpy/linalg/_linalg.py:2804
    ),
    "fuzz_animation_RuntimeWarning_usd_750.usda": Case(
        "animation",
        "shared/openusd_skinning_test_lbs.usda",
        ".usda",
        "",  # was RuntimeWarning at formats/usd.py:750
    ),
    "fuzz_animation_TypeError_gltf_animation_205.gltf": Case(
        "animation",
        "shared/SimpleSkin.gltf",
        ".usda",
        "",  # was TypeError at formats/gltf_animation.py:205
    ),
    "fuzz_animation_TypeError_usd_712.usda": Case(
        "animation",
        "shared/openusd_skinning_test_lbs.usda",
        ".usda",
        "",  # was TypeError at formats/usd.py:712
    ),
    "fuzz_animation_UnicodeDecodeError_usd_140.usda": Case(
        "animation",
        "written/lamp.usda",
        ".bvh",
        "",  # was UnicodeDecodeError at formats/usd.py:140 -> pxr/Tf/__init__.py:172
    ),
    "fuzz_animation_ValueError_skeleton_73.usda": Case(
        "animation",
        "written/lamp.usda",
        ".bvh",
        "",  # was ValueError at engine/skeleton.py:73
    ),
    "fuzz_bvh_RuntimeWarning_gltf_mesh_375.bvh": Case(
        "character",
        "",
        ".gltf",
        "",  # was RuntimeWarning at formats/gltf_mesh.py:375
    ),
    "fuzz_bvh_RuntimeWarning_view_231.bvh": Case(
        "character",
        "",
        ".usda",
        "",  # was RuntimeWarning at engine/view.py:231
    ),
    "fuzz_bvh_RuntimeWarning_view_244.bvh": Case(
        "character",
        "",
        ".usda",
        "",  # was RuntimeWarning at engine/view.py:244
    ),
    "fuzz_glb_IndexError_gltf_442.glb": Case(
        "character",
        "",
        ".gltf",
        "",  # was IndexError at formats/gltf.py:442
    ),
    "fuzz_glb_LinAlgError_usd_mesh_140.glb": Case(
        "character",
        "",
        ".usda",
        "",  # was LinAlgError at formats/usd_mesh.py:140 -> numpy/linalg/_linalg.py:144
    ),
    "fuzz_glb_NaN_or_infinity_in_a_gltf_output.glb": Case(
        "character",
        "",
        ".gltf",
        "",  # was NaN or infinity in a .gltf output
        may_convert=True,
    ),
    "fuzz_glb_OutputError_gltf_378.glb": Case(
        "character",
        "",
        ".gltf",
        "",  # was OutputError at formats/gltf.py:378
    ),
    "fuzz_glb_RuntimeWarning_gltf_231.glb": Case(
        "character",
        "",
        ".bvh",
        "",  # was RuntimeWarning at formats/gltf.py:231 -> numpy/linalg/_linalg.py:2768
    ),
    "fuzz_glb_RuntimeWarning_gltf_293.glb": Case(
        "character",
        "",
        ".usda",
        "",  # was RuntimeWarning at formats/gltf.py:293
    ),
    "fuzz_glb_RuntimeWarning_gltf_mesh_175.glb": Case(
        "character",
        "",
        ".usda",
        "",  # was RuntimeWarning at formats/gltf_mesh.py:175
    ),
    "fuzz_glb_RuntimeWarning_gltf_mesh_213.glb": Case(
        "character",
        "",
        ".usda",
        "",  # was RuntimeWarning at formats/gltf_mesh.py:213
    ),
    "fuzz_glb_RuntimeWarning_matcher_513.glb": Case(
        "character",
        "",
        ".usda",
        "",  # was RuntimeWarning at engine/matcher.py:513
    ),
    "fuzz_glb_a_usda_output_does_not_read_back_InputError_usd_308.glb": Case(
        "character",
        "",
        ".usda",
        "",  # was a .usda output not reading back (a joint 4.29e9 from its parent: the USD
        # reader reads distances up to 1e9, the glTF reader then read them up to 1e30)
    ),
    "fuzz_gltf_a_usda_output_does_not_read_back_InputError_usd_308.gltf": Case(
        "character",
        "",
        ".usda",
        "",  # was a .usda output not reading back (the same, in SimpleSkin.gltf)
    ),
    "fuzz_gltf_TypeError_gltf_document_270.gltf": Case(
        "character",
        "",
        ".usda",
        "",  # was TypeError at formats/gltf_document.py:270
    ),
    "fuzz_gltf_UnicodeEncodeError_gltf_380.gltf": Case(
        "character",
        "",
        ".gltf",
        "",  # was UnicodeEncodeError at formats/gltf.py:380
    ),
    "fuzz_gltf_ValueError_gltf_document_366.gltf": Case(
        "character",
        "",
        ".usda",
        "",  # was ValueError at formats/gltf_document.py:366 (the number 4AA\xf6.5e383)
    ),
    "fuzz_inkml_LookupError_strokes_inkml_110.inkml": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".usda",
        "",  # was LookupError at formats/strokes_inkml.py:110 -> xml/etree/ElementTree.py:1338
    ),
    "fuzz_inkml_MemoryError_analysis_562.inkml": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".usda",
        "",  # was MemoryError at engine/analysis.py:562 (a coordinate of 1e39: 20 s, then
        # 274 MiB to 490 GiB asked for, by the memory left)
        may_convert=True,
        isolate=True,
    ),
    "fuzz_inkml_RuntimeWarning_strokes_inkml_251.inkml": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".usda",
        "",  # was RuntimeWarning at formats/strokes_inkml.py:251 (it reads as a drawing)
        may_convert=True,
    ),
    "fuzz_json_RuntimeWarning_usd_606.json": Case(
        "sketch",
        "fixtures/humanoid.glb",
        ".usda",
        "",  # was RuntimeWarning at formats/usd.py:606
    ),
    "fuzz_quickdraw_RuntimeWarning_analysis_228.json": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".bvh",
        "",  # was RuntimeWarning at engine/analysis.py:228
    ),
    "fuzz_quickdraw_RuntimeWarning_body_line_443.ndjson": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".bvh",
        "",  # was RuntimeWarning at engine/body_line.py:443 -> numpy/linalg/_linalg.py:2804
    ),
    "fuzz_quickdraw_RuntimeWarning_strokes_49.ndjson": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".usda",
        "",  # was RuntimeWarning at engine/strokes.py:49 -> numpy/linalg/_linalg.py:2804
    ),
    "fuzz_quickdraw_RuntimeWarning_view_78.ndjson": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".usda",
        "",  # was RuntimeWarning at engine/view.py:78 -> numpy/linalg/_linalg.py:2768
    ),
    "fuzz_quickdraw_ValueError_hop_motion_499.ndjson": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".usda",
        "",  # was ValueError at engine/hop_motion.py:499 (a roll's loop drawn in no time)
        may_convert=True,
    ),
    "fuzz_svg_LookupError_strokes_svg_92.svg": Case(
        "sketch",
        "fixtures/humanoid.glb",
        ".usda",
        "",  # was LookupError at formats/strokes_svg.py:92 -> xml/etree/ElementTree.py:1292
    ),
    "fuzz_svg_MemoryError_strokes_svg_321.svg": Case(
        "sketch",
        "fixtures/humanoid.glb",
        ".gltf",
        "",  # was MemoryError at formats/strokes_svg.py:321 -> numpy/_core/function_base.py:142
    ),
    "fuzz_svg_RuntimeWarning_strokes_svg_320.svg": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".bvh",
        "",  # was RuntimeWarning at formats/strokes_svg.py:320 -> svgelements/svgelements.py:4791
    ),
    "fuzz_svg_RuntimeWarning_strokes_svg_323.svg": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".gltf",
        "",  # was RuntimeWarning at formats/strokes_svg.py:323 -> numpy/linalg/_linalg.py:2804
    ),
    "fuzz_svg_RuntimeWarning_view_244.svg": Case(
        "sketch",
        "fixtures/humanoid.glb",
        ".gltf",
        "",  # was RuntimeWarning at engine/view.py:244 (a viewBox 1e-320 wide framed the
        # character infinitely tall; found by the 10-minute fuzz of session 18)
    ),
    "fuzz_svg_ValueError_strokes_svg_321.svg": Case(
        "sketch",
        "fixtures/lamp.glb",
        ".gltf",
        "",  # was ValueError at formats/strokes_svg.py:321 -> numpy/_core/function_base.py:142
    ),
    "fuzz_svg_memory_runaway.svg": Case(
        "sketch",
        "fixtures/humanoid.glb",
        ".gltf",
        "",  # was memory runaway: peak resident memory over 1 GiB, 13 s
        may_convert=True,
        isolate=True,
    ),
    "fuzz_svg_memory_runaway_delfem2.svg": Case(
        "sketch",
        "fixtures/humanoid.glb",
        ".usda",
        "",  # was memory runaway: over 1 GiB (a cubic of delfem2's shape0 ending 10^6 px out,
        # sampled whole at once; found by the 15-minute fuzz)
        may_convert=True,
        isolate=True,
    ),
    "fuzz_usda_NaN_or_infinity_in_a_usda_output.usda": Case(
        "character",
        "",
        ".usda",
        "",  # was NaN or infinity in a .usda output
        may_convert=True,
    ),
    "fuzz_usda_OutputError_usd_820.usda": Case(
        "character",
        "",
        ".usda",
        "",  # was OutputError at formats/usd.py:820 (a rest scale of 890684)
        status=4,  # a valid rig (glTF and BVH hold it); a SkelAnimation's scales cannot
    ),
    "fuzz_usda_RuntimeWarning_transforms_82.usda": Case(
        "character",
        "",
        ".usda",
        "",  # was RuntimeWarning at engine/transforms.py:82 -> numpy/linalg/_linalg.py:2804
    ),
    "fuzz_usda_RuntimeWarning_usd_620.usda": Case(
        "character",
        "",
        ".usda",
        "",  # was RuntimeWarning at formats/usd.py:620
    ),
    "fuzz_usda_RuntimeWarning_usd_mesh_284.usda": Case(
        "character",
        "",
        ".gltf",
        "",  # was RuntimeWarning at formats/usd_mesh.py:284
    ),
    "fuzz_usda_TypeError_usd_161.usda": Case(
        "character",
        "",
        ".usda",
        "",  # was TypeError at formats/usd.py:161
    ),
    "fuzz_usda_TypeError_usd_175.usda": Case(
        "character",
        "",
        ".bvh",
        "",  # was TypeError at formats/usd.py:175
    ),
    "fuzz_usda_ValueError_transforms_38.usda": Case(
        "character",
        "",
        ".usda",
        "",  # was ValueError at engine/transforms.py:38 -> scipy _rotation_cy.pyx:490
    ),
    "fuzz_usdc_ErrorException_usd_441.usdc": Case(
        "character",
        "",
        ".usda",
        "",  # was ErrorException at formats/usd.py:441
    ),
    "fuzz_usdc_ErrorException_usd_mesh_468.usdc": Case(
        "character",
        "",
        ".gltf",
        "",  # was ErrorException at formats/usd_mesh.py:468
    ),
    "fuzz_usdc_ErrorException_usd_mesh_525.usdc": Case(
        "character",
        "",
        ".gltf",
        "",  # was ErrorException at formats/usd_mesh.py:525
    ),
    "fuzz_usdc_RuntimeWarning_usd_mesh_461.usdc": Case(
        "character",
        "",
        ".gltf",
        "",  # was RuntimeWarning at formats/usd_mesh.py:461
    ),
    "fuzz_usdc_killed_by_SIGSEGV_usd_441.usdc": Case(
        "character",
        "",
        ".usda",
        "",  # was killed by SIGSEGV at formats/usd.py:441
        isolate=True,
    ),
    "fuzz_usdc_killed_by_SIGSEGV_usd_mesh_525.usdc": Case(
        "character",
        "",
        ".gltf",
        "",  # was killed by SIGSEGV at formats/usd_mesh.py:525
        isolate=True,
    ),
    "fuzz_usdc_memory_runaway.usdc": Case(
        "character",
        "",
        ".usda",
        "",  # was memory runaway: peak resident memory over 1 GiB (usd-core allocates what
        # it declares)
        may_convert=True,
        isolate=True,
    ),
}


@pytest.fixture(scope="module")
def partners(tmp_path_factory):
    """Finds a case's partner file (the written ones are made once)."""
    made: dict[str, dict[str, Path]] = {}

    def find(name: str) -> Path:
        where, _, file = name.partition("/")
        if where == "fixtures":
            return CHARACTERS / file
        if where == "shared":
            return shared_or_skip() / "characters" / file
        assert where == "written", name
        if "files" not in made:
            made["files"] = written_files(tmp_path_factory.mktemp("written"))
        return made["files"][file]

    return find


def test_every_saved_input_has_a_case():
    saved = sorted(p.name for p in BAD.glob("fuzz_*"))
    assert saved == sorted(CASES), "add an entry to CASES for each tests/data/bad/fuzz_* file"


def case_params():
    for name, case in sorted(CASES.items()):
        marks = [pytest.mark.xfail(strict=True, reason=case.crash)] if case.crash else []
        yield pytest.param(name, case, id=name, marks=marks)


def run_cli(args: list, *, isolate: bool, folder: Path) -> tuple[int, str, str, int]:
    """Run ``sketchanim ARGS``: (exit status, stdout, stderr, the child's peak resident
    bytes, 0 when run in-process). Every Python warning is an error (printing one is a
    defect too); the address space stays capped."""
    args = [str(a) for a in args]
    if not isolate:
        with memory_cap(), alarm(ANSWER_SECONDS), warnings.catch_warnings():
            warnings.simplefilter("error")
            result = CliRunner().invoke(cli, args, catch_exceptions=False)
        return result.exit_code, result.stdout, result.stderr, 0

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (CHILD_ADDRESS_SPACE, CHILD_ADDRESS_SPACE))

    out, err = folder / "stdout", folder / "stderr"
    with out.open("w") as stdout, err.open("w") as stderr:
        child = subprocess.Popen(
            [sys.executable, "-W", "error", "-m", "sketchanim.cli.main", *args],
            stdout=stdout,
            stderr=stderr,
            preexec_fn=cap,
        )
        try:
            with alarm(ANSWER_SECONDS):
                _, status, usage = os.wait4(child.pid, 0)  # this child's own peak memory
        except BaseException:
            child.kill()
            child.wait()
            raise
        child.returncode = os.waitstatus_to_exitcode(status)
    return child.returncode, out.read_text(), err.read_text(), usage.ru_maxrss * 1024


@pytest.mark.parametrize(("name", "case"), list(case_params()))
def test_a_fuzzed_input_is_refused_with_one_line(name, case, partners, tmp_path):
    bad = BAD / name
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    output = out_dir / f"result{case.output}"
    if case.role == "animation":
        other = bad if case.partner == "self" else partners(case.partner)
        args = ["diff", "--json", bad, other]
    elif case.role == "sketch":
        args = ["convert", bad, "-c", partners(case.partner), "-o", output]
    else:
        strokes = partners(case.partner) if case.partner else tmp_path / "auto.json"
        if not case.partner:
            strokes.write_text(json.dumps(AUTO_STROKES))
        args = ["convert", strokes, "-c", bad, "-o", output]
    status, stdout, err, peak = run_cli(args, isolate=case.isolate, folder=tmp_path)
    assert "Traceback" not in err and "internal error" not in err, err
    assert peak < PEAK_BYTES, f"peak resident memory {peak >> 20} MiB (exit {status})"
    if status == case.status:
        named = bad if status == 3 else output
        assert err.count("\n") == 1 and err.startswith(f"sketchanim: error: {named}"), err
        assert not list(out_dir.iterdir()), "a refused input left a file behind"
        return
    assert case.may_convert, f"exit {status}, not {case.status}: {err}"
    if case.role == "animation":  # 0 equal, 1 different: a finite report either way
        assert status in (0, 1), err
        json.loads(stdout, parse_constant=pytest.fail)
        return
    assert status == 0, err
    assert nonfinite_in(output) == ""
    assert run_cli(["diff", output, output], isolate=False, folder=tmp_path)[0] == 0
