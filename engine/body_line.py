"""Body lines: the chain of joints a line of action shapes (§3.1, §3.4), and their mapping.

A body line is the tree path between two joints, ``from … root … to``; its *root* is the
path joint nearest the skeleton root. Its geometry is fixed once from the rest pose and the
stroke's view (DESIGN.md "Mapping, orientation, offsets and several lines"):

- coincident joints (within 1e-4 of the line's 3D rest length of their path parent) are
  merged into one *group*, rotated at its top-most member;
- group ``g`` maps to ``s_g``, its cumulative projected rest length from ``from``,
  normalised to [0, 1];
- each pair of consecutive groups is a *segment*, rotated at the group nearer the root;
  where the root is inside the path it has two segments, and the one more parallel to the
  projected rest chord ``to − from`` is matched while the other is an *offset* — except
  where the root has children off the line and does not carry the whole body (the chest
  of an arms line): the line does not turn it, both its segments are offsets, and each
  branch is matched from its first joint (:func:`_keeps_its_root`);
- a segment whose projected rest length is under 0.1 % of the line's is *degenerate*
  (a bone pointing at the camera): it keeps its rest rotation and takes no stretch.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .skeleton import Skeleton, resolve_joint, tree_path
from .sketch import BodyLineRef
from .tolerances import (
    COINCIDENT_FRACTION,
    DEGENERATE_FRACTION,
    TIE_PX,
    TINY,
    UNSEEN_CHAIN_PX,
)
from .view import View

FloatArray = NDArray[np.float64]

#: The text that asks for the nearest maximal chain (§3.4), unless the file defines a body
#: line of that name.
AUTO_LINE = "auto"


@dataclass(frozen=True)
class Segment:
    """A bone of the body line between two consecutive groups.

    Attributes
    ----------
    parent_group, child_group : int
        Group indices (along the line, ``from`` = 0); ``parent_group`` is nearer the root.
    joint : int
        The joint rotated to match it: the parent group's top-most member.
    child : int
        The child group's top-most member, whose local translation sets the bone's length.
    degenerate : bool
        Projected rest length under 0.1 % of the line's.
    offset : bool
        The root's second segment, which moves rigidly with the root.
    """

    parent_group: int
    child_group: int
    joint: int
    child: int
    degenerate: bool
    offset: bool


@dataclass(frozen=True)
class BodyLine:
    """A resolved body line with its rest-pose mapping in one view.

    Attributes
    ----------
    joints : tuple of int
        The tree path, from ``from`` to ``to``.
    groups : tuple of tuple of int
        Coincident-joint groups along the path; each lists its joints top-most first.
    root_group : int
        The group holding the path's root.
    s : (G,) float
        The line parameter of each group, 0 at ``from`` and 1 at ``to``.
    segments : tuple of Segment
        In solving order: from the root outwards, the matched root segment first.
    projected_length : float
        Projected rest length of the line in pixels.
    rest_chord : (2,) float
        Projected rest ``to − from`` in pixels (the orientation rule uses it).
    label : str
        ``From:To`` joint names, for messages.
    """

    joints: tuple[int, ...]
    groups: tuple[tuple[int, ...], ...]
    root_group: int
    s: FloatArray
    segments: tuple[Segment, ...]
    projected_length: float
    rest_chord: FloatArray
    label: str

    @property
    def root(self) -> int:
        return self.groups[self.root_group][0]

    @property
    def key(self) -> frozenset[int]:
        """What makes two body lines the same line: their joints (``A→B`` is ``B→A``)."""
        return frozenset(self.joints)


def is_automatic(ref: BodyLineRef, named: Mapping[str, BodyLineRef]) -> bool:
    """The reference asks for the nearest chain: the text ``auto``, unless the file defines
    a body line of that name."""
    return ref.spec is not None and ref.spec.strip() == AUTO_LINE and AUTO_LINE not in named


def resolve_path(
    skeleton: Skeleton, ref: BodyLineRef, named: Mapping[str, BodyLineRef]
) -> list[int]:
    """The joint path ``from … to`` a stroke's body-line reference names.

    The text form is read here, for every stroke format and the command line alike: a
    name from ``named`` wins; else ``A,B,C`` (a comma anywhere) is a joint list and
    ``FROM:TO`` the tree path between two joints (:func:`split_joint_pair`).

    Raises :class:`InputError` for an unknown name or joint, a single joint, a ``FROM:TO``
    that splits into joints more than one way, and an explicit joint list that is not a
    connected path of parent/child links.
    """
    if ref.spec is not None:
        spec = ref.spec.strip()
        if spec not in named:
            return _text_path(skeleton, spec, named)
        ref = named[spec]
        if ref.spec is not None:
            raise InputError(f"body line {spec!r} must name joints, not another line")
    if ref.joints is not None:
        return _explicit_path(skeleton, ref.joints)
    if ref.from_joint is None or ref.to_joint is None:
        raise InputError("a body line needs both 'from' and 'to'")
    start = resolve_joint(skeleton, ref.from_joint)
    end = resolve_joint(skeleton, ref.to_joint)
    return _tree_path(skeleton, start, end)


def split_joint_pair(skeleton: Skeleton, text: str) -> tuple[int, int]:
    """The two joints ``FROM:TO`` names: split at the ``:`` where both sides name joints.

    Joint names may hold ``:`` themselves (``mixamorig:Head:mixamorig:LeftFoot``), and a
    side may drop its namespace as :func:`resolve_joint` allows. Where several splits name
    joints, the one whose sides are both exact joint names wins, so the ``From:To`` label
    ``convert`` prints always reads back as the same line.

    Raises :class:`InputError` when several splits name different pairs of joints (listing
    them) and when none does (the unknown joint of the split that came closest, with the
    closest names).

    Examples
    --------
    On a Mixamo rig, ``Head:LeftFoot``, ``mixamorig:Head:LeftFoot`` and
    ``mixamorig:Head:mixamorig:LeftFoot`` all name ``mixamorig:Head`` and
    ``mixamorig:LeftFoot``: only one split of each gives two joints.
    """
    splits = [
        (text[:i].strip(), text[i + 1 :].strip()) for i, char in enumerate(text) if char == ":"
    ]
    splits = [(a, b) for a, b in splits if a and b]
    if not splits:
        raise InputError(f"body line {text!r}: FROM:TO needs a joint name on each side of a ':'")
    pairs: dict[tuple[int, int], None] = {}  # in split order
    exact: set[tuple[int, int]] = set()
    closest: tuple[tuple[int, int], InputError] | None = None
    for sides in splits:
        ends: list[int] = []
        n_exact = 0
        failed: InputError | None = None
        for name in sides:
            try:
                joint = resolve_joint(skeleton, name)
            except InputError as err:
                failed = failed or err
                continue
            ends.append(joint)
            n_exact += skeleton.names[joint] == name
        if failed is None:
            pair = (ends[0], ends[1])
            pairs[pair] = None
            if n_exact == 2:
                exact.add(pair)
        elif closest is None or (len(ends), n_exact) > closest[0]:
            # The split that came closest: most sides named, then most named exactly.
            closest = ((len(ends), n_exact), failed)
    if len(pairs) == 1:
        return next(iter(pairs))
    if len(exact) == 1:
        return next(iter(exact))
    if pairs:
        readings = " or ".join(f"{skeleton.names[a]!r} to {skeleton.names[b]!r}" for a, b in pairs)
        raise InputError(
            f"body line {text!r} names more than one pair of joints: {readings}; give the "
            "line as a joint list (A,B,C) or as separate from and to joints"
        )
    assert closest is not None
    raise closest[1]


def _text_path(skeleton: Skeleton, text: str, named: Mapping[str, BodyLineRef]) -> list[int]:
    """The path of a body line written as text that is not one of the file's names."""
    if not text:
        raise InputError("a body line must not be empty")
    if "," in text:
        names = tuple(name.strip() for name in text.split(","))
        if len(names) < 2 or not all(names):
            raise InputError(f"body line {text!r}: a joint list needs at least two joint names")
        return _explicit_path(skeleton, names)
    if ":" in text:
        return _tree_path(skeleton, *split_joint_pair(skeleton, text))
    known = ", ".join(sorted(named)) or "none defined"
    try:
        joint = resolve_joint(skeleton, text)
    except InputError:
        pass
    else:
        raise InputError(
            f"body line {text!r} is one joint ({skeleton.names[joint]}); a body line runs "
            "between two: FROM:TO"
        )
    raise InputError(
        f"unknown body line {text!r} (body_lines: {known}); a body line is a name, "
        "auto, FROM:TO or a joint list A,B,C"
    )


def _explicit_path(skeleton: Skeleton, names: tuple[str, ...]) -> list[int]:
    path = [resolve_joint(skeleton, name) for name in names]
    if len(path) < 2:
        raise InputError("a body line needs at least two joints")
    for a, b in zip(path, path[1:], strict=False):
        if skeleton.parents[a] != b and skeleton.parents[b] != a:
            raise InputError(
                f"joints {skeleton.names[a]!r} and {skeleton.names[b]!r} are not parent "
                "and child; an explicit body line must follow the skeleton"
            )
    if len(set(path)) != len(path):
        raise InputError("an explicit body line must not visit a joint twice")
    # A connected walk without repeats in a tree is the tree path between its ends.
    return path


def _tree_path(skeleton: Skeleton, start: int, end: int) -> list[int]:
    if start == end:
        raise InputError(f"body line from {skeleton.names[start]!r} to itself has no bones")
    path, _ = tree_path(skeleton, start, end)
    return path


def plan_body_line(
    skeleton: Skeleton, path: list[int], view: View, rest_positions: FloatArray
) -> BodyLine:
    """Groups, mapping and segments of the body line along ``path`` seen in ``view``."""
    depths = skeleton.depths()
    root_pos = int(np.argmin(depths[path]))
    label = f"{skeleton.names[path[0]]}:{skeleton.names[path[-1]]}"
    positions = rest_positions[path]
    length_3d = float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1)))
    tol = COINCIDENT_FRACTION * length_3d

    # Groups: walk outwards from the root; a joint coincident with its path parent joins
    # the parent's group.
    group_of = [-1] * len(path)
    groups: list[list[int]] = []
    group_of[root_pos] = 0
    groups.append([path[root_pos]])
    for direction in (-1, 1):
        i = root_pos + direction
        while 0 <= i < len(path):
            parent_i = i - direction
            if np.linalg.norm(positions[i] - positions[parent_i]) <= tol:
                group_of[i] = group_of[parent_i]
                groups[group_of[i]].append(path[i])
            else:
                group_of[i] = len(groups)
                groups.append([path[i]])
            i += direction
    # Order groups along the line (from -> to).
    order = sorted(range(len(groups)), key=lambda g: group_of.index(g))
    remap = {old: new for new, old in enumerate(order)}
    groups_sorted = tuple(tuple(groups[old]) for old in order)
    group_index = [remap[g] for g in group_of]
    root_group = group_index[root_pos]
    first_of_group = [group_index.index(g) for g in range(len(groups_sorted))]

    projected = view.project(positions[first_of_group])
    if not np.all(np.isfinite(projected)):
        raise InputError(f"body line {label} is behind the camera of view {view.name!r}")
    seg_px = np.linalg.norm(np.diff(projected, axis=0), axis=1)
    total = float(np.sum(seg_px))
    cum = np.concatenate([[0.0], np.cumsum(seg_px)])
    s = cum / total if total > 0 else np.linspace(0.0, 1.0, len(cum))
    rest_chord = projected[-1] - projected[0]

    def segment(parent_g: int, child_g: int, offset: bool) -> Segment:
        return Segment(
            parent_group=parent_g,
            child_group=child_g,
            joint=groups_sorted[parent_g][0],
            child=groups_sorted[child_g][0],
            degenerate=bool(
                total <= 0 or seg_px[min(parent_g, child_g)] < DEGENERATE_FRACTION * total
            ),
            offset=offset,
        )

    # Root segments: one towards `from`, one towards `to` when the root is inside the line.
    root_children = []
    if root_group > 0:
        root_children.append(root_group - 1)
    if root_group < len(groups_sorted) - 1:
        root_children.append(root_group + 1)
    segments: list[Segment] = []
    if len(root_children) == 2 and _keeps_its_root(skeleton, path, groups_sorted, root_group):
        # Both branches hang off a root this line does not turn (an arms line through the
        # chest): each is an offset carried by the root's pose from the lines above (or
        # rest), and each branch is matched from its first joint outwards.
        for child_g in root_children:
            segments.append(segment(root_group, child_g, offset=True))
    elif len(root_children) == 2:
        chord = rest_chord / max(np.linalg.norm(rest_chord), TINY)

        def parallelism(child_g: int) -> float:
            d = projected[child_g] - projected[root_group]
            n = np.linalg.norm(d)
            if n < DEGENERATE_FRACTION * max(total, TINY):
                return -1.0
            return abs(float(d @ chord)) / float(n)

        towards_from, towards_to = root_children
        # On a tie the segment towards `from` is matched.
        matched = (
            towards_to if parallelism(towards_to) > parallelism(towards_from) else towards_from
        )
        other = towards_from if matched == towards_to else towards_to
        segments.append(segment(root_group, matched, offset=False))
        segments.append(segment(root_group, other, offset=True))
    elif root_children:
        segments.append(segment(root_group, root_children[0], offset=False))
    for g in range(root_group - 1, 0, -1):
        segments.append(segment(g, g - 1, offset=False))
    for g in range(root_group + 1, len(groups_sorted) - 1):
        segments.append(segment(g, g + 1, offset=False))

    return BodyLine(
        joints=tuple(path),
        groups=groups_sorted,
        root_group=root_group,
        s=s,
        segments=tuple(segments),
        projected_length=total,
        rest_chord=rest_chord,
        label=label,
    )


def _keeps_its_root(
    skeleton: Skeleton,
    path: list[int],
    groups: tuple[tuple[int, ...], ...],
    root_group: int,
) -> bool:
    """Whether a line whose root lies inside its path leaves that root unturned
    (DESIGN.md "Decisions added 2026-12-15": a line rotates only its own branches).

    It does when turning the root would swing joints off the line (the neck and head for an
    arms line through the chest), unless the root carries the whole body — every ancestor's
    other children are leaves (a rig's ``Root`` or IK targets above the hips), so no line
    above can pose it and the offset rule (Fig 3-5) holds there — or unless the line has
    no segment beyond the root's two (a shoulder-to-shoulder line), which the root's turn
    is then the only way to match.
    """
    if len(groups) <= 3:
        return False
    on_line = set(path)
    root_members = groups[root_group]
    if not any(c not in on_line for j in root_members for c in skeleton.children(j)):
        return False  # nothing off the line to swing
    joint = root_members[0]
    parent = int(skeleton.parents[joint])
    while parent >= 0:
        if any(c != joint and skeleton.children(c) for c in skeleton.children(parent)):
            return True  # a branch above: the root is a limb's, not the body's
        joint, parent = parent, int(skeleton.parents[parent])
    return False


def nearest_chain(
    skeleton: Skeleton, points: FloatArray, view: View, rest_positions: FloatArray
) -> list[int]:
    """The maximal linear chain (§3.4) whose rest projection is closest to a stroke.

    Closeness is the symmetric mean distance between the stroke and the chain's projected
    rest polyline (each resampled at 32 points by arc length), so it does not matter which
    end the stroke starts from. Chains seen end-on are skipped. Raises :class:`InputError`
    when the skeleton has no chain to offer.
    """
    from .skeleton import maximal_chains
    from .strokes import arc_length_parameter, sample_polyline

    u = np.linspace(0.0, 1.0, 32)
    drawn = sample_polyline(points, arc_length_parameter(points), u)
    best: tuple[float, list[int]] | None = None
    for chain in maximal_chains(skeleton):
        px = view.project(rest_positions[chain])
        if (
            not np.all(np.isfinite(px))
            or np.sum(np.linalg.norm(np.diff(px, axis=0), axis=1)) <= UNSEEN_CHAIN_PX
        ):
            continue
        rest_line = sample_polyline(px, arc_length_parameter(px), u)
        score = 0.5 * (
            _mean_distance_to_polyline(drawn, rest_line)
            + _mean_distance_to_polyline(rest_line, drawn)
        )
        if best is None or score < best[0] - TIE_PX:
            best = (score, chain)
    if best is None:
        raise InputError("body_line 'auto': the skeleton has no chain visible in this view")
    return best[1]


def _mean_distance_to_polyline(points: FloatArray, polyline: FloatArray) -> float:
    a = polyline[:-1][None]  # (1, S, 2)
    d = np.diff(polyline, axis=0)[None]
    rel = points[:, None] - a  # (P, S, 2)
    length2 = np.maximum(np.sum(d * d, axis=-1), TINY)
    t = np.clip(np.sum(rel * d, axis=-1) / length2, 0.0, 1.0)
    nearest = a + t[..., None] * d
    return float(np.mean(np.min(np.linalg.norm(points[:, None] - nearest, axis=-1), axis=1)))


def joint_samples(line: BodyLine, s: FloatArray) -> NDArray[np.intp]:
    """The indices of line parameters ``s (S,)`` (which hold the line's joint parameters,
    see :func:`sketchanim.engine.pipeline.line_parameters`) nearest its joint groups."""
    return np.abs(s[:, None] - line.s[None, :]).argmin(axis=0)


def bone_length(points: FloatArray, joints: NDArray[np.intp]) -> FloatArray:
    """The length of lines ``(..., S, 2)`` as the body's bones see it: the polyline through
    the samples ``joints`` (a one-bone body bent along a curve is as long as its chord)."""
    at = points[..., joints, :]
    return np.linalg.norm(np.diff(at, axis=-2), axis=-1).sum(axis=-1)
