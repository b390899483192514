"""A glTF animation read back as a :class:`Clip` on the character's skeleton.

The inverse of the writer's animation (:mod:`.gltf`), for any glTF 2.0 animation: channels
that target joint nodes (paths ``translation``, ``rotation``, ``scale``) are sampled on the
sorted union of every used channel's key times. ``weights`` channels (morph targets) move no
joint and are ignored, as are channels targeting nodes that are neither joints nor above a
joint. Samplers follow the glTF 2.0 spec (§3.11, Appendix C): ``LINEAR`` (rotations by
spherical linear interpolation, scipy's ``Slerp``), ``STEP`` and ``CUBICSPLINE`` (cubic
Hermite with the keys' in- and out-tangents scaled by the key interval; rotations normalised
after). Every channel is held at its first value before its first key and at its last after
its last key; joints without a channel keep their rest transforms.

Non-joint nodes above or between joints (an armature, a ``Z_UP`` node) are folded into the
joints below them by the reader (:func:`.gltf.decode_character_gltf`); an animated one is
folded frame by frame the same way, so the clip's local transforms are the joints' true
motion in the engine's frame (a fold with shear is decomposed as the reader's rest is).

Times are the file's own seconds (not shifted to start at 0); ``fps`` is inferred from the
median key interval (``1 / step`` to 6 significant digits), 30 for a single time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits, check_limit
from sketchanim.engine.skeleton import Skeleton, forward_kinematics
from sketchanim.engine.tolerances import TIME_TOLERANCE
from sketchanim.engine.transforms import (
    decompose_matrices,
    make_hemisphere_continuous,
    matrices_to_quaternions,
    quaternions_to_matrices,
    trs_to_matrices,
)

from .gltf import GltfSource, node_local_matrices, node_parents
from .gltf_checks import MAX_MAGNITUDE, singular_linear_parts
from .gltf_document import objects_of

FloatArray = NDArray[np.float64]

INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
PATH_WIDTHS = {"translation": 3, "rotation": 4, "scale": 3}
#: The frame rate of a clip with a single time (nothing to infer it from).
DEFAULT_FPS = 30.0


class _Sampler:
    """One sampler's keys, checked: ``times (K,)`` strictly increasing, ``values (K, W)``
    (and for CUBICSPLINE the tangents ``inside``/``outside (K, W)``)."""

    def __init__(self, document: Any, sampler: Any, where: str, width: int):
        if not isinstance(sampler, dict):
            raise InputError("is not an object", where=where)
        interpolation = sampler.get("interpolation", "LINEAR")
        if interpolation not in INTERPOLATIONS:
            raise InputError(
                f"has interpolation {interpolation!r}; glTF has {', '.join(INTERPOLATIONS)}",
                where=where,
            )
        self.interpolation: str = interpolation
        # The indices are in range and float data finite (checked with the document).
        times = np.asarray(document.accessor(sampler["input"]), np.float64)
        values = np.asarray(document.accessor(sampler["output"]), np.float64)
        if times.shape[1] != 1 or times.shape[0] == 0:
            raise InputError("input must be a non-empty SCALAR accessor", where=where)
        self.times: FloatArray = times[:, 0]
        if np.any(np.diff(self.times) <= 0):
            raise InputError("input times do not increase strictly", where=where)
        n = len(self.times)
        per_key = 3 if interpolation == "CUBICSPLINE" else 1
        if values.shape[1] != width:
            raise InputError(
                f"output has {values.shape[1]} components per value, the path needs {width}",
                where=where,
            )
        if values.shape[0] != per_key * n:
            raise InputError(
                f"output holds {values.shape[0]} values for {n} input times"
                + (" (CUBICSPLINE needs 3 per time)" if per_key == 3 else ""),
                where=where,
            )
        if per_key == 3:
            triples = values.reshape(n, 3, width)
            self.inside: FloatArray = triples[:, 0]
            self.values: FloatArray = triples[:, 1]
            self.outside: FloatArray = triples[:, 2]
        else:
            self.values = values
        if width == 4 and not np.all(np.linalg.norm(self.values, axis=1) > 0):
            raise InputError("output holds a zero rotation quaternion", where=where)

    def sample(self, at: FloatArray, *, rotation: bool) -> FloatArray:
        """Values ``(T, W)`` at times ``at``, held outside the keys."""
        keys, values = self.times, self.values
        clamped = np.clip(at, keys[0], keys[-1])
        if len(keys) == 1:
            out = np.repeat(values[:1], len(at), axis=0)
            return self._unit(out, np.zeros(len(at), dtype=np.int64)) if rotation else out
        # Times on a key take it as it is (every interpolation passes through its keys):
        # a clip sampled at its own keys, the usual case, interpolates nothing.
        k = np.minimum(np.searchsorted(keys, clamped), len(keys) - 1)
        on_key = keys[k] == clamped
        out = np.empty((len(at), values.shape[1]))
        out[on_key] = values[k[on_key]]
        between = ~on_key
        if np.any(between):
            out[between] = self._between(clamped[between], rotation=rotation)
        return self._unit(out, k) if rotation else out

    def _unit(self, quaternions: FloatArray, k: NDArray[np.int64]) -> FloatArray:
        """``quaternions (T, 4)`` normalised. A cubic spline between opposite keys can pass
        through zero, which is no rotation: such a sample takes key ``k``'s value."""
        norms = np.linalg.norm(quaternions, axis=1, keepdims=True)
        flat = ~(norms[:, 0] > 0)
        if np.any(flat):
            quaternions[flat] = self.values[k[flat]]
            norms[flat] = np.linalg.norm(quaternions[flat], axis=1, keepdims=True)
        return quaternions / norms

    def _between(self, clamped: FloatArray, *, rotation: bool) -> FloatArray:
        """Values at times strictly between keys."""
        keys, values = self.times, self.values
        if self.interpolation == "STEP":
            return values[np.searchsorted(keys, clamped, side="right") - 1]
        if self.interpolation == "CUBICSPLINE":
            return self._hermite(clamped)
        if rotation:
            return Slerp(keys, Rotation.from_quat(values))(clamped).as_quat()
        k = np.searchsorted(keys, clamped, side="right") - 1
        u = ((clamped - keys[k]) / (keys[k + 1] - keys[k]))[:, None]
        return values[k] + u * (values[k + 1] - values[k])

    def _hermite(self, at: FloatArray) -> FloatArray:
        """glTF 2.0 Appendix C: ``p(s) = (2s³−3s²+1)v_k + td(s³−2s²+s)b_k + (−2s³+3s²)v_k+1
        + td(s³−s²)a_k+1`` with ``td`` the key interval, ``b`` out- and ``a`` in-tangents."""
        keys, v = self.times, self.values
        k = np.clip(np.searchsorted(keys, at, side="right") - 1, 0, len(keys) - 2)
        td = (keys[k + 1] - keys[k])[:, None]
        s = (at - keys[k])[:, None] / td
        s2, s3 = s * s, s * s * s
        return (
            (2 * s3 - 3 * s2 + 1) * v[k]
            + td * (s3 - 2 * s2 + s) * self.outside[k]
            + (-2 * s3 + 3 * s2) * v[k + 1]
            + td * (s3 - s2) * self.inside[k + 1]
        )


def animation_clip_gltf(
    character: Character, index: int = 0, *, limits: Limits = DEFAULT_LIMITS
) -> Clip | None:
    """The clip animation ``index`` of the character's glTF file holds (sketchanim writes
    its own at index 0), on ``character.skeleton`` in the engine's frame; None when the file
    has no animation.

    Raises :class:`InputError` (``where`` ``animations[i].channels[k]`` or
    ``animations[i].samplers[k]``) for an index out of range, a path glTF does not have, a
    node animated twice, input times that do not increase strictly, output counts that do
    not match the input's, a zero rotation; (``where`` ``animations[i]``) for more frames
    than ``limits.max_frames`` (the union of the key times, counted before the clip's
    arrays are allocated) and for motion that carries a joint beyond ±1e30 (where the
    world transforms of ``diff`` and ``render`` would overflow). The document's indices
    and the finiteness of its data are checked when the character is read.
    """
    source = character.source
    if character.source_format != "gltf" or not isinstance(source, GltfSource):
        raise ValueError("animation_clip_gltf needs a character read from glTF")
    document = source.document
    animations = document.objects("animations")
    if not animations:
        return None
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(animations):
        raise InputError(
            f"has no animation {index!r} (it has {len(animations)}: 0 to {len(animations) - 1})"
        )
    label = f"animations[{index}]"
    animation = animations[index]
    channels = objects_of(animation, "channels", label)
    samplers = objects_of(animation, "samplers", label)

    parent_of = node_parents(document)
    joint_nodes = [int(n) for n in source.joint_nodes]
    joint_set = set(joint_nodes)
    # The non-joint nodes folded into each joint, nearest first (as the reader folds them).
    folds: list[list[int]] = []
    for node in joint_nodes:
        chain = []
        up = parent_of.get(node)
        while up is not None and up not in joint_set:
            chain.append(up)
            up = parent_of.get(up)
        folds.append(chain)
    relevant = joint_set.union(*folds)

    used: dict[tuple[int, str], _Sampler] = {}
    for k, channel in enumerate(channels):
        where = f"{label}.channels[{k}]"
        target = channel["target"]
        path = target.get("path")
        if path == "weights":
            continue  # morph target weights move no joint
        if path not in PATH_WIDTHS:
            raise InputError(f"targets the path {path!r}, which glTF does not have", where=where)
        if target.get("node") is None:
            continue  # an extension's target (KHR_animation_pointer), not a node
        node, sampler_index = target["node"], channel["sampler"]
        if node not in relevant:
            continue
        if (node, path) in used:
            raise InputError(f"animates node {node}'s {path} a second time", where=where)
        used[(node, path)] = _Sampler(
            document,
            samplers[sampler_index],
            f"{label}.samplers[{sampler_index}]",
            PATH_WIDTHS[path],
        )

    times = _union_times([s.times for s in used.values()])
    check_limit(limits, "max_frames", len(times), where=label)
    clip = _clip_at(character, source, times, used, folds, label)
    _check_reach(character.skeleton, clip, label)
    return clip


def _check_reach(skeleton: Skeleton, clip: Clip, where: str) -> None:
    """Refuse a clip whose world transforms leave ±:data:`MAX_MAGNITUDE` (animated scales
    and translations, each within float32, compound along a chain): ``diff`` and
    ``render`` would overflow into infinities and NaN."""
    linear = quaternions_to_matrices(clip.rotations) * clip.scales[..., None, :]
    with np.errstate(over="ignore", invalid="ignore"):
        world_linear, positions = forward_kinematics(skeleton.parents, linear, clip.translations)
        reach = np.maximum(
            np.abs(world_linear).max(axis=(2, 3), initial=0.0),
            np.abs(positions).max(axis=2, initial=0.0),
        )
    bad = ~(reach <= MAX_MAGNITUDE)  # NaN is bad too
    if np.any(bad):
        frame, joint = (int(k[0]) for k in np.nonzero(bad))
        raise InputError(
            f"carries joint {skeleton.names[joint]!r} beyond ±{MAX_MAGNITUDE:g} at "
            f"t = {clip.times[frame]:.6g} s (its scales and translations compound along the "
            "chain)",
            where=where,
        )


def _union_times(key_times: list[FloatArray]) -> FloatArray:
    """The sorted union of the channels' key times, times within TIME_TOLERANCE of the one
    before kept once; ``[0]`` when no channel moves a joint."""
    if not key_times:
        return np.zeros(1)
    times = np.unique(np.concatenate(key_times))
    keep = np.concatenate([[True], np.diff(times) > TIME_TOLERANCE])
    # A cluster keeps its first time; a run of close times each within tolerance of the one
    # before is one time (the tolerance is far below any frame interval).
    return times[keep]


def _clip_at(
    character: Character,
    source: GltfSource,
    times: FloatArray,
    used: dict[tuple[int, str], _Sampler],
    folds: list[list[int]],
    where: str,
) -> Clip:
    """Sample every used channel at ``times`` and fold the non-joint nodes into the joints
    (an InputError at ``where`` when a fold carries a joint beyond ±1e30)."""
    document = source.document
    local = node_local_matrices(document)
    n_frames = len(times)
    animated_nodes = {node for node, _ in used}

    def node_trs(node: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """A node's file-local TRS ``(T, 3|4|3)``: its rest, its channels where it has them."""
        t0, r0, s0 = decompose_matrices(local[node])
        out = []
        for path, rest in (("translation", t0), ("rotation", r0), ("scale", s0)):
            sampler = used.get((node, path))
            if sampler is None:
                out.append(np.tile(rest, (n_frames, 1)))
            else:
                out.append(sampler.sample(times, rotation=path == "rotation"))
        return out[0], out[1], out[2]

    skeleton = character.skeleton
    n_joints = skeleton.n_joints
    translations = np.tile(np.asarray(skeleton.translations), (n_frames, 1, 1))
    rotations = np.tile(np.asarray(skeleton.rotations), (n_frames, 1, 1))
    scales = np.tile(np.asarray(skeleton.scales), (n_frames, 1, 1))
    for j in range(n_joints):
        node = int(source.joint_nodes[j])
        moving_fold = any(up in animated_nodes for up in folds[j])
        if node not in animated_nodes and not moving_fold:
            continue  # at rest all along: the reader's rest, to the bit
        t, r, s = node_trs(node)
        if not moving_fold and np.array_equal(source.pre[j], np.eye(4)):
            translations[:, j], rotations[:, j], scales[:, j] = t, r, s
            continue
        matrices = trs_to_matrices(t, r, s)
        with np.errstate(over="ignore", invalid="ignore"):  # refused just below
            if moving_fold:
                for up in folds[j]:  # nearest first: each ancestor multiplies from the left
                    ancestor = (
                        trs_to_matrices(*node_trs(up)) if up in animated_nodes else local[up][None]
                    )
                    matrices = ancestor @ matrices
            else:
                matrices = source.pre[j] @ matrices
        if not np.all(np.abs(matrices) <= MAX_MAGNITUDE):
            raise InputError(
                f"moves joint {skeleton.names[j]!r} with the nodes folded into it beyond "
                f"±{MAX_MAGNITUDE:g}",
                where=where,
            )
        translations[:, j], rotations[:, j], scales[:, j] = decompose_flattened(matrices)
    return Clip(
        fps=infer_fps(times),
        times=times,
        rotations=make_hemisphere_continuous(rotations, axis=0),
        translations=translations,
        scales=scales,
        joint_names=skeleton.names,
    )


def decompose_flattened(matrices: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`decompose_matrices` of ``(T, 4, 4)`` affine matrices, frames whose linear part
    is singular included: an animated zero scale (a part hidden for a while) flattens the
    matrix, which has no rotation of its own. Such a frame takes the rotation nearest to
    its linear part (the orthonormal polar factor ``U Vᵀ`` of its SVD, turned proper) and
    the scales that rotation leaves on the diagonal, so a ``(1, 0, 1)`` scale stays one."""
    translations, rotations, scales = (
        np.empty((len(matrices), 3)),
        np.empty((len(matrices), 4)),
        np.empty((len(matrices), 3)),
    )
    flat = singular_linear_parts(matrices)
    if not np.all(flat):
        solid = ~flat
        translations[solid], rotations[solid], scales[solid] = decompose_matrices(matrices[solid])
    if np.any(flat):
        linear = matrices[flat, :3, :3]
        u, _, vt = np.linalg.svd(linear)
        u[:, :, 2] *= np.linalg.det(u @ vt)[:, None]  # ±1: make the rotation proper
        nearest = u @ vt
        translations[flat] = matrices[flat, :3, 3]
        rotations[flat] = matrices_to_quaternions(nearest)
        scales[flat] = np.einsum("tji,tjk->tik", nearest, linear).diagonal(axis1=1, axis2=2)
    return translations, rotations, scales


def infer_fps(times: FloatArray) -> float:
    """``1 / median step`` to 6 significant digits (30 for a single time).

    >>> infer_fps(np.arange(10) / 24.0)
    24.0
    """
    if len(times) < 2:
        return DEFAULT_FPS
    step = float(np.median(np.diff(times)))
    return float(f"{1.0 / step:.6g}")
