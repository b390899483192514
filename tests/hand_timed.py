"""Hand-timed space-time strokes on the fixture characters, and the transforms that must not
change what they animate (issue 9).

A stroke is drawn as a pen draws it: a sequence of hops (bounces, and rolls holding one or
several loops) between contacts, each hop traced with a bell-shaped, minimum-jerk speed
(slowing to a stop into each cusp), a dwell at each contact (0–0.15 s), pen jitter
(0.3–1 px) and sampling at 60–240 Hz, sometimes with a hook at either end. The same
geometry is also traced at constant pen speed (no dwell), which separates what the timing
breaks from what the geometry does.

Geometry is in units of the body line's projected rest length ``L`` in the character's
view (:func:`sketchanim.engine.body_line.plan_body_line`): hops 1.2–3 ``L`` long, unequal,
taking off at 30–70° (a quarter of them vertically, as half-ellipses), loops of diameter
0.4–1.6 ``L`` (smaller and larger than the body), up to five of them in a hop. The stroke
starts where the body's lower tip stands at rest and travels left or right.

Transforms (:func:`time_scaled`, :func:`space_scaled`) apply to any sketch, the fixtures'
too: a uniform change of drawing speed, and a uniform change of drawing size about the
canvas centre with the views zoomed by the same factor (so the stroke covers the same part
of the world, and a scale-free method animates it identically).

Deterministic for a given seed.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from sketchanim.engine.body_line import BodyLine, plan_body_line, resolve_path
from sketchanim.engine.character import Character
from sketchanim.engine.pipeline import resolve_views
from sketchanim.engine.sketch import SPACE_TIME, BodyLineRef, Sketch, Stroke
from sketchanim.engine.view import ORTHOGRAPHIC, View
from sketchanim.formats.gltf import read_character_gltf

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
sys.path.insert(0, str(FIXTURES))
from synthetic_strokes import ellipse_hop, end_hook, loops_hop, parabola_hop  # noqa: E402

RATES_HZ = (60.0, 90.0, 120.0, 144.0, 200.0, 240.0)
#: Dense points per hop of the intended curve (and per loop in it).
POINTS_PER_HOP = 240
POINTS_PER_LOOP = 160


@dataclass(frozen=True)
class Rig:
    """A fixture character and the body line strokes are drawn for.

    ``view`` is a built-in framing: the default ``front`` except for the dragon, which
    faces the camera there (its head-to-tail line is seen nearly end-on) and is drawn from
    its ``right`` side.
    """

    file: str
    first: str
    last: str
    view: str = "front"


RIGS: dict[str, Rig] = {
    "lamp": Rig("lamp.glb", "Base", "HeadTip"),
    "worm": Rig("worm.glb", "Worm0", "Worm9"),
    "humanoid": Rig("humanoid.glb", "mixamorig:LeftFoot", "mixamorig:Head"),
    "dragon": Rig("dragon.glb", "HeadTip", "Tail7", view="right"),
    # third-party rigs of ../shared/characters (``shared:`` files)
    "cesium": Rig("shared:CesiumMan.glb", "leg_joint_L_5", "Skeleton_neck_joint_2"),
    "robot": Rig("shared:RobotExpressive.glb", "Foot.L", "Head"),
    "figure": Rig("shared:RiggedFigure.glb", "leg_joint_L_5", "neck_joint_2"),
    "fox": Rig("shared:Fox.glb", "b_LeftFoot02_018", "b_Head_05", view="right"),
    "cesium-usd": Rig("shared:CesiumMan.usdz", "leg_joint_L_5", "Skeleton_neck_joint_2"),
    "cmu-bvh": Rig("shared:cmu_walk_cgspeed.bvh", "LeftToeBase_End", "Head_End"),
    "figure-usd": Rig("shared:RiggedFigure.usdz", "leg_joint_L_5", "neck_joint_2"),
    # the Khronos and OpenUSD sample rigs: one bone, or a short chain lying along the
    # view's horizontal (or, for the arm, pointing at the front camera: drawn from the side)
    "simple": Rig("shared:RiggedSimple.glb", "node_2", "node_3"),
    "simple-usd": Rig("shared:RiggedSimple.usdz", "Bone", "Bone_001"),
    "simple-skin": Rig("shared:SimpleSkin.gltf", "node_1", "node_2"),
    "arm": Rig("shared:openusd_skinnedArm.usda", "Shoulder", "Hand", view="right"),
    "two-bends": Rig("shared:openusd_twoBends.usda", "joint1", "joint4", view="top"),
    "bake-lbs": Rig("shared:openusd_bakeSkinning_lbs.usda", "joint1", "joint3"),
    "test-lbs": Rig("shared:openusd_skinning_test_lbs.usda", "joint1", "joint3"),
}
#: The rigs whose files come from ../shared/characters.
SHARED_RIGS = tuple(name for name, rig in RIGS.items() if rig.file.startswith("shared:"))


@cache
def character(name: str) -> Character:
    """A fixture character by file name (``lamp.glb``), or a shared one
    (``shared:CesiumMan.glb``, from ``../shared/characters``), read once."""
    if name.startswith("shared:"):
        from conftest import SHARED

        from sketchanim.formats.registry import read_character

        return read_character(SHARED / "characters" / name.removeprefix("shared:"))
    return read_character_gltf(FIXTURES / "characters" / name)


@dataclass(frozen=True)
class Placement:
    """Where strokes for a rig go: its view, its body line, the body's projected rest
    length ``body_px`` and the rest pixel of its lower tip (the first contact)."""

    rig: Rig
    view: View
    line: BodyLine
    body_px: float
    foot: np.ndarray


@cache
def placement(rig_name: str) -> Placement:
    rig = RIGS[rig_name]
    skeleton = character(rig.file).skeleton
    views, _ = resolve_views(Sketch(), skeleton, rig.view)
    view = views[rig.view]
    rest = skeleton.rest_positions()
    path = resolve_path(skeleton, BodyLineRef(from_joint=rig.first, to_joint=rig.last), {})
    line = plan_body_line(skeleton, path, view, rest)
    ends = view.project(rest[[line.joints[0], line.joints[-1]]])
    foot = ends[int(np.argmax(ends[:, 1]))]  # canvas y grows downwards
    return Placement(rig, view, line, float(line.projected_length), foot)


@dataclass(frozen=True)
class HandTimed:
    """A generated stroke: the intended hops, the pen's samples, and the same geometry at
    constant speed.

    Attributes
    ----------
    rig : str
        A key of :data:`RIGS`.
    label : tuple of str
        Hop behaviours in order (``bounce`` or ``roll``).
    loops : tuple of int
        Loops drawn in each hop (0 for a bounce).
    spans : tuple of float
        Each hop's length in body lengths.
    takeoffs_deg : tuple of float
        Each hop's take-off angle above the ground (90 for a half-ellipse).
    dwells : tuple of float
        Seconds the pen rests at each contact.
    points, times : (N, 2) pixels, (N,) seconds
        The pen's samples, hand-timed.
    constant_points, constant_times :
        The same curve traced at constant speed over the same duration, no dwell.
    rate_hz, jitter_px : float
    hooks : str
        ``""``, ``"start"`` or ``"end"``: where a hook was drawn.
    """

    rig: str
    label: tuple[str, ...]
    loops: tuple[int, ...]
    spans: tuple[float, ...]
    takeoffs_deg: tuple[float, ...]
    dwells: tuple[float, ...]
    points: np.ndarray
    times: np.ndarray
    constant_points: np.ndarray
    constant_times: np.ndarray
    rate_hz: float
    jitter_px: float
    hooks: str = ""

    @property
    def name(self) -> str:
        hops = "+".join(
            b if n <= 1 else f"{b}x{n}" for b, n in zip(self.label, self.loops, strict=True)
        )
        return f"{self.rig}:{hops}"

    def sketch(self, *, constant_speed: bool = False, fps: float | None = None) -> Sketch:
        """The stroke as a one-stroke sketch on its rig's body line and view."""
        place = placement(self.rig)
        pts, times = (
            (self.constant_points, self.constant_times)
            if constant_speed
            else (self.points, self.times)
        )
        stroke = Stroke(
            id="hand",
            kind=SPACE_TIME,
            points=pts,
            times=times,
            view=place.view.name,
            body_line=BodyLineRef(from_joint=place.rig.first, to_joint=place.rig.last),
            # One hop has no cusp: geometrically a path, so it says what it is.
            behaviour="bounce" if self.label == ("bounce",) else None,
        )
        return Sketch(strokes=(stroke,), views={place.view.name: place.view}, fps=fps)


def minimum_jerk(tau: np.ndarray) -> np.ndarray:
    """Progress ``10τ³ − 15τ⁴ + 6τ⁵`` of a minimum-jerk reach: a bell-shaped speed, zero at
    both ends (Flash and Hogan's model of a hand's point-to-point movement)."""
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _arc(curve: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])


def _along(curve: np.ndarray, arc: np.ndarray, at: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(at, arc, curve[:, 0]), np.interp(at, arc, curve[:, 1])], axis=1)


def _sample_times(rng: np.random.Generator, duration: float, rate_hz: float) -> np.ndarray:
    """A tablet's clock: ``rate_hz`` samples a second with a little timing noise, first and
    last at 0 and ``duration``, non-decreasing."""
    times = np.append(np.arange(0.0, duration, 1.0 / rate_hz), duration)
    times[1:-1] += rng.normal(0.0, 0.08 / rate_hz, len(times) - 2)
    return np.maximum.accumulate(np.clip(times, 0.0, duration))


def hand_timed(
    rng: np.random.Generator,
    rig: str,
    label: tuple[str, ...],
    *,
    loops: tuple[int, ...] | None = None,
    rate_hz: float | None = None,
    jitter_px: float | None = None,
    hooks: bool = False,
    shallow: bool = False,
) -> HandTimed:
    """A hand-timed stroke of ``label``'s hops on ``rig`` (see the module docstring).

    ``loops`` gives the loops of each hop (default: one per roll); ``shallow`` makes every
    bounce take off at 30–40°; unset ``rate_hz`` and ``jitter_px`` are drawn from 60–240 Hz
    and 0.3–1 px.
    """
    place = placement(rig)
    body = place.body_px
    loops = loops or tuple(1 if b == "roll" else 0 for b in label)
    rate_hz = rate_hz or float(rng.choice(RATES_HZ))
    jitter_px = jitter_px if jitter_px is not None else float(rng.uniform(0.3, 1.0))
    direction = 1.0 if rng.random() < 0.6 else -1.0

    pieces: list[np.ndarray] = []
    spans, takeoffs, durations = [], [], []
    start = place.foot.copy()
    for behaviour, n_loops in zip(label, loops, strict=True):
        span = float(rng.uniform(1.2, 3.0))
        end = start + np.array([direction * span * body, rng.uniform(-0.05, 0.05) * body])
        steep = behaviour == "bounce" and not shallow and rng.random() < 0.25
        angle = 90.0 if steep else float(rng.uniform(30.0, 40.0 if shallow else 70.0))
        height = span * body * (rng.uniform(0.3, 0.6) if steep else np.tan(np.radians(angle)) / 4)
        n = POINTS_PER_HOP + POINTS_PER_LOOP * n_loops
        if behaviour == "roll":
            radius = float(rng.uniform(0.2, 0.8)) * body
            height = max(height, 1.2 * radius)  # the loops stay above the ground
            piece, _ = loops_hop(start, end, height, radius, n, loops=n_loops)
        else:
            piece = (ellipse_hop if steep else parabola_hop)(start, end, height, n)
        pieces.append(piece)
        spans.append(span)
        takeoffs.append(angle)
        durations.append(float(rng.uniform(0.35, 0.7)) * (1.0 + 0.35 * n_loops))
        start = end
    dwells = [float(rng.uniform(0.0, 0.15)) for _ in label[1:]]

    # The pen's clock: hop k runs over [t0, t0 + T_k] along its own arc with minimum-jerk
    # progress; between hops it rests on the contact for the dwell.
    pauses = [*dwells, 0.0]
    bounds = np.cumsum(np.column_stack([durations, pauses]).ravel())  # hop ends, pause ends
    total = float(bounds[-1])
    times = _sample_times(rng, total, rate_hz)
    phase = np.minimum(np.searchsorted(bounds, times, side="right"), len(bounds) - 1)
    hop = phase // 2
    starts = np.concatenate([[0.0], bounds[1::2]])[hop]
    tau = np.clip((times - starts) / np.asarray(durations)[hop], 0.0, 1.0)
    tau[phase % 2 == 1] = 1.0  # resting on the contact
    points = np.empty((len(times), 2))
    for k, piece in enumerate(pieces):
        arc = _arc(piece)
        points[hop == k] = _along(piece, arc, minimum_jerk(tau[hop == k]) * arc[-1])
    curve = np.vstack([p if k == 0 else p[1:] for k, p in enumerate(pieces)])
    arc = _arc(curve)
    constant_times = _sample_times(rng, total, rate_hz)
    constant_points = _along(curve, arc, constant_times / total * arc[-1])

    where = ""
    if hooks:
        where = "start" if rng.random() < 0.5 else "end"
        flick_time = float(rng.uniform(0.04, 0.08))
        if where == "start":
            hook = end_hook(rng, curve[0], curve[8] - curve[0])[:-1]
            hook_times = np.linspace(0.0, flick_time, len(hook) + 1)[:-1]
            points = np.vstack([hook, points])
            times = np.concatenate([hook_times, times + flick_time])
            constant_points = np.vstack([hook, constant_points])
            constant_times = np.concatenate([hook_times, constant_times + flick_time])
        else:
            hook = end_hook(rng, curve[-1], curve[-9] - curve[-1])[-2::-1]
            hook_times = np.linspace(0.0, flick_time, len(hook) + 1)[1:]
            points = np.vstack([points, hook])
            times = np.concatenate([times, times[-1] + hook_times])
            constant_points = np.vstack([constant_points, hook])
            constant_times = np.concatenate([constant_times, constant_times[-1] + hook_times])
    points = points + rng.normal(0.0, jitter_px, points.shape)
    constant_points = constant_points + rng.normal(0.0, jitter_px, constant_points.shape)
    return HandTimed(
        rig,
        tuple(label),
        tuple(loops),
        tuple(spans),
        tuple(takeoffs),
        tuple(dwells),
        points,
        times,
        constant_points,
        constant_times,
        rate_hz,
        jitter_px,
        where,
    )


#: Bounce sequences and roll sequences (with the loops of each hop) the samples cycle
#: through: unequal hops come from the random spans.
BOUNCES: tuple[tuple[str, ...], ...] = (
    ("bounce", "bounce"),
    ("bounce", "bounce", "bounce"),
    ("bounce", "bounce", "bounce", "bounce"),
    ("bounce",),
)
ROLLS: tuple[tuple[tuple[str, ...], tuple[int, ...]], ...] = (
    (("roll",), (1,)),
    (("bounce", "roll"), (0, 3)),
    (("roll",), (2,)),
    (("bounce", "roll", "bounce"), (0, 1, 0)),
    (("roll", "roll"), (1, 1)),
    (("roll",), (5,)),
)


def sample(
    n: int, seed: int = 0, rigs: tuple[str, ...] = ("lamp", "worm", "humanoid")
) -> list[HandTimed]:
    """``n`` hand-timed strokes cycling over ``rigs``, alternating bounces and rolls (a
    third of the bounces shallow, 30–40°), a sixth of them with a hook at one end."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        rig = rigs[i % len(rigs)]
        k = i // len(rigs)
        if k % 2 == 0:
            label, loops = BOUNCES[(k // 2) % len(BOUNCES)], None
        else:
            label, loops = ROLLS[(k // 2) % len(ROLLS)]
        out.append(hand_timed(rng, rig, label, loops=loops, hooks=i % 6 == 5, shallow=k % 6 == 4))
    return out


# transforms ------------------------------------------------------------------------------


def time_scaled(sketch: Sketch, factor: float) -> Sketch:
    """The sketch drawn ``factor`` times slower (``0.5``: twice as fast): every sample
    time, key time and start scaled about 0. Clip time ``t`` of the original corresponds to
    ``factor · t``."""

    def scale(stroke: Stroke) -> Stroke:
        return dataclasses.replace(
            stroke,
            times=stroke.times * factor,
            key_time=None if stroke.key_time is None else stroke.key_time * factor,
            start=stroke.start * factor,
        )

    return dataclasses.replace(sketch, strokes=tuple(scale(s) for s in sketch.strokes))


def space_scaled(sketch: Sketch, factor: float, skeleton) -> Sketch:
    """The sketch drawn ``factor`` times larger about the canvas centre, every view (the
    built-in framings too) zoomed in by ``factor`` so each stroke covers the same part of
    the world: a scale-free conversion gives the same 3D motion. Orthographic views only
    (a perspective view's zoom is not a scale of the canvas about one point)."""
    views, _ = resolve_views(sketch, skeleton)
    centre = np.array(sketch.canvas) / 2.0
    zoomed = {}
    for name, view in views.items():
        if view.projection != ORTHOGRAPHIC:
            raise ValueError(f"space_scaled needs orthographic views; {name!r} is not")
        assert view.ortho_height is not None
        zoomed[name] = dataclasses.replace(view, ortho_height=view.ortho_height / factor)
    strokes = tuple(
        dataclasses.replace(s, points=centre + factor * (s.points - centre)) for s in sketch.strokes
    )
    return dataclasses.replace(sketch, strokes=strokes, views=zoomed)
