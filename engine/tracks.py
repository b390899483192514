"""Tracks: key lines whose body lines change over time, the dynamic bone sets Ω(t) of §4.3.

A *track* is a set of key strokes (``"track": "name"``) that interpolate together in time
although each names its own body line: a head-to-left-foot key, then a head-to-right-foot
key, and the line of action passes from one leg to the other (Fig 4-5). As §4.3 puts it,
the bones the line constrains are ``Ω(t_k)`` at a key — the key's own body line ``L_k``,
matched exactly as any key line — and ``Ω(t) = Ω(t_k) ∩ Ω(t_{k+1})`` between two keys:
the bones both lines share.

Between keys ``t_k`` and ``t_{k+1}`` (``u = (t − t_k) / (t_{k+1} − t_k)``):

- The *shared line* ``C_k = L_k ∩ L_{k+1}`` (a path: two tree paths meet in one) is
  interpolated in polar form, as eq 5.3 interpolates a key line, bone by bone: each bone's
  chord on the canvas (angle and length, between the key's points at its joint groups)
  and the root's point follow cubic Hermite splines through the keys, with Catmull-Rom
  tangents where the bone is shared with the keys on both sides and zero where it joins or
  leaves the line at that key. Angles are unwrapped outward from the root along each
  branch and each key's branch is shifted by whole turns to the key before it (its mean
  turn under half a turn), so a line curling round turns the same way along its length.
- A bone both keys match (the same joints, matched in both lines, not the root's offset)
  is *constrained*: its joint is turned so the bone follows the interpolated chord exactly,
  by the same solve as any line.
- Every other joint either key turns is *eased*: its turn about ``f`` relative to its parent
  goes from its value at key ``k`` to its value at key ``k+1`` along the smoothstep
  ``3u² − 2u³``, the short way round — the angle the matcher solved at a key where the joint
  is on the line, 0 (its rest pose, where a joint off every line stays) at a key where it is
  off it — and its bone's length (its child's local translation) likewise. That is a leg
  leaving the line, relaxing to its rest pose as the line passes to the other leg, a leg
  joining it, and a joint both keys turn for different bones (the hips following the spine
  in one key and the thigh in the next, by the offset rule), whose bones below then follow
  the interpolated line from where it puts them.

Nothing pops at a switch: at ``u = 0`` every one of these values is key ``k``'s own (the
interpolated chords are the key's, the eased turns its solved ones), so the matched pose is
the key's pose, by induction from the root; likewise at ``u = 1``. The eased joints leave
and reach their key values with zero angular velocity (the smoothness eq 4.4 asks of the
bones of Ω(t); the exact matcher has no energy to minimise, and the smoothstep is the
cubic with zero speed at both ends between two fixed poses), and the chords of bones that
join or leave the shared line have zero angular velocity there too, so a joint changing its
role at a key keeps a bounded speed: its canvas direction is continuous, and its speed
changes by at most its parent's.

Several lines (DESIGN.md): a track is solved in its place root-side first, by the depth of
its (one) root. It keeps every joint one of its keys turns in every frame — held at rest
where it is off the current line, eased between keys — so a line solved after it never
turns such a joint, in no frame (its segments from it are offsets, as from any joint an
earlier line claims): a wing line rooted on a track's spine follows the spine whichever leg
the track is on. A joint a line solved before the track claims is never the track's.

Restrictions, each an :class:`InputError` on the stroke: the keys of a track share one
view and one root joint (the primary line's root carries the body: it must be one joint),
consecutive keys share a bone, key times are distinct frames, and a track's keys take no
``loop``, elastic interpolation, twist cans or ``influence``, nor the body line of a
space-time curve, of keys of their own or of a wave.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .body_line import BodyLine, Segment
from .errors import InputError
from .keyframes import hermite_basis, interpolate_hermite
from .matcher import EasedJoints, LineTargets, MatchedPose, match_skeleton
from .skeleton import Skeleton
from .sketch import INTERPOLATION_ELASTIC, MAPPING_ICP, Stroke
from .tolerances import TIME_TOLERANCE
from .view import View

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: A bone between two joints: (the joint turned to match it, its child), as
#: :class:`~sketchanim.engine.body_line.Segment` names them.
Bone = tuple[int, int]


@dataclass(frozen=True)
class TrackKey:
    """One key of a track.

    Attributes
    ----------
    stroke : Stroke
        Cleaned, with its ``key_time``.
    line : BodyLine
        Its own body line in the track's view.
    """

    stroke: Stroke
    line: BodyLine

    @property
    def time(self) -> float:
        assert self.stroke.key_time is not None
        return float(self.stroke.key_time)


@dataclass(frozen=True)
class Track:
    """A track's keys, in time order (at least one).

    Attributes
    ----------
    name : str
    keys : tuple of TrackKey
    """

    name: str
    keys: tuple[TrackKey, ...]

    @property
    def times(self) -> FloatArray:
        return np.array([k.time for k in self.keys])

    @property
    def labels(self) -> tuple[str, ...]:
        """Its keys' body lines, each once, in key order."""
        return tuple(dict.fromkeys(k.line.label for k in self.keys))


@dataclass(frozen=True)
class Span:
    """The shared line between two consecutive keys and its interpolation.

    Attributes
    ----------
    line : BodyLine
        ``C_k``, the body line both keys' lines hold, as key ``k``'s line groups it; its
        segments are key ``k``'s, the unconstrained ones marked offsets (they claim no joint).
    angles, lengths : (2, B) float
        Each segment's chord angle (radians, outward from the root) and length (pixels) at
        the two keys, in ``line.segments`` order.
    angle_slopes, length_slopes : (2, B) float
        Their Hermite tangents at the two keys (per second).
    constrained : frozenset of int
        The joints ``line`` turns (its segments that are not offsets).
    """

    line: BodyLine
    angles: FloatArray
    lengths: FloatArray
    angle_slopes: FloatArray
    length_slopes: FloatArray
    constrained: frozenset[int]


@dataclass(frozen=True)
class TrackMotion:
    """A track ready to match: its keys' targets and the spans between them.

    Attributes
    ----------
    track : Track
    view : View
    points : tuple of (G_k, 2) float
        Each key's line at its joint groups, canvas pixels (squash and stretch limited).
    spans : tuple of Span
        One between each two consecutive keys.
    joints : frozenset of int
        Every joint one of its keys' lines turns: the track keeps them in every frame.
    """

    track: Track
    view: View
    points: tuple[FloatArray, ...]
    spans: tuple[Span, ...]
    joints: frozenset[int]

    @property
    def root_points(self) -> FloatArray:
        """``(M, 2)``: each key's point at the (shared) root."""
        keys = self.track.keys
        return np.stack([p[k.line.root_group] for p, k in zip(self.points, keys, strict=True)])


@dataclass(frozen=True)
class KeyPose:
    """What the matcher made of a track's key (§4.3's ``Ω(t_k)``): the joints the key's line
    turned, with their turns relative to their parents, and its bones' lengths.

    Attributes
    ----------
    angles : dict joint -> float, radians
    translations : dict joint -> (3,) float
        The local translation of each matched bone's child.
    """

    angles: dict[int, float]
    translations: dict[int, FloatArray]


# Planning -----------------------------------------------------------------------------


def check_track_key(stroke: Stroke, name: str) -> None:
    """Refuse what a track's key cannot be (see the module notes)."""
    if stroke.key_time is None:
        raise InputError("a key stroke needs 'key_time' (seconds)", where=stroke.where)
    refused = [
        (stroke.loop, "'loop' repeats the keys of one body line"),
        (
            stroke.interpolation == INTERPOLATION_ELASTIC,
            "interpolation 'elastic' simulates one body line's chain",
        ),
        (bool(stroke.twist), "twist cans twist one body line"),
        (stroke.mapping == MAPPING_ICP, "mapping 'icp' re-maps one body line's joints"),
        (stroke.influence is not None, "'influence' is for keys drawn over a space-time curve"),
    ]
    for refuse, why in refused:
        if refuse:
            raise InputError(
                f"{why}; the keys of track {name!r} take no such field", where=stroke.where
            )


def plan_track(name: str, keys: Sequence[TrackKey], names: Sequence[str]) -> Track:
    """A track from its keys (any order): sorted by time and checked — distinct times, one
    root joint, and a bone shared by each two consecutive keys."""
    ordered = sorted(keys, key=lambda k: k.time)
    first = ordered[0]
    place = {id(k): i for i, k in enumerate(keys)}  # file order
    for before, key in zip(ordered[:-1], ordered[1:], strict=True):
        if key.time - before.time <= TIME_TOLERANCE:
            later = max(before, key, key=lambda k: place[id(k)])
            other = before if later is key else key
            raise InputError(
                f"key_time {later.time:g} s is within {TIME_TOLERANCE:g} s of the key time "
                f"of {other.stroke.where} on track {name!r}; the keys of a track are at "
                "distinct times",
                where=later.stroke.where,
            )
    for before, key in zip(ordered[:-1], ordered[1:], strict=True):
        if len(set(before.line.joints) & set(key.line.joints)) < 2:
            raise InputError(
                f"track {name!r}: its body line {key.line.label} shares no bone with "
                f"{before.line.label}, the body line of the key before it "
                f"({before.stroke.where}); consecutive keys of a track share a bone",
                where=key.stroke.where,
            )
    for key in ordered[1:]:
        if key.line.root != first.line.root:
            raise InputError(
                f"track {name!r}: its body line {key.line.label} turns about "
                f"{names[key.line.root]}, the first key's {first.line.label} "
                f"({first.stroke.where}) about {names[first.line.root]}; the keys of a track "
                "share their root joint (the body line's joint nearest the skeleton root)",
                where=key.stroke.where,
            )
    return Track(name, tuple(ordered))


def turned_joints(line: BodyLine) -> set[int]:
    """The joints a body line may turn: those its matched segments start at."""
    return {seg.joint for seg in line.segments if not seg.offset}


def plan_track_motion(
    track: Track, view: View, points: Sequence[FloatArray], names: Sequence[str]
) -> TrackMotion:
    """A track's spans, from each key's line ``points (G_k, 2)`` at its joint groups."""
    keys = track.keys
    times = track.times
    angles, lengths = _bone_polar(keys, points)
    spans = []
    for k in range(len(keys) - 1):
        spans.append(_span(keys, times, angles, lengths, points, k, names))
    joints = frozenset().union(*(turned_joints(k.line) for k in keys))
    return TrackMotion(track, view, tuple(np.asarray(p) for p in points), tuple(spans), joints)


def _outward_bones(line: BodyLine) -> list[tuple[int, Segment]]:
    """The line's segments outward from its root, each with its side (−1 towards ``from``,
    +1 towards ``to``), in solving order (each after the one leading to it)."""
    return [(1 if seg.child_group > seg.parent_group else -1, seg) for seg in line.segments]


def _bone_polar(
    keys: Sequence[TrackKey], points: Sequence[FloatArray]
) -> tuple[list[dict[Bone, float]], list[dict[Bone, float]]]:
    """Each key's bones' chord angles (unwrapped outward from the root along each branch,
    each branch shifted by whole turns to the key before it) and lengths."""
    angles: list[dict[Bone, float]] = []
    lengths: list[dict[Bone, float]] = []
    for k, (key, px) in enumerate(zip(keys, points, strict=True)):
        own_angles: dict[Bone, float] = {}
        own_lengths: dict[Bone, float] = {}
        for side in (-1, 1):
            bones = [seg for s, seg in _outward_bones(key.line) if s == side]
            if not bones:
                continue
            chords = np.array([px[seg.child_group] - px[seg.parent_group] for seg in bones])
            raw = np.unwrap(np.arctan2(chords[:, 1], chords[:, 0]))
            pairs = [(seg.joint, seg.child) for seg in bones]
            if k > 0:  # the branch turns the short way, on the mean, from the key before
                shared = [(i, b) for i, b in enumerate(pairs) if b in angles[k - 1]]
                if shared:
                    turn = np.mean([raw[i] - angles[k - 1][b] for i, b in shared])
                    raw = raw - 2 * np.pi * np.round(turn / (2 * np.pi))
            own_angles.update(zip(pairs, raw.tolist(), strict=True))
            own_lengths.update(
                zip(pairs, np.hypot(chords[:, 0], chords[:, 1]).tolist(), strict=True)
            )
        angles.append(own_angles)
        lengths.append(own_lengths)
    return angles, lengths


def _span(
    keys: Sequence[TrackKey],
    times: FloatArray,
    angles: list[dict[Bone, float]],
    lengths: list[dict[Bone, float]],
    points: Sequence[FloatArray],
    k: int,
    names: Sequence[str],
) -> Span:
    """The shared line between keys ``k`` and ``k+1`` with its bones' Hermite data."""
    line, after = keys[k].line, keys[k + 1].line
    on_after = set(after.joints)
    # C_k grouped as key k groups it: each group's members on both lines (a prefix from
    # the root side, as groups run outward), the empty ones dropped
    kept = [tuple(j for j in g if j in on_after) for g in line.groups]
    index: dict[int, int] = {}  # key k's group -> C_k's
    groups: list[tuple[int, ...]] = []
    for g, members in enumerate(kept):
        if members:
            index[g] = len(groups)
            groups.append(members)
    joints = tuple(j for j in line.joints if j in on_after)
    roles_after = {(seg.joint, seg.child): seg for seg in after.segments}
    segments = []
    constrained: set[int] = set()
    for seg in line.segments:
        if seg.parent_group not in index or seg.child_group not in index:
            continue
        bone = (seg.joint, seg.child)
        twin = roles_after.get(bone)
        same = (
            twin is not None
            and not seg.offset
            and not twin.offset
            and twin.degenerate == seg.degenerate
            and after.groups[twin.parent_group] == groups[index[seg.parent_group]]
            and after.groups[twin.child_group] == groups[index[seg.child_group]]
        )
        segments.append(
            Segment(
                parent_group=index[seg.parent_group],
                child_group=index[seg.child_group],
                joint=seg.joint,
                child=seg.child,
                degenerate=seg.degenerate,
                offset=not same,
            )
        )
        if same:
            constrained.add(seg.joint)
    shared = BodyLine(
        joints=joints,
        groups=tuple(groups),
        root_group=index[line.root_group],
        s=line.s[sorted(index)],
        segments=tuple(segments),
        projected_length=line.projected_length,
        rest_chord=line.rest_chord,
        label=f"{names[joints[0]]}:{names[joints[-1]]}",
    )
    bones = [(seg.joint, seg.child) for seg in segments]
    ends = np.empty((2, 2, len(bones)))  # (angle, length) x (key k, key k+1) x bone
    slopes = np.zeros((2, 2, len(bones)))
    for i, bone in enumerate(bones):
        for e, m in enumerate((k, k + 1)):
            if bone in angles[m]:
                ends[0, e, i], ends[1, e, i] = angles[m][bone], lengths[m][bone]
            else:  # key k+1 groups the bone's joints otherwise: its chord between them
                ends[:, e, i] = _chord_polar(keys[m].line, points[m], bone, ends[0, 0, i])
        for e, m in enumerate((k, k + 1)):  # Catmull-Rom where shared on both sides
            lo, hi = m - 1, m + 1
            if lo < 0 or hi >= len(keys) or bone not in angles[lo] or bone not in angles[hi]:
                continue
            if bone not in angles[m]:
                continue
            span = times[hi] - times[lo]
            slopes[0, e, i] = (angles[hi][bone] - angles[lo][bone]) / span
            slopes[1, e, i] = (lengths[hi][bone] - lengths[lo][bone]) / span
    return Span(
        line=shared,
        angles=ends[0],
        lengths=ends[1],
        angle_slopes=slopes[0],
        length_slopes=slopes[1],
        constrained=frozenset(constrained),
    )


def _chord_polar(line: BodyLine, px: FloatArray, bone: Bone, near: float) -> tuple[float, float]:
    """The chord from ``bone``'s joint to its child on a key's line (their groups' points):
    its angle the whole turns nearest ``near``, and its length."""
    group = {j: g for g, members in enumerate(line.groups) for j in members}
    chord = px[group[bone[1]]] - px[group[bone[0]]]
    angle = float(np.arctan2(chord[1], chord[0]))
    angle += 2 * np.pi * round((near - angle) / (2 * np.pi))
    return angle, float(np.hypot(chord[0], chord[1]))


# Sampling -----------------------------------------------------------------------------


def track_states(key_times: FloatArray, times: FloatArray) -> IntArray:
    """Where each output time is on a track: ``2k`` at key ``k`` (within
    :data:`TIME_TOLERANCE`, and held before the first key and after the last), ``2k + 1``
    strictly between keys ``k`` and ``k + 1``.

    >>> track_states(np.array([0.0, 1.0]), np.array([-1.0, 0.0, 0.5, 1.0, 2.0])).tolist()
    [0, 0, 1, 2, 2]
    """
    t = np.asarray(times, dtype=np.float64)
    keys = np.asarray(key_times, dtype=np.float64)
    k = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, len(keys) - 1)
    states = 2 * k + 1
    after = np.minimum(k + 1, len(keys) - 1)  # the keys either side are the nearest
    near_after = np.abs(keys[after] - t) < np.abs(t - keys[k])
    nearest = np.where(near_after, after, k)
    at_key = np.abs(t - keys[nearest]) <= TIME_TOLERANCE
    states = np.where(at_key, 2 * nearest, states)
    states = np.where(t <= keys[0], 0, states)
    states = np.where(t >= keys[-1], 2 * (len(keys) - 1), states)
    return states.astype(np.intp)


def span_points(motion: TrackMotion, k: int, times: FloatArray) -> FloatArray:
    """The shared line ``C_k`` at ``times (T,)`` strictly between keys ``k`` and ``k+1``:
    ``(T, G, 2)`` at its groups (see the module notes)."""
    span = motion.spans[k]
    t0, t1 = motion.track.keys[k].time, motion.track.keys[k + 1].time
    width = t1 - t0
    basis = hermite_basis((np.asarray(times) - t0) / width)  # (4, T)

    def hermite(values: FloatArray, slopes: FloatArray) -> FloatArray:
        return (
            basis[0][:, None] * values[0]
            + (basis[1] * width)[:, None] * slopes[0]
            + basis[2][:, None] * values[1]
            + (basis[3] * width)[:, None] * slopes[1]
        )

    theta = hermite(span.angles, span.angle_slopes)  # (T, B)
    length = np.maximum(hermite(span.lengths, span.length_slopes), 0.0)
    out = np.empty((len(times), len(span.line.groups), 2))
    out[:, span.line.root_group] = interpolate_hermite(
        motion.track.times, motion.root_points, times
    )
    for i, seg in enumerate(span.line.segments):  # outward: each after its parent group
        step = np.stack([np.cos(theta[:, i]), np.sin(theta[:, i])], axis=-1)
        out[:, seg.child_group] = out[:, seg.parent_group] + length[:, i, None] * step
    return out


def key_pose(pose: MatchedPose, line: BodyLine, index: int, frame: int = 0) -> KeyPose:
    """The turns and bone lengths a key's match gave the joints line ``index`` turned."""
    angles: dict[int, float] = {}
    translations: dict[int, FloatArray] = {}
    for seg in line.segments:
        if seg.offset or seg.degenerate or pose.claimed.get(seg.joint) != index:
            continue
        angles[seg.joint] = float(pose.angles[seg.joint][frame])
        translations[seg.child] = np.array(pose.translations[frame, seg.child])
    return KeyPose(angles, translations)


def smoothstep(u: FloatArray) -> FloatArray:
    """``3u² − 2u³`` (the Hermite basis' ``h01``): 0 at ``u = 0`` and 1 at ``u = 1`` with
    zero slope at both, its steepest slope 1.5 at ``u = ½``."""
    return hermite_basis(u)[2]


def eased_joints(
    motion: TrackMotion,
    k: int,
    poses: Sequence[KeyPose],
    times: FloatArray,
    rest_translations: FloatArray,
    line: int,
) -> EasedJoints:
    """The joints keys ``k`` and ``k+1`` turn that their shared line does not constrain, at
    ``times (T,)`` between them: turns and lengths eased by the smoothstep (module notes);
    the track's other joints held at rest. ``line`` is the track's place in the matcher's
    lines."""
    span = motion.spans[k]
    t0, t1 = motion.track.keys[k].time, motion.track.keys[k + 1].time
    ease = smoothstep((np.asarray(times) - t0) / (t1 - t0))
    start, end = poses[k], poses[k + 1]
    angles = {}
    for joint in sorted((set(start.angles) | set(end.angles)) - span.constrained):
        a, b = start.angles.get(joint, 0.0), end.angles.get(joint, 0.0)
        turn = (b - a + np.pi) % (2 * np.pi) - np.pi  # the short way round
        angles[joint] = a + turn * ease
    translations = {}
    for joint in sorted(set(start.translations) | set(end.translations)):
        a = start.translations.get(joint, rest_translations[joint])
        b = end.translations.get(joint, rest_translations[joint])
        translations[joint] = a + (b - a) * ease[:, None]
    held = motion.joints - span.constrained - set(angles)
    return EasedJoints(motion.view.forward, line, angles, translations, frozenset(held))


def fast_turns(rotations: FloatArray, joints: Sequence[int]) -> FloatArray:
    """The largest turn (degrees) any of ``joints`` makes between consecutive frames of
    local rotations ``(T, J, 4)``: ``(T−1,)``, what a player interpolates across a step."""
    q = np.asarray(rotations)[:, list(joints)]
    dot = np.abs(np.sum(q[1:] * q[:-1], axis=-1))
    turn = np.degrees(2.0 * np.arccos(np.minimum(dot, 1.0)))
    return np.asarray(turn.max(axis=1, initial=0.0), dtype=np.float64)


# Matching -----------------------------------------------------------------------------


Entry = LineTargets | TrackMotion


def match_tracks(
    skeleton: Skeleton, entries: Sequence[Entry], times: FloatArray, *, stretch: bool = True
) -> MatchedPose:
    """:func:`~sketchanim.engine.matcher.match_skeleton` for lines some of which are tracks.

    ``entries`` are the lines in solving order: a :class:`LineTargets` over all ``times``
    for a line of its own, a :class:`TrackMotion` for a track. The frames are matched in
    groups where every track is in one state (at a key, or between two): first each
    track's keys, in solving order (a key's match needs only the lines before it), then
    every group with the keys' turns eased between them. Each frame is solved from the rest
    pose, so the groups' frames are what one match of all frames would give them.
    """
    t = np.asarray(times, dtype=np.float64)
    tracks = [i for i, e in enumerate(entries) if isinstance(e, TrackMotion)]
    if not tracks:
        lines = [e for e in entries if isinstance(e, LineTargets)]
        return match_skeleton(skeleton, lines, stretch=stretch)
    states = {i: track_states(_motion(entries[i]).track.times, t) for i in tracks}
    rest_t = np.asarray(skeleton.translations)
    poses: dict[int, list[KeyPose]] = {}
    for i in tracks:
        motion = _motion(entries[i])
        own = []
        for k, key in enumerate(motion.track.keys):
            frame = int(np.argmin(np.abs(t - key.time)))
            frames = np.array([frame])
            at = {j: states[j][frames] for j in tracks if j < i}
            at[i] = np.array([2 * k])
            targets, eased = _group(entries[: i + 1], frames, t, at, poses, rest_t)
            pose = match_skeleton(skeleton, targets, stretch=stretch, eased=eased)
            own.append(key_pose(pose, key.line, i))
        poses[i] = own

    codes = np.stack([states[i] for i in tracks])  # (tracks, T)
    _, which = np.unique(codes, axis=1, return_inverse=True)
    which = np.asarray(which).reshape(-1)
    n_frames, n_joints = len(t), skeleton.n_joints
    rotations = np.empty((n_frames, n_joints, 4))
    translations = np.empty((n_frames, n_joints, 3))
    stretched: dict[tuple[int, int], None] = {}
    claimed: dict[int, int] = {}
    inexact = 0
    idle = set(range(len(entries)))
    for group in range(int(which.max()) + 1 if n_frames else 0):
        frames = np.flatnonzero(which == group)
        at = {i: states[i][frames] for i in tracks}
        targets, eased = _group(entries, frames, t, at, poses, rest_t)
        pose = match_skeleton(skeleton, targets, stretch=stretch, eased=eased)
        rotations[frames] = pose.rotations
        translations[frames] = pose.translations
        stretched.update(dict.fromkeys(pose.stretched))
        claimed.update(pose.claimed)
        inexact += pose.inexact_frames
        idle &= set(pose.idle_lines)
    return MatchedPose(
        rotations=rotations,
        translations=translations,
        stretched=tuple(stretched),
        claimed=claimed,
        inexact_frames=inexact,
        idle_lines=tuple(sorted(idle)),
    )


def _motion(entry: Entry) -> TrackMotion:
    assert isinstance(entry, TrackMotion)
    return entry


def _group(
    entries: Sequence[Entry],
    frames: IntArray,
    times: FloatArray,
    states: dict[int, IntArray],
    poses: dict[int, list[KeyPose]],
    rest_translations: FloatArray,
) -> tuple[list[LineTargets], list[EasedJoints]]:
    """The matcher's lines and eased joints for ``frames``, where each track is in one
    state (``states``: each track's state at those frames)."""
    targets = []
    eased = []
    for index, entry in enumerate(entries):
        if isinstance(entry, LineTargets):
            twist = entry.twist[frames] if entry.twist is not None else None
            targets.append(LineTargets(entry.line, entry.view, entry.points[frames], twist))
            continue
        state = int(states[index][0])
        k = state // 2
        if state % 2 == 0:  # at key k: its own line, as drawn; the rest of the track at rest
            line = entry.track.keys[k].line
            points = np.broadcast_to(entry.points[k], (len(frames), *entry.points[k].shape))
            targets.append(LineTargets(line, entry.view, np.array(points)))
            held = entry.joints - turned_joints(line)
            eased.append(EasedJoints(entry.view.forward, index, held=frozenset(held)))
            continue
        at = times[frames]
        targets.append(LineTargets(entry.spans[k].line, entry.view, span_points(entry, k, at)))
        eased.append(eased_joints(entry, k, poses[index], at, rest_translations, index))
    return targets, eased
