"""The conversion pipeline: ``plan_lines → build_dynamic_lines → match_skeleton →
pose_to_clip``, each step importable and tested alone (``plan_lines`` cleans and
classifies the strokes as it groups them by body line)."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .analysis import PATH
from .body_line import (
    AUTO_LINE,
    BodyLine,
    is_automatic,
    joint_samples,
    nearest_chain,
    plan_body_line,
    resolve_path,
)
from .classification import StrokeClassification, classify_stroke
from .clip import STRETCH_OFF, Clip, ClipReport, pose_to_clip, sample_times
from .contacts import pin_contacts
from .dynamic_line import DynamicLine
from .elastic import elastic_settings, interpolate_elastic_key_lines
from .errors import InputError
from .facing import front_end, looks_along_up, turned_around, yawed_strokes
from .hop_motion import HopMotion, plan_hop_motion
from .icp_mapping import icp_mappings, rigid_pose_projector
from .keyframes import interpolate_key_lines
from .limits import DEFAULT_LIMITS, Limits, check_limit
from .looping import interpolate_looped_key_lines, loop_period
from .matcher import LineTargets, MatchedPose, match_skeleton
from .options import DEFAULT_FPS, SOLVER_OPTIMIZE, ConvertOptions
from .overdrawn_keys import OverdrawnKey, blend_overdrawn_keys, plan_overdrawn_keys
from .reference_mapping import reference_mapping
from .skeleton import Skeleton, forward_kinematics
from .sketch import (
    AUTO,
    INTERPOLATION_ELASTIC,
    KEY,
    KINDS,
    MAPPING_ICP,
    ORIENT_AS_DRAWN,
    REFERENCE,
    SPACE_TIME,
    SPEED_UNIFORM,
    TWIST,
    WAVE,
    BodyLineRef,
    Sketch,
    Stroke,
)
from .smoothing import fit_hermite_curve
from .space_time import (
    SpaceTimeCurve,
    lower_tip_is_from,
    path_line,
    space_time_curve,
    uniform_speed,
)
from .stretch_limits import limit_stretch
from .strokes import arc_length_parameter, clean_stroke, is_a_tap, sample_polyline
from .tolerances import DISTINCT_PARAMETER, GRID_ROUNDING, SAME_KEY_TIME, STRETCH_WARNING, TINY
from .tracks import (
    Track,
    TrackKey,
    TrackMotion,
    check_track_key,
    fast_turns,
    match_tracks,
    plan_track,
    plan_track_motion,
)
from .transforms import quaternions_to_matrices
from .twist import check_cans, curve_twist_field, key_twist_field
from .view import BUILTIN_VIEWS, View, check_canvas, framing_view
from .wave import WaveLayer, apply_waves, plan_wave, rest_motion, sub_line_span

if TYPE_CHECKING:  # imported when the optimiser runs (scipy.optimize is slow to import)
    from .optimize import OptimizeReport

FloatArray = NDArray[np.float64]

#: Kinds of stroke this version turns into motion.
SUPPORTED_KINDS = (KEY, SPACE_TIME, AUTO, WAVE, REFERENCE)


@dataclass(frozen=True)
class PlannedLine:
    """A body line of the sketch with the strokes that drive it.

    Attributes
    ----------
    line : BodyLine
    view : View
    keys : tuple of Stroke
        Its key strokes, cleaned, in key-time order; on a space-time line, the keys drawn
        over its curve, each ``key_time`` its time ``t*`` (see ``overdrawn``).
    order : int
        Position of its first stroke in the file (ties of root depth are broken by it).
    curve : StrokeClassification or None
        The space-time curve that drives it instead of keys.
    lead_to : bool or None
        For a path: whether its ``to`` end leads (set where the character turns to face
        its travel, :func:`face_travel`); None leaves it to the orientation rule.
    waves : tuple of WaveLayer
        The waves layered on its motion (§5.3.2, engine/wave.py).
    overdrawn : tuple of OverdrawnKey
        The keys drawn over its curve, with their times and influence intervals (§5.3.1).
    reference : str or None
        Where its reference stroke is (§3.5.2), when it has one: it fixes ``line.s``.
    key_mappings : tuple of ((G,) float or None)
        Per key (as ``keys``), the joint parameters along the key's stroke the ICP loop
        found (§3.5.1, :func:`fit_key_mappings`); None, or an empty tuple for all keys:
        ``line.s``.
    track : Track or None
        A track (§4.3, :mod:`~sketchanim.engine.tracks`): keys whose body lines differ;
        ``line`` is then its first key's, ``keys`` its keys in time order.
    """

    line: BodyLine
    view: View
    keys: tuple[Stroke, ...]
    order: int
    curve: StrokeClassification | None = None
    lead_to: bool | None = None
    waves: tuple[WaveLayer, ...] = ()
    overdrawn: tuple[OverdrawnKey, ...] = ()
    reference: str | None = None
    key_mappings: tuple[FloatArray | None, ...] = ()
    track: Track | None = None

    @property
    def body_lines(self) -> tuple[BodyLine, ...]:
        """Its body lines: a track's keys' (each once, in key order), else ``line``."""
        if self.track is None:
            return (self.line,)
        return tuple({k.line.key: k.line for k in self.track.keys}.values())


@dataclass(frozen=True)
class StrokePlan:
    """What the pipeline makes of one stroke.

    Attributes
    ----------
    stroke : Stroke
        As read, with the body line it takes (the default when it names none).
    classification : StrokeClassification or None
        None for a kind not animated yet, and for a tap passed over.
    line : BodyLine or None
        The body line it landed on (None without a skeleton, or for a tap).
    skipped : str
        Why it is passed over (its warning names the stroke too); "" when it is used.
    overdrawn : OverdrawnKey or None
        A key drawn over its line's space-time curve: its time and influence (§5.3.1).
    loop_period : float or None
        A key of a line that loops: the loop's period, seconds.
    """

    stroke: Stroke
    classification: StrokeClassification | None = None
    line: BodyLine | None = None
    skipped: str = ""
    overdrawn: OverdrawnKey | None = None
    loop_period: float | None = None


@dataclass(frozen=True)
class ConvertResult:
    """A clip and what the user should hear about how it was made.

    ``turned`` says the character was yawed 180° to face its path's travel
    (:func:`face_travel`): ``lines`` were planned and ``pose`` matched on that turned rest
    pose, ``rest``. With ``--solver optimize``, ``optimized`` says what the optimiser did
    and ``targets`` are the lines it matched (the dynamic lines at their joints).
    """

    clip: Clip
    lines: tuple[PlannedLine, ...]
    pose: MatchedPose
    report: ClipReport
    warnings: tuple[str, ...]
    turned: bool = False
    rest: Skeleton | None = None
    optimized: OptimizeReport | None = None
    targets: tuple[LineTargets, ...] = ()


def resolve_views(
    sketch: Sketch, skeleton: Skeleton, default_view: str | None = None
) -> tuple[dict[str, View], str]:
    """The views strokes may name: the built-in framings of the character's rest pose
    (``front``, ``back``, ``left``, ``right``, ``top``), replaced by the file's own views
    of the same name, plus the file's other views; and the name of the default view."""
    width, height = sketch.canvas
    check_canvas(width, height)  # (the readers check where they can name the element)
    rest = skeleton.rest_positions()
    views = {name: framing_view(name, rest, width, height) for name in BUILTIN_VIEWS}
    views.update(sketch.views)
    name = default_view or "front"
    if name not in views:
        raise InputError(f"unknown view {name!r}; views: {', '.join(sorted(views))}")
    return views, name


def plan_lines(
    sketch: Sketch,
    strokes: Sequence[Stroke],
    skeleton: Skeleton,
    views: dict[str, View],
    default_view: str,
    default_body_line: BodyLineRef | None = None,
) -> tuple[list[PlannedLine], list[str]]:
    """Group the strokes by body line, fix each line's mapping in its view and classify its
    strokes (key lines or one space-time curve).

    ``strokes`` are as read (a space-time curve's pauses are timing, so cleaning depends on
    the use); a stroke naming no body line takes ``default_body_line`` (else ``"auto"``).
    A stroke that cannot join the line it landed on without naming it is passed over with
    a warning (the rule :func:`classify_strokes` shares). Returns the lines sorted
    root-side first (by the depth of their root, ties in stroke order), and warnings.
    """
    _, planned, warnings = _plan(
        sketch, strokes, skeleton, views, default_view, default_body_line, list_unsupported=False
    )
    return planned, warnings


def classify_strokes(
    sketch: Sketch,
    skeleton: Skeleton | None = None,
    *,
    default_view: str | None = None,
    default_body_line: BodyLineRef | None = None,
) -> tuple[list[StrokePlan], list[str]]:
    """What ``convert`` makes of every stroke of a sketch, and its warnings.

    With a skeleton, each stroke is planned exactly as :func:`plan_lines` plans it (the
    same body lines, classifications, strokes passed over, warnings and errors); kinds not
    animated yet are listed (classification None) where ``convert`` refuses them. Without
    one, no body line is resolved: an ``auto`` stroke without ``key_time`` is a curve.
    """
    views: dict[str, View] = dict(sketch.views)
    view = default_view or "front"
    if skeleton is not None:
        views, view = resolve_views(sketch, skeleton, default_view)
    plans, planned, warnings = _plan(
        sketch, sketch.strokes, skeleton, views, view, default_body_line, list_unsupported=True
    )
    if skeleton is not None:
        rest = face_travel(skeleton, planned)
        if rest is not skeleton:  # planned as convert plans it: on the turned character
            strokes = _turned_with(sketch.strokes, planned[0], skeleton, views, view)
            plans, _, warnings = _plan(
                sketch, strokes, rest, views, view, default_body_line, list_unsupported=True
            )
    return plans, warnings


def _plan(
    sketch: Sketch,
    strokes: Sequence[Stroke],
    skeleton: Skeleton | None,
    views: dict[str, View],
    default_view: str,
    default_body_line: BodyLineRef | None,
    *,
    list_unsupported: bool,
) -> tuple[list[StrokePlan], list[PlannedLine], list[str]]:
    """The one walk over the strokes ``convert`` and ``classify`` share.

    The rule for a stroke that cannot be used: when its body line is named in the file,
    that is an error; when the line came by default — the nearest chain (``auto``) or
    ``default_body_line`` — the stroke is passed over with a warning, as recordings
    (Quick, Draw!, InkML), which name no lines, hold pen taps and more strokes than lines.
    """
    default_body_line = default_body_line or BodyLineRef(spec=AUTO_LINE)
    rest = skeleton.rest_positions() if skeleton is not None else None
    by_key: dict[frozenset[int], _LineDraft] = {}
    plans: list[StrokePlan] = []
    warnings: list[str] = []
    waves: list[_WaveDraft] = []  # placed once every other stroke has found its line
    tracks: dict[str, _TrackDraft] = {}  # by name, planned once every stroke is read

    for order, raw in enumerate(strokes):
        ref = raw.body_line or default_body_line
        automatic = is_automatic(ref, sketch.body_lines)
        by_default = raw.body_line is None or automatic

        try:
            stroke = clean_stroke(raw)  # validation for every kind
        except InputError as err:
            if not is_a_tap(raw):
                raise
            _pass_over(
                plans, warnings, raw, by_default, err.message, "the stroke (a tap) is skipped"
            )
            continue
        if stroke.kind not in KINDS:
            raise InputError(f"unknown kind {stroke.kind!r}", where=stroke.where)
        if stroke.kind not in SUPPORTED_KINDS:
            if list_unsupported:
                plans.append(StrokePlan(raw))
                continue
            # DESIGN.md's twist-can stroke: the cans are a list on the stroke they turn
            hint = ""
            if stroke.kind == TWIST:
                hint = "; give twist cans as a 'twist' list on the key or space-time stroke"
            raise InputError(
                f"kind {stroke.kind!r} is not supported by this version of sketchanim "
                f"(supported: {', '.join(SUPPORTED_KINDS)}){hint}",
                where=stroke.where,
            )
        stroke = dataclasses.replace(stroke, body_line=ref)
        raw = dataclasses.replace(raw, body_line=ref)
        used = raw if stroke.kind != KEY else stroke
        if skeleton is None or rest is None:
            if stroke.kind in (WAVE, REFERENCE):  # layers, not keys or curves
                plans.append(StrokePlan(raw))
                continue
            if stroke.track is not None:
                check_track_key(stroke, stroke.track)
            classified = classify_stroke(used)
            warnings.extend(classified.warnings)
            check_cans(stroke.twist, on_curve=classified.kind == SPACE_TIME, where=stroke.where)
            if stroke.kind != KEY:  # a key may take its time from a curve (unknown here)
                _check_key_time(stroke, classified)
            plans.append(StrokePlan(raw, classified))
            continue

        view_name = stroke.view or default_view
        if view_name not in views:
            raise InputError(
                f"unknown view {view_name!r}; views: {', '.join(sorted(views))}",
                where=stroke.where,
            )
        try:
            if automatic:
                path = nearest_chain(skeleton, stroke.points, views[view_name], rest)
            else:
                path = resolve_path(skeleton, ref, sketch.body_lines)
        except InputError as err:
            raise err.located(where=stroke.where) from None
        if stroke.kind == WAVE:
            waves.append(_WaveDraft(len(plans), stroke, raw, path, view_name, order, by_default))
            plans.append(StrokePlan(raw))
            continue
        if stroke.track is not None:  # §4.3: planned with its track once all are read
            track = tracks.setdefault(stroke.track, _TrackDraft(view_name, order))
            if track.view != view_name:
                raise InputError(
                    f"track {stroke.track!r} is drawn in view {track.view!r} by "
                    f"{track.keys[0][0].where} and in view {view_name!r} here; the keys of a "
                    "track share one view",
                    where=stroke.where,
                )
            check_track_key(stroke, stroke.track)
            track.keys.append((stroke, path, len(plans)))
            plans.append(StrokePlan(raw, classify_stroke(stroke)))
            continue
        key = frozenset(path)
        draft = by_key.get(key)
        if draft is None:
            try:
                line = plan_body_line(skeleton, path, views[view_name], rest)
            except InputError as err:
                raise err.located(where=stroke.where) from None
            draft = by_key[key] = _LineDraft(line=line, view=view_name, order=order)
        line = draft.line
        skip = functools.partial(_pass_over, plans, warnings, raw, by_default, line=line)
        why = (
            f"the stroke is skipped (its body line {line.label} was chosen as the nearest chain)"
            if automatic
            else f"the stroke is skipped (its body line {line.label} is the default for "
            "strokes that name none)"
        )

        if draft.view != view_name:
            skip(
                f"its body line {ref.describe()} is drawn in view {draft.view!r} by an "
                f"earlier stroke and in view {view_name!r} here; the strokes of one body "
                "line share one view",
                why,
            )
            continue
        if stroke.kind == REFERENCE:  # eq 3.4: the line's mapping, for all its strokes
            if draft.reference is not None:
                raise InputError(
                    f"body line {line.label} already has the reference {draft.reference}",
                    where=stroke.where,
                )
            draft.reference = stroke.where
            draft.line = reference_mapping(line, stroke, views[view_name], rest, skeleton.names)
            plans.append(StrokePlan(raw, None, draft.line))
            continue
        classified = classify_stroke(used, body_length_px=line.projected_length or None)
        warnings.extend(classified.warnings)
        check_cans(stroke.twist, on_curve=classified.kind == SPACE_TIME, where=stroke.where)
        if classified.kind == SPACE_TIME:
            other = draft.curve.stroke if draft.curve is not None else draft.keyframes_only
            if other is not None:
                skip(
                    f"its body line is already driven by {other.where}; a body line takes "
                    "one space-time curve, and keys drawn over it from strokes of kind "
                    "'key' or on a body line the file names",
                    why,
                    classification=classified,
                )
                continue
            draft.curve = classified
            plans.append(StrokePlan(raw, classified, line))
            continue
        # A key over-sketches a curve of its line (§5.3.1) when it says it is a key or its
        # line is named: an 'auto' stroke on a line taken by default (recordings hold many)
        # is passed over there, as before over-sketching existed.
        overdraws = stroke.kind == KEY or not by_default
        if not overdraws:
            _check_key_time(stroke, classified)
        if draft.curve is not None and not overdraws:
            skip(
                f"its body line is already driven by the space-time curve "
                f"{draft.curve.stroke.where}; an 'auto' stroke on a body line it took by "
                'default does not over-sketch a curve (make it "kind": "key" or name its '
                "body line)",
                why,
                classification=classified,
            )
            continue
        if not overdraws and draft.keyframes_only is None:
            draft.keyframes_only = stroke
        if stroke.key_time is None:  # its time is found on the curve once the file is read
            draft.plan_index.append(len(plans))
            draft.keys.append(stroke)
            plans.append(StrokePlan(raw, classified, line))
            continue
        clash = next(
            (
                o
                for o in draft.keys
                if o.key_time is not None and abs(_key_time(o) - stroke.key_time) <= SAME_KEY_TIME
            ),
            None,
        )
        if clash is not None:
            skip(
                f"key_time {stroke.key_time:g} s is also the key time of {clash.where} "
                "on the same body line",
                why,
                classification=classified,
            )
            continue
        draft.plan_index.append(len(plans))
        draft.keys.append(stroke)
        plans.append(StrokePlan(raw, classified, line))
        if draft.curve is None and is_reversed(stroke, line):
            warnings.append(reversed_key_warning(stroke, line, skeleton))

    if skeleton is not None and rest is not None:
        _place_waves(waves, by_key, plans, warnings, skeleton, views, rest)
    depths = skeleton.depths() if skeleton is not None else None
    planned: list[PlannedLine] = []
    for draft in by_key.values():
        if not draft.keys and draft.curve is None and not draft.waves:
            continue  # every stroke that landed on it was passed over
        if draft.curve is None:
            for stroke, index in zip(draft.keys, draft.plan_index, strict=True):
                as_key = plans[index].classification
                if stroke.key_time is None and as_key is not None:
                    _check_key_time(stroke, as_key)  # no curve to take its time from
        if draft.reference is not None:  # the reference fixes the mapping: no other
            mapped = next((k for k in draft.keys if k.mapping is not None), None)
            if mapped is not None:
                raise InputError(
                    f"mapping {mapped.mapping!r} on a key of body line {draft.line.label}, "
                    f"whose mapping the reference {draft.reference} fixes; a line takes a "
                    "reference stroke or 'mapping' on its keys, not both",
                    where=mapped.where,
                )
        view = views[draft.view]
        line = draft.line
        if line.projected_length <= 0:
            warnings.append(
                f"body line {line.label} is seen end-on in view {view.name!r}; "
                "it has nothing to match and keeps its rest pose"
            )
            continue
        if draft.curve is not None and draft.keys:
            planned.append(_over_sketched(draft, view, plans))
            if skeleton is not None:  # keys drawn before the curve: not turned by the rule
                for stroke in draft.keys:
                    said = reversed_key_warning(stroke, line, skeleton)
                    if said in warnings:
                        warnings.remove(said)
            continue
        keys = tuple(sorted(draft.keys, key=_key_time))
        waves_on = tuple(draft.waves)
        period = loop_period(keys, np.array([_key_time(k) for k in keys]))
        if period is not None:
            for index in draft.plan_index:
                plans[index] = dataclasses.replace(plans[index], loop_period=period)
        planned.append(
            PlannedLine(
                line,
                view,
                keys,
                draft.order,
                draft.curve,
                waves=waves_on,
                reference=draft.reference,
            )
        )
    if skeleton is not None and rest is not None:
        planned += _plan_tracks(tracks, by_key, plans, warnings, skeleton, views, rest)
    if depths is not None:
        planned.sort(key=lambda p: (int(depths[p.line.root]), p.order))
    return plans, planned, warnings


@dataclass
class _TrackDraft:
    """A track while its keys are being gathered: each key with its joint path and the
    place of its StrokePlan."""

    view: str
    order: int
    keys: list[tuple[Stroke, list[int], int]] = field(default_factory=list)


def _plan_tracks(
    tracks: dict[str, _TrackDraft],
    by_key: dict[frozenset[int], _LineDraft],
    plans: list[StrokePlan],
    warnings: list[str],
    skeleton: Skeleton,
    views: dict[str, View],
    rest: FloatArray,
) -> list[PlannedLine]:
    """Each track's line (§4.3): its keys on their own body lines (a line's reference
    mapping applies to them), checked by :func:`~sketchanim.engine.tracks.plan_track`."""
    out = []
    for name, draft in tracks.items():
        view = views[draft.view]
        keys = []
        for stroke, path, index in draft.keys:
            other = by_key.get(frozenset(path))
            if other is not None and (other.curve is not None or other.keys or other.waves):
                label = other.line.label
                if other.curve is not None:
                    problem = (
                        f"is driven by the space-time curve {other.curve.stroke.where}; keys on a "
                        "track are not drawn over a curve (over-sketched keys take no track)"
                    )
                elif other.keys:
                    problem = (
                        f"has keys of its own ({other.keys[0].where}); give them the track "
                        "too, or put this key on no track"
                    )
                else:
                    problem = (
                        f"carries a wave ({other.waves[0].stroke.where}); waves are not "
                        "layered on tracks"
                    )
                raise InputError(
                    f"track {name!r}: its body line {label} {problem}", where=stroke.where
                )
            mapped = None  # a reference drawn for the line in the track's view maps it (eq 3.4)
            if other is not None and other.reference is not None and other.view == draft.view:
                mapped = other.line
            try:
                line = mapped or plan_body_line(skeleton, path, view, rest)
            except InputError as err:
                raise err.located(where=stroke.where) from None
            if line.projected_length <= 0:
                raise InputError(
                    f"track {name!r}: its body line {line.label} is seen end-on in view "
                    f"{view.name!r} and has nothing to match",
                    where=stroke.where,
                )
            keys.append(TrackKey(stroke, line))
            plans[index] = dataclasses.replace(plans[index], line=line)
            if is_reversed(stroke, line):
                warnings.append(reversed_key_warning(stroke, line, skeleton))
        track = plan_track(name, keys, skeleton.names)
        strokes = tuple(k.stroke for k in track.keys)
        out.append(PlannedLine(track.keys[0].line, view, strokes, draft.order, track=track))
    return out


def _pass_over(
    plans: list[StrokePlan],
    warnings: list[str],
    stroke: Stroke,
    by_default: bool,
    problem: str,
    why: str,
    *,
    line: BodyLine | None = None,
    classification: StrokeClassification | None = None,
) -> None:
    """A stroke that cannot be used: an error (``problem``) when the file named its body
    line, else passed over with a warning saying ``why`` the stroke could be dropped."""
    if not by_default:
        raise InputError(problem, where=stroke.where)
    warnings.append(f"{stroke.where}: {problem}; {why}")
    plans.append(StrokePlan(stroke, classification, line, skipped=f"{problem}; {why}"))


def _check_key_time(stroke: Stroke, classified: StrokeClassification) -> None:
    """A stroke used as a key line must sit somewhere on the timeline."""
    if classified.kind == SPACE_TIME or stroke.key_time is not None:
        return
    raise InputError(
        "a key stroke needs 'key_time' (seconds)"
        if stroke.kind == KEY
        else f"this 'auto' stroke is a key line ({classified.reason}) and needs "
        '\'key_time\' (seconds); or make it "kind": "space-time"',
        where=stroke.where,
    )


@dataclass
class _LineDraft:
    """A body line while its strokes are being gathered."""

    line: BodyLine
    view: str
    order: int
    keys: list[Stroke] = field(default_factory=list)
    curve: StrokeClassification | None = None
    waves: list[WaveLayer] = field(default_factory=list)
    # where each key's StrokePlan is in the plans, and the first key that cannot
    # over-sketch a curve (an 'auto' stroke on a line taken by default)
    plan_index: list[int] = field(default_factory=list)
    keyframes_only: Stroke | None = None
    reference: str | None = None  # where the line's reference stroke is, once read


@dataclass(frozen=True)
class _WaveDraft:
    """A wave stroke waiting for the line it rides on (engine/wave.py)."""

    plan: int  # its place in the plans
    stroke: Stroke
    raw: Stroke
    path: list[int]
    view: str
    order: int
    by_default: bool


def _place_waves(
    waves: Sequence[_WaveDraft],
    by_key: dict[frozenset[int], _LineDraft],
    plans: list[StrokePlan],
    warnings: list[str],
    skeleton: Skeleton,
    views: dict[str, View],
    rest: FloatArray,
) -> None:
    """Put each wave on the line it rides on: the line of its own joints, else the first
    line (in file order) its body line lies along, else a line of its own, which only
    waves move (over its rest pose). A wave drawn in another view than that line's is
    passed over by the rule of :func:`_plan`."""
    for wave in waves:
        view = views[wave.view]
        try:
            own = plan_body_line(skeleton, wave.path, view, rest)
        except InputError as err:
            raise err.located(where=wave.stroke.where) from None
        host = by_key.get(own.key)
        span = sub_line_span(host.line, wave.path) if host is not None else None
        if span is None:
            host = next(
                (
                    d
                    for d in by_key.values()
                    if (d.keys or d.curve is not None) and sub_line_span(d.line, wave.path)
                ),
                None,
            )
            span = sub_line_span(host.line, wave.path) if host is not None else None
        if host is None or span is None:
            host = by_key[own.key] = _LineDraft(line=own, view=wave.view, order=wave.order)
            span = (0.0, 1.0)
        if host.view != wave.view:
            _pass_over(
                plans,
                warnings,
                wave.raw,
                wave.by_default,
                f"the wave rides on body line {host.line.label}, drawn in view {host.view!r} "
                f"by an earlier stroke, and is drawn in view {wave.view!r}; a wave is drawn "
                "in its line's view",
                "the stroke is skipped",
                line=host.line,
            )
            plans[wave.plan] = plans.pop()
            continue
        alone = not host.keys and host.curve is None
        groups = [g[0] for g in host.line.groups]
        rest_px = view.project(rest[groups]) if alone else None
        try:
            layer = plan_wave(wave.stroke, own, span, rest_px)
        except InputError as err:
            raise err.located(where=wave.stroke.where) from None
        host.waves.append(layer)
        plans[wave.plan] = StrokePlan(wave.raw, None, host.line)


def _over_sketched(draft: _LineDraft, view: View, plans: list[StrokePlan]) -> PlannedLine:
    """The line of a space-time curve with keys drawn over it (§5.3.1): each key at the
    time it gives or finds on the curve (:mod:`~sketchanim.engine.overdrawn_keys`), its
    StrokePlan told the time and the influence interval."""
    curve = draft.curve
    assert curve is not None
    planned = PlannedLine(draft.line, view, (), draft.order, curve)
    for stroke in draft.keys:
        if stroke.loop:
            raise InputError(
                "'loop' repeats the keys of a line no space-time curve drives; this key is "
                f"drawn over {curve.stroke.where}",
                where=stroke.where,
            )
    overdrawn = plan_overdrawn_keys(line_curve(planned), curve.hops, draft.keys)
    order = {id(stroke): i for i, stroke in enumerate(draft.keys)}
    for before, after in zip(overdrawn[:-1], overdrawn[1:], strict=True):
        if after.time - before.time <= SAME_KEY_TIME:
            later = max(before, after, key=lambda k: order[id(k.stroke)])
            other = before if later is after else after
            raise InputError(
                f"it sits at {later.time:g} s on {curve.stroke.where}, the time of "
                f"{other.stroke.where} on the same body line",
                where=later.stroke.where,
            )
    for key in overdrawn:
        index = draft.plan_index[order[id(key.stroke)]]
        plans[index] = dataclasses.replace(plans[index], overdrawn=key)
    keys = tuple(dataclasses.replace(k.stroke, key_time=k.time) for k in overdrawn)
    return dataclasses.replace(planned, keys=keys, overdrawn=overdrawn)


def _key_time(stroke: Stroke) -> float:
    assert stroke.key_time is not None
    return float(stroke.key_time)


def _times_of(planned: PlannedLine) -> FloatArray:
    return np.array([_key_time(k) for k in planned.keys])


def is_reversed(stroke: Stroke, line: BodyLine) -> bool:
    """Whether the orientation rule turns a key stroke end for end (DESIGN.md "Mapping,
    orientation"): ``(last − first) · (to − from)_projected < 0``, unless the stroke says
    ``"orient": "as-drawn"``."""
    points = stroke.points
    return (
        stroke.orient != ORIENT_AS_DRAWN and float((points[-1] - points[0]) @ line.rest_chord) < 0
    )


def reversed_key_warning(stroke: Stroke, line: BodyLine, skeleton: Skeleton) -> str:
    """The one line that says the orientation rule turned a key end for end (a head-down
    key is turned upright), naming the stroke."""
    first, last = (skeleton.names[line.joints[i]] for i in (0, -1))
    return (
        f"{stroke.where}: key drawn from the {last} end towards {first}, against body line "
        f"{line.label}; it is turned end for end so {first} is at its first point "
        '("orient": "as-drawn" keeps it as drawn)'
    )


def oriented_points(stroke: Stroke, line: BodyLine) -> FloatArray:
    """The stroke's samples with ``s = 0`` at the body line's ``from`` joint (DESIGN.md
    orientation rule, :func:`is_reversed`)."""
    if is_reversed(stroke, line):
        return stroke.points[::-1].copy()
    return stroke.points


def line_parameters(line: BodyLine, n_uniform: int) -> FloatArray:
    """The S line parameters a key line is sampled at: ``n_uniform`` evenly spaced ones and
    the parameters of the line's joint groups, so the joints' targets are exact stroke
    points."""
    s = np.unique(np.concatenate([np.linspace(0.0, 1.0, n_uniform), line.s]))
    keep = np.concatenate([[True], np.diff(s) > DISTINCT_PARAMETER])
    return s[keep]


def key_line_polyline(stroke: Stroke, line: BodyLine) -> FloatArray:
    """A key stroke as its line of action: oriented, optionally C/S-smoothed (§3.1)."""
    points = oriented_points(stroke, line)
    if stroke.smooth:
        points = fit_hermite_curve(points, stroke.smooth)
    return points


def key_line_points(
    stroke: Stroke, line: BodyLine, s: FloatArray, mapping: FloatArray | None = None
) -> FloatArray:
    """A key stroke as a line of action at parameters ``s (S,)``, parameterised by arc
    length (the samples linearly interpolated).

    With ``mapping`` (the ``(G,)`` parameters of the line's joint groups along the stroke,
    :func:`fit_key_mappings`), ``s`` is read through the piecewise-linear warp that takes
    each group's ``line.s`` to its parameter in ``mapping``: the joints' targets are the
    stroke at ``mapping``, and each bone covers its stretch of the stroke evenly.
    """
    points = key_line_polyline(stroke, line)
    if mapping is not None:
        s = np.interp(s, line.s, mapping)
    return sample_polyline(points, arc_length_parameter(points), s)


def icp_keys(planned: PlannedLine, default: str | None) -> list[bool]:
    """Which of ``planned``'s keys ask for the ICP mapping (§3.5.1): their ``mapping``,
    else ``default`` (``convert --mapping``)."""
    return [(k.mapping or default) == MAPPING_ICP for k in planned.keys]


def fit_key_mappings(
    skeleton: Skeleton, planned: PlannedLine, default: str | None, warnings: list[str]
) -> PlannedLine:
    """``planned`` with the ICP mapping (§3.5.1) of each key stroke that asks for it — its
    ``mapping``, else ``default`` (``convert --mapping``) — in ``key_mappings``.

    A line whose reference stroke fixes its mapping keeps it (a key that also says
    ``mapping`` was refused when the line was planned). Keys drawn over a space-time curve
    are read at the curve's mapping: one that says ``icp`` is told so in ``warnings``.
    All the ICP keys of a line are solved together (the matcher vectorised over them);
    one whose loop stopped at the cap still moving gets a warning, and its last mapping.
    """
    if planned.track is not None:  # its keys' lines differ; mapping 'icp' was refused
        if default == MAPPING_ICP:
            warnings.append(
                f"--mapping icp: the keys of track {planned.track.name!r} keep the arc-length "
                "mapping (the ICP loop re-maps one body line; a track's body lines change)"
            )
        return planned
    wanted = icp_keys(planned, default)
    if planned.curve is not None:
        if any(k.mapping == MAPPING_ICP for k in planned.keys):
            warnings.append(
                f"body line {planned.line.label}: keys drawn over its space-time curve are "
                "read at the curve's mapping; mapping 'icp' applies to key lines alone and "
                "is ignored there"
            )
        return planned
    if planned.reference is not None or not any(wanted):
        return planned
    keys = [k for k, w in zip(planned.keys, wanted, strict=True) if w]
    result = icp_mappings(
        rigid_pose_projector(skeleton, planned.line, planned.view),
        [key_line_polyline(k, planned.line) for k in keys],
        planned.line.s,
    )
    found = iter(result.mappings)
    for key, settled, passes in zip(keys, result.settled, result.iterations, strict=True):
        if not settled:
            warnings.append(
                f"{key.where}: the ICP mapping was still moving after {passes} passes; its "
                "last mapping is used"
            )
    mappings = tuple(next(found) if w else None for w in wanted)
    return dataclasses.replace(planned, key_mappings=mappings)


def line_curve(planned: PlannedLine) -> SpaceTimeCurve:
    """The space-time curve ``c(u)`` of a line driven by one, placed on the timeline."""
    classified = planned.curve
    assert classified is not None and classified.analysis is not None
    stroke = classified.stroke
    return space_time_curve(
        stroke.points,
        stroke.times,
        classified.analysis,
        start=stroke.start,
        time_scale=stroke.time_scale,
    )


def build_dynamic_lines(
    lines: Sequence[PlannedLine],
    times: FloatArray,
    *,
    line_samples: int,
    stretch_limits: tuple[float, float] | None = None,
    warnings: list[str] | None = None,
    hop_plans: dict[int, HopMotion] | None = None,
) -> list[DynamicLine]:
    """Each line's dynamic line over ``times``: its key strokes interpolated in polar form
    (eq 5.3), or its space-time curve's path, bounce or roll (§5.2.2), its length held
    within ``stretch_limits`` of the body's (a warning added to ``warnings`` when the
    strokes ask for more).

    ``hop_plans`` keeps the bounces' and rolls' plans by line index between calls on the
    same ``lines`` and ``line_samples`` at other times (what a line's hops are does not
    depend on the times it is sampled at)."""
    out = []
    for index, planned in enumerate(lines):
        s = line_parameters(planned.line, line_samples)
        anchor = int(np.argmin(np.abs(s - planned.line.s[planned.line.root_group])))
        if planned.curve is not None:
            curve = line_curve(planned)
            hops = planned.curve.hops
            try:
                if hops[0].behaviour == PATH:
                    if planned.curve.stroke.speed == SPEED_UNIFORM:
                        curve = uniform_speed(curve)
                    as_drawn = planned.curve.stroke.orient == ORIENT_AS_DRAWN
                    points = path_line(
                        curve, planned.line, s, times, as_drawn=as_drawn, lead_to=planned.lead_to
                    )
                else:
                    if planned.curve.stroke.speed == SPEED_UNIFORM:
                        raise InputError(
                            "speed 'uniform' applies to paths and waves; a bounce or roll is "
                            "timed by the pen (its contacts by the time spent at them)"
                        )
                    motion = hop_plans.get(index) if hop_plans is not None else None
                    if motion is None:
                        analysis = planned.curve.analysis
                        assert analysis is not None
                        motion = plan_hop_motion(curve, analysis, hops, planned.line, s)
                        if hop_plans is not None:
                            hop_plans[index] = motion
                    points = motion.at(times)
                    # a hop's lower tip stands on its contacts
                    anchor = 0 if lower_tip_is_from(planned.line) else len(s) - 1
            except InputError as err:
                raise err.located(where=planned.curve.stroke.where) from None
            if planned.overdrawn:  # keys drawn over the curve (§5.3.1)
                points = blend_overdrawn_keys(points, times, s, planned.overdrawn)
                if warnings is not None and any(
                    o.stroke.interpolation == INTERPOLATION_ELASTIC for o in planned.overdrawn
                ):
                    warnings.append(
                        f"body line {planned.line.label}: keys drawn over its space-time "
                        "curve blend into the curve's motion; interpolation 'elastic' applies "
                        "to key lines alone and is ignored there"
                    )
        elif planned.keys:
            mappings = planned.key_mappings or (None,) * len(planned.keys)
            key_points = np.stack(
                [
                    key_line_points(k, planned.line, s, m)
                    for k, m in zip(planned.keys, mappings, strict=True)
                ]
            )
            key_times = np.array([_key_time(k) for k in planned.keys])
            period = loop_period(planned.keys, key_times)
            elastic = elastic_settings(planned.keys)
            if elastic is not None:  # §4.2: the line as a simulated elastic chain
                if period is not None:
                    raise InputError(
                        "a looping body line cannot be elastic (its keys repeat; the "
                        "chain's momentum would not)",
                        where=planned.keys[0].where,
                    )
                stiffness, damping = elastic
                points = interpolate_elastic_key_lines(
                    key_times, key_points, times, stiffness=stiffness, damping=damping
                )
            elif period is None:
                points = interpolate_key_lines(key_times, key_points, times)
            else:  # the keys repeat over the whole clip (§5.3.1)
                points = interpolate_looped_key_lines(key_times, key_points, times, period)
        else:  # only waves move it: they ride on its rest pose
            points = rest_motion(planned.waves[0], planned.line, s, len(times))
        if stretch_limits is not None:
            points, low, high = limit_stretch(
                points,
                planned.line.projected_length,
                stretch_limits,
                anchor,
                joint_samples(planned.line, s),
            )
            lo, hi = stretch_limits
            if (low < lo or high > hi) and warnings is not None:
                warnings.append(
                    f"body line {planned.line.label}: the strokes ask for {low:.2f} to "
                    f"{high:.2f} times its length; held within {lo:g} to {hi:g} "
                    "(--stretch-limits)"
                )
        # §5.3.2: angles added, lengths (held above) and the anchor kept
        points = apply_waves(points, planned.waves, s, times, anchor)
        out.append(DynamicLine(s=s, points=points, twist=twist_field(planned, s, times)))
    return out


def twist_field(planned: PlannedLine, s: FloatArray, times: FloatArray) -> FloatArray:
    """The twist field ``γ(s, t)`` ``(T, S)`` of a line's twist cans
    (:mod:`sketchanim.engine.twist`): its keys' cans, or its space-time curve's."""
    if planned.curve is not None:
        curve = line_curve(planned)
        return curve_twist_field(
            planned.curve.stroke.twist, lambda u: float(curve.clip_time(u)), s, times
        )
    key_times = np.array([_key_time(k) for k in planned.keys])
    return key_twist_field(key_times, [k.twist for k in planned.keys], s, times)


#: No body-line segment turns more than this between two output samples: where a frame
#: step would, samples are added within it (glTF and USD keep them; BVH, one frame time,
#: cannot).
REFINE_TURN_DEG = 45.0
#: Segments shorter than this fraction of the body's projected length have no direction.
SHORT_SEGMENT_FRACTION = 1e-3
#: Rounds of adding samples (a turn that is not uniform within a step may need a second).
REFINE_PASSES = 3
#: The most samples one frame step is split into.
MAX_REFINE = 32


def refinement_times(
    lines: Sequence[PlannedLine], dynamic: Sequence[DynamicLine], times: FloatArray
) -> FloatArray:
    """Times to add within the steps of ``times`` where a body line's segment (between its
    joint groups) turns more than :data:`REFINE_TURN_DEG`, on the canvas or about itself
    (its twist): each such step split evenly into as many parts as its turn needs."""
    if len(times) < 2:
        return np.zeros(0)
    worst = np.zeros(len(times) - 1)
    for planned, line in zip(lines, dynamic, strict=True):
        points = line.at(planned.line.s)  # (T, G, 2) at the joint groups
        seg = np.diff(points, axis=1)
        angle = np.arctan2(seg[..., 1], seg[..., 0])
        turn = np.abs((np.diff(angle, axis=0) + np.pi) % (2 * np.pi) - np.pi)
        # a segment shrunk to a point has no direction to turn
        length = np.linalg.norm(seg, axis=-1)
        seen = length > SHORT_SEGMENT_FRACTION * max(planned.line.projected_length, TINY)
        turn = np.where(seen[1:] & seen[:-1], turn, 0.0)
        worst = np.maximum(worst, np.degrees(turn.max(axis=1, initial=0.0)))
        # a bone turning about itself (twist cans) turns as much
        twist = np.abs(np.diff(line.twist[:, joint_samples(planned.line, line.s)], axis=0))
        worst = np.maximum(worst, np.degrees(twist.max(axis=1, initial=0.0)))
    return split_steps(times, worst)


def split_steps(times: FloatArray, worst: FloatArray) -> FloatArray:
    """Times to add so no step of ``times`` turns more than :data:`REFINE_TURN_DEG`, given
    each step's largest turn ``worst (T−1,)`` degrees: each step split evenly into as many
    parts as its turn needs (at most :data:`MAX_REFINE`)."""
    parts = np.minimum(np.ceil(worst / REFINE_TURN_DEG), MAX_REFINE).astype(np.int64)
    extra = [
        times[k] + (times[k + 1] - times[k]) * np.arange(1, n) / n
        for k, n in enumerate(parts)
        if n > 1
    ]
    return np.concatenate(extra) if extra else np.zeros(0)


def output_times(
    lines: Sequence[PlannedLine], fps: float, *, limits: Limits = DEFAULT_LIMITS
) -> FloatArray:
    """Frame times from 0 to the end of the last layer, plus key times off the grid (and the
    start and end of each space-time curve). A sketch that spans no time (one key at 0) is
    held for one frame: two samples, 1/fps apart, since players divide by the duration
    (three.js's mixer turns a zero-length clip's time into NaN).

    The number of frames, duration × fps, is checked against ``limits.max_frames`` before
    any is made: an InputError located at the stroke that ends last."""
    extra = [(_key_time(k), k) for p in lines for k in p.keys]
    for planned in lines:  # a loop alone spans one period from its first key
        if planned.curve is None and (period := loop_period(planned.keys, _times_of(planned))):
            extra.append((_key_time(planned.keys[0]) + period, planned.keys[0]))
    for planned in lines:
        if planned.curve is not None:
            curve = line_curve(planned)
            extra += [(curve.start, planned.curve.stroke), (curve.end, planned.curve.stroke)]
    if not any(t > 0 for t, _ in extra):  # nothing else spans time: one period of each wave
        extra += [(w.period, w.stroke) for p in lines for w in p.waves]
    marks = np.array([t for t, _ in extra])
    end = float(marks.max()) if len(marks) else 0.0
    if extra:
        last = max(extra, key=lambda mark: mark[0])[1]
        check_limit(
            limits,
            "max_frames",
            math.floor(end * fps + GRID_ROUNDING) + 1,  # the grid of sample_times
            what=f"the clip, {end:.6g} s at {fps:g} fps,",
            where=last.where,
        )
    times = sample_times(end, fps, marks)
    return times if len(times) > 1 else np.array([0.0, 1.0 / fps])


def convert_sketch(
    sketch: Sketch,
    skeleton: Skeleton,
    options: ConvertOptions | None = None,
    *,
    limits: Limits = DEFAULT_LIMITS,
) -> ConvertResult:
    """The whole pipeline: a sketch and a skeleton in, a clip out, of at most
    ``limits.max_frames`` samples (checked before they are made)."""
    options = options or ConvertOptions()
    fps = options.fps or sketch.fps or DEFAULT_FPS
    views, default_view = resolve_views(sketch, skeleton, options.default_view)
    strokes = sketch.strokes
    if not strokes:
        raise InputError("the stroke file has no strokes")
    for stroke in strokes:
        if stroke.key_time is not None and stroke.key_time < 0:
            raise InputError("key_time must not be negative", where=stroke.where)
    lines, warnings = plan_lines(
        sketch, strokes, skeleton, views, default_view, options.default_body_line
    )
    rest = face_travel(skeleton, lines)
    turned = rest is not skeleton
    if turned:
        strokes = _turned_with(strokes, lines[0], skeleton, views, default_view)
        lines, warnings = plan_lines(
            sketch, strokes, rest, views, default_view, options.default_body_line
        )
        lines[0] = dataclasses.replace(lines[0], lead_to=front_end(skeleton, lines[0].line) > 0)
    elif lines and looks_along_up(lines[0].view) and _travels_tail_first(skeleton, lines[0]):
        lines[0] = dataclasses.replace(lines[0], lead_to=front_end(skeleton, lines[0].line) > 0)
    times = output_times(lines, fps, limits=limits) if lines else np.zeros(1)
    if not lines:
        raise InputError("no body line of the stroke file can be matched in its view")
    lines = [fit_key_mappings(rest, p, options.mapping, warnings) for p in lines]
    held = options.stretch_limits if options.stretch != STRETCH_OFF else None
    hop_plans: dict[int, HopMotion] = {}  # planned once, sampled at each pass's times
    motions: dict[int, TrackMotion] = {}
    if any(p.track is not None for p in lines):
        pose, times, dynamic, targets, motions = _match_with_tracks(
            rest, lines, times, options, held, warnings, hop_plans, limits
        )
    else:
        times, targets, dynamic = _line_targets(
            lines, times, options, held, warnings, hop_plans, limits
        )
        pose = match_skeleton(rest, targets, stretch=options.stretch != STRETCH_OFF)
    optimized = None
    if options.solver == SOLVER_OPTIMIZE and _finite(pose):
        pose, optimized, targets = _optimized(
            sketch, rest, pose, lines, dynamic, targets, times, options, warnings, motions
        )
    if motions:  # the lines of their own only: the fit error reads lines over every frame
        targets = []
    if not _finite(pose):
        perspective = [p.view.name for p in lines if p.view.projection != "orthographic"]
        raise InputError(
            "the strokes put joints at or behind the eye of perspective view "
            f"{', '.join(repr(n) for n in perspective) or '(none)'}; move the camera back"
        )
    for index in pose.idle_lines:
        warnings.append(
            f"body line {lines[index].line.label} has nothing left to match: every joint it "
            "could rotate is already shaped by an earlier line"
        )
    if pose.inexact_frames:
        warnings.append(
            f"{pose.inexact_frames} bone-frames could not be matched exactly in perspective "
            "(the target ray misses the bone's reach); their joints sit on the ray at rest depth"
        )
    clip, report = pose_to_clip(
        skeleton,
        pose,
        times,
        fps,
        stretch=options.stretch,
        preserve_volume=options.preserve_volume,
    )
    if sketch.contacts and optimized is None:  # beyond the thesis: the exact path's contacts
        clip = pin_contacts(skeleton, clip, sketch.contacts, warnings)
    if sketch.ground is not None and optimized is None:
        if targets:  # beyond the thesis too: the ground's contacts, as the optimiser finds them
            from .contact_pins import ground_contacts

            on_ground = ground_contacts(
                rest,
                [(t.line, t.view, t.points) for t in targets],
                sketch.ground,
                times,
                sketch.contacts,
            )
            clip = pin_contacts(skeleton, clip, on_ground, warnings)
        else:
            warnings.append(
                "'ground' on a track is used by --solver optimize only; the exact path does "
                "not pin joints on the ground line there (give 'contacts' for that)"
            )
    warnings.extend(overstretch_warnings(skeleton, clip, lines))
    return ConvertResult(
        clip=clip,
        lines=tuple(lines),
        pose=pose,
        report=report,
        warnings=tuple(warnings),
        turned=turned,
        rest=rest,
        optimized=optimized,
        targets=tuple(targets),
    )


def _line_targets(
    lines: Sequence[PlannedLine],
    times: FloatArray,
    options: ConvertOptions,
    held: tuple[float, float] | None,
    warnings: list[str] | None,
    hop_plans: dict[int, HopMotion],
    limits: Limits,
) -> tuple[FloatArray, list[LineTargets], list[DynamicLine]]:
    """The output times, with the samples added where a line turns fast between two of
    them, the lines' dynamic lines at their group parameters (the matcher's targets), and
    the dynamic lines themselves (what ``--solver optimize`` fits)."""
    dynamic = build_dynamic_lines(
        lines,
        times,
        line_samples=options.line_samples,
        stretch_limits=held,
        warnings=warnings,
        hop_plans=hop_plans,
    )
    # Where the drawing turns the body fast between two frames (a loop dashed off, keys
    # milliseconds apart), samples are added between them, so that a client interpolating
    # the frames never sweeps through a wrong pose.
    for _ in range(REFINE_PASSES):
        extra = refinement_times(lines, dynamic, times)
        if not len(extra):
            break
        times = _with_samples(times, extra, limits)
        dynamic = build_dynamic_lines(
            lines,
            times,
            line_samples=options.line_samples,
            stretch_limits=held,
            hop_plans=hop_plans,
        )
    targets = [
        LineTargets(
            line=p.line,
            view=p.view,
            points=d.at(p.line.s),
            twist=d.twist[:, joint_samples(p.line, d.s)] if np.any(d.twist) else None,
        )
        for p, d in zip(lines, dynamic, strict=True)
    ]
    return times, targets, list(dynamic)


def _with_samples(times: FloatArray, extra: FloatArray, limits: Limits) -> FloatArray:
    """``times`` with the samples ``extra`` added, within ``limits.max_frames``."""
    check_limit(
        limits,
        "max_frames",
        len(times) + len(extra),
        what=f"the clip, with {len(extra)} samples added where the body turns fast between frames,",
    )
    return np.union1d(times, extra)


def _match_with_tracks(
    rest: Skeleton,
    lines: Sequence[PlannedLine],
    times: FloatArray,
    options: ConvertOptions,
    held: tuple[float, float] | None,
    warnings: list[str],
    hop_plans: dict[int, HopMotion],
    limits: Limits,
) -> tuple[MatchedPose, FloatArray, list[DynamicLine], list[LineTargets], dict[int, TrackMotion]]:
    """The match of lines some of which are tracks (§4.3,
    :func:`~sketchanim.engine.tracks.match_tracks`), and its output times: samples are added
    where a joint a track turns would turn more than :data:`REFINE_TURN_DEG` between two
    (the lines of their own add theirs as :func:`refinement_times` finds them). Also the
    dynamic lines and targets of the lines of their own, in order, and each track's motion
    by its place among ``lines`` (what ``--solver optimize`` fits)."""
    free = [p for p in lines if p.track is None]
    times, targets, dynamic = _line_targets(free, times, options, held, warnings, hop_plans, limits)
    motions = {
        index: track_motion(p, rest, options.line_samples, held, warnings)
        for index, p in enumerate(lines)
        if p.track is not None
    }
    on_tracks = sorted({j for p in lines if p.track for b in p.body_lines for j in b.joints})
    stretch = options.stretch != STRETCH_OFF

    pose = match_tracks(rest, _entries(targets, motions, len(lines)), times, stretch=stretch)
    for _ in range(REFINE_PASSES):
        extra = split_steps(times, fast_turns(pose.rotations, on_tracks))
        if not len(extra):
            break
        times = _with_samples(times, extra, limits)
        times, targets, dynamic = _line_targets(free, times, options, held, None, hop_plans, limits)
        pose = match_tracks(rest, _entries(targets, motions, len(lines)), times, stretch=stretch)
    return pose, times, dynamic, targets, motions


def _entries(
    targets: Sequence[LineTargets], motions: dict[int, TrackMotion], n_lines: int
) -> list[LineTargets | TrackMotion]:
    """:func:`~sketchanim.engine.tracks.match_tracks`' entries: each track's motion in its
    place, the lines of their own (``targets``, in order) in theirs."""
    own = iter(targets)
    return [motions[index] if index in motions else next(own) for index in range(n_lines)]


def track_motion(
    planned: PlannedLine,
    skeleton: Skeleton,
    line_samples: int,
    stretch_limits: tuple[float, float] | None,
    warnings: list[str] | None,
) -> TrackMotion:
    """A track's keys as the matcher takes them (§4.3): each key's stroke as a line of
    action on its own body line (oriented, smoothed, arc-length parameterised as any key),
    its length held within ``stretch_limits`` like a dynamic line's (a warning added when
    the stroke asks for more), at its joint groups."""
    track = planned.track
    assert track is not None
    points = []
    for key in track.keys:
        line = key.line
        s = line_parameters(line, line_samples)
        samples = key_line_points(key.stroke, line, s)[None]
        joints = joint_samples(line, s)
        if stretch_limits is not None:
            anchor = int(np.argmin(np.abs(s - line.s[line.root_group])))
            samples, low, high = limit_stretch(
                samples, line.projected_length, stretch_limits, anchor, joints
            )
            lo, hi = stretch_limits
            if (low < lo or high > hi) and warnings is not None:
                warnings.append(
                    f"{key.stroke.where} (track {track.name!r}): the stroke asks for "
                    f"{high:.2f} times the length of body line {line.label}; held within "
                    f"{lo:g} to {hi:g} (--stretch-limits)"
                )
        points.append(samples[0, joints])
    return plan_track_motion(track, planned.view, points, skeleton.names)


def _finite(pose: MatchedPose) -> bool:
    return bool(np.all(np.isfinite(pose.rotations)) and np.all(np.isfinite(pose.translations)))


#: Planar rounds after the first in which ``--solver optimize`` re-solves the ICP mapping
#: (problem 3.3) of the key lines that ask for it.
ICP_ROUNDS = 3


def _optimized(
    sketch: Sketch,
    rest: Skeleton,
    pose: MatchedPose,
    lines: Sequence[PlannedLine],
    dynamic: Sequence[DynamicLine],
    targets: Sequence[LineTargets],
    times: FloatArray,
    options: ConvertOptions,
    warnings: list[str],
    motions: dict[int, TrackMotion],
) -> tuple[MatchedPose, OptimizeReport, list[LineTargets]]:
    """``--solver optimize`` (:mod:`~sketchanim.engine.optimize`), started from the exact
    solve without its twist (the optimiser's 3D step honours the cans instead).

    Key lines all of whose keys ask for the ICP mapping (§3.5.1) start from the exact path's
    ICP mapping and have it re-solved between rounds of the planar step, per frame, by eq 3.3
    (:func:`~sketchanim.engine.icp_mapping.solve_mapping`, :data:`ICP_ROUNDS` rounds), as
    the thesis alternates problems 3.2 and 3.3; a line with a reference stroke, or keys that
    keep the arc-length mapping, keeps its mapping. The targets returned are the lines at
    the mappings the solve ended with (what its fit error is measured against).

    A track (``motions``, by its place among ``lines``; ``dynamic`` and ``targets`` are then
    the other lines', in order) is started from the exact track solution and solved on its
    keys' lines and shared lines, each in the frames where it is ``Ω(t)``
    (:func:`~sketchanim.engine.optimize_inputs.track_solver_lines`)."""
    from .optimize import optimize_pose
    from .optimize_inputs import solver_lines

    stretch = options.stretch != STRETCH_OFF
    start = pose
    if any(t.twist is not None for t in targets):
        untwisted = [dataclasses.replace(t, twist=None) for t in targets]
        if motions:
            entries = _entries(untwisted, motions, len(lines))
            start = match_tracks(rest, entries, times, stretch=stretch)
        else:
            start = match_skeleton(rest, untwisted, stretch=stretch)
    solving = solver_lines(lines, dynamic, times, tracks=motions)
    settings = options.optimize
    remapped = [
        p.track is None
        and p.curve is None
        and p.reference is None
        and all(icp_keys(p, options.mapping))
        for p in lines
    ]
    if any(remapped) and settings.remap is None:
        from .icp_mapping import solve_mapping

        solving = [
            dataclasses.replace(sl, remap=sl.remap and remapped[sl.owner])
            if sl.owner is not None
            else sl
            for sl in solving
        ]
        settings = dataclasses.replace(settings, remap=solve_mapping, remap_rounds=ICP_ROUNDS)
    result = optimize_pose(
        rest,
        solving,
        start,
        times,
        contacts=sketch.contacts,
        ground=sketch.ground,
        options=settings,
    )
    warnings.extend(result.warnings)
    if any(remapped) and not motions:  # the joints' targets moved along their lines
        targets = [
            dataclasses.replace(t, points=_at_mappings(d, m)) if r else t
            for t, d, m, r in zip(targets, dynamic, result.mappings, remapped, strict=True)
        ]
    return result.pose, result.report, list(targets)


def _at_mappings(line: DynamicLine, mappings: FloatArray) -> FloatArray:
    """``line``'s points ``(T, G, 2)`` at a mapping per frame ``(T, G)`` (linear along the
    line, as :meth:`~sketchanim.engine.dynamic_line.DynamicLine.at`)."""
    s = np.asarray(line.s)
    idx = np.clip(np.searchsorted(s, mappings, side="right") - 1, 0, len(s) - 2)
    span = s[idx + 1] - s[idx]
    w = np.clip((mappings - s[idx]) / np.where(span > 0, span, 1.0), 0.0, 1.0)[..., None]
    frames = np.arange(len(mappings))[:, None]
    return line.points[frames, idx] * (1.0 - w) + line.points[frames, idx + 1] * w


def _travels_tail_first(skeleton: Skeleton, planned: PlannedLine) -> bool:
    """Whether a line's space-time path, left to the orientation rule, would lead with the
    character's back end: a path (not ``"orient": "as-drawn"``) on a line that runs front to
    back (:func:`front_end`) whose travel the rest chord points against the facing."""
    curve = planned.curve
    if curve is None or curve.hops[0].behaviour != PATH or curve.stroke.orient == ORIENT_AS_DRAWN:
        return False
    front = front_end(skeleton, planned.line)
    if front == 0:
        return False
    points = line_curve(planned).points
    to_leads = float((points[-1] - points[0]) @ planned.line.rest_chord) >= 0
    return to_leads != (front > 0)


def _turned_with(
    strokes: Sequence[Stroke],
    primary: PlannedLine,
    skeleton: Skeleton,
    views: dict[str, View],
    default_view: str,
) -> tuple[Stroke, ...]:
    """The strokes of every line but the primary path turned with the character
    (:func:`~sketchanim.engine.facing.yawed_strokes`), about the primary line's root."""
    keep = [primary.curve.stroke] if primary.curve is not None else []
    keep += primary.keys  # keys drawn over the path are drawn with it
    keep += [w.stroke for w in primary.waves]  # drawn over the line, not the character
    pivot = skeleton.rest_positions()[primary.line.root]
    return yawed_strokes(strokes, keep, views, default_view, pivot)


def face_travel(skeleton: Skeleton, lines: Sequence[PlannedLine]) -> Skeleton:
    """The rest pose to match against: ``skeleton`` itself, or, where the primary line is a
    path the orientation rule would run tail first, the character yawed 180° about its up
    axis through that line's root (:func:`turned_around`), so it faces its travel and the
    head leads (DESIGN.md "Decisions added 2026-12-15").

    The turn is decided here, before the lines' mappings are fixed, because it changes them
    (the projected rest chord mirrors left-right); the caller re-plans every line on the
    turned rest pose. Only the primary line turns the character (its root carries the
    whole body); a secondary path keeps the orientation rule. No turn is made in a view
    looking along the up axis (the caller lets the head lead there by the choice of the
    leading end, a yaw being a turn in the drawing plane) nor where the turn would not
    make the rest chord point along the travel (a line seen end-on, as from the front).
    """
    if not lines or not _travels_tail_first(skeleton, lines[0]):
        return skeleton
    primary = lines[0]
    if looks_along_up(primary.view):
        return skeleton
    rest = skeleton.rest_positions()
    turned = turned_around(skeleton, rest[primary.line.root])
    turned_rest = turned.rest_positions()
    ends = primary.view.project(turned_rest[[primary.line.joints[0], primary.line.joints[-1]]])
    points = line_curve(primary).points
    to_leads = float((points[-1] - points[0]) @ (ends[1] - ends[0])) >= 0
    if to_leads != (front_end(skeleton, primary.line) > 0):
        return skeleton
    return turned


def body_line_lengths(skeleton: Skeleton, clip: Clip, path: Sequence[int]) -> FloatArray:
    """The 3D length ``(T,)`` of a joint path (consecutive joints parent and child) in each
    frame of a clip: the sum of its bones' world lengths.

    A bone's world length is its child's local translation scaled by the parent's world
    linear part; rotations keep lengths, so where every scale is the same on all three axes
    (every rig without squash-and-stretch scaling, whatever its armature scale) that is the
    translation's length times the product of the scales above it — no forward kinematics
    over the whole skeleton. Other scales take the full forward kinematics.
    """
    scales = clip.scales
    bones = zip(path[:-1], path[1:], strict=True)
    pairs = [(a, b) if int(skeleton.parents[b]) == a else (b, a) for a, b in bones]
    if not np.all(scales == scales[..., :1]):
        # Forward kinematics over the path's joints and those above them only: the same
        # numbers, for a fraction of a large rig (float32 scales are rarely exactly equal).
        kept = sorted({a for j in path for a in skeleton.ancestors(j)})
        index = {j: k for k, j in enumerate(kept)}
        parents = np.array([index.get(int(skeleton.parents[j]), -1) for j in kept])
        rotations = quaternions_to_matrices(clip.rotations[:, kept])
        _, ends = forward_kinematics(
            parents, rotations * scales[:, kept, None, :], clip.translations[:, kept]
        )
        return sum(
            (np.linalg.norm(ends[:, index[c]] - ends[:, index[p]], axis=-1) for p, c in pairs),
            np.zeros(clip.n_frames),
        )
    uniform = scales[..., 0]  # (T, J)
    above = np.ones((clip.n_frames, skeleton.n_joints))  # product of the scales down to j
    for j, parent in enumerate(skeleton.parents):
        above[:, j] = uniform[:, j] * (above[:, parent] if parent >= 0 else 1.0)
    length = np.zeros(clip.n_frames)
    for parent, child in pairs:
        length += above[:, parent] * np.linalg.norm(clip.translations[:, child], axis=-1)
    return length


def overstretch_warnings(skeleton: Skeleton, clip: Clip, lines: Sequence[PlannedLine]) -> list[str]:
    """A warning for each body line whose 3D length (the sum of its bones) goes beyond
    :data:`STRETCH_WARNING` times its rest length at some frame."""
    rest = skeleton.rest_positions()
    out = []
    for line in (b for planned in lines for b in planned.body_lines):
        path = list(line.joints)
        rest_length = float(np.linalg.norm(np.diff(rest[path], axis=0), axis=-1).sum())
        if rest_length <= 0:
            continue
        length = body_line_lengths(skeleton, clip, path)
        k = int(np.argmax(length))
        ratio = float(length[k]) / rest_length
        if ratio > STRETCH_WARNING:
            out.append(
                f"body line {line.label} stretches to {ratio:.1f} times its rest length "
                f"(at {clip.times[k]:.3f} s): is the stroke a line of action, or an outline or "
                "several strokes drawn as one?"
            )
    return out
