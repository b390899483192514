"""``convert --solver optimize`` (issue 13 item 3): the space-time optimiser of thesis
chapters 3-4, its objective terms and Hermite reduction, contacts and ground pins, twist
cans, its report, and what it leaves alone (``--solver exact`` bytes)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES
from scipy.spatial.transform import Rotation

import sketchanim.engine.optimize as optimize_module
from sketchanim.cli.main import cli
from sketchanim.engine.fit_error import fit_error
from sketchanim.engine.hermite_reduction import (
    curve_nodes,
    hermite_weights,
    key_line_nodes,
    refined_nodes,
)
from sketchanim.engine.objective_terms import (
    position_residuals,
    segment_integrals,
    smoothness_energy,
    stroke_moments,
)
from sketchanim.engine.options import ConvertOptions, OptimizeOptions
from sketchanim.engine.pipeline import ConvertResult, convert_sketch
from sketchanim.engine.skeleton import Skeleton, world_matrices
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import read_sketch_json, stroke_schema

CHARACTERS = FIXTURES / "characters"
STROKES = FIXTURES / "strokes"
HUMANOID = CHARACTERS / "humanoid.glb"
KEYS = STROKES / "humanoid_keys.json"
PLANTED = STROKES / "humanoid_planted.json"
GROUND = STROKES / "humanoid_ground.json"
TWIST = STROKES / "worm_twist.json"
FEET = ("mixamorig:LeftFoot", "mixamorig:RightFoot")
OPTIMIZE = ConvertOptions(solver="optimize")


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def humanoid() -> Skeleton:
    return read_character_gltf(HUMANOID).skeleton


@pytest.fixture(scope="module")
def worm() -> Skeleton:
    return read_character_gltf(CHARACTERS / "worm.glb").skeleton


def positions(skeleton: Skeleton, result: ConvertResult) -> np.ndarray:
    clip = result.clip
    return world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)[..., :3, 3]


def frames(skeleton: Skeleton, result: ConvertResult) -> Rotation:
    clip = result.clip
    world = world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)
    return world[..., :3, :3]


def height(skeleton: Skeleton) -> float:
    return float(np.ptp(skeleton.rest_positions()[:, 1]))


def smoothness(skeleton: Skeleton, result: ConvertResult) -> float:
    """Eq 4.4 on a clip, with the optimiser's weights, over the joints the lines rotate."""
    options = OptimizeOptions()
    root = skeleton.ancestors(result.lines[0].line.root)[-1]
    return smoothness_energy(
        result.clip.rotations,
        positions(skeleton, result)[:, root],
        result.clip.times,
        sorted(result.pose.claimed),
        rotation_weight=options.smoothness_weight,
        root_weight=options.root_smoothness_weight,
        height=height(skeleton),
    )


# --- the solve on key lines ------------------------------------------------------------


@pytest.fixture(scope="module")
def keys(humanoid) -> tuple[ConvertResult, ConvertResult]:
    sketch = read_sketch_json(KEYS)
    return convert_sketch(sketch, humanoid), convert_sketch(sketch, humanoid, OPTIMIZE)


def test_started_from_the_exact_solution_it_keeps_the_fit_and_smooths(humanoid, keys) -> None:
    exact, optimized = keys
    report = optimized.optimized
    assert report is not None and [s.name for s in report.steps] == ["planar"]
    error = fit_error(humanoid, optimized.clip, optimized.targets)
    assert error.segments == 15
    assert error.angle_deg_max < 0.5
    assert error.length_max < 0.01
    # it moved off the exact solution, and the space-time smoothness (eq 4.4) went down
    assert error.angle_deg_max > 1e-3
    assert smoothness(humanoid, optimized) < smoothness(humanoid, exact)
    exact_error = fit_error(humanoid, exact.clip, exact.targets)
    assert exact_error.angle_deg_max < 1e-9 and exact_error.root_px_max < 1e-9


def test_the_report_holds_every_term_and_the_steps(keys) -> None:
    _, optimized = keys
    report = optimized.optimized
    assert report is not None
    assert set(report.costs) == {"position", "tangent", "smoothness", "twist", "contact", "planar"}
    (step,) = report.steps
    assert step.final == report.costs and step.status > 0
    assert step.iterations >= 1 and step.evaluations >= step.iterations
    assert step.unknowns > 0 and step.residuals > step.unknowns
    # the optimiser lowered its objective from the start (the exact solution's fit)
    assert sum(step.final.values()) < sum(step.initial.values())
    assert report.costs["twist"] == report.costs["contact"] == 0.0


def test_stretch_off_is_the_thesis_rigid_solve(humanoid) -> None:
    sketch = read_sketch_json(KEYS)
    result = convert_sketch(
        sketch, humanoid, ConvertOptions(solver="optimize", stretch="off", fps=10)
    )
    np.testing.assert_array_equal(
        result.clip.translations[:, 1:],
        np.broadcast_to(humanoid.translations[1:], result.clip.translations[:, 1:].shape),
    )


# --- contacts and ground ---------------------------------------------------------------


def test_a_contact_holds_the_foot_while_the_line_moves_the_body(humanoid) -> None:
    sketch = read_sketch_json(PLANTED)
    result = convert_sketch(sketch, humanoid, OPTIMIZE)
    assert result.warnings == ()
    report = result.optimized
    assert report is not None and [s.name for s in report.steps] == ["planar", "3D"]
    assert report.pins == ("contacts[0] (mixamorig:LeftFoot)", "contacts[1] (mixamorig:RightFoot)")
    times = result.clip.times
    inside = (times >= 0.3 - 1e-9) & (times <= 1.6 + 1e-9)
    at = positions(humanoid, result)
    hips = at[inside, humanoid.index("mixamorig:Hips")]
    assert np.ptp(hips, axis=0).max() > 0.05 * height(humanoid)  # the line drives the body
    world = frames(humanoid, result)
    for foot in FEET:
        j = humanoid.index(foot)
        held = at[inside, j]
        assert np.abs(held - held[0]).max() < 1e-4 * height(humanoid)
        turns = (
            Rotation.from_matrix(world[inside, j]) * Rotation.from_matrix(world[inside, j][0]).inv()
        )
        assert np.degrees(turns.magnitude().max()) < 0.01
    # ...and the spine line still follows its strokes
    assert fit_error(humanoid, result.clip, result.targets).angle_deg_max < 0.5


def test_the_ground_pins_a_joint_while_its_line_is_on_it(humanoid) -> None:
    sketch = read_sketch_json(GROUND)
    assert sketch.ground == pytest.approx(808.2)
    result = convert_sketch(sketch, humanoid, OPTIMIZE)
    report = result.optimized
    assert report is not None
    name = "ground (mixamorig:Head:mixamorig:LeftFoot, mixamorig:LeftFoot)"
    assert report.pins == (name, name)  # down before the jump, and after it
    (target,) = result.targets
    view = target.view
    foot = humanoid.index("mixamorig:LeftFoot")
    group = next(g for g, members in enumerate(target.line.groups) if foot in members)
    touch = 808.2 - 0.01 * target.line.projected_length
    on = target.points[:, group, 1] >= touch
    runs = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    assert len(runs) == 4  # two runs
    at = positions(humanoid, result)[:, foot]
    pixels = view.project(at)
    for start, stop in zip(runs[::2], runs[1::2], strict=True):
        held = at[start:stop]
        assert np.abs(held - held[0]).max() < 1e-4 * height(humanoid)
        np.testing.assert_allclose(pixels[start:stop, 1], 808.2, atol=0.05)
    assert pixels[~on, 1].min() < 808.2 - 80  # the jump lifts it
    # the exact path holds it too, by its contacts' two-bone IK over the same runs (where
    # the line first touches, not moved onto the row), and lets it go in the jump; without
    # the ground it slides where the line puts it
    # — but for the frames at the take-off where the line already lifts the hips past the
    # leg's reach, which the warning counts
    exact = convert_sketch(sketch, humanoid)
    at = positions(humanoid, exact)[:, foot]
    strays = 0
    for start, stop in zip(runs[::2], runs[1::2], strict=True):
        held = at[start:stop]
        strays += int(np.sum(np.abs(held - held[0]).max(axis=1) > 1e-4 * height(humanoid)))
    assert view.project(at)[~on, 1].min() < 808.2 - 80
    (said,) = [w for w in exact.warnings if "ground" in w]
    assert said.startswith(
        f"ground (mixamorig:LeftFoot) is out of its limb's reach on {strays} frames of its "
        "interval, by up to "
    )
    assert 0 < strays <= 4
    free = convert_sketch(dataclasses.replace(sketch, ground=None), humanoid)
    slide = positions(humanoid, free)[runs[0] : runs[1], foot]
    assert np.abs(slide - slide[0]).max() > 1e-2 * height(humanoid)


def test_a_contact_on_an_unknown_joint_is_refused_as_on_the_exact_path(humanoid, tmp_path) -> None:
    doc = json.loads(PLANTED.read_text())
    doc["contacts"][1]["joint"] = "mixamorig:LeftFot"
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    messages = []
    for solver in ("exact", "optimize"):
        out = tmp_path / f"{solver}.glb"
        result = run("convert", path, "-c", HUMANOID, "-o", out, "--solver", solver)
        assert result.exit_code == 3 and not out.exists()
        messages.append(result.output.strip().splitlines()[-1])
    assert messages[0] == messages[1]
    assert messages[0].startswith(f"sketchanim: error: {path}: contacts[1].joint: ")


# --- twist -----------------------------------------------------------------------------


def test_twist_cans_are_honoured(worm) -> None:
    sketch = read_sketch_json(TWIST)
    exact = convert_sketch(sketch, worm)
    result = convert_sketch(sketch, worm, OPTIMIZE)
    report = result.optimized
    assert report is not None and [s.name for s in report.steps] == ["planar", "3D"]
    bare = dataclasses.replace(
        sketch, strokes=tuple(dataclasses.replace(s, twist=()) for s in sketch.strokes)
    )
    untwisted = convert_sketch(bare, worm, OPTIMIZE)
    tip = worm.n_joints - 1
    got, want, none = (frames(worm, r)[:, tip] for r in (result, exact, untwisted))
    off = (Rotation.from_matrix(got) * Rotation.from_matrix(want).inv()).magnitude()
    turned = (Rotation.from_matrix(got) * Rotation.from_matrix(none).inv()).magnitude()
    assert np.degrees(off.max()) < 1.0  # the cans' twist, as the exact path reads them
    assert np.degrees(turned.max()) > 100.0  # (the cans ask for 120 degrees at the tip)
    assert report.costs["twist"] < 1e-3


# --- the pieces ------------------------------------------------------------------------


def test_key_lines_have_2n_minus_1_nodes_and_curves_a_node_every_twelfth() -> None:
    np.testing.assert_allclose(
        key_line_nodes([0.0, 0.6, 1.2, 2.0], 0.0, 2.0), [0, 0.3, 0.6, 0.9, 1.2, 1.6, 2.0]
    )
    # keys that do not reach the clip's ends: the ends are nodes too (the line holds there)
    np.testing.assert_allclose(key_line_nodes([0.5, 1.0], 0.0, 2.0), [0, 0.5, 0.75, 1.0, 2.0])
    nodes = curve_nodes([0.0, 0.5, 1.0], 0.0, 1.0)
    assert np.diff(nodes).max() <= 1 / 12 + 1e-12 and {0.5}.issubset(set(np.round(nodes, 12)))
    refined = refined_nodes(np.array([0.0, 1.0, 2.0]), 0.25, 0.75, 0.1)
    inside = refined[(refined >= 0.25) & (refined <= 0.75)]
    assert inside[0] == 0.25 and inside[-1] == 0.75 and np.diff(inside).max() <= 0.1 + 1e-12
    assert {0.0, 1.0, 2.0}.issubset(set(refined))


def test_the_hermite_basis_holds_a_cubic_between_nodes_exactly() -> None:
    times = np.linspace(0.0, 2.0, 81)
    basis = hermite_weights(np.array([0.0, 0.7, 2.0]), times)
    assert basis.columns.shape == (81, 4) and basis.n_coefficients == 6
    cubic = 0.3 - 1.2 * times + 0.8 * times**2 - 0.25 * times**3
    coefficients = basis.fit(cubic[:, None])
    np.testing.assert_allclose(basis.evaluate(coefficients)[:, 0], cubic, atol=1e-12)
    np.testing.assert_allclose(basis.matrix() @ coefficients[:, 0], cubic, atol=1e-12)
    one = hermite_weights(np.array([0.5]), times)
    assert one.n_coefficients == 1
    np.testing.assert_array_equal(one.evaluate(np.array([[2.0]])), np.full((81, 1), 2.0))


def test_the_position_integral_is_exact_on_a_piecewise_linear_stroke() -> None:
    rng = np.random.default_rng(7)
    s = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 20)]))
    points = rng.normal(0, 50, (3, len(s), 2)) + 400
    moments = stroke_moments(s, points)
    a, b = np.array([0.13, 0.7, 0.95]), np.array([0.41, 0.2, 0.95001])
    anchor = np.array([0.05, 0.9, 0.3])
    p_a, p_b, p_z = (rng.normal(400, 60, (3, 2)) for _ in range(3))
    for relative in (False, True):
        term = segment_integrals(
            moments,
            line=0,
            joint=1,
            child=2,
            s_joint=a,
            s_child=b,
            anchor=3 if relative else None,
            s_anchor=anchor if relative else None,
            scale=1 / 500,
        )
        got = np.sum(position_residuals(term, p_a, p_b, p_z if relative else None) ** 2, axis=1)
        got = term.length * (got + term.position_rest)
        # brute force: the body's straight bone against the stroke, on a fine grid
        for t in range(3):
            u = np.linspace(0.0, 1.0, 200001)
            ss = a[t] + u * (b[t] - a[t])
            loa = np.stack([np.interp(ss, s, points[t, :, k]) for k in range(2)], axis=1)
            body = (1 - u)[:, None] * p_a[t] + u[:, None] * p_b[t]
            if relative:
                at = [np.interp(anchor[t], s, points[t, :, k]) for k in range(2)]
                loa = loa - at
                body = body - p_z[t]
            want = np.trapezoid(np.sum((body - loa) ** 2, axis=1), u) * abs(b[t] - a[t])
            assert got[t] == pytest.approx(want / 500**2, rel=1e-6)


@pytest.mark.parametrize(
    "strokes, character, steps",
    [
        (PLANTED, "humanoid", {"planar", "3D"}),  # contacts: every term but twist
        (TWIST, "worm", {"planar", "3D"}),  # twist cans
        (STROKES / "worm_perspective.json", "worm", {"planar"}),  # a perspective view
    ],
    ids=["contacts", "twist", "perspective"],
)
def test_the_analytic_jacobians_are_the_derivatives(strokes, character, steps, monkeypatch) -> None:
    """Each step's sparse Jacobian against central differences."""
    captured = {}
    solve = optimize_module._Step.solve

    def spy(self, x0, options):
        captured.setdefault(self.name, (self, x0.copy()))
        return solve(self, x0, options)

    monkeypatch.setattr(optimize_module._Step, "solve", spy)
    sketch = read_sketch_json(strokes)
    skeleton = read_character_gltf(CHARACTERS / f"{character}.glb").skeleton
    convert_sketch(sketch, skeleton, ConvertOptions(solver="optimize", fps=8))
    assert set(captured) == steps
    rng = np.random.default_rng(3)
    for step, x0 in captured.values():
        x = x0 + rng.normal(0.0, 0.05, len(x0))
        # every joint's and the root's coefficients are among the columns checked
        columns = np.unique(
            np.concatenate([np.arange(0, len(x), 7), np.arange(len(x) - 8, len(x))])
        )
        analytic = step.jac(x).toarray()[:, columns]
        numeric = np.empty_like(analytic)
        for k, i in enumerate(columns):
            up, down = x.copy(), x.copy()
            up[i] += 1e-6
            down[i] -= 1e-6
            numeric[:, k] = (step.fun(up) - step.fun(down)) / 2e-6
        assert np.abs(numeric).max() > 0.1
        assert np.abs(analytic - numeric).max() < 1e-6 * np.abs(numeric).max()


def test_the_mapping_seam_re_solves_each_line_between_planar_rounds(humanoid) -> None:
    """The ICP mapping (eq 3.3) plugs in as ``remap``: called per line and frame with the
    line of action, the projected joints in line order and the mapping; one that keeps the
    mapping changes nothing, one that moves it moves the fit."""
    sketch = read_sketch_json(KEYS)
    seen = []

    def keep(loa, bones, s0):
        seen.append((loa.shape, bones.shape, s0.shape))
        calls.append((loa, bones, s0))
        return s0

    calls = []

    base = OptimizeOptions()
    plain = convert_sketch(sketch, humanoid, ConvertOptions(solver="optimize", fps=10))
    kept = convert_sketch(
        sketch,
        humanoid,
        ConvertOptions(
            solver="optimize",
            fps=10,
            optimize=dataclasses.replace(base, remap=keep, remap_rounds=1),
        ),
    )
    n_frames = plain.clip.n_frames
    assert len(seen) == 3 * n_frames  # three lines, every frame
    assert {shape[1][0] for shape in seen} == {len(t.line.groups) for t in plain.targets}
    assert all(loa[1] == 2 and bones[1] == 2 and loa[0] > bones[0] for loa, bones, _ in seen)
    # the secondary leg line (Hips:RightFoot, its root at s = 0) is handed over through its
    # root joint, as the exact matcher moves it
    for loa, bones, s0 in calls[n_frames : 2 * n_frames]:
        assert s0[0] == 0.0
        np.testing.assert_allclose(loa[0], bones[0], atol=1e-9)
    np.testing.assert_allclose(kept.clip.rotations, plain.clip.rotations, atol=1e-9)
    assert kept.optimized is not None and kept.optimized.rounds == 2

    def squeeze(loa, bones, s0):
        return 0.5 + 0.9 * (s0 - 0.5)

    moved = convert_sketch(
        sketch,
        humanoid,
        ConvertOptions(
            solver="optimize",
            fps=10,
            optimize=dataclasses.replace(base, remap=squeeze, remap_rounds=1),
        ),
    )
    assert np.abs(moved.clip.rotations - plain.clip.rotations).max() > 1e-3


# --- the command line ------------------------------------------------------------------


def test_convert_prints_the_solve_and_verbose_its_steps(tmp_path) -> None:
    out = tmp_path / "out.glb"
    result = run("convert", PLANTED, "-c", HUMANOID, "-o", out, "--solver", "optimize")
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    solve = next(line for line in lines if line.startswith("  solver optimize: "))
    assert "planar " in solve and "3D " in solve and "iteration" in solve
    cost = next(line for line in lines if line.startswith("  cost: "))
    for term in ("position", "tangent", "smoothness", "twist", "contact", "planar", "total"):
        assert f"{term} " in cost
    assert any(line.startswith("  fit error: angle ") and " px max" in line for line in lines)
    assert "planar step:" not in result.output
    verbose = run("convert", PLANTED, "-c", HUMANOID, "-o", out, "--solver", "optimize", "-v")
    assert "  planar step: " in verbose.output and "  3D step: " in verbose.output
    assert "  pinned: contacts[0] (mixamorig:LeftFoot)" in verbose.output
    assert "    contact: " in verbose.output
    exact = run("convert", PLANTED, "-c", HUMANOID, "-o", out)
    assert "solver optimize" not in exact.output and "cost:" not in exact.output


def test_outputs_are_the_same_bytes_every_run_and_valid_gltf(tmp_path, gltf_validator) -> None:
    written = []
    for strokes, character in (
        (PLANTED, HUMANOID),
        (GROUND, HUMANOID),
        (KEYS, HUMANOID),
        (TWIST, CHARACTERS / "worm.glb"),
    ):
        for attempt in (1, 2):
            out = tmp_path / f"{strokes.stem}_{attempt}.glb"
            result = run("convert", strokes, "-c", character, "-o", out, "--solver", "optimize")
            assert result.exit_code == 0, result.output
            written.append(out)
        assert written[-1].read_bytes() == written[-2].read_bytes()
    for path in written[::2]:
        assert gltf_validator.error_codes(path) == {}


@pytest.mark.parametrize("strokes", [KEYS, PLANTED, GROUND], ids=lambda p: p.stem)
def test_solver_exact_is_the_default_and_its_bytes(strokes, tmp_path) -> None:
    default, exact = tmp_path / "default.glb", tmp_path / "exact.glb"
    assert run("convert", strokes, "-c", HUMANOID, "-o", default).exit_code == 0
    assert run("convert", strokes, "-c", HUMANOID, "-o", exact, "--solver", "exact").exit_code == 0
    assert default.read_bytes() == exact.read_bytes()


def test_an_unknown_solver_is_a_usage_error(tmp_path) -> None:
    out = tmp_path / "out.glb"
    result = run("convert", KEYS, "-c", HUMANOID, "-o", out, "--solver", "fast")
    assert result.exit_code == 2 and not out.exists()
    assert "'fast' is not one of 'exact', 'optimize'" in result.output


@pytest.mark.parametrize(
    "ground, message",
    [
        ('"800"', "ground: must be a finite number"),
        ("true", "ground: must be a finite number"),
        ("NaN", "ground: must be a finite number"),
        ("1e10", "ground: is 1e+10 px; sketchanim reads at most 1e+09 px either way from 0"),
        ("[800]", "ground: must be a finite number"),
    ],
)
def test_a_bad_ground_is_refused_naming_it(ground, message, tmp_path) -> None:
    text = KEYS.read_text().rstrip()
    assert text.endswith("}")
    path = tmp_path / "bad.json"
    path.write_text(text[:-1] + f',"ground":{ground}}}')
    out = tmp_path / "out.glb"
    result = run("convert", path, "-c", HUMANOID, "-o", out, "--solver", "optimize")
    assert result.exit_code == 3 and not out.exists()
    assert f"sketchanim: error: {path}: {message}" in result.output
    assert "Traceback" not in result.output


def test_the_schema_takes_a_ground_number_only() -> None:
    import jsonschema

    validator = jsonschema.Draft202012Validator(stroke_schema())
    doc = json.loads(GROUND.read_text())
    validator.validate(doc)
    for bad in ("800", True, [800], 1e10):
        assert not validator.is_valid({**doc, "ground": bad})
