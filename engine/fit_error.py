"""How closely a clip follows the lines of action it was made from: per matched segment and
frame, the angle between the projected bone and the line's chord over it, and the relative
error of its projected length; and how far the primary line's root is from its stroke.

The same measure serves both solvers (``convert --solver``'s report and the solver
benchmark): the exact matcher's error is zero up to rounding wherever it can match
(DESIGN.md "Mapping"), the optimiser's is what its smoothness and 3D terms cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .clip import Clip
from .matcher import LineTargets, assign_segments
from .skeleton import Skeleton, world_matrices
from .tolerances import ZERO_LENGTH_PX

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FitError:
    """Errors against the lines of action over every matched segment and frame.

    Attributes
    ----------
    angle_deg_max, angle_deg_mean : float
        Angle between each projected bone and its chord on the line, degrees.
    length_max, length_mean : float
        ``| |projected bone| / |chord| − 1 |``.
    root_px_max, root_px_mean : float
        Distance of the primary line's root from its stroke, pixels.
    segments : int
        Matched segments measured (each over every frame).
    """

    angle_deg_max: float
    angle_deg_mean: float
    length_max: float
    length_mean: float
    root_px_max: float
    root_px_mean: float
    segments: int


def fit_error(skeleton: Skeleton, clip: Clip, targets: Sequence[LineTargets]) -> FitError:
    """The clip's :class:`FitError` against ``targets`` (the lines as the solvers took
    them, primary first)."""
    world = world_matrices(skeleton, clip.rotations, clip.translations, clip.scales)
    positions = world[..., :3, 3]
    claims = assign_segments([t.line for t in targets])
    angles: list[FloatArray] = []
    lengths: list[FloatArray] = []
    for index, seg in claims.values():
        if seg.degenerate:
            continue
        target = targets[index]
        got = target.view.project(positions[:, seg.child]) - target.view.project(
            positions[:, seg.joint]
        )
        want = target.points[:, seg.child_group] - target.points[:, seg.parent_group]
        n_want = np.linalg.norm(want, axis=-1)
        seen = n_want > ZERO_LENGTH_PX
        cross = got[:, 0] * want[:, 1] - got[:, 1] * want[:, 0]
        angle = np.degrees(np.abs(np.arctan2(cross, np.sum(got * want, axis=-1))))
        angles.append(angle[seen])
        lengths.append(np.abs(np.linalg.norm(got, axis=-1)[seen] / n_want[seen] - 1.0))
    primary = targets[0]
    root_px = np.linalg.norm(
        primary.view.project(positions[:, primary.line.root])
        - primary.points[:, primary.line.root_group],
        axis=-1,
    )
    angle_all = np.concatenate(angles) if angles else np.zeros(0)
    length_all = np.concatenate(lengths) if lengths else np.zeros(0)
    return FitError(
        angle_deg_max=float(angle_all.max(initial=0.0)),
        angle_deg_mean=float(angle_all.mean()) if len(angle_all) else 0.0,
        length_max=float(length_all.max(initial=0.0)),
        length_mean=float(length_all.mean()) if len(length_all) else 0.0,
        root_px_max=float(root_px.max(initial=0.0)),
        root_px_mean=float(root_px.mean()) if len(root_px) else 0.0,
        segments=len(angles),
    )
