"""The exact matcher against ``--solver optimize`` on the humanoid fixture at 600 frames,
side by side in one run (issue 13 item 7: the thesis' point that the exact solver is both
faster and more accurate; goal: exact >= 100x faster at lower error).

Two groups, each timing both solvers on the same dynamic lines:

- ``solve``: the solver alone — :func:`match_skeleton` against :func:`optimize_pose`
  (which includes the exact solve it starts from);
- ``convert``: the whole engine, :func:`convert_sketch` (planning, dynamic lines, the
  solve, the clip) with ``solver="exact"`` and ``"optimize"``.

Each records the clip's error against the drawn lines (angle and length of every matched
segment, the primary root's distance from its stroke), and the second solver of a group
the ratio of the medians. Run:
python -m pytest tests/benchmarks/test_bench_solver.py --benchmark-only -s"""

from __future__ import annotations

import pytest
from conftest import FIXTURES

from sketchanim.engine.clip import pose_to_clip
from sketchanim.engine.fit_error import FitError, fit_error
from sketchanim.engine.matcher import match_skeleton
from sketchanim.engine.optimize import optimize_pose
from sketchanim.engine.optimize_inputs import solver_lines
from sketchanim.engine.options import DEFAULT_LINE_SAMPLES, ConvertOptions
from sketchanim.engine.pipeline import build_dynamic_lines, convert_sketch
from sketchanim.engine.tolerances import DEFAULT_STRETCH_LIMITS
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.strokes_json import read_sketch_json

#: 600 frames over the fixture's 2 s: 598 on the grid (597 steps of 1/298.5 s) and its keys
#: at 0.6 and 1.2 s, which fall between frames.
FPS = 298.5
FRAMES = 600
SOLVERS = ("exact", "optimize")

#: (group, solver) -> (median seconds, fit error), filled in the order the tests run
MEASURED: dict[tuple[str, str], tuple[float, FitError]] = {}


@pytest.fixture(scope="module")
def case():
    """The fixture, its skeleton, and what the solvers take: the exact conversion (its
    targets, lines and rest pose) and the dynamic lines at its output times."""
    skeleton = read_character_gltf(FIXTURES / "characters" / "humanoid.glb").skeleton
    sketch = read_sketch_json(FIXTURES / "strokes" / "humanoid_keys.json")
    exact = convert_sketch(sketch, skeleton, ConvertOptions(fps=FPS))
    times = exact.clip.times
    dynamic = build_dynamic_lines(
        exact.lines, times, line_samples=DEFAULT_LINE_SAMPLES, stretch_limits=DEFAULT_STRETCH_LIMITS
    )
    return sketch, skeleton, exact, solver_lines(exact.lines, dynamic, times)


def solve(skeleton, exact, lines, solver):
    """The solve stage as ``convert`` runs it (the optimiser starts from the exact pose)."""
    pose = match_skeleton(skeleton, exact.targets)
    if solver == "optimize":
        pose = optimize_pose(skeleton, lines, pose, exact.clip.times).pose
    return pose


def record(benchmark, group, solver, error):
    benchmark.extra_info.update(
        frames=FRAMES,
        angle_deg_max=error.angle_deg_max,
        angle_deg_mean=error.angle_deg_mean,
        length_max=error.length_max,
        root_px_max=error.root_px_max,
        root_px_mean=error.root_px_mean,
    )
    stats = getattr(benchmark, "stats", None)
    if stats is None:  # --benchmark-disable: nothing was timed
        return
    MEASURED[group, solver] = (float(stats.stats.median), error)
    if all((group, s) in MEASURED for s in SOLVERS):
        (t_exact, e_exact), (t_opt, e_opt) = (MEASURED[group, s] for s in SOLVERS)
        benchmark.extra_info["exact_speedup"] = t_opt / t_exact
        print(f"\n{group}: {'median s':>10}{'angle max':>11}{'mean':>9}{'length':>9}{'root px':>9}")
        for name, seconds, e in (("exact", t_exact, e_exact), ("optimize", t_opt, e_opt)):
            print(
                f"{name:>{len(group) + 1}} {seconds:10.4f}{e.angle_deg_max:10.4f}°"
                f"{e.angle_deg_mean:8.4f}°{100 * e.length_max:8.3f}%{e.root_px_max:9.3f}"
            )
        print(f"exact is {t_opt / t_exact:.0f}x faster")
        # the thesis' point in numbers: the exact solve is the more accurate one
        assert e_exact.angle_deg_max < e_opt.angle_deg_max
        assert e_exact.root_px_max < e_opt.root_px_max


@pytest.mark.parametrize("solver", SOLVERS)
def test_solve_humanoid_keys_600_frames(benchmark, case, solver):
    _, skeleton, exact, lines = case
    benchmark.group = f"solve: humanoid_keys.json, {FRAMES} frames"
    pose = benchmark.pedantic(
        solve,
        args=(skeleton, exact, lines, solver),
        rounds=20 if solver == "exact" else 3,
        warmup_rounds=1,
    )
    clip, _ = pose_to_clip(skeleton, pose, exact.clip.times, FPS)
    assert clip.n_frames == FRAMES
    record(benchmark, "solve", solver, fit_error(skeleton, clip, exact.targets))


@pytest.mark.parametrize("solver", SOLVERS)
def test_convert_humanoid_keys_600_frames(benchmark, case, solver):
    sketch, skeleton, _, _ = case
    benchmark.group = f"convert: humanoid_keys.json, {FRAMES} frames"
    result = benchmark.pedantic(
        convert_sketch,
        args=(sketch, skeleton, ConvertOptions(fps=FPS, solver=solver)),
        rounds=10 if solver == "exact" else 3,
        warmup_rounds=1,
    )
    assert result.clip.n_frames == FRAMES
    if result.optimized is not None:
        benchmark.extra_info["iterations"] = [s.iterations for s in result.optimized.steps]
    record(benchmark, "convert", solver, fit_error(skeleton, result.clip, result.targets))
