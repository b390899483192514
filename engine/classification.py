"""What each stroke is: a key line or a space-time curve, and how a curve moves (§5.1).

- ``key`` strokes are key lines; ``space-time`` strokes are curves.
- ``auto`` strokes are curves when they hold a cusp or a loop, or when they are much longer
  than their body line (more than :data:`LONG_STROKE_RATIO` times its projected rest
  length); otherwise they are key lines. Without a body line to compare with (``classify``
  run without a character), an ``auto`` stroke without ``key_time`` is a curve.
- A curve is a ``path`` when it has neither cusp nor loop; otherwise its hops (split at the
  cusps) are ``bounce``\\ s, or ``roll``\\ s when they hold a loop. A stroke's ``behaviour``
  overrides: ``roll`` on a stroke without a loop falls back to ``bounce``, with a warning.
"""

from __future__ import annotations

from dataclasses import dataclass

from .analysis import (
    BOUNCE,
    PATH,
    ROLL,
    AnalysisOptions,
    Hop,
    StrokeAnalysis,
    analyse_stroke,
    split_hops,
)
from .sketch import AUTO, KEY, SPACE_TIME, Stroke
from .strokes import clean_timed_stroke, polyline_length
from .tolerances import LONG_STROKE_RATIO


@dataclass(frozen=True)
class StrokeClassification:
    """How a stroke will be used.

    Attributes
    ----------
    stroke : Stroke
        The stroke, cleaned for its use (timed cleaning for a curve).
    kind : ``"key"`` or ``"space-time"``
    hops : tuple of Hop
        The curve's hops (empty for a key line).
    analysis : StrokeAnalysis or None
        The events found (None for a ``key`` stroke).
    reason : str
        Why ``auto`` chose what it chose ("" otherwise).
    warnings : tuple of str
    """

    stroke: Stroke
    kind: str
    hops: tuple[Hop, ...] = ()
    analysis: StrokeAnalysis | None = None
    reason: str = ""
    warnings: tuple[str, ...] = ()

    @property
    def behaviours(self) -> tuple[str, ...]:
        return tuple(h.behaviour for h in self.hops)

    @property
    def summary(self) -> str:
        """``key``, ``path``, ``bounce`` (all hops bounce), ``roll``, or the hop sequence."""
        if self.kind == KEY:
            return KEY
        names = self.behaviours
        if len(set(names)) == 1:
            return names[0]
        return "+".join(names)


def classify_stroke(
    stroke: Stroke,
    *,
    body_length_px: float | None = None,
    options: AnalysisOptions | None = None,
) -> StrokeClassification:
    """Classify one stroke (already validated by :func:`clean_stroke`'s rules).

    ``body_length_px`` is the projected rest length of its body line in its view, when
    known: ``auto`` compares the stroke with it.
    """
    if stroke.kind == KEY:
        return StrokeClassification(stroke, KEY)
    timed = clean_timed_stroke(stroke)
    analysis = analyse_stroke(timed.points, timed.times, options)
    reason = ""
    if stroke.kind == AUTO and stroke.behaviour is None:
        if analysis.cusps or analysis.loops:
            reason = "it holds cusps or loops"
        else:
            length = polyline_length(timed.points)
            if body_length_px is not None and length > LONG_STROKE_RATIO * body_length_px:
                reason = f"it is {length / body_length_px:.1f} times longer than its body line"
            elif body_length_px is None and stroke.key_time is None:
                reason = "it has no key_time"
            else:
                why = (
                    f"it is {length / body_length_px:.1f} times its body line's length"
                    if body_length_px
                    else "it has a key_time"
                )
                return StrokeClassification(stroke, KEY, reason=f"{why}, with no cusp or loop")
    elif stroke.kind == AUTO:
        reason = f"its behaviour is {stroke.behaviour!r}"
    elif stroke.kind != SPACE_TIME:
        raise ValueError(
            f"classify_stroke takes key, space-time and auto strokes, not {stroke.kind}"
        )
    warnings: tuple[str, ...] = ()
    behaviour = stroke.behaviour
    if behaviour == ROLL and not analysis.loops:
        warnings = (
            f"{stroke.where}: behaviour 'roll' but the stroke closes no loop; it bounces instead",
        )
        behaviour = BOUNCE
    hops = split_hops(analysis, behaviour)
    assert hops and all(h.behaviour in (PATH, BOUNCE, ROLL) for h in hops)
    return StrokeClassification(timed, SPACE_TIME, hops, analysis, reason, warnings)
