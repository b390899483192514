"""``convert --solver optimize`` on a track (issue 13 items 2 and 3, thesis §4.3 with
chapter 4 §3): the dynamic bone sets ``Ω(t)`` solved by space-time least squares.

The fixture ``humanoid_track.json`` (five keys on one track, the line passing from one leg
to the other and then to the raised hands, 0.6 s apart) is solved from the exact track
solution: each key's own line at its key frame, the bones two consecutive keys share on the
interpolated shared line between them, and the joints that join or leave the line carried
by the smoothness term alone.
"""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from support import joint_positions, matched_segment_errors
from test_tracks import DRAGON, HUMANOID, TRACK, _convert, _dragon_doc, _key_frame

from sketchanim.cli.main import cli
from sketchanim.engine import pipeline
from sketchanim.engine.body_line import joint_samples
from sketchanim.engine.objective_terms import smoothness_energy
from sketchanim.engine.optimize_inputs import solver_lines
from sketchanim.engine.options import DEFAULT_LINE_SAMPLES, ConvertOptions, OptimizeOptions
from sketchanim.engine.tracks import fast_turns, span_points, track_states
from sketchanim.formats.gltf import read_character_gltf
from sketchanim.formats.registry import read_sketch

ConvertResult = pipeline.ConvertResult


@pytest.fixture(scope="module")
def humanoid():
    return read_character_gltf(HUMANOID).skeleton


@pytest.fixture(scope="module")
def solved(humanoid) -> tuple[ConvertResult, ConvertResult]:
    sketch = read_sketch(TRACK)
    exact = pipeline.convert_sketch(sketch, humanoid)
    return exact, pipeline.convert_sketch(sketch, humanoid, ConvertOptions(solver="optimize"))


def _key_errors(result: ConvertResult, skeleton) -> list[tuple[float, float, float]]:
    """Each key's own line at its key frame: the worst angle (degrees) and relative length
    error of its matched segments, and its root's distance from the stroke (pixels)."""
    planned = result.lines[0]
    positions = joint_positions(skeleton, result.clip)
    out = []
    for key in planned.track.keys:
        line = key.line
        s = pipeline.line_parameters(line, DEFAULT_LINE_SAMPLES)
        drawn = pipeline.key_line_points(key.stroke, line, s)[joint_samples(line, s)]
        frame = _key_frame(result, key.time)
        pixels = planned.view.project(positions[frame][[g[0] for g in line.groups]])
        error = matched_segment_errors(line, pixels, drawn)
        out.append((error.angle_deg, error.length_rel, error.root_px))
    return out


def _span_errors(result: ConvertResult, skeleton) -> list[tuple[float, float, float]]:
    """Strictly between each two keys, the worst error of the bones both keys match on the
    interpolated shared line, over the frames there."""
    planned = result.lines[0]
    motion = pipeline.track_motion(planned, skeleton, DEFAULT_LINE_SAMPLES, (0.5, 2.0), None)
    positions = joint_positions(skeleton, result.clip)
    times = result.clip.times
    out = []
    for k, span in enumerate(motion.spans):
        t0, t1 = planned.track.keys[k].time, planned.track.keys[k + 1].time
        frames = np.flatnonzero((times > t0 + 1e-3) & (times < t1 - 1e-3))
        targets = span_points(motion, k, times[frames])
        worst = np.zeros(3)
        for i, frame in enumerate(frames):
            pixels = planned.view.project(positions[frame][[g[0] for g in span.line.groups]])
            error = matched_segment_errors(span.line, pixels, targets[i])
            worst = np.maximum(worst, (error.angle_deg, error.length_rel, error.root_px))
        out.append(tuple(worst.tolist()))
    return out


def _smoothness(result: ConvertResult, skeleton) -> float:
    """Eq 4.4 on a clip with the optimiser's weights, over every joint the track turns."""
    options = OptimizeOptions()
    joints = sorted({seg.joint for key in result.lines[0].track.keys for seg in key.line.segments})
    root = skeleton.ancestors(result.lines[0].line.root)[-1]
    return smoothness_energy(
        result.clip.rotations,
        joint_positions(skeleton, result.clip)[:, root],
        result.clip.times,
        joints,
        rotation_weight=options.smoothness_weight,
        root_weight=options.root_smoothness_weight,
        height=float(np.ptp(skeleton.rest_positions()[:, 1])),
    )


def _turn_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle (degrees) between local rotations ``a`` and ``b`` ``(…, 4)``."""
    dot = np.abs(np.sum(a * b, axis=-1))
    return np.degrees(2.0 * np.arccos(np.minimum(dot, 1.0)))


def test_the_solver_sees_each_key_line_and_each_shared_line_in_their_frames(humanoid) -> None:
    """A track is handed over as its keys' lines then its shared lines, all on the keys'
    2N − 1 nodes and owned by the track: in every frame exactly one of them holds (its key
    at the key's frame, weighted as its frame and the time nearer to it than to its
    neighbours, 0.6 s inside, 0.3 s at the ends, where the frame weighs half; the shared
    line strictly between two keys)."""
    result = pipeline.convert_sketch(read_sketch(TRACK), humanoid)
    planned = result.lines[0]
    motion = pipeline.track_motion(planned, humanoid, DEFAULT_LINE_SAMPLES, (0.5, 2.0), None)
    times = result.clip.times
    lines = solver_lines([planned], [], times, tracks={0: motion})
    keys = planned.track.keys
    assert [sl.line for sl in lines] == [k.line for k in keys] + [s.line for s in motion.spans]
    assert all(sl.owner == 0 and not sl.remap and sl.twist is None for sl in lines)
    assert all(np.array_equal(sl.nodes, lines[0].nodes) for sl in lines)
    assert np.allclose(lines[0].nodes, np.arange(9) * 0.3)  # keys 0.6 s apart: 2·5 − 1
    on = np.array([sl.frames > 0 for sl in lines])
    assert np.all(on.sum(axis=0) == 1)
    states = track_states(planned.track.times, times)
    for k in range(len(keys)):
        frame = int(np.flatnonzero(states == 2 * k)[0])
        assert on[k].tolist() == (states == 2 * k).tolist()
        assert lines[k].frames[frame] == pytest.approx(19.0)  # (1/30 + 0.6) / (1/30)
        assert np.array_equal(lines[k].points[frame], motion.points[k])
    for k in range(len(motion.spans)):
        assert on[len(keys) + k].tolist() == (states == 2 * k + 1).tolist()
        assert np.all(lines[len(keys) + k].frames[on[len(keys) + k]] == 1.0)


def test_each_key_keeps_its_own_line_at_its_time(solved, humanoid) -> None:
    """At its key frame each key's own body line (``Ω(t_k)``) stays within 0.5° and 1 % of
    its drawn key on every segment it matches (the root within a pixel), having moved off
    the exact solution, which matches it exactly."""
    exact, optimized = solved
    report = optimized.optimized
    assert report is not None and [s.name for s in report.steps] == ["planar"]
    errors = np.array(_key_errors(optimized, humanoid))
    assert errors[:, 0].max() < 0.5 and errors[:, 1].max() < 0.01 and errors[:, 2].max() < 1.0
    assert errors[:, 0].max() > 1e-3
    assert np.array(_key_errors(exact, humanoid))[:, 0].max() < 1e-9


def test_the_shared_bones_follow_the_shared_line_between_keys(solved, humanoid) -> None:
    """Strictly between keys the bones both keys match (``Ω(t_k) ∩ Ω(t_{k+1})``) stay
    within 0.5° and 1 % of the interpolated shared line in every frame."""
    _, optimized = solved
    errors = np.array(_span_errors(optimized, humanoid))
    assert errors.shape == (4, 3)
    assert errors[:, 0].max() < 0.5 and errors[:, 1].max() < 0.01 and errors[:, 2].max() < 1.0


def test_it_lowers_the_space_time_smoothness_of_the_exact_track(solved, humanoid) -> None:
    """Eq 4.4 over every joint the track turns, measured on the two clips: the optimiser's
    is at most 70 % of the exact path's (whose eased joints stop at every key)."""
    exact, optimized = solved
    assert _smoothness(optimized, humanoid) < 0.7 * _smoothness(exact, humanoid)


def test_no_joint_turns_faster_than_the_exact_paths_bound(solved, humanoid) -> None:
    """The exact path's speed bound (tests/test_tracks.py): twice the largest key-to-key
    turn along the smoothstep's steepest slope over the frames between keys. No joint of
    the optimised clip turns faster in any frame, nor faster than the exact clip's fastest
    turn: nothing pops where a joint joins or leaves the line."""
    exact, optimized = solved
    frames = [int(np.argmin(np.abs(exact.clip.times - t))) for t in exact.lines[0].track.times]
    rotations = exact.clip.rotations
    asked = max(
        _turn_deg(rotations[a], rotations[b]).max()
        for a, b in zip(frames[:-1], frames[1:], strict=True)
    )
    between = min(b - a for a, b in zip(frames[:-1], frames[1:], strict=True))
    bound = 2.0 * 1.5 * asked / between
    turns = fast_turns(optimized.clip.rotations, range(humanoid.n_joints))
    exact_turns = fast_turns(exact.clip.rotations, range(humanoid.n_joints))
    assert turns.max() <= bound and turns.max() <= exact_turns.max(), turns.max()


def test_a_joint_far_from_the_keys_it_is_on_follows_the_exact_ease(humanoid) -> None:
    """The shoulders are on the last two keys' lines only. At the first frame, 1.2 s before
    they join the line, the loose pull keeps them within 2° of the exact path's rest pose;
    without it (smoothness alone carries them) they are held raised, at their pose at the
    key they join at, more than 20° from it."""
    sketch = read_sketch(TRACK)
    exact = pipeline.convert_sketch(sketch, humanoid)
    shoulders = [humanoid.names.index(f"mixamorig:{s}Shoulder") for s in ("Left", "Right")]
    gaps = {}
    for weight in (OptimizeOptions().loose_weight, 0.0):
        options = ConvertOptions(solver="optimize", optimize=OptimizeOptions(loose_weight=weight))
        got = pipeline.convert_sketch(sketch, humanoid, options)
        gaps[weight] = _turn_deg(
            got.clip.rotations[0, shoulders], exact.clip.rotations[0, shoulders]
        )
    assert gaps[OptimizeOptions().loose_weight].max() < 2.0
    assert gaps[0.0].max() > 20.0


def test_a_line_rooted_on_a_track_is_solved_with_it() -> None:
    """The dragon's wing line, rooted on the spine its track turns (tests/test_tracks.py),
    solved with the track: the track keeps the spine, the wing follows its own line within
    0.5° in every frame."""
    dragon = read_character_gltf(DRAGON).skeleton
    result = _convert(_dragon_doc(), dragon, stretch_limits=None, solver="optimize")
    assert result.optimized is not None and result.warnings == ()
    wing = result.lines[1]
    assert result.pose.claimed[dragon.names.index("Spine3")] == 0
    targets = pipeline.build_dynamic_lines(
        [wing], result.clip.times, line_samples=DEFAULT_LINE_SAMPLES
    )
    rotated = {j for j, line in result.pose.claimed.items() if line == 1}
    positions = joint_positions(dragon, result.clip)
    for frame in range(result.clip.n_frames):
        pixels = wing.view.project(positions[frame][[g[0] for g in wing.line.groups]])
        error = matched_segment_errors(
            wing.line, pixels, targets[0].at(wing.line.s)[frame], primary=False, rotated=rotated
        )
        assert error.angle_deg < 0.5 and error.length_rel < 0.01


def test_convert_is_the_same_bytes_every_run_and_valid_gltf(tmp_path, gltf_validator) -> None:
    """``convert --solver optimize`` on the track: exit 0, the solve printed (no fit error
    against lines that change), the same bytes twice, a glTF the validator passes."""
    written = []
    for attempt in (1, 2):
        out = tmp_path / f"track_{attempt}.glb"
        args = ["convert", str(TRACK), "-c", str(HUMANOID), "-o", str(out), "--solver", "optimize"]
        result = CliRunner().invoke(cli, args, catch_exceptions=False)
        assert result.exit_code == 0, result.output
        assert "solver optimize: planar" in result.output
        assert "fit error: not measured on tracks (their body lines change)" in result.output
        written.append(out.read_bytes())
    assert written[0] == written[1]
    assert gltf_validator.error_codes(tmp_path / "track_1.glb") == {}
