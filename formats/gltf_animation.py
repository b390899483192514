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
from sketchanim.engine.tolerances import TIME_TOLERANCE
from sketchanim.engine.transforms import (
    decompose_matrices,
    make_hemisphere_continuous,
    trs_to_matrices,
)

from .gltf import GltfSource, node_local_matrices, node_parents
from .gltf_document import index_in, objects_of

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
        try:
            times = np.asarray(document.accessor(sampler.get("input"), "its input"), np.float64)
            values = np.asarray(document.accessor(sampler.get("output"), "its output"), np.float64)
        except InputError as err:
            raise err.located(where=where) from None
        if times.ndim != 2 or times.shape[1] != 1 or times.shape[0] == 0:
            raise InputError("input must be a non-empty SCALAR accessor", where=where)
        self.times: FloatArray = times[:, 0]
        if not np.all(np.isfinite(self.times)):
            raise InputError("input holds a non-finite time", where=where)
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
        if not np.all(np.isfinite(values)):
            raise InputError("output holds a non-finite value", where=where)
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
            return np.repeat(values[:1], len(at), axis=0) / self._norms(values[:1], rotation)
        # Times on a key take it as it is (every interpolation passes through its keys):
        # a clip sampled at its own keys, the usual case, interpolates nothing.
        k = np.minimum(np.searchsorted(keys, clamped), len(keys) - 1)
        on_key = keys[k] == clamped
        out = np.empty((len(at), values.shape[1]))
        out[on_key] = values[k[on_key]]
        between = ~on_key
        if np.any(between):
            out[between] = self._between(clamped[between], rotation=rotation)
        return out / self._norms(out, rotation)

    @staticmethod
    def _norms(values: FloatArray, rotation: bool) -> FloatArray | float:
        return np.linalg.norm(values, axis=1, keepdims=True) if rotation else 1.0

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


def animation_clip_gltf(character: Character, index: int = 0) -> Clip | None:
    """The clip animation ``index`` of the character's glTF file holds (sketchanim writes
    its own at index 0), on ``character.skeleton`` in the engine's frame; None when the file
    has no animation.

    Raises :class:`InputError` (``where`` ``animations[i].channels[k]`` or
    ``animations[i].samplers[k]``) for an index out of range, a sampler or node index that
    names nothing, input times that do not increase strictly, output counts that do not
    match the input's, and non-finite values.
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
    try:
        channels = objects_of(animation, "channels")
        samplers = objects_of(animation, "samplers")
    except InputError as err:
        raise err.located(where=label) from None

    nodes = document.objects("nodes")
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
        target = channel.get("target")
        if not isinstance(target, dict):
            raise InputError("has no target object", where=where)
        path = target.get("path")
        if path == "weights":
            continue  # morph target weights move no joint
        if path not in PATH_WIDTHS:
            raise InputError(f"targets the path {path!r}, which glTF does not have", where=where)
        if target.get("node") is None:
            continue  # an extension's target (KHR_animation_pointer), not a node
        try:
            node = index_in(target["node"], len(nodes), "its target node")
            sampler_index = index_in(channel.get("sampler"), len(samplers), "its sampler")
        except InputError as err:
            raise err.located(where=where) from None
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
    return _clip_at(character, source, times, used, folds)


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
) -> Clip:
    """Sample every used channel at ``times`` and fold the non-joint nodes into the joints."""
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
        if moving_fold:
            for up in folds[j]:  # nearest first: each ancestor multiplies from the left
                ancestor = (
                    trs_to_matrices(*node_trs(up)) if up in animated_nodes else local[up][None]
                )
                matrices = ancestor @ matrices
        else:
            matrices = source.pre[j] @ matrices
        translations[:, j], rotations[:, j], scales[:, j] = decompose_matrices(matrices)
    return Clip(
        fps=infer_fps(times),
        times=times,
        rotations=make_hemisphere_continuous(rotations, axis=0),
        translations=translations,
        scales=scales,
        joint_names=skeleton.names,
    )


def infer_fps(times: FloatArray) -> float:
    """``1 / median step`` to 6 significant digits (30 for a single time).

    >>> infer_fps(np.arange(10) / 24.0)
    24.0
    """
    if len(times) < 2:
        return DEFAULT_FPS
    step = float(np.median(np.diff(times)))
    return float(f"{1.0 / step:.6g}")
