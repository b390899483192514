"""Byte-mutation fuzzing of every reader (issue 10 item 7): a mutated file is refused with an
:class:`InputError` or read, and what reads converts to a finite output that reads back.

Each example takes a seed file — the fixtures, files ``convert`` writes from them, and small
files of the shared folder — applies a few mutations drawn by hypothesis (a byte set,
flipped, deleted or duplicated; a token such as ``1e309``, ``NaN``, ``-1``, ``{`` or a
stray UTF-8 byte put in or over the bytes; one of the file's numbers replaced; the file
cut short; for a GLB, optionally the JSON chunk mutated and the container re-packed with
true lengths so the mutation reaches the reader behind the chunk check), writes it under
``tmp_path`` and calls the reader in-process (``formats.registry``). It holds when:

- the reader returns, or raises sketchanim's :class:`InputError` — any other exception is
  a crash, and every Python or numpy warning is an error (``warnings.simplefilter``);
- a file that reads converts (``cli.convert.run_convert``; ``cli.diff.run_diff`` against
  the unmutated seed for the animation readers ``diff`` uses) without any exception but
  :class:`InputError`; a refused conversion leaves nothing in its output folder;
- a written output holds no NaN or infinity (USDA and BVH text, glTF JSON and buffers) and
  reads back with ``read_animation``; a ``diff`` report is finite JSON;
- no example runs past :data:`HANG_SECONDS` (an alarm) or the hypothesis ``deadline``.

The default run is deterministic (``derandomize=True`` and a fixed seed per reader and seed
source) and small: :data:`DEFAULT_EXAMPLES` examples per reader and source, within 30 s in
all. ``SKETCHANIM_FUZZ_SECONDS=900 python -m pytest tests/test_fuzz.py -k long -s`` runs
the long fuzz: random examples for that many seconds shared among the readers, every
distinct crash site (exception type and the raising frame, or the finding) collected rather
than stopping at the first, in a worker process (this file run as a script) so that an
input that kills the process is found too, each minimised and saved under the test's
``tmp_path`` (the failure message lists them with their paths; add one to
``tests/data/bad/`` as ``fuzz_…`` with an entry in ``test_fuzz_regressions.py``). Both
runs keep the address space under :data:`MEMORY_HEADROOM` more than it was
(``RLIMIT_AS``), so an input that asks usd-core or numpy for tens of gigabytes fails to
allocate instead of taking the machine's memory.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import json
import math
import os
import re
import resource
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
import zipfile
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from conftest import FIXTURES, ROOT, SHARED, shared_or_skip
from hypothesis import HealthCheck, Phase, given, note, seed, settings
from hypothesis import strategies as st

from sketchanim.engine.errors import InputError, UnrepresentableValue

#: The environment variable that turns on the long run: its total seconds.
FUZZ_SECONDS_ENV = "SKETCHANIM_FUZZ_SECONDS"
#: Examples per reader and seed source in the default run.
DEFAULT_EXAMPLES = 25
#: An example running longer than this is a hang (issue 10: "no hang over 20 s").
HANG_SECONDS = 20.0
#: The default run's per-example deadline: generous for a loaded two-core machine, far
#: below a hang.
DEADLINE = timedelta(seconds=8)
#: Address space allowed above what the test process had when the fuzz started.
MEMORY_HEADROOM = 3 << 30
#: Peak resident memory above the start that the long run reports as a runaway (the issue
#: asks for under 1 GiB on far larger valid inputs than any seed here).
RUNAWAY_BYTES = 1 << 30
#: How long the long run spends minimising one crashing input.
MINIMISE_SECONDS = 10.0

CHARACTERS = FIXTURES / "characters"
STROKES = FIXTURES / "strokes"
PACKAGE_DIRS = tuple(str(ROOT / d) + os.sep for d in ("formats", "engine", "cli"))

#: Two key strokes naming no body line: the engine picks the nearest chain of any rig, so
#: every fuzzed character can be converted with them.
AUTO_STROKES = {
    "format": "sketchanim.strokes",
    "version": 1,
    "canvas": {"width": 100, "height": 100},
    "strokes": [
        {
            "id": "a",
            "kind": "key",
            "key_time": 0.0,
            "points": [[50, 20, 0], [52, 40, 0.01], [50, 60, 0.02], [48, 80, 0.03]],
        },
        {
            "id": "b",
            "kind": "key",
            "key_time": 0.5,
            "points": [[40, 20, 0], [50, 40, 0.01], [55, 60, 0.02], [60, 80, 0.03]],
        },
    ],
}

#: A Quick, Draw! raw drawing (as Google publishes them: x, y, milliseconds per stroke).
QUICKDRAW = {
    "word": "cat",
    "countrycode": "GB",
    "recognized": True,
    "key_id": "5651840127197184",
    "drawing": [
        [[110, 150, 190, 185], [40, 20, 40, 80], [0, 40, 90, 130]],
        [[100, 200, 150], [90, 90, 140], [400, 520, 600]],
    ],
}

#: What the mutations put in: numbers at the edges of what parsers and numpy take, JSON,
#: XML and USD punctuation, and bytes that are not UTF-8.
NUMBERS = (
    *b"0 -0 1 -1 2 3 255 65536 1000000 2147483648 4294967296 9007199254740993".split(),
    *b"1e309 -1e309 1e308 -1e308 1e-320 3.5e38 0.0 NaN nan inf -inf Infinity".split(),
    b"1" * 40,
)
TOKENS = (
    *NUMBERS,
    *b'null true [] {} "" " \\ \\u0000 < > /> &amp; &#0; <!-- ]]> { } [ ] , : ( ) / # \' !'.split(),
    *(b"", b"\x00", b"\xff", b"\xc3(", b"\xef\xbb\xbf", b"\n", b" "),
)
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
#: A quoted string (a JSON string, an XML attribute, a USD name or asset path).
STRING = re.compile(rb'"(?:[^"\\\n]|\\.){0,200}"')
#: What a quoted string is replaced with: other JSON types, odd names, odd escapes.
VALUES = (
    *b'null 0 -1 1e309 [] {} [[]] true "" "x" "\\ud800" "\\u0000" "../" "NaN" "a:b"'.split(),
    b'{"a": 1}',
    b'"' + b"x" * 300 + b'"',
)

#: Outputs a fuzzed file is converted to: the formats whose text (or glTF buffers) the
#: finiteness check reads.
OUTPUT_SUFFIXES = (".usda", ".gltf", ".bvh")


@dataclasses.dataclass(frozen=True)
class Seed:
    """A valid file the mutations start from.

    Attributes
    ----------
    name : str
        Where it came from, for messages (``fixtures/lamp.glb``, ``written/lamp.usda``).
    suffix : str
        The suffix the mutated file is written with (it picks the reader).
    data : bytes
        The file's bytes.
    partner : Path or None
        What it is converted with: the character for a stroke file, the stroke file for a
        character (None: :data:`AUTO_STROKES`); for an animation, None (it is compared with
        the unmutated seed).
    """

    name: str
    suffix: str
    data: bytes
    partner: Path | None = None


@dataclasses.dataclass(frozen=True)
class Target:
    """A reader under fuzz: its name and its role (``character``, ``sketch`` or
    ``animation``, which says which registry function reads it and what it converts with)."""

    name: str
    role: str


TARGETS = {
    t.name: t
    for t in (
        Target("gltf", "character"),
        Target("glb", "character"),
        Target("usda", "character"),
        Target("usdc", "character"),
        Target("bvh", "character"),
        Target("json", "sketch"),
        Target("svg", "sketch"),
        Target("inkml", "sketch"),
        Target("quickdraw", "sketch"),
        Target("animation", "animation"),
    )
}
SOURCES = ("fixtures", "shared")
#: The shared folder has no sketchanim JSON stroke file.
ITEMS = [(t, s) for t in TARGETS for s in SOURCES if (t, s) != ("json", "shared")]


# Seeds -------------------------------------------------------------------------------------


def written_files(folder: Path) -> dict[str, Path]:
    """What ``convert`` writes from a fixture (lamp.glb and worm.glb with two key strokes)
    in every format: seeds for the USD, BVH and glTF readers and the animation readers."""
    from sketchanim.cli.convert import run_convert

    strokes = folder / "auto.json"
    strokes.write_text(json.dumps(AUTO_STROKES))
    files = {}
    for rig in ("lamp", "worm"):
        for suffix in (".gltf", ".glb", ".usda", ".usdc", ".bvh"):
            path = folder / f"{rig}{suffix}"
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                run_convert(strokes, CHARACTERS / f"{rig}.glb", path)
            files[f"{rig}{suffix}"] = path
    return files


def fixture_seeds(target: str, written: dict[str, Path]) -> list[Seed]:
    """Seeds from the repository: the fixtures and what ``convert`` writes from them."""

    def file(path: Path, partner: Path | None = None, name: str | None = None) -> Seed:
        return Seed(name or f"fixtures/{path.name}", path.suffix, path.read_bytes(), partner)

    def out(name: str) -> Seed:
        path = written[name]
        return Seed(f"written/{name}", path.suffix, path.read_bytes())

    if target == "glb":
        return [file(CHARACTERS / f"{rig}.glb") for rig in ("lamp", "worm", "humanoid")]
    if target in ("gltf", "usda", "usdc", "bvh"):
        return [out(f"{rig}.{target}") for rig in ("lamp", "worm")]
    if target == "json":
        pairs = ("humanoid_pose", "worm_stretch", "lamp_side_reversed", "dragon_path")
        return [file(STROKES / f"{p}.json", CHARACTERS / f"{p.split('_')[0]}.glb") for p in pairs]
    if target == "svg":
        return [file(STROKES / "inkscape_walk.svg", CHARACTERS / "humanoid.glb")]
    if target == "inkml":
        return [
            file(STROKES / f"{p}.inkml", CHARACTERS / "lamp.glb")
            for p in ("tablet_delta", "tablet_xytf")
        ]
    if target == "quickdraw":
        line = json.dumps(QUICKDRAW).encode()
        lamp = CHARACTERS / "lamp.glb"
        return [
            Seed("inline/cat.ndjson", ".ndjson", line + b"\n" + line + b"\n", lamp),
            Seed("inline/cat.json", ".json", b"[" + line + b"]", lamp),
        ]
    assert target == "animation"
    return [out(f"lamp{s}") for s in (".glb", ".gltf", ".usda", ".usdc", ".bvh")]


def shared_seeds(target: str, shared: Path) -> list[Seed]:
    """Seeds from the small files of the shared folder (some cut down to a few frames or
    drawings, or taken out of their ``.usdz``)."""
    chars = shared / "characters"
    strokes = shared / "strokes"
    lamp = CHARACTERS / "lamp.glb"

    def file(path: Path, partner: Path | None = None) -> Seed:
        return Seed(f"shared/{path.name}", path.suffix, path.read_bytes(), partner)

    def usdc(name: str) -> Seed:
        with zipfile.ZipFile(chars / name) as archive:
            member = next(n for n in archive.namelist() if n.endswith(".usdc"))
            return Seed(f"shared/{name}:{member}", ".usdc", archive.read(member))

    if target == "glb":
        return [file(chars / "RiggedSimple.glb"), file(chars / "RiggedFigure.glb")]
    if target == "gltf":
        return [file(chars / "SimpleSkin.gltf")]
    if target == "usda":
        return [
            file(chars / n) for n in ("openusd_skinnedArm.usda", "openusd_skinning_test_lbs.usda")
        ]
    if target == "usdc":
        return [usdc("RiggedSimple.usdz"), usdc("RiggedFigure.usdz")]
    if target == "bvh":
        return [short_bvh(chars / "cmu_walk_cgspeed.bvh")]
    if target == "svg":
        return [file(strokes / "svg" / f"delfem2_shape{n}.svg", lamp) for n in (0, 2)]
    if target == "inkml":
        return [file(strokes / "inkml" / "wacom_reference.inkml", lamp)]
    if target == "quickdraw":
        bee = json.loads((strokes / "quickdraw" / "small_raw_bee.json").read_bytes())[:2]
        plane = json.loads((strokes / "quickdraw" / "small_raw_airplane.json").read_bytes())[:2]
        return [
            Seed(
                "shared/small_raw_bee.json[:2]",
                ".ndjson",
                b"\n".join(json.dumps(d).encode() for d in bee),
                lamp,
            ),
            Seed("shared/small_raw_airplane.json[:2]", ".json", json.dumps(plane).encode(), lamp),
        ]
    assert target == "animation"
    return [
        file(chars / "RiggedSimple.glb"),
        file(chars / "SimpleSkin.gltf"),
        file(chars / "openusd_skinning_test_lbs.usda"),
        short_bvh(chars / "cmu_walk_cgspeed.bvh"),
    ]


def short_bvh(path: Path, frames: int = 4) -> Seed:
    """A BVH cut to its first ``frames`` frames (the whole CMU walk is 260 KB)."""
    text = path.read_text()
    head, motion = text.split("MOTION", 1)
    lines = motion.strip().splitlines()
    timing = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
    body = [f"Frames: {frames}", lines[timing], *lines[timing + 1 : timing + 1 + frames]]
    data = (head + "MOTION\n" + "\n".join(body) + "\n").encode()
    return Seed(f"shared/{path.name}[:{frames} frames]", ".bvh", data)


@pytest.fixture(scope="session")
def seeds_of(tmp_path_factory) -> Callable[[str, str], list[Seed]]:
    """The seeds of a reader from a source; the shared ones skip (fail under CI) where the
    shared folder is absent."""
    cache: dict[str, dict[str, Path]] = {}

    def seeds(target: str, source: str) -> list[Seed]:
        if source == "shared":
            return shared_seeds(target, shared_or_skip())
        if "written" not in cache:
            cache["written"] = written_files(tmp_path_factory.mktemp("fuzz_seeds"))
        return fixture_seeds(target, cache["written"])

    return seeds


# Mutations ---------------------------------------------------------------------------------

POSITION = st.integers(min_value=0, max_value=2**32 - 1)
NUMBER_OP = st.tuples(st.just("number"), POSITION, st.sampled_from(NUMBERS))
STRING_OP = st.tuples(st.just("string"), POSITION, st.sampled_from(VALUES))
# The operations that keep a text file's syntax (a number or a quoted string replaced) are
# drawn three times as often: most byte edits stop at the parser, these reach the reader.
OPERATION = st.one_of(
    NUMBER_OP,
    NUMBER_OP,
    NUMBER_OP,
    STRING_OP,
    STRING_OP,
    STRING_OP,
    st.tuples(st.just("insert"), POSITION, st.sampled_from(TOKENS)),
    st.tuples(st.just("overwrite"), POSITION, st.integers(1, 16), st.sampled_from(TOKENS)),
    st.tuples(st.just("byte"), POSITION, st.integers(0, 255)),
    st.tuples(st.just("flip"), POSITION, st.integers(0, 7)),
    st.tuples(st.just("delete"), POSITION, st.integers(1, 256)),
    st.tuples(st.just("duplicate"), POSITION, st.integers(1, 256), POSITION),
    st.tuples(st.just("truncate"), POSITION),
)
#: One example: which seed, whether a GLB's JSON chunk is mutated and re-packed, the
#: mutations, and the format a file that reads is converted to.
CASE = st.tuples(
    st.integers(min_value=0, max_value=63),
    st.booleans(),
    st.lists(OPERATION, min_size=1, max_size=4),
    st.sampled_from(OUTPUT_SUFFIXES),
)


def mutate(data: bytes, operations) -> bytes:
    """``data`` with each operation applied in turn (positions wrap round the length)."""
    out = bytearray(data)
    for op in operations:
        kind, at = op[0], op[1] % (len(out) + 1)
        if kind == "number":
            numbers = list(NUMBER.finditer(out))
            if numbers:
                match = numbers[op[1] % len(numbers)]
                out[match.start() : match.end()] = op[2]
        elif kind == "string":
            strings = list(STRING.finditer(out))
            if strings:
                match = strings[op[1] % len(strings)]
                out[match.start() : match.end()] = op[2]
        elif kind == "insert":
            out[at:at] = op[2]
        elif kind == "overwrite":
            out[at : at + op[2]] = op[3]
        elif kind == "byte" and out:
            out[min(at, len(out) - 1)] = op[2]
        elif kind == "flip" and out:
            out[min(at, len(out) - 1)] ^= 1 << op[2]
        elif kind == "delete":
            del out[at : at + op[2]]
        elif kind == "duplicate":
            chunk = bytes(out[at : at + op[2]])
            dest = op[3] % (len(out) + 1)
            out[dest:dest] = chunk
        elif kind == "truncate":
            del out[at:]
    return bytes(out)


def glb_chunks(data: bytes) -> list[tuple[int, bytes]] | None:
    """A GLB's chunks (type, bytes), or None when the container does not parse."""
    if len(data) < 12 or data[:4] != b"glTF":
        return None
    chunks, at = [], 12
    while at + 8 <= len(data):
        length, kind = struct.unpack_from("<II", data, at)
        chunks.append((kind, data[at + 8 : at + 8 + length]))
        at += 8 + length
    return chunks


def glb_pack(chunks: list[tuple[int, bytes]]) -> bytes:
    """A GLB of ``chunks`` with true lengths, each padded to four bytes (JSON with spaces)."""
    body = b""
    for kind, chunk in chunks:
        pad = b" " if kind == 0x4E4F534A else b"\0"
        chunk = chunk + pad * (-len(chunk) % 4)
        body += struct.pack("<II", len(chunk), kind) + chunk
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def case_bytes(seed_file: Seed, repack: bool, operations) -> bytes:
    """The mutated file of one example."""
    chunks = glb_chunks(seed_file.data) if repack and seed_file.suffix == ".glb" else None
    if not chunks:
        return mutate(seed_file.data, operations)
    (kind, first), *rest = chunks
    return glb_pack([(kind, mutate(first, operations)), *rest])


# One example -------------------------------------------------------------------------------


class Finding(AssertionError):
    """What the fuzz found that is not a crash of the reader itself: a NaN in an output, an
    output that does not read back, a file left behind, a hang, a memory runaway."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


class Hang(BaseException):
    """Raised by the alarm; a BaseException so no reader's ``except Exception`` hides it."""


@contextlib.contextmanager
def alarm(seconds: float) -> Iterator[None]:
    """Raise :class:`Hang` in the example if it runs past ``seconds``."""

    def ring(signum, frame):
        raise Hang(f"ran past {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run_case(target: Target, seed_file: Seed, data: bytes, out_suffix: str, work: Path) -> str:
    """Feed ``data`` to the reader and, when it reads, through a conversion; return what
    happened (``refused``, ``read``, ``unrepresentable`` or ``converted``). A crash raises
    its exception, a finding :class:`Finding`. ``unrepresentable`` is a valid input making
    a value the output's format cannot hold (a USD scale beyond half floats): exit 4, one
    line, nothing written, as the README documents."""
    from sketchanim.cli.convert import run_convert
    from sketchanim.cli.diff import comparison_report, run_diff
    from sketchanim.formats.registry import read_animation, read_character, read_sketch

    path = work / f"fuzzed{seed_file.suffix}"
    path.write_bytes(data)
    out_dir = work / "out"
    out_dir.mkdir()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            if target.role == "character":
                read_character(path)
            elif target.role == "sketch":
                read_sketch(path)
            else:
                _, clip = read_animation(path)
                if clip is None:
                    return "read"
        except InputError:
            return "refused"
        if target.role == "animation":
            original = work / f"seed{seed_file.suffix}"
            original.write_bytes(seed_file.data)
            try:
                comparison = run_diff(path, original, tolerance=1e-4)
            except InputError:
                return "read"
            report = comparison_report(comparison, path, original)
            try:
                json.dumps(report, allow_nan=False)
            except ValueError:
                raise Finding("non-finite diff report", f"{report}"[:300]) from None
            return "converted"
        if target.role == "character":
            strokes = seed_file.partner or work / "auto.json"
            if seed_file.partner is None:
                strokes.write_text(json.dumps(AUTO_STROKES))
            character = path
        else:
            strokes, character = path, seed_file.partner
        output = out_dir / f"result{out_suffix}"
        try:
            run_convert(strokes, character, output)
        except (InputError, UnrepresentableValue) as err:
            left = sorted(p.name for p in out_dir.iterdir())
            if left:
                raise Finding("file left by a refused conversion", ", ".join(left)) from None
            return "read" if isinstance(err, InputError) else "unrepresentable"
        check_output(output)
        return "converted"


def check_output(path: Path) -> None:
    """A written output holds only finite numbers and reads back with ``read_animation``."""
    from sketchanim.formats.registry import read_animation

    bad = nonfinite_in(path)
    if bad:
        raise Finding(f"NaN or infinity in a {path.suffix} output", bad)
    try:
        read_animation(path)
    except Exception as err:
        raise Finding(
            f"a {path.suffix} output does not read back", f"{type(err).__name__}: {err}"[:300]
        ) from err


#: A non-finite number where USD text or BVH motion holds a value (not inside a name).
TEXT_NONFINITE = re.compile(r"(?:^|[\s(\[,=])[-+]?(?:nan|inf|infinity)(?=[\s)\],]|$)", re.I | re.M)


def nonfinite_in(path: Path) -> str:
    """The first non-finite value in an output ("" when none)."""
    if path.suffix in (".usda", ".bvh"):
        text = path.read_text(errors="replace")
        if path.suffix == ".bvh":  # joint names are free text; the numbers follow OFFSET and MOTION
            text = "\n".join(
                line for line in text.splitlines() if not re.match(r"\s*(ROOT|JOINT|End)\b", line)
            )
        match = TEXT_NONFINITE.search(text)
        return text[max(match.start() - 60, 0) : match.end() + 20] if match else ""
    assert path.suffix == ".gltf", path
    return gltf_nonfinite(
        json.loads(path.read_bytes(), parse_constant=lambda c: _raise_nonfinite(c))
    )


def _raise_nonfinite(constant: str):
    raise Finding("NaN or infinity in a .gltf output", f"JSON constant {constant}")


def gltf_nonfinite(document: dict) -> str:
    """The first non-finite float in a self-contained glTF's FLOAT accessors ("" if none)."""
    import numpy as np

    buffers = []
    for buffer in document.get("buffers", []):
        uri = buffer.get("uri", "")
        buffers.append(base64.b64decode(uri.split(",", 1)[1]) if uri.startswith("data:") else b"")
    sizes = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
    views = document.get("bufferViews", [])
    for index, accessor in enumerate(document.get("accessors", [])):
        if accessor.get("componentType") != 5126 or "bufferView" not in accessor:
            continue
        try:  # an accessor the writer copied through malformed is not this check's to judge
            view = views[accessor["bufferView"]]
            data = buffers[view["buffer"]]
            width = sizes[accessor["type"]]
            stride = view.get("byteStride", 4 * width)
            start = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
            count = (accessor["count"] - 1) * stride // 4 + width
            flat = np.frombuffer(data, dtype="<f4", offset=start, count=count)
            rows = np.lib.stride_tricks.as_strided(
                flat, shape=(accessor["count"], width), strides=(stride, 4)
            )
        except (KeyError, IndexError, TypeError, ValueError, OverflowError):
            continue
        if not np.isfinite(rows).all():
            return f"accessor {index} ({accessor.get('name', '')})"
    return ""


# Crash sites -------------------------------------------------------------------------------


def frame_name(filename: str, lineno: int) -> str:
    """A frame as ``formats/gltf.py:123`` (the project) or ``numpy/_core/x.py:4``."""
    library = re.match(r".*[/\\]python3\.\d+[/\\](?:site-packages[/\\])?(.*)", filename)
    if library:
        return f"{library.group(1)}:{lineno}"
    if filename.startswith(str(ROOT) + os.sep):
        return f"{os.path.relpath(filename, ROOT)}:{lineno}"
    return f"{filename}:{lineno}"


def crash_site(err: BaseException) -> tuple[str, str]:
    """(kind, site) of a crash or finding: the exception type and its raising frame, with
    the innermost frame of sketchanim's own code when the raising frame is in a library."""
    if isinstance(err, Finding):
        cause = err.__cause__
        if cause is not None and not isinstance(cause, Finding):
            return f"{err.kind} ({type(cause).__name__})", crash_site(cause)[1]
        return err.kind, ""
    frames = traceback.extract_tb(err.__traceback__)
    if not frames:
        return type(err).__name__, "?"
    raising = frames[-1]
    ours = [f for f in frames if f.filename.startswith(PACKAGE_DIRS)]
    site = frame_name(raising.filename, raising.lineno or 0)
    if ours and ours[-1] is not raising:
        site = f"{frame_name(ours[-1].filename, ours[-1].lineno or 0)} -> {site}"
    return type(err).__name__, site


# Budgets: memory and time ------------------------------------------------------------------


def address_space() -> int:
    """The process's current virtual size in bytes."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return 0


@contextlib.contextmanager
def memory_cap() -> Iterator[None]:
    """Cap the address space at :data:`MEMORY_HEADROOM` above today's, restored after."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = address_space() + MEMORY_HEADROOM
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    if soft != resource.RLIM_INFINITY:
        cap = min(cap, soft)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def fuzz_seconds() -> float:
    """The long run's total seconds (0: no long run)."""
    text = os.environ.get(FUZZ_SECONDS_ENV, "").strip()
    try:
        return max(float(text), 0.0) if text else 0.0
    except ValueError:
        pytest.fail(f"{FUZZ_SECONDS_ENV}={text!r} is not a number of seconds")


settings.register_profile(
    "sketchanim-fuzz",
    max_examples=DEFAULT_EXAMPLES,
    deadline=DEADLINE,
    derandomize=True,
    database=None,
    # Shrinking a crash can take longer than the whole budget; the long run minimises.
    phases=(Phase.explicit, Phase.generate),
    suppress_health_check=(HealthCheck.too_slow, HealthCheck.data_too_large),
    print_blob=False,
)
settings.register_profile(
    "sketchanim-fuzz-long",
    parent=settings.get_profile("sketchanim-fuzz"),
    max_examples=200,
    deadline=None,
    derandomize=False,
    phases=(Phase.generate,),
)


def item_id(item) -> str:
    return f"{item[0]}-{item[1]}"


# The default run ---------------------------------------------------------------------------

#: The default examples that crash on the readers as they are; the lead removes an entry
#: when the fix for its crash lands (strict: an entry that passes fails). None is left:
#: a non-UTF-8 byte in a .usda and an unknown XML encoding are refused since issue 10.
KNOWN_DEFAULT_CRASHES: dict[tuple[str, str], str] = {}


def default_items():
    for item in ITEMS:
        reason = KNOWN_DEFAULT_CRASHES.get(item)
        marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
        yield pytest.param(*item, id=item_id(item), marks=marks)


@pytest.mark.parametrize(("target", "source"), list(default_items()))
def test_every_reader_refuses_or_reads_a_mutated_file(target, source, seeds_of, tmp_path):
    """The deterministic default run: :data:`DEFAULT_EXAMPLES` mutated files of this reader's
    seeds, each refused with InputError or read and converted to a finite output."""
    reader = TARGETS[target]
    files = seeds_of(target, source)
    counts: Counter[str] = Counter()

    @seed(zlib.crc32(f"{target}/{source}".encode()))
    @settings(settings.get_profile("sketchanim-fuzz"))
    @given(case=CASE)
    def example(case):
        index, repack, operations, out_suffix = case
        seed_file = files[index % len(files)]
        note(f"seed {seed_file.name}, operations {operations}, output {out_suffix}")
        work = Path(tempfile.mkdtemp(dir=tmp_path))
        try:
            with alarm(HANG_SECONDS):
                data = case_bytes(seed_file, repack, operations)
                try:
                    counts[run_case(reader, seed_file, data, out_suffix, work)] += 1
                except Hang as err:
                    raise Finding("hang", str(err)) from None
                except Exception as err:
                    kind, site = crash_site(err)
                    note(f"crash: {kind} at {site}")
                    raise
        finally:
            shutil.rmtree(work, ignore_errors=True)

    with memory_cap():
        example()
    print(f"\nfuzz {target}/{source}: {dict(counts)}")
    assert sum(counts.values()) >= DEFAULT_EXAMPLES, counts


def test_every_seed_converts_unmutated(seeds_of, tmp_path):
    """The fixture seeds themselves read and convert (so the fuzz reaches the conversion);
    the shared ones are checked by the long run, which starts from them."""
    outcomes = {}
    for target in TARGETS:
        for n, seed_file in enumerate(seeds_of(target, "fixtures")):
            work = tmp_path / f"{target}{n}"
            work.mkdir()
            outcomes[seed_file.name + "->" + target] = run_case(
                TARGETS[target], seed_file, seed_file.data, ".usda", work
            )
    assert set(outcomes.values()) == {"converted"}, outcomes


def test_every_shared_seed_reads_and_converts(seeds_of, tmp_path):
    """The shared seeds read and convert unmutated (openusd_skinnedArm.usda reads, but its
    arm has no chain the front view sees, so its conversion is refused)."""
    outcomes = {}
    for target, source in ITEMS:
        if source != "shared":
            continue
        for n, seed_file in enumerate(seeds_of(target, source)):
            work = tmp_path / f"{target}{n}"
            work.mkdir()
            outcomes[f"{seed_file.name}->{target}"] = run_case(
                TARGETS[target], seed_file, seed_file.data, ".usda", work
            )
    refused = {k for k, v in outcomes.items() if v != "converted"}
    assert refused == {"shared/openusd_skinnedArm.usda->usda"}, outcomes
    assert outcomes["shared/openusd_skinnedArm.usda->usda"] == "read"


def test_a_value_the_output_cannot_hold_is_an_outcome_not_a_crash(tmp_path):
    """A rig whose joint the fuzz scaled by 890684 is valid: glTF holds it, and a USD
    output is refused as the README says (exit 4, UnrepresentableValue, nothing written).
    Any other OutputError is still a crash."""
    data = (Path(__file__).parent / "data/bad/fuzz_usda_OutputError_usd_820.usda").read_bytes()
    seed_file = Seed("bad/fuzz_usda_OutputError_usd_820.usda", ".usda", data)
    outcomes = {}
    for suffix in (".usda", ".gltf"):
        work = tmp_path / suffix[1:]
        work.mkdir()
        outcomes[suffix] = run_case(TARGETS["usda"], seed_file, data, suffix, work)
    assert outcomes == {".usda": "unrepresentable", ".gltf": "converted"}


def test_mutations_do_what_they_say():
    data = b'{"a": [1, 2.5, -3e2]}'
    assert mutate(data, [("number", 1, b"NaN")]) == b'{"a": [1, NaN, -3e2]}'
    assert mutate(data, [("number", 5, b"0")]) == b'{"a": [1, 2.5, 0]}'  # 5 wraps to 2
    assert mutate(data, [("string", 3, b"[]")]) == b"{[]: [1, 2.5, -3e2]}"
    assert mutate(b'<a b="1" c="x\\"y">', [("string", 1, b"0")]) == b'<a b="1" c=0>'
    assert mutate(data, [("insert", 0, b"\xff")]) == b"\xff" + data
    assert mutate(data, [("overwrite", 1, 3, b"{")]) == b"{{: [1, 2.5, -3e2]}"
    assert mutate(data, [("byte", 0, 91)]) == b'["a": [1, 2.5, -3e2]}'
    assert mutate(data, [("flip", 0, 0)]) == b'z"a": [1, 2.5, -3e2]}'
    assert mutate(data, [("delete", 1, 4)]) == b"{ [1, 2.5, -3e2]}"
    assert mutate(data, [("duplicate", 0, 2, 2)]) == b'{"{"a": [1, 2.5, -3e2]}'
    assert mutate(data, [("truncate", 3)]) == b'{"a'
    assert mutate(b"", [("byte", 7, 1), ("flip", 3, 1), ("number", 2, b"1")]) == b""
    glb = glb_pack([(0x4E4F534A, b'{"asset":{}}'), (0x004E4942, b"\1\2")])
    assert glb_chunks(glb) == [(0x4E4F534A, b'{"asset":{}}'), (0x004E4942, b"\1\2\0\0")]
    seed_file = Seed("x", ".glb", glb)
    repacked = case_bytes(seed_file, True, [("insert", 1, b" ")])
    assert glb_chunks(repacked)[0] == (0x4E4F534A, b'{ "asset":{}}   ')
    assert struct.unpack_from("<I", repacked, 8)[0] == len(repacked)


def test_crash_sites_name_the_raising_frame_and_ours():
    from sketchanim.formats.registry import read_sketch

    def fail():
        return {}["missing"]

    try:
        fail()
    except KeyError as err:
        kind, site = crash_site(err)
    assert kind == "KeyError" and site.startswith("tests/test_fuzz.py:")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            read_sketch(None)  # type: ignore[arg-type]
    except TypeError as err:
        kind, site = crash_site(err)
    assert kind == "TypeError"
    assert re.fullmatch(r"formats/registry\.py:\d+ -> .*pathlib.*\.py:\d+", site), site
    finding = Finding("a .usda output does not read back", "x")
    finding.__cause__ = ValueError("y")
    assert crash_site(finding)[0] == "a .usda output does not read back (ValueError)"


def test_a_crash_in_c_code_is_placed_at_our_innermost_frame():
    dump = (
        "Fatal Python error: Segmentation fault\n\n"
        "Current thread 0x00007fc76d63bb80 (most recent call first):\n"
        f'  File "{ROOT}/.venv/lib/python3.11/site-packages/pxr/Usd/__init__.py", line 9 in f\n'
        f'  File "{ROOT}/formats/usd_mesh.py", line 525 in _flattened\n'
        f'  File "{ROOT}/formats/usd.py", line 224 in load_meshes\n'
        f'  File "{ROOT}/tests/test_fuzz.py", line 579 in run_case\n'
    )
    assert death_site(dump) == "formats/usd_mesh.py:525 -> pxr/Usd/__init__.py:9"
    assert death_site(dump.replace("pxr/Usd/__init__", "x").split("  File", 1)[0]) == "?"


def test_minimise_keeps_what_still_fails():
    data = b"a\nb\nBAD\nc\n" * 3
    assert minimise(data, lambda d: b"BAD" in d, 5.0) == b"BAD"
    assert minimise(b"keep", lambda d: d == b"keep", 5.0) == b"keep"


def test_the_finiteness_check_finds_nan_in_outputs(tmp_path):
    usda = tmp_path / "a.usda"
    usda.write_text('def Xform "nan" {\n  float3 xformOp:scale = (1, nan, 2)\n}\n')
    assert "(1, nan" in nonfinite_in(usda)
    usda.write_text('def Xform "nan" {\n  float3[] v = [(1, 2, 3), (4, 5, -inf)]\n}\n')
    assert "-inf)" in nonfinite_in(usda)
    usda.write_text('def Xform "inf" {\n  token name = "nan"\n}\n</Root/nan>\n')
    assert nonfinite_in(usda) == ""
    bvh = tmp_path / "a.bvh"
    bvh.write_text("HIERARCHY\nROOT nan\n{\n OFFSET 0 0 0\n}\nMOTION\nFrames: 1\n0 NaN 1\n")
    assert "NaN" in nonfinite_in(bvh)
    import numpy as np

    floats = np.array([0.0, 1.0, np.inf], dtype="<f4").tobytes()
    document = {
        "buffers": [
            {"uri": "data:application/octet-stream;base64," + base64.b64encode(floats).decode()}
        ],
        "bufferViews": [{"buffer": 0, "byteLength": 12}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "SCALAR"}],
    }
    gltf = tmp_path / "a.gltf"
    gltf.write_text(json.dumps(document))
    assert nonfinite_in(gltf) == "accessor 0 ()"
    document["accessors"][0]["count"] = 2
    gltf.write_text(json.dumps(document))
    assert nonfinite_in(gltf) == ""


# The long run ------------------------------------------------------------------------------
#
# The long run explores in a worker process (this file run as a script), so that a reader
# that kills the process — a segmentation fault in usd-core, a hang the alarm cannot reach
# in C code — is a found crash like any other: the worker writes each example's input to
# ``current.*`` before running it, and the test restarts it for the time left.


def attempt(
    reader: Target, seed_file: Seed, data: bytes, out_suffix: str, folder: Path
) -> tuple[str, tuple[str, str] | None, str]:
    """One example of the long run: (outcome, crash site or None, what the crash said)."""
    work = Path(tempfile.mkdtemp(dir=folder))
    try:
        with alarm(HANG_SECONDS):
            return run_case(reader, seed_file, data, out_suffix, work), None, ""
    except (KeyboardInterrupt, SystemExit):
        raise
    except Hang as err:
        return "hang", ("hang", str(err)), ""
    except BaseException as err:
        return "crash", crash_site(err), f"{type(err).__name__}: {err}"[:300]
    finally:
        shutil.rmtree(work, ignore_errors=True)


def saved_name(target: str, kind: str, site: str, suffix: str, taken: set[str]) -> str:
    """A short file name for a crash: ``fuzz_<reader>_<type>_<module>_<line><suffix>``."""
    ours = re.match(r"(?:formats|engine|cli)/(\w+)\.py:(\d+)", site)
    where = f"{ours.group(1)}_{ours.group(2)}" if ours else ""
    stem = re.sub(r"[^A-Za-z0-9]+", "_", f"fuzz_{target}_{kind}_{where}").strip("_")[:70]
    name, n = stem + suffix, 2
    while name in taken:
        name, n = f"{stem}_{n}{suffix}", n + 1
    taken.add(name)
    return name


def minimise(data: bytes, still_fails: Callable[[bytes], bool], seconds: float) -> bytes:
    """A smaller input that still fails the same way: delta debugging over lines, then
    bytes, for at most ``seconds``."""
    deadline = time.monotonic() + seconds
    for split in (lambda d: d.splitlines(keepends=True), lambda d: [bytes([b]) for b in d]):
        parts = split(data)
        chunks = 2
        while len(parts) >= 2 and time.monotonic() < deadline:
            size = math.ceil(len(parts) / chunks)
            for start in range(0, len(parts), size):
                if time.monotonic() >= deadline:
                    break
                candidate = parts[:start] + parts[start + size :]
                if candidate and still_fails(b"".join(candidate)):
                    parts = candidate
                    chunks = max(chunks - 1, 2)
                    break
            else:
                if size == 1:
                    break
                chunks = min(chunks * 2, len(parts))
        data = b"".join(parts)
        if len(data) > 20_000:  # byte-level delta debugging of a large file takes too long
            break
    return data


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def record_crash(folder: Path, entry: dict, data: bytes) -> None:
    """Keep a new crash: its input as ``found/N.suffix``, its entry in ``found.jsonl``."""
    found = folder / "found"
    found.mkdir(exist_ok=True)
    number = len(read_jsonl(folder / "found.jsonl"))
    path = found / f"{number}{entry['suffix']}"
    path.write_bytes(data)
    with (folder / "found.jsonl").open("a") as log:
        log.write(json.dumps({**entry, "input": str(path)}) + "\n")


def worker_seeds(target: str, source: str, folder: Path) -> list[Seed]:
    """The seeds, the written ones made once per run (a restarted worker reuses them)."""
    if source == "shared":
        return shared_seeds(target, SHARED)
    made = folder / "seeds"
    if not made.is_dir():
        scratch = Path(tempfile.mkdtemp(dir=folder))
        written_files(scratch)
        scratch.rename(made)
    return fixture_seeds(target, {p.name: p for p in made.iterdir()})


def explore_worker(target: str, source: str, seconds: float, folder: Path) -> None:
    """Explore for ``seconds``: random examples; a new crash site recorded as it is found
    (:func:`record_crash`), repeats and outcomes counted in ``counts-PID.json``."""
    reader = TARGETS[target]
    files = worker_seeds(target, source, folder)
    known = {(c["kind"], c["site"]) for c in read_jsonl(folder / "found.jsonl")}
    counts: Counter[str] = Counter()
    repeats: Counter[tuple[str, str]] = Counter()
    slowest = [0.0, ""]
    peak_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    tally = folder / f"counts-{os.getpid()}.json"
    written_at = [0.0]

    def write_tally(force: bool = False) -> None:
        if force or time.monotonic() - written_at[0] > 2.0:
            rows = [[*k, n] for k, n in repeats.items()]
            tally.write_text(json.dumps({"counts": counts, "repeats": rows, "slowest": slowest}))
            written_at[0] = time.monotonic()

    @settings(settings.get_profile("sketchanim-fuzz-long"))
    @given(case=CASE)
    def explore(case):
        nonlocal peak_start
        if time.monotonic() > stop:
            return
        index, repack, operations, out_suffix = case
        seed_file = files[index % len(files)]
        data = case_bytes(seed_file, repack, operations)
        about = {
            "seed": seed_file.name,
            "operations": repr(operations),
            "out_suffix": out_suffix,
            "suffix": seed_file.suffix,
        }
        (folder / f"current{seed_file.suffix}").write_bytes(data)
        (folder / "current.json").write_text(json.dumps(about))
        began = time.monotonic()
        outcome, found, detail = attempt(reader, seed_file, data, out_suffix, folder)
        took = time.monotonic() - began
        if took > slowest[0]:
            slowest[:] = [took, f"{seed_file.name} {operations} {out_suffix}: {outcome}"]
        counts[outcome] += 1
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        if found is None and peak - peak_start > RUNAWAY_BYTES:
            found = ("memory runaway", f"peak resident memory over {RUNAWAY_BYTES >> 20} MiB")
            detail = f"peak resident memory rose {(peak - peak_start) >> 20} MiB"
            peak_start = peak
        if found is not None:
            if found in known:
                repeats[found] += 1
            else:
                known.add(found)
                record_crash(
                    folder, {"kind": found[0], "site": found[1], "detail": detail, **about}, data
                )
        write_tally()

    stop = time.monotonic() + seconds
    while time.monotonic() < stop:
        explore()
    write_tally(force=True)


def minimise_worker(target: str, source: str, folder: Path, number: int) -> None:
    """Minimise crash ``number`` of ``found.jsonl`` into ``found/N.min.suffix``, written at
    each step so a worker killed on the way leaves the smallest input it had."""
    entry = read_jsonl(folder / "found.jsonl")[number]
    reader = TARGETS[target]
    seed_file = next(s for s in worker_seeds(target, source, folder) if s.name == entry["seed"])
    key = (entry["kind"], entry["site"])
    best = folder / "found" / f"{number}.min{entry['suffix']}"
    scratch = Path(tempfile.mkdtemp(dir=folder))

    def still_fails(data: bytes) -> bool:
        if attempt(reader, seed_file, data, entry["out_suffix"], scratch)[1] != key:
            return False
        best.write_bytes(data)
        return True

    data = Path(entry["input"]).read_bytes()
    best.write_bytes(data)
    minimise(data, still_fails, MINIMISE_SECONDS)


def worker_main(argv: list[str]) -> int:
    """``explore TARGET SOURCE SECONDS FOLDER`` or ``minimise TARGET SOURCE FOLDER N``."""
    import faulthandler

    faulthandler.enable()  # a crash in C code names the Python frames on stderr
    if argv[0] == "explore":
        target, source, seconds, folder = argv[1:]
        with memory_cap():
            explore_worker(target, source, float(seconds), Path(folder))
    else:
        target, source, folder, number = argv[1:]
        with memory_cap():
            minimise_worker(target, source, Path(folder), int(number))
    return 0


#: A frame of faulthandler's dump: ``File "/…/formats/usd_mesh.py", line 525 in _flattened``.
DUMPED_FRAME = re.compile(r'File "([^"]+)", line (\d+) in ')


def death_site(stderr: str) -> str:
    """The innermost sketchanim frame (and the innermost frame) of a faulthandler dump."""
    frames = [(f, int(n)) for f, n in DUMPED_FRAME.findall(stderr)]  # innermost first
    if not frames:
        return "?"
    ours = next((f for f in frames if f[0].startswith(PACKAGE_DIRS)), None)
    site = frame_name(*frames[0])
    return site if ours in (None, frames[0]) else f"{frame_name(*ours)} -> {site}"


def run_worker(args: list[str], folder: Path, timeout: float, log: Path) -> int | str:
    """Run this file as a worker; its exit status, or ``timeout`` when it was killed."""
    command = [sys.executable, str(Path(__file__).resolve()), *args]
    with log.open("w") as stderr:
        try:
            done = subprocess.run(
                command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=stderr, timeout=timeout
            )
        except subprocess.TimeoutExpired:
            return "timeout"
    return done.returncode


@pytest.mark.parametrize(("target", "source"), [pytest.param(*i, id=item_id(i)) for i in ITEMS])
def test_long_fuzz(target, source, tmp_path):
    """The opt-in long run (``SKETCHANIM_FUZZ_SECONDS``): random examples for this reader's
    share of the seconds in a worker process, every distinct crash site collected (a worker
    killed by a signal or a hang included), minimised and saved under ``tmp_path/crashes``;
    a record of the run in ``tmp_path/fuzz_record.json``."""
    total = fuzz_seconds()
    if not total:
        pytest.skip(f"the long fuzz runs with {FUZZ_SECONDS_ENV}=SECONDS set")
    if source == "shared":
        shared_or_skip()
    budget = total / len(ITEMS)
    stop = time.monotonic() + budget
    deaths: Counter[tuple[str, str]] = Counter()
    runs = 0
    while (left := stop - time.monotonic()) > 1.0:
        log = tmp_path / f"worker{runs}.log"
        args = ["explore", target, source, f"{left:.1f}", str(tmp_path)]
        status = run_worker(args, tmp_path, left + HANG_SECONDS + 60.0, log)
        runs += 1
        if status == 0:
            continue
        if isinstance(status, int) and status > 0:
            pytest.fail(f"the fuzz worker failed (exit {status}):\n{log.read_text()[-3000:]}")
        about = json.loads((tmp_path / "current.json").read_text())
        if status == "timeout":
            key = ("hang (the alarm did not stop it)", death_site(log.read_text()))
        else:
            key = (f"killed by {signal.Signals(-status).name}", death_site(log.read_text()))
        known = {(c["kind"], c["site"]) for c in read_jsonl(tmp_path / "found.jsonl")}
        if key in known:
            deaths[key] += 1
        else:
            data = (tmp_path / f"current{about['suffix']}").read_bytes()
            record_crash(tmp_path, {"kind": key[0], "site": key[1], "detail": "", **about}, data)

    counts: Counter[str] = Counter()
    repeats: Counter[tuple[str, str]] = Counter(deaths)
    slowest = [0.0, ""]
    for tally in tmp_path.glob("counts-*.json"):
        record = json.loads(tally.read_text())
        counts.update(record["counts"])
        repeats.update({(k, s): n for k, s, n in record["repeats"]})
        slowest = max(slowest, record["slowest"])
    crashes = read_jsonl(tmp_path / "found.jsonl")
    (tmp_path / "crashes").mkdir()
    taken: set[str] = set()
    for number, crash in enumerate(crashes):
        crash["count"] = 1 + repeats[(crash["kind"], crash["site"])]
        counts["crash"] += crash["kind"].startswith(("killed by", "hang (the alarm"))
        smallest = Path(crash["input"])
        if not crash["kind"].startswith(("killed by", "hang", "memory runaway")):
            args = ["minimise", target, source, str(tmp_path), str(number)]
            run_worker(args, tmp_path, MINIMISE_SECONDS + 60.0, tmp_path / f"min{number}.log")
            minimised = smallest.with_name(f"{number}.min{crash['suffix']}")
            smallest = minimised if minimised.exists() else smallest
        name = saved_name(target, crash["kind"], crash["site"], crash["suffix"], taken)
        crash["saved"] = str(tmp_path / "crashes" / name)
        shutil.copyfile(smallest, crash["saved"])

    summary = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    print(
        f"\nfuzz {target}/{source}: {sum(counts.values())} examples in {budget:.0f} s, "
        f"{runs} worker run(s) ({summary}); slowest {slowest[0]:.2f} s ({slowest[1]})"
    )
    lines = [
        f"{c['kind']} at {c['site']} ({c['count']}x; first from {c['seed']}, "
        f"{c['operations']}, output {c['out_suffix']}; {c['detail']}) -> {c['saved']}"
        for c in crashes
    ]
    for line in lines:
        print("  " + line)
    record = {"target": target, "source": source, "seconds": budget, "runs": runs}
    record.update(counts=counts, slowest=slowest, crashes=crashes)
    (tmp_path / "fuzz_record.json").write_text(json.dumps(record, indent=1))
    assert not crashes, f"{len(crashes)} distinct crash sites:\n" + "\n".join(lines)


if __name__ == "__main__":
    sys.exit(worker_main(sys.argv[1:]))
