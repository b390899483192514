"""The animation clip every writer writes, and how a matched pose becomes one.

Squash and stretch (DESIGN.md "Writers"):

- ``translate`` (default): a bone's length changes by moving its child joint along the bone
  (the child's local translation). Exact joint positions in every format, no shear.
- ``scale``: the stretched joint also scales along its bone axis so rigidly weighted mesh
  parts stretch too (optionally volume-preserving, ``1/√k`` across), the inverse applied to
  its children. A parent's non-uniform scale shears a rotated child; the child's scale takes
  the diagonal of the inverse in its own frame, and the largest remaining shear is reported.
  Joint positions stay exact: every translation is re-solved against the scaled parents.
- ``off``: rest lengths (the matcher matched directions only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .matcher import MatchedPose
from .skeleton import Skeleton, translations_for_positions, world_matrices
from .tolerances import GRID_ROUNDING, MIN_SCALE, TIME_TOLERANCE, TINY
from .transforms import make_hemisphere_continuous, quaternions_to_matrices

FloatArray = NDArray[np.float64]

STRETCH_TRANSLATE = "translate"
STRETCH_SCALE = "scale"
STRETCH_OFF = "off"
STRETCH_MODES = (STRETCH_TRANSLATE, STRETCH_SCALE, STRETCH_OFF)


@dataclass(frozen=True)
class Clip:
    """Joint-local animation sampled at increasing times.

    Attributes
    ----------
    fps : float
        The frame rate the grid was sampled at.
    times : (T,) float, seconds, strictly increasing from 0
    rotations : (T, J, 4) float, xyzw, unit, hemisphere-continuous along T
    translations : (T, J, 3) float, metres
    scales : (T, J, 3) float
    joint_names : tuple of str, (J,)
    """

    fps: float
    times: FloatArray
    rotations: FloatArray
    translations: FloatArray
    scales: FloatArray
    joint_names: tuple[str, ...]

    def __post_init__(self) -> None:
        for name in ("times", "rotations", "translations", "scales"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        t, j = self.rotations.shape[:2]
        if self.times.shape != (t,):
            raise ValueError("times and rotations disagree on the number of frames")
        if self.translations.shape != (t, j, 3) or self.scales.shape != (t, j, 3):
            raise ValueError("translations and scales must be (T, J, 3)")
        if len(self.joint_names) != j:
            raise ValueError("joint_names must have one name per joint")
        if t > 1 and np.any(np.diff(self.times) <= 0):
            raise ValueError("clip times must increase strictly")
        for name in ("times", "rotations", "translations", "scales"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"clip {name} holds a non-finite value")

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if self.n_frames else 0.0


def sample_times(end: float, fps: float, extra: FloatArray | None = None) -> FloatArray:
    """Output times: the grid ``k / fps`` from 0 through ``end``, plus the ``extra`` times
    (key times) that are not on it. ``end = 0`` gives the single time 0.

    >>> sample_times(0.1, 30, np.array([0.05])).round(4).tolist()
    [0.0, 0.0333, 0.05, 0.0667, 0.1]
    """
    n = int(np.floor(end * fps + GRID_ROUNDING))
    grid = np.arange(n + 1) / fps
    times = grid
    if extra is not None and len(extra):
        extra = np.asarray(extra, dtype=np.float64)
        nearest = np.abs(extra[:, None] - grid[None, :]).min(axis=1)
        off = extra[nearest > TIME_TOLERANCE]
        if len(off):
            times = np.unique(np.concatenate([grid, off]))
            keep = np.concatenate([[True], np.diff(times) > TIME_TOLERANCE])
            times = times[keep]
    return times


@dataclass(frozen=True)
class ClipSample:
    """A clip's joint-local transforms at chosen times (see :func:`sample_clip`)."""

    times: FloatArray
    rotations: FloatArray
    translations: FloatArray
    scales: FloatArray


def sample_clip(clip: Clip, times: FloatArray) -> ClipSample:
    """``clip``'s local transforms at ``times`` (seconds, any order), held at its first and
    last frames outside its span: translations and scales interpolated linearly, rotations
    along the shortest arc (glTF's LINEAR sampler, USD's linear interpolation), through
    scipy's ``Rotation``. Times on a frame give that frame exactly.
    """
    at = np.asarray(times, dtype=np.float64).reshape(-1)
    n = clip.n_frames
    if n == 1 or len(at) == 0:
        pick = np.zeros(len(at), dtype=np.int64)
        return ClipSample(at, clip.rotations[pick], clip.translations[pick], clip.scales[pick])
    clamped = np.clip(at, clip.times[0], clip.times[-1])
    k = np.clip(np.searchsorted(clip.times, clamped, side="right") - 1, 0, n - 2)
    span = clip.times[k + 1] - clip.times[k]
    a = (clamped - clip.times[k]) / span
    on_next = a >= 1.0
    k = np.where(on_next, k + 1, k)
    a = np.where(on_next, 0.0, a)
    last = np.minimum(k + 1, n - 1)
    weight = a[:, None, None]
    translations = clip.translations[k] + weight * (clip.translations[last] - clip.translations[k])
    scales = clip.scales[k] + weight * (clip.scales[last] - clip.scales[k])
    n_joints = clip.rotations.shape[1]
    start = Rotation.from_quat(clip.rotations[k].reshape(-1, 4))
    end = Rotation.from_quat(clip.rotations[last].reshape(-1, 4))
    step = (start.inv() * end).as_rotvec() * np.repeat(a, n_joints)[:, None]
    rotations = (start * Rotation.from_rotvec(step)).as_quat().reshape(len(at), n_joints, 4)
    exact = a == 0.0
    rotations[exact] = clip.rotations[k[exact]]
    return ClipSample(at, rotations, translations, scales)


@dataclass(frozen=True)
class ClipReport:
    """What turning a pose into a clip lost: the largest shear ``--stretch scale`` leaves
    (degrees off square between a joint's world axes) and the joint where it is."""

    max_shear_deg: float = 0.0
    max_shear_joint: str | None = None


def pose_to_clip(
    skeleton: Skeleton,
    pose: MatchedPose,
    times: FloatArray,
    fps: float,
    *,
    stretch: str = STRETCH_TRANSLATE,
    preserve_volume: bool = False,
) -> tuple[Clip, ClipReport]:
    """The clip of a matched pose, with squash and stretch written the ``stretch`` way."""
    n_frames = pose.rotations.shape[0]
    rotations = pose.rotations
    translations = pose.translations
    scales = np.broadcast_to(np.asarray(skeleton.scales), (n_frames, skeleton.n_joints, 3))
    report = ClipReport()
    if stretch == STRETCH_SCALE and pose.stretched:
        translations, scales, report = _stretch_by_scale(
            skeleton, pose, preserve_volume=preserve_volume
        )
    quats = make_hemisphere_continuous(rotations, axis=0)
    clip = Clip(
        fps=float(fps),
        times=times,
        rotations=quats,
        translations=translations,
        scales=scales,
        joint_names=skeleton.names,
    )
    return clip, report


def _stretch_by_scale(
    skeleton: Skeleton, pose: MatchedPose, *, preserve_volume: bool
) -> tuple[FloatArray, FloatArray, ClipReport]:
    n_frames, n_joints = pose.rotations.shape[:2]
    rest_t = np.asarray(skeleton.translations)
    scales = np.empty((n_frames, n_joints, 3))
    scales[:] = skeleton.scales
    ones = np.ones((n_frames, n_joints, 3))
    targets = world_matrices(skeleton, pose.rotations, pose.translations, ones * skeleton.scales)
    goal = targets[:, :, :3, 3]

    factor = np.ones((n_frames, n_joints, 3))  # the stretch scale of each joint's own axes
    for parent, child in pose.stretched:
        axis_local = rest_t[child]
        norm = np.linalg.norm(axis_local)
        if norm <= 0:
            continue
        axis = int(np.argmax(np.abs(axis_local)))
        k = np.linalg.norm(pose.translations[:, child], axis=1) / norm
        k = np.maximum(k, MIN_SCALE)
        across = 1.0 / np.sqrt(k) if preserve_volume else np.ones_like(k)
        f = np.repeat(across[:, None], 3, axis=1)
        f[:, axis] = k
        factor[:, parent] *= f
    scales *= factor
    # Children undo their parent's stretch in their own frame as far as a diagonal scale can.
    local_rotations = quaternions_to_matrices(pose.rotations)
    for j, p in enumerate(skeleton.parents):
        if p < 0 or np.all(factor[:, p] == 1.0):
            continue
        r = local_rotations[:, j]  # (T, 3, 3): child axes in the parent's frame
        inverse_in_child = np.einsum("tki,tk->ti", r * r, 1.0 / factor[:, p])
        scales[:, j] *= inverse_in_child

    translations, axes = translations_for_positions(
        skeleton.parents, local_rotations * scales[..., None, :], goal
    )
    unit = axes / np.maximum(np.linalg.norm(axes, axis=-2, keepdims=True), TINY)
    gram = np.abs(np.einsum("tjki,tjkl->tjil", unit, unit))
    gram[..., [0, 1, 2], [0, 1, 2]] = 0.0
    worst = gram.max(axis=(-1, -2))  # (T, J): |cos| of the least square pair of axes
    t_idx, j_idx = np.unravel_index(int(np.argmax(worst)), worst.shape)
    shear_deg = float(np.degrees(np.arcsin(min(1.0, worst[t_idx, j_idx]))))
    report = ClipReport(
        max_shear_deg=shear_deg,
        max_shear_joint=skeleton.names[j_idx] if shear_deg > 0 else None,
    )
    return translations, scales, report
