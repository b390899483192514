"""The dynamic line of action: a 2D parametric surface ``x(s, t)`` on the canvas (§5.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DynamicLine:
    """``x(s, t)`` sampled at line parameters ``s`` and output times.

    Attributes
    ----------
    s : (S,) float, increasing in [0, 1]
    points : (T, S, 2) float, canvas pixels
    twist : (T, S) float, radians (the twist field γ(s, t); zero without twist cans)
    """

    s: FloatArray
    points: FloatArray
    twist: FloatArray

    def __post_init__(self) -> None:
        for name in ("s", "points", "twist"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.points.ndim != 3 or self.points.shape[1:] != (self.s.shape[0], 2):
            raise ValueError("points must be (T, S, 2) with S = len(s)")
        if self.twist.shape != self.points.shape[:2]:
            raise ValueError("twist must be (T, S)")

    def at(self, s: FloatArray) -> FloatArray:
        """Points ``(T, Q, 2)`` at line parameters ``s (Q,)`` (linear along the line; exact
        at the sampled parameters)."""
        q = np.asarray(s, dtype=np.float64)
        idx = np.clip(np.searchsorted(self.s, q, side="right") - 1, 0, len(self.s) - 2)
        span = self.s[idx + 1] - self.s[idx]
        w = np.where(span > 0, (q - self.s[idx]) / np.where(span > 0, span, 1.0), 0.0)
        w = np.clip(w, 0.0, 1.0)[None, :, None]
        return self.points[:, idx] * (1.0 - w) + self.points[:, idx + 1] * w
