"""What a stroke file says: strokes with their timing, the views and the body lines they use."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .twist import TwistCan
from .view import View

FloatArray = NDArray[np.float64]

KEY = "key"
SPACE_TIME = "space-time"
WAVE = "wave"
TWIST = "twist"
REFERENCE = "reference"
AUTO = "auto"
KINDS = (KEY, SPACE_TIME, WAVE, TWIST, REFERENCE, AUTO)

ORIENT_AUTO = "auto"
ORIENT_AS_DRAWN = "as-drawn"

# Space-time parameterisation (§5.2.2): the drawing's speed is squash and stretch, or the
# stroke is played as if drawn at constant speed (parameterised by arc length).
SPEED_AS_DRAWN = "as-drawn"
SPEED_UNIFORM = "uniform"
SPEEDS = (SPEED_AS_DRAWN, SPEED_UNIFORM)
# How a body line moves between its key strokes: polar Hermite interpolation (eq 5.3) or
# the elastic chain of §4.2.
INTERPOLATION_POLAR = "polar"
INTERPOLATION_ELASTIC = "elastic"
INTERPOLATIONS = (INTERPOLATION_POLAR, INTERPOLATION_ELASTIC)
# Where a key line's joints lie along it: at their rest proportions (the arc-length
# mapping), or where ICP fits the rigid bones to the drawing (§3.5.1, eq 3.3).
MAPPING_ARC_LENGTH = "arc-length"
MAPPING_ICP = "icp"
MAPPINGS = (MAPPING_ARC_LENGTH, MAPPING_ICP)


@dataclass(frozen=True)
class BodyLineRef:
    """How a stroke names its body line, as written (exactly one of the three forms).

    The text form is kept as written because only the skeleton can say what it means:
    :func:`sketchanim.engine.body_line.resolve_path` reads it, in one place for every
    format and the command line.

    Attributes
    ----------
    spec : str or None
        Text: a name from the file's ``body_lines``, ``auto`` (the nearest chain),
        ``FROM:TO`` (the tree path between two joints, split at the ``:`` where both sides
        name joints, so namespaced names need no care: ``mixamorig:Head:mixamorig:LeftFoot``)
        or ``A,B,C`` (an explicit joint list).
    from_joint, to_joint : str or None
        The two ends of a tree path, given apart (a JSON ``{"from", "to"}``).
    joints : tuple of str or None
        An explicit joint list, given as a list.
    """

    spec: str | None = None
    from_joint: str | None = None
    to_joint: str | None = None
    joints: tuple[str, ...] | None = None

    def describe(self) -> str:
        if self.spec is not None:
            return self.spec
        if self.joints is not None:
            return ",".join(self.joints)
        return f"{self.from_joint}:{self.to_joint}"


@dataclass(frozen=True)
class Stroke:
    """One pen stroke as recorded.

    Attributes
    ----------
    id : str
        Unique within its file; used in every message about the stroke.
    kind : str
        One of :data:`KINDS`.
    points : (N, 2) float, canvas pixels
    times : (N,) float, seconds on the file's clock
    pressure : (N,) float or None
    view : str or None
        The name of the view it was drawn in (None: the default view).
    body_line : BodyLineRef or None
    key_time : float or None
        Seconds; where a ``key`` stroke sits on the timeline.
    orient : ``"auto"`` or ``"as-drawn"``
        ``auto`` reverses a stroke drawn from the ``to`` end of its body line.
    smooth : int
        0 uses the stroke as drawn; n ≥ 1 fits a cubic Hermite curve of n segments (§3.1).
    behaviour : ``"path"``, ``"bounce"``, ``"roll"`` or None
        Overrides the classification of a space-time curve.
    start : float
        Clip time (seconds) a space-time curve starts playing at.
    time_scale : float
        A space-time curve plays over its drawing duration times this.
    period : float or None
        Seconds a ``wave`` takes to travel once through its body line (None: its drawing
        duration).
    gain : float
        A ``wave``'s amplitude scale: its angle offsets are multiplied by it (0: no wave).
    speed : ``"as-drawn"`` or ``"uniform"``
        How a space-time curve or a wave is parameterised: by drawing time (the pen's speed
        is squash and stretch) or by arc length (as if drawn at constant speed, §5.2.2).
    influence : float or None
        Seconds a key over-sketched on a space-time curve blends in and out over
        (:mod:`~sketchanim.engine.overdrawn_keys`); None: up to its neighbours.
    loop : bool
        The keys of its body line repeat over the whole clip (:mod:`~sketchanim.engine.looping`).
    loop_period : float or None
        Seconds one repeat lasts (None: the keys' span and one mean key spacing).
    interpolation : ``"polar"``, ``"elastic"`` or None
        How a ``key`` stroke's body line moves between its keys: polar Hermite
        interpolation (eq 5.3) or the elastic chain of §4.2
        (:mod:`~sketchanim.engine.elastic`); None: polar, unless the run says otherwise.
    stiffness, damping : float or None
        The elastic chain's spring (1/s²) and damper (1/s); None: the defaults of
        :mod:`~sketchanim.engine.elastic`.
    mapping : ``"arc-length"``, ``"icp"`` or None
        Where a ``key`` stroke's joints lie along it: at their rest proportions, or where
        the ICP loop of §3.5.1 fits the rigid bones (:mod:`~sketchanim.engine.icp_mapping`);
        None: arc length, unless the run says otherwise.
    track : str or None
        A ``key`` stroke's track (§4.3, :mod:`~sketchanim.engine.tracks`): the keys of one
        track interpolate together although their body lines differ; None: the key
        belongs to its body line's own keys.
    twist : tuple of TwistCan
        Its twist cans (§4.3.1, §5.3.3; :mod:`sketchanim.engine.twist`), in file order;
        empty for none.
    where : str
        Where the stroke is in its file, for messages (``stroke 'k1' (strokes[0])``).
    sample_where : callable (int -> str) or None
        Where sample ``i`` is in its file, for messages about one sample
        (``stroke 'k1' (strokes[0].points[3])``); None: ``where`` and the sample's index.

    Raises
    ------
    InputError
        When the times decrease, located at the first sample earlier than the one before
        it: every reader's strokes pass through here, so this is the one check of it.
    """

    id: str
    kind: str
    points: FloatArray
    times: FloatArray
    pressure: FloatArray | None = None
    view: str | None = None
    body_line: BodyLineRef | None = None
    key_time: float | None = None
    orient: str = ORIENT_AUTO
    smooth: int = 0
    behaviour: str | None = None
    start: float = 0.0
    time_scale: float = 1.0
    # wave curves and the space-time parameterisation (§5.3.2, §5.2.2)
    period: float | None = None
    gain: float = 1.0
    speed: str = SPEED_AS_DRAWN
    # over-sketched keys and looping lines (§5.3.1)
    influence: float | None = None
    loop: bool = False
    loop_period: float | None = None
    # end of the §5.3.1 fields
    # elastic key lines (§4.2)
    interpolation: str | None = None
    stiffness: float | None = None
    damping: float | None = None
    mapping: str | None = None  # ICP re-mapping of key lines (§3.5.1)
    # changing bone sets Ω(t) (§4.3)
    track: str | None = None
    twist: tuple[TwistCan, ...] = ()
    where: str = ""
    sample_where: Callable[[int], str] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        points = np.array(self.points, dtype=np.float64).reshape(-1, 2)
        times = np.array(self.times, dtype=np.float64).reshape(-1)
        points.setflags(write=False)
        times.setflags(write=False)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "times", times)
        if self.pressure is not None:
            pressure = np.array(self.pressure, dtype=np.float64).reshape(-1)
            pressure.setflags(write=False)
            object.__setattr__(self, "pressure", pressure)
        if not self.where:
            object.__setattr__(self, "where", f"stroke {self.id!r}")
        earlier = np.flatnonzero(np.diff(times) < 0.0)  # NaN compares False: not a decrease
        if earlier.size:
            i = int(earlier[0]) + 1
            # A place in the file may time several samples (an SVG segment sampled between
            # its two nodes): report the time it gives, that of its last sample.
            place, last = self.where_of(i), i
            while last + 1 < times.shape[0] and self.where_of(last + 1) == place:
                last += 1
            raise InputError(
                f"times decrease ({times[i - 1]:.6g} s then {times[last]:.6g} s)", where=place
            )

    def where_of(self, i: int) -> str:
        """Where sample ``i`` of the stroke (as read) is in its file, for messages."""
        if self.sample_where is not None:
            return self.sample_where(i)
        return f"{self.where}, sample {i}"

    @property
    def n_samples(self) -> int:
        return int(self.points.shape[0])


@dataclass(frozen=True)
class Contact:
    """A joint pinned in world position and orientation over a time interval (the file's
    ``"contacts"``); :mod:`sketchanim.engine.contacts` holds it with two-bone IK.

    Attributes
    ----------
    joint : str
        The pinned joint, as the file names it (a foot or a hand: two bones above it).
    start, end : float, seconds
        The interval (the file's ``from`` and ``to``), ``start < end``.
    where : str
        Its place in the file (``contacts[0]``), for messages.
    """

    joint: str
    start: float
    end: float
    where: str = ""


@dataclass(frozen=True)
class Sketch:
    """A stroke file's content.

    Attributes
    ----------
    canvas : (width, height) in pixels
    fps : float or None
        The file's output frame rate (None: the default, 30).
    views : dict name -> View
        Views the file defines (a ``front`` entry replaces the default framing).
    body_lines : dict name -> BodyLineRef
    strokes : tuple of Stroke, in file order
    contacts : tuple of Contact
        Joints pinned over intervals (empty: none, the clip is the exact match alone).
    ground : float or None
        The ground line's canvas row (pixels, +y down) in each line's view: joints of a
        line of action on it are pinned by ``--solver optimize``
        (:mod:`sketchanim.engine.contact_pins`); None: no ground.
    notes : tuple of str
        What the reader passed over (elements that are not strokes), for ``--verbose``.
    warnings : tuple of str
        What the reader had to assume (strokes without timing drawn at constant speed),
        always reported.
    """

    canvas: tuple[float, float] = (1000.0, 1000.0)
    fps: float | None = None
    views: dict[str, View] = field(default_factory=dict)
    body_lines: dict[str, BodyLineRef] = field(default_factory=dict)
    strokes: tuple[Stroke, ...] = ()
    contacts: tuple[Contact, ...] = ()
    ground: float | None = None
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
