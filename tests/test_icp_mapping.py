"""ICP re-mapping of key lines (§3.5.1, eq 3.3): the joints where the rigid bones fit the
drawing, for lines drawn with another rhythm than the body."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES
from hypothesis import given, settings
from hypothesis import strategies as st
from support import joint_positions, key_stroke, rest_line_pixels, sketch_of

from sketchanim.engine.errors import InputError
from sketchanim.engine.icp_mapping import (
    DEFAULT_WEIGHTS,
    MIN_SPACING,
    MappingWeights,
    curvature_profile,
    icp_mappings,
    rigid_pose_projector,
    solve_mapping,
    strictly_increasing,
)
from sketchanim.engine.options import ConvertOptions
from sketchanim.engine.pipeline import convert_sketch
from sketchanim.engine.strokes import arc_length_parameter, sample_polyline
from sketchanim.engine.view import framing_view
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import read_sketch_json

WORM = FIXTURES / "characters" / "worm.glb"


@pytest.fixture(scope="module")
def worm():
    skeleton = read_character_gltf(WORM).skeleton
    view = framing_view("front", skeleton.rest_positions(), 1000, 1000)
    line, px = rest_line_pixels(skeleton, list(range(10)), view)
    return skeleton, view, line, px


def s_line(start: np.ndarray, first: float, second: float, n: int = 300) -> np.ndarray:
    """An S drawn upward from ``start``: a bowl ``first`` px long turning 2 rad one way,
    then one ``second`` px long turning back."""
    u = (np.arange(n) + 0.5) / n
    heading = -np.pi / 2 - 1.0 + 2.0 * u
    heading = np.concatenate([heading, heading[-1] - 2.0 * u])
    lengths = np.repeat([first / n, second / n], n)
    steps = lengths[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    return np.concatenate([[start], start + np.cumsum(steps, axis=0)])


def fit_errors(loa: np.ndarray, joints: np.ndarray) -> tuple[float, float]:
    """How well projected joints ``(G, 2)`` follow a drawn line: the mean distance (px) of
    each joint to the polyline, and the mean angle (degrees) between each bone and the
    polyline's direction at the point closest to the bone's middle."""

    def closest(points):
        a, d = loa[:-1], np.diff(loa, axis=0)
        rel = points[:, None] - a[None]
        t = np.clip(np.sum(rel * d, axis=-1) / np.sum(d * d, axis=-1), 0.0, 1.0)
        gap = np.linalg.norm(rel - t[..., None] * d, axis=-1)
        k = np.argmin(gap, axis=1)
        return gap[np.arange(len(points)), k], d[k]

    distance, _ = closest(joints)
    bones = np.diff(joints, axis=0)
    _, tangent = closest(0.5 * (joints[1:] + joints[:-1]))
    cross = bones[:, 0] * tangent[:, 1] - bones[:, 1] * tangent[:, 0]
    angle = np.degrees(np.abs(np.arctan2(cross, np.sum(bones * tangent, axis=1))))
    return float(distance.mean()), float(angle.mean())


def matched_joints(skeleton, view, loa, **options) -> np.ndarray:
    key = key_stroke("k", loa, 0.0, start="Worm0", end="Worm9")
    result = convert_sketch(sketch_of(key), skeleton, ConvertOptions(**options))
    return view.project(joint_positions(skeleton, result.clip)[0])


def test_joints_on_a_straight_line_map_to_where_they_lie():
    """The docstring's example: bones at the quarter points of a straight line."""
    loa = np.array([[0.0, 0.0], [100.0, 0.0]])
    bones = np.array([[0.0, 0.0], [25.0, 0.0], [50.0, 0.0], [75.0, 0.0], [100.0, 0.0]])
    for s0 in ([0.0, 0.2, 0.55, 0.7, 1.0], [0.05, 0.3, 0.45, 0.8, 0.95]):
        s = solve_mapping(loa, bones, np.array(s0))
        assert s == pytest.approx([0.0, 0.25, 0.5, 0.75, 1.0], abs=1e-6)


def test_icp_fits_an_s_with_a_large_upper_bowl_better(worm):
    """The worm drawn as an S whose lower bowl is the worm's lower half at its size and
    whose upper bowl is half as long again: the arc-length mapping spreads the joints evenly
    over the whole stroke, so the rigid bones (stretch off) fall away from it; ICP finds
    where they fit — the joints lie on the line and the bones follow its direction."""
    skeleton, view, line, px = worm
    loa = s_line(px[0], line.projected_length / 2, 0.75 * line.projected_length)
    arc = fit_errors(loa, matched_joints(skeleton, view, loa, stretch="off"))
    icp = fit_errors(loa, matched_joints(skeleton, view, loa, stretch="off", mapping="icp"))
    assert arc[0] > 20.0 and arc[1] > 10.0  # px, degrees
    assert icp[0] < arc[0] / 8 and icp[1] < arc[1] / 8
    # the same when the lower bowl is drawn small too
    loa = s_line(px[0], 0.35 * line.projected_length, 0.75 * line.projected_length)
    arc = fit_errors(loa, matched_joints(skeleton, view, loa, stretch="off"))
    icp = fit_errors(loa, matched_joints(skeleton, view, loa, stretch="off", mapping="icp"))
    assert icp[0] < arc[0] / 8 and icp[1] < arc[1] / 4


def test_with_stretch_the_part_drawn_at_the_body_size_keeps_its_length(worm):
    """Squash and stretch on (the default): the arc-length mapping stretches every bone by
    the stroke's length over the body's; with ICP the lower half, drawn at the body's size,
    keeps its rest length, and the joints still lie on the line."""
    skeleton, view, line, px = worm
    loa = s_line(px[0], line.projected_length / 2, 0.75 * line.projected_length)
    rest = np.linalg.norm(np.diff(px, axis=0), axis=1)
    arc = matched_joints(skeleton, view, loa)
    icp = matched_joints(skeleton, view, loa, mapping="icp")
    arc_ratio = np.linalg.norm(np.diff(arc, axis=0), axis=1) / rest
    icp_ratio = np.linalg.norm(np.diff(icp, axis=0), axis=1) / rest
    assert np.all(arc_ratio[:4] > 1.15)
    assert np.all(np.abs(icp_ratio[:4] - 1.0) < 0.02)
    assert fit_errors(loa, icp)[0] < 1e-6


def test_an_evenly_drawn_line_keeps_the_arc_length_mapping(worm):
    """A line through a pose of the worm's rigid bones (each turned, rest lengths), and a
    smooth S as long as the worm: ICP stays at (or by the second, whose bones are chords of
    its arcs, within 2 % of) the arc-length mapping."""
    skeleton, view, line, px = worm
    turns = np.cumsum(np.linspace(0.1, 0.35, 9))
    lengths = np.linalg.norm(np.diff(px, axis=0), axis=1)
    steps = lengths[:, None] * np.stack([np.sin(turns), -np.cos(turns)], axis=1)
    posed = np.concatenate([[px[0]], px[0] + np.cumsum(steps, axis=0)])
    project = rigid_pose_projector(skeleton, line, view)
    smooth = s_line(px[0], line.projected_length / 2, line.projected_length / 2)
    result = icp_mappings(project, [posed, smooth], line.s)
    assert result.settled.all()
    assert result.mappings[0] == pytest.approx(line.s, abs=1e-3)
    assert result.mappings[1] == pytest.approx(line.s, abs=0.02)


def l_line(px: np.ndarray, length: float, corner: float) -> np.ndarray:
    """The worm's length drawn up from its tail and then, at ``corner`` of the way, turned
    sharply right."""
    up = corner * length
    return np.array([px[0], px[0] + [0.0, -up], px[0] + [length - up, -up]])


def corner_place(s: np.ndarray, corner: float) -> float:
    """Where a corner at parameter ``corner`` falls in the bone covering it (0 and 1: at
    its joints)."""
    k = int(np.searchsorted(s, corner)) - 1
    return float((corner - s[k]) / (s[k + 1] - s[k]))


@pytest.mark.parametrize("corner", [0.4, 0.5, 0.6])
def test_the_curvature_term_keeps_a_bone_off_a_sharp_corner(worm, corner):
    """An L whose corner the arc-length mapping puts in the middle half of a bone: with the
    curvature term a joint moves onto the corner (it lies within the last tenth of a bone);
    without it, it stays in the middle half of one."""
    skeleton, view, line, px = worm
    loa = l_line(px, line.projected_length, corner)
    assert 0.25 < corner_place(line.s, corner) < 0.75
    project = rigid_pose_projector(skeleton, line, view)
    plain = dataclasses.replace(DEFAULT_WEIGHTS, curvature=0.0)
    with_term = icp_mappings(project, [loa], line.s).mappings[0]
    without = icp_mappings(project, [loa], line.s, weights=plain).mappings[0]
    assert min(corner_place(with_term, corner), 1 - corner_place(with_term, corner)) < 0.1
    assert 0.25 < corner_place(without, corner) < 0.75


def test_the_curvature_term_alone_moves_a_joint_onto_the_corner():
    """solve_mapping on its own: bones lying straight along an L's first leg and past its
    corner, one of them straddling it; the term pulls the nearer joint onto the corner."""
    loa = np.array([[0.0, 0.0], [0.0, -50.0], [50.0, -50.0]])  # corner at s = 0.5
    s0 = np.array([0.05, 0.35, 0.65, 0.95])  # the corner in the middle of the second bone
    bones = sample_polyline(loa, arc_length_parameter(loa), s0)
    strong = MappingWeights(curvature=1.0)
    s = solve_mapping(loa, bones, s0, strong)
    assert np.min(np.abs(s - 0.5)) < 0.01
    plain = solve_mapping(loa, bones, s0, dataclasses.replace(strong, curvature=0.0))
    assert 0.4 < corner_place(plain, 0.5) < 0.6  # mid-bone, as it started


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 12),
    st.integers(0, 2**31 - 1),
    st.sampled_from([DEFAULT_WEIGHTS, MappingWeights(order=0.0, connectivity=0.0)]),
)
def test_parameters_increase_within_the_unit_interval(n_joints, seed, weights):
    """Whatever the line, the bones and the start (even with the order and spacing terms
    off), the mapping increases by at least MIN_SPACING and stays within [0, 1]."""
    rng = np.random.default_rng(seed)
    loa = np.cumsum(rng.normal(0.0, 30.0, (rng.integers(2, 40), 2)), axis=0)
    loa[-1] += 1.0  # at least two distinct points
    bones = rng.uniform(-200.0, 200.0, (n_joints, 2))
    s0 = rng.uniform(-0.5, 1.5, n_joints)
    s = solve_mapping(loa, bones, s0, weights)
    assert np.all(np.isfinite(s))
    assert s[0] >= 0.0 and s[-1] <= 1.0
    assert np.all(np.diff(s) >= MIN_SPACING * (1 - 1e-9))


def test_strictly_increasing_moves_the_least():
    assert strictly_increasing(np.array([0.1, 0.5, 0.9]), 3) == pytest.approx([0.1, 0.5, 0.9])
    got = strictly_increasing(np.array([0.3, 0.2, 1.2]), 3)
    assert got == pytest.approx([0.3, 0.3 + MIN_SPACING, 1.0])
    got = strictly_increasing(np.array([1.0, 1.0, 1.0]), 3)
    assert got == pytest.approx([1.0 - 2 * MIN_SPACING, 1.0 - MIN_SPACING, 1.0])


def test_weights_are_checked():
    with pytest.raises(ValueError, match="curvature weight must be non-negative"):
        MappingWeights(curvature=-1.0)
    with pytest.raises(ValueError, match="kernel must be positive"):
        MappingWeights(kernel=0.0)
    with pytest.raises(ValueError, match="mapping must be one of"):
        ConvertOptions(mapping="closest")


# Stroke files and the command line -------------------------------------------------------


def s_document(px: np.ndarray, length: float, **key: object) -> dict[str, object]:
    """A stroke file with one key: the worm's S with a large upper bowl."""
    loa = s_line(px[0], length / 2, 0.75 * length)
    rows = [[round(x, 3), round(y, 3), round(0.002 * i, 3)] for i, (x, y) in enumerate(loa)]
    stroke = {"id": "k", "kind": "key", "key_time": 0, "body_line": "Worm0:Worm9"}
    return {
        "format": "sketchanim.strokes",
        "version": 1,
        "strokes": [{**stroke, "points": rows, **key}],
    }


def write(tmp_path: Path, doc: dict[str, object], name: str = "s.json") -> Path:
    folder = tmp_path / f"f{len(list(tmp_path.iterdir()))}"
    folder.mkdir()
    path = folder / name  # the animation is named after the stem: one for all
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def run(args: list[str]):
    from click.testing import CliRunner

    from sketchanim.cli.main import cli

    return CliRunner().invoke(cli, args)


def convert(strokes: Path, out: Path, *options: str) -> bytes:
    result = run(["convert", str(strokes), "-c", str(WORM), "-o", str(out), "-q", *options])
    assert result.exit_code == 0, result.output
    return out.read_bytes()


def test_the_field_and_the_option(tmp_path, worm):
    """``"mapping": "icp"`` and ``--mapping icp`` give the same bytes, twice; without them,
    ``--mapping arc-length`` and ``"mapping": "arc-length"`` give today's output; a key's
    own field wins over the option."""
    _, _, line, px = worm
    plain = write(tmp_path, s_document(px, line.projected_length))
    icp = write(tmp_path, s_document(px, line.projected_length, mapping="icp"))
    arc = write(tmp_path, s_document(px, line.projected_length, mapping="arc-length"))
    first = convert(icp, tmp_path / "icp.glb")
    assert convert(icp, tmp_path / "again.glb") == first
    assert convert(plain, tmp_path / "option.glb", "--mapping", "icp") == first
    default = convert(plain, tmp_path / "plain.glb")
    assert default != first
    assert convert(plain, tmp_path / "arc.glb", "--mapping", "arc-length") == default
    assert convert(arc, tmp_path / "own.glb", "--mapping", "icp") == default


def test_a_bad_mapping_is_refused(tmp_path, worm):
    _, _, line, px = worm
    strokes = write(tmp_path, s_document(px, line.projected_length, mapping="closest"))
    result = run(["convert", str(strokes), "-c", str(WORM), "-o", str(tmp_path / "x.glb")])
    assert result.exit_code == 3
    assert result.output == (
        f"sketchanim: error: {strokes}: stroke 'k' (strokes[0].mapping): mapping must be one "
        "of arc-length, icp (got 'closest')\n"
    )
    assert not (tmp_path / "x.glb").exists()
    with pytest.raises(InputError) as err:
        read_sketch_json(write(tmp_path, s_document(px, 600.0, mapping=True)))
    assert str(err.value).endswith("mapping must be one of arc-length, icp (got True)")


def test_a_bad_mapping_option_is_a_usage_error(tmp_path, worm):
    _, _, line, px = worm
    strokes = write(tmp_path, s_document(px, line.projected_length))
    args = ["convert", str(strokes), "-c", str(WORM), "-o", str(tmp_path / "x.glb")]
    result = run([*args, "--mapping", "closest"])
    assert result.exit_code == 2
    assert (
        "Invalid value for '--mapping': 'closest' is not one of 'arc-length', 'icp'."
        in result.output
    )
    assert not (tmp_path / "x.glb").exists()


def reference_row(px: np.ndarray) -> dict[str, object]:
    rows = [[float(x), float(y), 1.0 + 0.1 * i] for i, (x, y) in enumerate(px)]
    return {"id": "ref", "kind": "reference", "body_line": "Worm0:Worm9", "points": rows}


def test_a_reference_and_a_mapping_field_are_refused_together(tmp_path, worm):
    """The reference fixes the line's mapping: a key of its line that also says
    ``mapping`` is refused, naming both."""
    _, _, line, px = worm
    doc = s_document(px, line.projected_length, mapping="icp")
    doc["strokes"].append(reference_row(px))
    strokes = write(tmp_path, doc)
    result = run(["convert", str(strokes), "-c", str(WORM), "-o", str(tmp_path / "x.glb")])
    assert result.exit_code == 3
    assert result.output == (
        f"sketchanim: error: {strokes}: stroke 'k' (strokes[0]): mapping 'icp' on a key of "
        "body line Worm0:Worm9, whose mapping the reference stroke 'ref' (strokes[1]) fixes; "
        "a line takes a reference stroke or 'mapping' on its keys, not both\n"
    )
    assert not (tmp_path / "x.glb").exists()


def test_the_option_leaves_a_referenced_line_its_reference(tmp_path, worm):
    _, _, line, px = worm
    doc = s_document(px, line.projected_length)
    doc["strokes"].append(reference_row(px))
    strokes = write(tmp_path, doc)
    with_reference = convert(strokes, tmp_path / "ref.glb")
    assert convert(strokes, tmp_path / "opt.glb", "--mapping", "icp") == with_reference


def test_keys_over_a_curve_ignore_icp_with_a_warning(worm):
    from support import curve_stroke, winding

    skeleton, *_ = worm
    curve = curve_stroke(winding(), np.linspace(0.0, 2.0, 400), "Worm0", "Worm9")
    key = dataclasses.replace(
        key_stroke("k", winding()[180:230], 1.0, start="Worm0", end="Worm9"), mapping="icp"
    )
    result = convert_sketch(sketch_of(curve, key), skeleton)
    assert (
        "body line Worm0:Worm9: keys drawn over its space-time curve are read at the curve's "
        "mapping; mapping 'icp' applies to key lines alone and is ignored there"
    ) in result.warnings
    plain = convert_sketch(sketch_of(curve, dataclasses.replace(key, mapping=None)), skeleton)
    np.testing.assert_array_equal(result.clip.rotations, plain.clip.rotations)


def test_svg_attribute_and_schema(worm):
    import jsonschema

    from sketchanim.formats.strokes_json import stroke_schema
    from sketchanim.formats.strokes_svg import decode_sketch_svg

    svg = (
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 1000 1000">'
        '<path id="p" d="M 500 800 L 500 400" data-kind="key" data-key-time="0" '
        'data-mapping=" icp"/></svg>'
    )
    assert decode_sketch_svg(svg).strokes[0].mapping == "icp"
    with pytest.raises(InputError) as err:
        decode_sketch_svg(svg.replace('" icp"', '"ICP"'))
    assert str(err.value).endswith(
        "data-mapping): mapping must be one of arc-length, icp (got 'ICP')"
    )
    _, _, line, px = worm
    validator = jsonschema.Draft202012Validator(stroke_schema())
    validator.validate(s_document(px, line.projected_length, mapping="icp"))
    assert not validator.is_valid(s_document(px, line.projected_length, mapping="closest"))


def test_the_zigzag_fixture_puts_a_joint_on_each_corner():
    """fixtures/strokes/worm_zigzag.json (docs/worm_zigzag_sheet.png): the same zigzag twice.
    Read by arc length its two corners fall mid-bone (the bones cut them); with
    ``"mapping": "icp"`` a joint sits on each, and the bones keep about their length."""
    from sketchanim.engine.pipeline import key_line_polyline
    from sketchanim.formats.registry import read_sketch

    skeleton = read_character_gltf(WORM).skeleton
    result = convert_sketch(read_sketch(FIXTURES / "strokes" / "worm_zigzag.json"), skeleton)
    planned = result.lines[0]
    assert planned.key_mappings[0] is None
    icp = planned.key_mappings[1]
    for key in planned.keys:
        grid, kappa = curvature_profile(key_line_polyline(key, planned.line), 0.01)
        halves = [(grid > 0.1) & (grid < 0.5), (grid > 0.5) & (grid < 0.9)]
        corners = [float(grid[half][np.argmax(kappa[half])]) for half in halves]
        assert corners == pytest.approx([2.5 / 9, 6.5 / 9], abs=0.01)  # as drawn
        mapping = planned.line.s if key.mapping is None else icp
        places = [corner_place(mapping, c) for c in corners]
        if key.mapping is None:
            assert all(0.4 < p < 0.6 for p in places)
        else:
            assert all(min(p, 1 - p) < 0.1 for p in places)
    spans = np.diff(icp) / np.diff(planned.line.s)
    assert np.all(np.abs(spans - 1.0) < 0.25)


def test_a_loop_stopped_at_the_cap_is_told(worm, monkeypatch):
    """A loop that still moves at its last pass is not settled, and convert says so."""
    import sketchanim.engine.pipeline as pipeline

    skeleton, view, line, px = worm
    loa = s_line(px[0], line.projected_length / 2, 0.75 * line.projected_length)
    project = rigid_pose_projector(skeleton, line, view)
    capped = icp_mappings(project, [loa], line.s, max_iterations=2)
    assert capped.iterations.tolist() == [2] and not capped.settled[0]
    full = icp_mappings(project, [loa], line.s)
    assert full.settled[0] and full.iterations[0] > 2

    def two_passes(*args, **kwargs):
        return icp_mappings(*args, **kwargs, max_iterations=2)

    monkeypatch.setattr(pipeline, "icp_mappings", two_passes)
    key = dataclasses.replace(key_stroke("k", loa, 0.0, start="Worm0", end="Worm9"), mapping="icp")
    result = convert_sketch(sketch_of(key), skeleton)
    assert result.warnings == (
        "stroke 'k': the ICP mapping was still moving after 2 passes; its last mapping is used",
    )


def test_the_optimiser_re_solves_the_icp_mapping_and_keeps_its_fit(worm, monkeypatch):
    """``--solver optimize`` with ``--mapping icp`` starts from the exact path's ICP mapping
    and re-solves eq 3.3 per frame between its planar rounds (the thesis alternates problems
    3.2 and 3.3): the rigid bones stay on the S drawn with a large upper bowl, far closer
    than the optimiser gets with the arc-length mapping."""
    import sketchanim.engine.icp_mapping as icp_module
    from sketchanim.engine.pipeline import ICP_ROUNDS

    skeleton, view, line, px = worm
    loa = s_line(px[0], line.projected_length / 2, 0.75 * line.projected_length)
    calls = []
    solve = icp_module.solve_mapping

    def counted(*args, **kwargs):
        calls.append(args[2].copy())
        return solve(*args, **kwargs)

    monkeypatch.setattr(icp_module, "solve_mapping", counted)
    arc = fit_errors(loa, matched_joints(skeleton, view, loa, stretch="off", solver="optimize"))
    exact_calls = len(calls)
    key = key_stroke("k", loa, 0.0, start="Worm0", end="Worm9")
    result = convert_sketch(
        sketch_of(key),
        skeleton,
        ConvertOptions(stretch="off", solver="optimize", mapping="icp"),
    )
    icp = fit_errors(loa, view.project(joint_positions(skeleton, result.clip)[0]))
    assert exact_calls == 0  # without icp nothing re-maps
    assert result.optimized is not None and result.optimized.rounds == 1 + ICP_ROUNDS
    n_frames = result.clip.n_frames
    assert len(calls) > ICP_ROUNDS * n_frames  # the exact path's loop, then every frame
    assert all(np.all(np.diff(s0) > 0) and 0 <= s0[0] and s0[-1] <= 1 for s0 in calls)
    assert arc[0] > 20.0
    assert icp[0] < arc[0] / 8 and icp[1] < arc[1] / 4
    # the report measures the fit where the joints now map, not at the first mapping
    from sketchanim.engine.fit_error import fit_error

    error = fit_error(skeleton, result.clip, result.targets)
    assert error.angle_deg_max < 1.0 and error.length_max < 0.05, error
    assert error.root_px_max < 0.01 * line.projected_length, error
