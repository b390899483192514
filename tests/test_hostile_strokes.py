"""Hostile stroke files through the real command line: every one a clear answer.

Each file here is malformed, extreme or made to break a reader (issue 10, items 2 and 4):
JSON nested far too deep or holding numbers no float holds, SVG paths with degenerate arcs
or numbers that do not parse, ``<use>`` elements that fan out or go round in a circle,
XML that declares entities or names DTDs, InkML whose points do not match their channels,
and devices that never end. Each run must exit 3 with exactly one line naming the file and
the element, print no traceback and write no output. The small files live in
``tests/data/bad/`` (``strokes_*``); the large ones are made here, under ``tmp_path``.
"""

from __future__ import annotations

import http.server
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import jsonschema
import pytest
from click.testing import CliRunner
from conftest import FIXTURES, ROOT
from test_cli import key_doc

from sketchanim.cli.main import cli
from sketchanim.engine.errors import InputError
from sketchanim.formats.strokes_json import decode_sketch_json, stroke_schema

BAD = ROOT / "tests" / "data" / "bad"
HUMANOID = FIXTURES / "characters" / "humanoid.glb"
SVG_HEAD = (
    '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" '
    'viewBox="0 0 1000 1000">'
)
INKML_HEAD = (
    '<ink xmlns="http://www.w3.org/2003/InkML"><traceFormat><channel name="X"/>'
    '<channel name="Y"/><channel name="T"/></traceFormat>'
)


def write(folder: Path, name: str, content: str | bytes | dict) -> Path:
    path = folder / name
    if isinstance(content, dict):
        content = json.dumps(content)
    if isinstance(content, str):
        content = content.encode("utf-8")
    path.write_bytes(content)
    return path


def convert(strokes: Path, out_folder: Path, *extra: str):
    """``sketchanim convert`` in this process, its output in ``out_folder``."""
    args = ["convert", str(strokes), "-c", str(HUMANOID), "-o", str(out_folder / "out.glb")]
    return CliRunner().invoke(cli, [*args, *extra])


def assert_refused(result, path: Path, located: str, out_folder: Path) -> None:
    """Exit status 3, exactly the one line ``sketchanim: error: <file>: <located>``, no
    traceback, nothing on standard output and no output file (nor a temporary one)."""
    assert result.exit_code == 3, result.output
    assert result.stderr == f"sketchanim: error: {path}: {located}\n"
    assert result.stdout == ""
    assert "Traceback" not in result.output
    assert not [p for p in out_folder.iterdir() if p.name.startswith(("out", ".out"))]


# The files kept in tests/data/bad/, each with the one line it must give.
KEPT = [
    ("strokes_canvas_1e309.json", "canvas.width: must be a finite number"),
    (
        "strokes_coordinate_1e308.json",
        "stroke 'k1' (strokes[0].points[0]): a coordinate is 1e+308 px; sketchanim reads at "
        "most 1e+09 px either way from 0",
    ),
    (
        "strokes_smooth_million.json",
        "stroke 'k1' (strokes[0].smooth): smooth asks for 1000000 Hermite segments; a "
        "smoothed stroke takes at most 64 (the fit is made against 256 points along the "
        "stroke, at least four a segment)",
    ),
    (
        "strokes_key_time_1e9.json",
        "stroke 'k1' (strokes[0]): the clip, 1e+09 s at 30 fps, asks for 30000000001 "
        "frames; the limit is 1000000, set by --max-frames",
    ),
    ("strokes_bad_number.svg", "<path id='p'>: 'd' is not valid path data"),
    ("strokes_unknown_encoding.svg", "is not valid XML: unknown encoding: x-no-such-encoding"),
    (
        "strokes_odd_points.svg",
        "<polyline id='p'>: 'points' holds 5 numbers; each point is two, x and y",
    ),
    (
        "strokes_use_fanout.svg",
        "<path id='p0'>: <use> elements draw it 1000000 times and make 2222221 copies of "
        "elements in all; the limit is 100000, set by --max-strokes",
    ),
    (
        "strokes_use_circle.svg",
        "<use id='again'>: the <use> refers to an element that holds it: its copies would "
        "never end",
    ),
    (
        "strokes_billion_laughs.svg",
        "declares the XML entity 'lol' (line 3); sketchanim reads XML without entity declarations",
    ),
    (
        "strokes_billion_laughs.inkml",
        "declares the XML entity 'lol' (line 3); sketchanim reads XML without entity declarations",
    ),
    (
        "strokes_channels_mismatch.inkml",
        "stroke 't' (<trace> 0, point 2): a point has 2 values but the traceFormat has 3 "
        "channels (X Y T)",
    ),
    (
        "strokes_time_1e20.inkml",
        "stroke 't' (<trace> 0, point 1): the time is 1e+20 s; sketchanim reads at most "
        "1e+12 s either way from 0",
    ),
    (
        "strokes_quickdraw_1e400.ndjson",
        "stroke 'd0.s0' (drawing 0, stroke 0): x[2] is not a finite number (got inf)",
    ),
    # Found by the fuzz loop: a viewport transform too small to undo (ZeroDivisionError in
    # svgelements), device units too large for pixels (a numpy overflow warning).
    (
        "strokes_fuzz_viewbox_1e219.svg",
        "<svg>: the viewBox must be within ±1e+09 (got '-40 -20 840 1111111111111111111111111...')",
    ),
    (
        "strokes_fuzz_inches_1e308.inkml",
        "stroke 't' (<trace> 0, point 1): not a finite number (NaN or infinity)",
    ),
]


@pytest.mark.parametrize("name, located", KEPT, ids=[name for name, _ in KEPT])
def test_each_kept_bad_file_is_refused_with_its_one_line(name, located, tmp_path):
    path = BAD / name
    assert_refused(convert(path, tmp_path), path, located, tmp_path)


def test_every_kept_strokes_file_is_tested():
    kept = sorted(p.name for p in BAD.glob("strokes_*"))
    assert kept == sorted(name for name, _ in [*KEPT, *READABLE, *ENGINE_CRASHES])


# Found by the byte-mutation fuzz loop: valid stroke files whose conversion crashed in the
# engine (a roll's time warp handed PCHIP times that did not increase when two samples of
# a roll spike to the canvas edge: ValueError, exit 1).
ENGINE_CRASHES = [("strokes_fuzz_spike_roll.json", "worm.glb")]


@pytest.mark.parametrize("name, character", ENGINE_CRASHES, ids=[n for n, _ in ENGINE_CRASHES])
def test_fuzzed_strokes_convert_or_are_refused(name, character, tmp_path):
    args = [str(BAD / name), "-c", str(FIXTURES / "characters" / character)]
    result = CliRunner().invoke(cli, ["convert", *args, "-o", str(tmp_path / "out.glb")])
    assert result.exit_code in (0, 3), result.output
    assert "internal error" not in result.output


# Files that are odd but readable: they convert.
READABLE = [("strokes_degenerate_arcs.svg", 200.0)]


@pytest.mark.parametrize("name, length_px", READABLE, ids=[name for name, _ in READABLE])
def test_degenerate_arcs_are_straight_lines(name, length_px):
    # A zero radius is a line (SVG F.6.2), coincident ends add nothing, radii of 1e-300
    # are a line too: 100 + 0 + 100 px, no ZeroDivisionError.
    result = CliRunner().invoke(cli, ["classify", str(BAD / name), "--json"])
    assert result.exit_code == 0, result.output
    (stroke,) = json.loads(result.stdout)["strokes"]
    assert stroke["length_px"] == length_px


def test_json_nested_a_hundred_thousand_deep_is_located(tmp_path):
    text = '{"format": "sketchanim.strokes", "version": 1, "extras": ' + "[" * 100_000
    path = write(tmp_path, "deep.json", text + "]" * 100_000 + "}")
    assert_refused(
        convert(path, tmp_path),
        path,
        "is not valid JSON: arrays and objects nest more than 500 deep (at line 1 column "
        "557), deeper than the JSON reader follows",
        tmp_path,
    )


def test_quickdraw_nested_deep_names_its_line(tmp_path):
    path = write(tmp_path, "deep.ndjson", '{"word": "x"}\n{"drawing": ' + "[" * 100_000)
    result = CliRunner().invoke(cli, ["classify", str(path), "--drawing", "1"])
    assert_refused(
        result,
        path,
        "line 2 is not valid JSON: arrays and objects nest more than 500 deep (at line 1 "
        "column 512), deeper than the JSON reader follows",
        tmp_path,
    )


@pytest.mark.parametrize(
    "stroke, located",
    [
        (
            {"points": [[10**400, 236, 0.0], [530, 500, 0.1]]},
            "stroke 'k1' (strokes[0].points[0]): not a finite number (NaN or infinity)",
        ),
        (
            {"points": [[500, 236, 0.0], [530, 500, 1e20]]},
            "stroke 'k1' (strokes[0].points[1]): the time is 1e+20 s; sketchanim reads at "
            "most 1e+12 s either way from 0",
        ),
        ({"key_time": 10**500}, "stroke 'k1' (strokes[0].key_time): must be a finite number"),
        (
            {"start": 1e15, "kind": "space-time"},
            "stroke 'k1' (strokes[0].start): start must be at most 1e+12 s (got 1e+15)",
        ),
        (
            {"time_scale": 1e300},
            "stroke 'k1' (strokes[0].time_scale): must be at most 1e+12 (got 1e+300)",
        ),
        (
            {"smooth": "SMOOTH"},
            "stroke 'k1' (strokes[0].smooth): smooth asks for an unbounded number of Hermite "
            "segments; a smoothed stroke takes at most 64 (the fit is made against 256 points "
            "along the stroke, at least four a segment)",
        ),
    ],
    ids=["integer 1e400", "time 1e20", "key_time 1e500", "start 1e15", "time_scale", "smooth"],
)
def test_json_numbers_beyond_floats_are_refused_where_they_are(stroke, located, tmp_path):
    # An integer of 5000 digits (json.dumps itself refuses to write one).
    text = json.dumps(key_doc(**stroke)).replace('"SMOOTH"', "1" + "0" * 5000)
    path = write(tmp_path, "s.json", text)
    assert_refused(convert(path, tmp_path), path, located, tmp_path)


@pytest.mark.parametrize(
    "top, located",
    [
        ({"fps": 1e9}, "fps: must be at most 10000 (got 1e+09)"),
        (
            {"canvas": {"width": 1e12, "height": 10}},
            "canvas.width: must be at most 1e+09 (got 1e+12)",
        ),
        (
            {"canvas": {"width": 1e-320, "height": 6}},
            "canvas: the canvas is 9.99989e-321 by 6 px; each side must be at least 1e-06 px",
        ),
        (
            {"canvas": {"width": 1e-3, "height": 1e4}},
            "canvas: the canvas is 0.001 by 10000 px; neither side may be more than 1e+06 "
            "times the other",
        ),
        (
            {"views": {"far": {"eye": [0, 1e300, 5], "target": [0, 1, 0], "ortho_height": 2}}},
            "views.far.eye: must be within 1e+09 m of the origin (got [0, 1e+300, 5])",
        ),
    ],
    ids=["fps", "canvas", "subnormal canvas", "canvas aspect", "eye"],
)
def test_json_document_fields_beyond_reason_are_refused(top, located, tmp_path):
    path = write(tmp_path, "s.json", {**key_doc(), **top})
    assert_refused(convert(path, tmp_path), path, located, tmp_path)


@pytest.mark.parametrize(
    "body, located",
    [
        ('<path id="q" d="M 0 0 L 10 x"/>', "<path id='q'>: 'd' is not valid path data"),
        (
            '<path id="q" d="M 0 0 L 10 1e999"/>',
            "<path id='q'>: 'd' reaches the coordinate inf, beyond the ±1e+09 sketchanim reads",
        ),
        (
            '<path id="q" d="M 0 0 l 9e8 0 9e8 0"/>',
            "<path id='q'>: 'd' reaches the coordinate 1.8e+09, beyond the ±1e+09 sketchanim reads",
        ),
        (
            '<g transform="scale(1e300)"><path id="q" d="M 0 0 L 10 10"/></g>',
            "<path id='q'>: its transform takes it beyond ±1e+09 px",
        ),
        (
            '<polyline id="q" points="0,0 10,x"/>',
            "<polyline id='q'>: 'points' is not a list of numbers",
        ),
        (
            '<path id="q" d=""/>',
            "has no <path>, <polyline>, <polygon> or <line> to read as a stroke",
        ),
        (
            "<g>" * 101 + '<path d="M 0 0 L 1 1"/>' + "</g>" * 101,
            "elements nest more than 100 deep (<g> at line 1); sketchanim reads at most 100 levels",
        ),
    ],
    ids=["number", "infinite", "relative beyond", "transform", "points", "empty", "nesting"],
)
def test_svg_geometry_that_cannot_be_read_names_the_element(body, located, tmp_path):
    path = write(tmp_path, "s.svg", SVG_HEAD + body + "</svg>")
    assert_refused(convert(path, tmp_path), path, located, tmp_path)


def test_svg_in_a_foreign_namespace_is_not_svg(tmp_path):
    path = write(tmp_path, "s.svg", '<svg xmlns="urn:not-svg"><path d="M0 0 L1 1"/></svg>')
    assert_refused(
        convert(path, tmp_path),
        path,
        "is not an SVG document (the root element is <svg> in the namespace 'urn:not-svg')",
        tmp_path,
    )


def test_svg_nested_a_hundred_thousand_deep(tmp_path):
    body = "<g>" * 100_000 + '<path d="M 0 0 L 1 1"/>' + "</g>" * 100_000
    path = write(tmp_path, "s.svg", SVG_HEAD + body + "</svg>")
    assert_refused(
        convert(path, tmp_path),
        path,
        "elements nest more than 100 deep (<g> at line 1); sketchanim reads at most 100 levels",
        tmp_path,
    )


@pytest.mark.parametrize(
    "body, located",
    [
        (
            '<trace xml:id="t">0 0 0, 1e999 0 1</trace>',
            "stroke 't' (<trace> 0, point 1): not a finite number (NaN or infinity)",
        ),
        (
            '<trace xml:id="t">0 0 0, \'1e300 0 1</trace>',
            "stroke 't' (<trace> 0, point 1): a coordinate is 1e+300 px; sketchanim reads at "
            "most 1e+09 px either way from 0",
        ),
        (
            '<trace xml:id="t">0 0 0, 1 1 1 1</trace>',
            "stroke 't' (<trace> 0, point 1): a point has 4 values but the traceFormat has 3 "
            "channels (X Y T)",
        ),
        (
            "<traceGroup>" * 101 + "<trace>0 0 0, 1 1 1</trace>" + "</traceGroup>" * 101,
            "elements nest more than 100 deep (<traceGroup> at line 1); sketchanim reads at "
            "most 100 levels",
        ),
    ],
    ids=["infinite", "difference beyond", "values", "nesting"],
)
def test_inkml_points_that_cannot_be_read_name_the_trace(body, located, tmp_path):
    path = write(tmp_path, "s.inkml", INKML_HEAD + body + "</ink>")
    assert_refused(convert(path, tmp_path), path, located, tmp_path)


def test_inkml_contexts_in_a_circle_of_ten_thousand(tmp_path):
    contexts = "".join(
        f'<context xml:id="c{i}" contextRef="#c{(i + 1) % 10_000}"/>' for i in range(10_000)
    )
    body = f'<definitions>{contexts}</definitions><trace contextRef="#c0">0 0, 1 1</trace>'
    path = write(tmp_path, "s.inkml", f'<ink xmlns="http://www.w3.org/2003/InkML">{body}</ink>')
    assert_refused(
        convert(path, tmp_path),
        path,
        "<context xml:id='c0'>: contexts refer to each other in a circle",
        tmp_path,
    )


# XML safety (item 4): no entity is expanded, no DTD or entity fetched, for SVG and InkML.


def xml_documents(kind: str, doctype: str, use: str) -> str:
    """An SVG or InkML document with ``doctype`` and ``use`` (an entity reference) in the
    text of an element."""
    if kind == "svg":
        stroke = '<path data-kind="key" d="M0 0 L9 9"/>'
        return f'<?xml version="1.0"?>\n{doctype}\n{SVG_HEAD}<title>{use}</title>{stroke}</svg>'
    return (
        f'<?xml version="1.0"?>\n{doctype}\n<ink xmlns="http://www.w3.org/2003/InkML">'
        f"<trace>0 0, 9 9 {use}</trace></ink>"
    )


@pytest.fixture
def dtd_server(tmp_path):
    """A local HTTP server that serves a DTD and counts the requests it gets."""
    (tmp_path / "served").mkdir()
    (tmp_path / "served" / "x.dtd").write_text('<!ENTITY e "FETCHED">')
    requests = []

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, directory=str(tmp_path / "served"), **kwargs)

        def do_GET(self):
            requests.append(self.path)
            super().do_GET()

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/x.dtd", requests
    server.shutdown()
    server.server_close()


# Each attack: the DOCTYPE (given the local secret file and the DTD server's URL), the
# entity reference the document makes, and the one line that refuses it.
XML_ATTACKS = [
    (
        lambda secret, url: f'<!DOCTYPE x [<!ENTITY leak SYSTEM "file://{secret}">]>',
        "&leak;",
        "declares the XML entity 'leak' (line 2); sketchanim reads XML without entity declarations",
    ),
    (
        lambda secret, url: f'<!DOCTYPE x SYSTEM "{url}">',
        "&e;",
        "refers to the entity 'e' (line 3), which only a DTD could declare; sketchanim does "
        "not read DTDs",
    ),
    (
        lambda secret, url: f'<!DOCTYPE x [<!ENTITY % remote SYSTEM "{url}"> %remote;]>',
        "&e;",
        "declares the XML parameter entity 'remote' (line 2); sketchanim reads XML without "
        "entity declarations",
    ),
]


@pytest.mark.parametrize("kind", ["svg", "inkml"])
@pytest.mark.parametrize(
    "doctype, use, located",
    XML_ATTACKS,
    ids=["XXE on a local file", "external DTD", "external parameter entity"],
)
def test_xml_never_expands_nor_fetches_an_entity(kind, doctype, use, located, tmp_path, dtd_server):
    url, requests = dtd_server
    secret = write(tmp_path, "secret.txt", "TOP-SECRET")
    path = write(tmp_path, f"s.{kind}", xml_documents(kind, doctype(secret, url), use))
    result = convert(path, tmp_path)
    assert_refused(result, path, located, tmp_path)
    assert requests == []
    assert "TOP-SECRET" not in result.output and "FETCHED" not in result.output


def test_a_doctype_naming_the_svg_dtd_reads_without_fetching_it(tmp_path, dtd_server):
    url, requests = dtd_server
    doctype = f'<!DOCTYPE svg PUBLIC "-//W3C//DTD SVG 1.1//EN" "{url}">'
    path = write(
        tmp_path,
        "s.svg",
        xml_documents("svg", doctype, "key").replace(
            'data-kind="key"', 'data-kind="key" data-key-time="0" data-body-line="Hips:Head"'
        ),
    )
    result = convert(path, tmp_path)
    assert result.exit_code == 0, result.output
    assert requests == []


# A device is refused before it is read (/dev/zero was read until memory ran out); a pipe
# that never ends is read until it passes --max-file-size.


@pytest.mark.parametrize("suffix", [".json", ".svg", ".inkml", ".ndjson"])
def test_dev_zero_as_a_stroke_file_is_refused_before_it_is_read(suffix, tmp_path):
    path = tmp_path / f"zero{suffix}"
    os.symlink("/dev/zero", path)
    result = convert(path, tmp_path, "--max-file-size", "1M")
    assert_refused(result, path, "is a device, not a file", tmp_path)


def test_dev_urandom_through_the_console_script_gives_one_line(tmp_path):
    path = tmp_path / "noise.svg"
    os.symlink("/dev/urandom", path)
    proc = subprocess.run(
        [sys.executable, "-m", "sketchanim.cli.main", "classify", str(path)]
        + ["--max-file-size", "64K"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 3
    assert proc.stderr == f"sketchanim: error: {path}: is a device, not a file\n"
    assert proc.stdout == ""


BOUNDED = [
    ({"fps": 10_000}, {"fps": 10_001}),
    ({"canvas": {"width": 1e9, "height": 1}}, {"canvas": {"width": 1.1e9, "height": 1}}),
    (
        {"views": {"v": {"eye": [0, 0, 1e9], "target": [0, 0, 0], "ortho_height": 1e9}}},
        {"views": {"v": {"eye": [0, 0, 2e9], "target": [0, 0, 0], "ortho_height": 1}}},
    ),
    (key_doc(smooth=64)["strokes"][0], key_doc(smooth=65)["strokes"][0]),
    (key_doc(key_time=1e12)["strokes"][0], key_doc(key_time=2e12)["strokes"][0]),
    (
        key_doc(points=[[-1e9, 0, -1e12], [1e9, 0, 1e12]])["strokes"][0],
        key_doc(points=[[-1e9, 0, 0], [1e10, 0, 1]])["strokes"][0],
    ),
]


@pytest.mark.parametrize(
    "inside, beyond", BOUNDED, ids=["fps", "canvas", "view", "smooth", "key_time", "points"]
)
def test_the_schema_and_the_reader_draw_the_same_bounds(inside, beyond):
    validator = jsonschema.Draft202012Validator(stroke_schema())

    def document(part):
        return {**key_doc(), **part} if "points" not in part else key_doc(**part)

    decode_sketch_json(json.dumps(document(inside)))
    assert validator.is_valid(document(inside))
    with pytest.raises(InputError):
        decode_sketch_json(json.dumps(document(beyond)))
    assert not validator.is_valid(document(beyond))
