"""Options of the pipeline steps: frozen dataclasses, their defaults in one place."""

from __future__ import annotations

from dataclasses import dataclass

from .clip import STRETCH_MODES, STRETCH_TRANSLATE
from .sketch import MAPPINGS, BodyLineRef
from .stretch_limits import DEFAULT_STRETCH_LIMITS

DEFAULT_FPS = 30.0
#: Uniform samples along a key line (the body line's joint parameters are added to them).
DEFAULT_LINE_SAMPLES = 129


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
    """

    fps: float | None = None
    stretch: str = STRETCH_TRANSLATE
    preserve_volume: bool = False
    default_view: str | None = None
    line_samples: int = DEFAULT_LINE_SAMPLES
    default_body_line: BodyLineRef | None = None
    stretch_limits: tuple[float, float] | None = DEFAULT_STRETCH_LIMITS
    mapping: str | None = None

    def __post_init__(self) -> None:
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
