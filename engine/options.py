"""Options of the pipeline steps: frozen dataclasses, their defaults in one place."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .clip import STRETCH_MODES, STRETCH_TRANSLATE
from .sketch import MAPPINGS, BodyLineRef
from .tolerances import DEFAULT_STRETCH_LIMITS

DEFAULT_FPS = 30.0
#: The solvers ``convert`` offers: the exact matcher (§5.4.1, the default) and the space-time
#: optimiser of chapters 3–4 (:mod:`sketchanim.engine.optimize`).
SOLVER_EXACT = "exact"
SOLVER_OPTIMIZE = "optimize"
SOLVERS = (SOLVER_EXACT, SOLVER_OPTIMIZE)
#: Uniform samples along a key line (the body line's joint parameters are added to them).
DEFAULT_LINE_SAMPLES = 129


#: ``remap(loa (M, 2), bones (G, 2), s0 (G,)) -> s (G,)``: a line's joint parameters
#: re-solved from its line of action (from its ``from`` end) and its projected joints in line
#: order at one frame, starting from ``s0`` (the ICP mapping of eq 3.3).
Remap = Callable[
    [NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]
]


@dataclass(frozen=True)
class OptimizeOptions:
    """Weights and stopping rules of ``--solver optimize``.

    Every term is an integral over the clip's time (seconds): line positions in units of
    the line's projected length, tangents as unit vectors, rotations in radians, the root
    and contact positions in character heights.

    Attributes
    ----------
    position_weight : float
        ``w_x`` of eq 3.2.
    tangent_weight : float
        ``w_∂`` of eq 3.2: larger than ``w_x``, the soft form of the hard tangent
        constraint of eq 3.1 (§3.3).
    smoothness_weight : float
        Eq 4.4's rotation term, per joint: ``∫ |ω|² dt`` against the line terms. Its square
        root is about the time (seconds) over which the motion is smoothed.
    root_smoothness_weight : float
        Eq 4.4's root term.
    twist_weight : float
        Eq 4.5.
    contact_weight, contact_orientation_weight : float
        ``w_x`` and ``w_q`` of eq 4.6 (stiff: a pinned foot should not slide).
    planar_weight : float
        The 3D step's pull towards the planar solve (``∫ |φ|² dt``, radians), which decides
        what no other term does: a bone's spin about itself, a knee's swing about the line
        from hip to foot.
    loose_weight : float
        The planar step's pull of a track's joints outside ``Ω(t)`` (§4.3; those joining or
        leaving the line) towards the exact track solution (``∫ |θ − θ_exact|² dt``,
        radians, reported with the planar term): against the smoothness weight, its square
        root over the smoothness weight's is about the time (seconds, 0.32 s) over which
        such a joint's ease is smoothed.
    pin_node_spacing : float
        Seconds: inside a pin's frames, the joints freed to hold it (a foot and the two bones
        above it) have nodes at most this far apart, so the limb can hold the foot still
        while the body above moves on its own spline.
    max_evaluations : int
        Evaluations of the objective per step at most.
    tolerance : float
        ``least_squares``' ``ftol``, ``xtol`` and ``gtol``.
    remap : Remap or None
        Re-solves each line's mapping between planar rounds (ICP, eq 3.3); None keeps the
        rest-pose mapping (DESIGN.md "Mapping").
    remap_rounds : int
        Planar solves after the first, each after a re-mapping (with ``remap``).
    """

    position_weight: float = 1.0
    tangent_weight: float = 10.0
    smoothness_weight: float = 1e-4
    root_smoothness_weight: float = 1e-4
    twist_weight: float = 1.0
    contact_weight: float = 1e4
    contact_orientation_weight: float = 1e2
    planar_weight: float = 1e-4
    loose_weight: float = 1e-3
    pin_node_spacing: float = 1.0 / 16.0
    max_evaluations: int = 100
    tolerance: float = 1e-6
    remap: Remap | None = None
    remap_rounds: int = 0


@dataclass(frozen=True)
class ConvertOptions:
    """How ``convert`` turns a sketch into a clip.

    Attributes
    ----------
    fps : float or None
        Output frame rate; None takes the stroke file's ``fps``, else 30.
    stretch : ``"translate"``, ``"scale"`` or ``"off"``
        How squash and stretch is written (see :mod:`sketchanim.engine.clip`).
    preserve_volume : bool
        With ``stretch="scale"``, scale ``1/√k`` across a bone stretched by ``k``.
    default_view : str or None
        The view of strokes that name none (None: ``front``).
    line_samples : int
        Uniform samples along each key line before interpolation.
    default_body_line : BodyLineRef or None
        The body line of strokes that name none (None: ``"auto"``, the nearest maximal
        chain) — stroke formats without body lines (Quick, Draw!, InkML) rely on it.
    stretch_limits : (lo, hi) or None
        Each body line's length within ``[lo, hi]`` times its projected rest length,
        applied smoothly (:mod:`sketchanim.engine.stretch_limits`); None: no limits.
    mapping : ``"arc-length"``, ``"icp"`` or None
        The mapping of key strokes whose file says none (``convert --mapping``); a line
        with a reference stroke keeps the reference's. None: arc length.
    solver : ``"exact"`` or ``"optimize"``
        The exact matcher, or the space-time optimiser started from its solution.
    optimize : OptimizeOptions
        The optimiser's weights and stopping rules (``solver="optimize"``).
    """

    fps: float | None = None
    stretch: str = STRETCH_TRANSLATE
    preserve_volume: bool = False
    default_view: str | None = None
    line_samples: int = DEFAULT_LINE_SAMPLES
    default_body_line: BodyLineRef | None = None
    stretch_limits: tuple[float, float] | None = DEFAULT_STRETCH_LIMITS
    mapping: str | None = None
    solver: str = SOLVER_EXACT
    optimize: OptimizeOptions = field(default_factory=OptimizeOptions)

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}")
        if self.stretch not in STRETCH_MODES:
            raise ValueError(f"stretch must be one of {STRETCH_MODES}")
        if self.fps is not None and not self.fps > 0:
            raise ValueError("fps must be positive")
        if self.line_samples < 2:
            raise ValueError("line_samples must be at least 2")
        if self.stretch_limits is not None:
            lo, hi = self.stretch_limits
            if not 0 < lo < 1 < hi:
                raise ValueError("stretch limits must be 0 < lo < 1 < hi")
        if self.mapping is not None and self.mapping not in MAPPINGS:
            raise ValueError(f"mapping must be one of {MAPPINGS}")
