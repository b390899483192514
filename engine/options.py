"""Options of the pipeline steps: frozen dataclasses, their defaults in one place."""

from __future__ import annotations

from dataclasses import dataclass

from .clip import STRETCH_MODES, STRETCH_TRANSLATE
from .sketch import BodyLineRef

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
    """

    fps: float | None = None
    stretch: str = STRETCH_TRANSLATE
    preserve_volume: bool = False
    default_view: str | None = None
    line_samples: int = DEFAULT_LINE_SAMPLES
    default_body_line: BodyLineRef | None = None

    def __post_init__(self) -> None:
        if self.stretch not in STRETCH_MODES:
            raise ValueError(f"stretch must be one of {STRETCH_MODES}")
        if self.fps is not None and not self.fps > 0:
            raise ValueError("fps must be positive")
        if self.line_samples < 2:
            raise ValueError("line_samples must be at least 2")
