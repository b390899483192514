"""BVH (Biovision Hierarchy) characters in, BVH motion out (see ``BVH.md``).

Reading: the HIERARCHY's ROOT and JOINTs become the skeleton in file (depth-first) order,
each joint's rest local translation its OFFSET, rest rotation identity, scale 1. An
``End Site`` becomes a leaf joint ``<parent>_End`` only when its OFFSET is not zero. BVH
declares no units: values are taken as metres, +Y up, without scaling. The MOTION table is
kept (``BvhSource``) and :func:`motion_clip_bvh` turns it into a :class:`Clip`.

The reader validates before it trusts (every failure an :class:`InputError` naming the
line): the hierarchy is walked without recursion (a chain of any depth reads), joints are
counted against ``Limits.max_joints`` and ``Frames:`` against ``Limits.max_frames``
before the table is allocated; the table must hold exactly ``Frames:`` rows of exactly the
hierarchy's channel count; every number is plain ASCII decimal (``1.5e-3``), finite and
within ±:data:`~.files.MAX_MAGNITUDE`; ``Frame Time`` lies within
[:data:`MIN_FRAME_TIME`, :data:`MAX_FRAME_TIME`]; names hold no control characters.

Writing (DESIGN.md "Writers"): one ROOT (a forest goes under a synthetic ``Root``); names
sanitised to ``[A-Za-z0-9_.-]``; every joint a JOINT with rotation channels, a leaf ending
in a zero ``End Site``. BVH has neither scale nor rest rotations, so each joint's world
matrix is reduced to its orthonormal rotation ``U`` and position ``p``; the local rotation
is ``U_parent^T U`` and the local offset ``U_parent^T (p − p_parent)``. OFFSETs are those
offsets in the rest pose; a non-root joint whose offset leaves its OFFSET in some frame (a
stretched bone) also gets position channels, which replace its OFFSET. Joint positions are
therefore exact in every frame. The motion is computed and written :data:`FRAME_CHUNK`
frames at a time, so the writer's memory does not grow with the clip's length.

Conventions converted here and nowhere else: BVH's degrees and per-joint Euler order.
``Zrotation Xrotation Yrotation`` means the local rotation ``Rz · Rx · Ry`` (column
vectors), scipy's intrinsic ``Rotation.from_euler("ZXY", [z, x, y])``.
"""

from __future__ import annotations

import re
import unicodedata
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from sketchanim.engine.character import Character
from sketchanim.engine.clip import Clip
from sketchanim.engine.errors import InputError, OutputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits, check_limit
from sketchanim.engine.skeleton import Skeleton, world_matrices
from sketchanim.engine.tolerances import (
    BVH_GRID_TOLERANCE,
    BVH_SCALE_TOLERANCE,
    BVH_STRETCH_TOLERANCE,
)
from sketchanim.engine.transforms import make_hemisphere_continuous

from .files import MAX_MAGNITUDE, read_input, write_atomically

FloatArray = NDArray[np.float64]

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNEL_NAMES = POSITION_CHANNELS + ROTATION_CHANNELS
#: The rotation orders the writer takes (``"ZXY"``: ``Zrotation Xrotation Yrotation``).
ROTATION_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
DEFAULT_ROTATION_ORDER = "ZXY"
#: The name of the ROOT added over a skeleton with several roots.
SYNTHETIC_ROOT = "Root"
SCALE_WARNING = (
    "BVH has no scale: scaled joints are written as rotations and positions "
    "(exact joint positions; mesh stretch is lost)"
)
#: ``Frame Time`` bounds, seconds: 1/10000 s is the highest ``--fps``; 10⁶ s keeps a clip
#: of ``Limits.max_frames`` frames finite in time.
MIN_FRAME_TIME = 1e-4
MAX_FRAME_TIME = 1e6
#: Frames the writer computes and formats at once (and the reader converts at once).
FRAME_CHUNK = 1024

#: Motion values: 10 significant digits (positions in metres, angles in degrees) keep joint
#: positions within 1e-8 of the rig's size; OFFSETs get 15.
MOTION_FORMAT = "%.10g"
OFFSET_FORMAT = "%.15g"
#: ``Frame Time`` with 10 significant digits, trailing zeros kept (1/25 s is
#: ``0.04000000000``): with 7, ``0.03333333`` reads back in Blender as 30.000004 fps.
FRAME_TIME_FORMAT = "%#.10g"

_CHANNEL_LOOKUP = {name.lower(): name for name in CHANNEL_NAMES}
_UNSAFE_NAME = re.compile(r"[^A-Za-z0-9_.\-]")
_TOKEN = re.compile(r"[{}]|[^\s{}]+")
#: A BVH number: ASCII decimal, optional exponent (Python's float() also takes ``1_0``,
#: ``inf`` and non-ASCII digits, none of which a BVH file holds).
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
#: Any character a motion row of plain decimal numbers cannot hold.
_NOT_NUMERIC = re.compile(r"[^0-9eE+\-. \t]")
#: Unicode categories a joint name may not hold: controls (a terminal escape), format
#: characters (a right-to-left override) and lone surrogates.
_FORBIDDEN_CATEGORIES = ("Cc", "Cf", "Cs")


@dataclass(frozen=True)
class BvhSource:
    """What a BVH file held beyond the skeleton: its channels and its own motion.

    Attributes
    ----------
    channels : tuple of tuple of str, (J,)
        The CHANNELS of each skeleton joint as listed (canonical spelling, ``Xposition`` …
        ``Zrotation``); ``()`` for a leaf made from an End Site.
    frames : (F, C) float
        The MOTION rows: C is the total channel count, columns in hierarchy order.
    frame_time : float, seconds
        ``Frame Time``.
    """

    channels: tuple[tuple[str, ...], ...]
    frames: FloatArray
    frame_time: float

    def __post_init__(self) -> None:
        frames = np.array(self.frames, dtype=np.float64)
        frames.setflags(write=False)
        object.__setattr__(self, "frames", frames)

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time


# reading ------------------------------------------------------------------------------------


def read_character_bvh(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> Character:
    """Read a BVH file into a :class:`Character` (InputError naming the file and line),
    within ``limits`` (file size, joints, frames)."""
    path = Path(path)
    return read_input(
        path,
        lambda data: decode_character_bvh(data, name=path.stem, limits=limits),
        limits=limits,
    )


def decode_character_bvh(
    data: bytes | str, *, name: str = "character", limits: Limits = DEFAULT_LIMITS
) -> Character:
    """A :class:`Character` from the text (or bytes) of a BVH file.

    Errors are :class:`InputError` whose ``where`` is the line (``line 412``). Bytes are
    read as UTF-8 (a UTF-16 file by its byte order mark), else as Latin-1.
    """
    text = _decode_text(data) if isinstance(data, bytes) else data
    lines = text.splitlines()
    motion_line = next(
        (n for n, line in enumerate(lines, start=1) if line.split()[:1] == ["MOTION"]), None
    )
    hierarchy = lines[: motion_line - 1] if motion_line else lines
    joints = _HierarchyParser(
        hierarchy, end_line=motion_line or max(len(lines), 1), limits=limits
    ).parse()
    if motion_line is None:
        raise _error(len(lines), "the file has no MOTION section")
    frames, frame_time = _parse_motion(
        lines, motion_line, sum(len(j.channels) for j in joints), limits
    )

    skeleton_joints = joints  # depth-first, each End Site after its joint's channels
    index = {id(j): i for i, j in enumerate(skeleton_joints)}
    parents = np.array(
        [-1 if j.parent is None else index[id(j.parent)] for j in skeleton_joints], dtype=np.int64
    )
    names = _joint_names(skeleton_joints, parents)
    n_joints = len(skeleton_joints)
    skeleton = Skeleton(
        names=tuple(names),
        parents=parents,
        translations=np.array([j.offset for j in skeleton_joints]).reshape(n_joints, 3),
        rotations=np.tile([0.0, 0.0, 0.0, 1.0], (n_joints, 1)),
        scales=np.ones((n_joints, 3)),
    )
    source = BvhSource(
        channels=tuple(j.channels for j in skeleton_joints),
        frames=frames,
        frame_time=frame_time,
    )
    return Character(skeleton=skeleton, name=name, source_format="bvh", source=source)


def _decode_text(data: bytes) -> str:
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        try:
            return data.decode("utf-16")
        except UnicodeDecodeError:
            raise InputError("is UTF-16 text that does not decode", where="line 1") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


@dataclass(eq=False)
class _Joint:
    name: str
    parent: _Joint | None
    line: int
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    channels: tuple[str, ...] = ()
    is_end_site: bool = False


def _error(line: int, message: str) -> InputError:
    return InputError(message, where=f"line {line}")


def _shown(text: str, limit: int = 40) -> str:
    """``text`` quoted for a message, cut short when long (a 5000-digit number)."""
    return repr(text if len(text) <= limit else text[:limit] + "…")


@dataclass
class _Open:
    """A ROOT or JOINT being parsed: its body is read until its closing brace."""

    joint: _Joint
    keyword: str
    has_offset: bool = False
    has_channels: bool = False

    @property
    def label(self) -> str:
        return f"{self.keyword} {self.joint.name!r} (line {self.joint.line})"


class _HierarchyParser:
    """The HIERARCHY's tokens, every token knowing its line, parsed with an explicit stack
    of the joints still open (no recursion: a chain of any depth reads)."""

    def __init__(self, lines: list[str], *, end_line: int, limits: Limits = DEFAULT_LIMITS):
        self.tokens: list[tuple[int, str]] = [
            (number, token)
            for number, line in enumerate(lines, start=1)
            for token in _TOKEN.findall(line)
        ]
        self.pos = 0
        self.end_line = end_line  # the MOTION line, else the file's last
        self.limits = limits
        self.joints: list[_Joint] = []

    def peek(self) -> tuple[int, str] | None:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def take(self, expected: str) -> tuple[int, str]:
        item = self.peek()
        if item is None:
            raise _error(
                self.end_line,
                f"the hierarchy ends where {expected} was expected"
                + (" (the hierarchy's braces do not balance)" if "'}'" in expected else ""),
            )
        self.pos += 1
        return item

    def rest_of_line(self, line: int) -> list[str]:
        """The tokens left on ``line`` up to (not including) a brace."""
        out = []
        while (item := self.peek()) is not None and item[0] == line and item[1] not in "{}":
            out.append(item[1])
            self.pos += 1
        return out

    def parse(self) -> list[_Joint]:
        """The joints, depth-first (End Sites with a non-zero OFFSET included)."""
        if self.peek() is None:
            raise _error(1, "is empty; a BVH file starts with HIERARCHY")
        line, token = self.take("HIERARCHY")
        if token != "HIERARCHY":
            raise _error(line, f"expected HIERARCHY, found {_shown(token)}; is this a BVH file?")
        root: _Joint | None = None
        while (item := self.peek()) is not None:
            line, token = item
            if token == "ROOT":
                if root is not None:
                    self.pos += 1
                    name = " ".join(self.rest_of_line(line))
                    raise _error(
                        line,
                        f"a second ROOT {_shown(name)} (the first, {root.name!r}, is on line "
                        f"{root.line}); sketchanim reads BVH files with exactly one ROOT",
                    )
                root = self.parse_tree()
            elif token == "}":
                raise _error(line, "'}' closes nothing: the hierarchy's braces do not balance")
            else:
                raise _error(line, f"expected ROOT or MOTION, found {_shown(token)}")
        if root is None:
            raise _error(self.end_line, "the hierarchy has no ROOT")
        return self.joints

    def parse_tree(self) -> _Joint:
        """The ROOT at the cursor and everything under it, to its closing brace."""
        stack = [self.open_joint(None)]
        root = stack[0].joint
        while stack:
            top = stack[-1]
            at, token = self.take(f"'}}' closing {top.label}")
            if token == "}":
                if not top.has_offset:
                    raise _error(top.joint.line, f"{top.label} has no OFFSET")
                stack.pop()
            elif token == "OFFSET":
                if top.has_offset:
                    raise _error(at, f"a second OFFSET in {top.label}")
                top.joint.offset = self.parse_offset(at)
                top.has_offset = True
            elif token == "CHANNELS":
                if top.has_channels:
                    raise _error(at, f"a second CHANNELS in {top.label}")
                top.joint.channels = self.parse_channels(at)
                top.has_channels = True
            elif token == "JOINT":
                self.pos -= 1
                stack.append(self.open_joint(top.joint))
            elif token == "End":
                self.parse_end_site(top.joint, at)
            elif token == "ROOT":
                raise _error(
                    at,
                    f"ROOT inside {top.label}: a '}}' is missing (the hierarchy's braces do "
                    "not balance)",
                )
            else:
                raise _error(at, f"unexpected {_shown(token)} in {top.label}")
        return root

    def open_joint(self, parent: _Joint | None) -> _Open:
        line, keyword = self.take("ROOT or JOINT")
        name = " ".join(self.rest_of_line(line))
        if not name:
            raise _error(line, f"{keyword} without a name")
        if any(unicodedata.category(c) in _FORBIDDEN_CATEGORIES for c in name):
            raise _error(line, f"{keyword} name {_shown(name)} holds a control character")
        self.add(_Joint(name=name, parent=parent, line=line))
        self.expect_open(f"{keyword} {name}")
        return _Open(self.joints[-1], keyword)

    def add(self, joint: _Joint) -> None:
        check_limit(
            self.limits,
            "max_joints",
            len(self.joints) + 1,
            what="the hierarchy",
            where=f"line {joint.line}",
        )
        self.joints.append(joint)

    def expect_open(self, what: str) -> None:
        at, token = self.take(f"'{{' after {what}")
        if token != "{":
            raise _error(at, f"expected '{{' after {what}, found {_shown(token)}")

    def parse_offset(self, line: int) -> tuple[float, float, float]:
        values = self.rest_of_line(line)
        if len(values) != 3:
            raise _error(line, f"OFFSET needs 3 numbers, found {len(values)}")
        x, y, z = (_number(v, line, "OFFSET value") for v in values)
        return (x, y, z)

    def parse_channels(self, line: int) -> tuple[str, ...]:
        words = self.rest_of_line(line)
        if not words:
            raise _error(line, "CHANNELS without a count")
        if not words[0].isascii() or not words[0].isdigit():
            raise _error(line, f"CHANNELS count {_shown(words[0])} is not a whole number")
        count = int(words[0]) if len(words[0]) < 10 else -1
        names = words[1:]
        if count != len(names):
            raise _error(
                line, f"CHANNELS says {words[0][:20]} but {len(names)} channel names follow it"
            )
        channels = []
        for word in names:
            channel = _CHANNEL_LOOKUP.get(word.lower())
            if channel is None:
                raise _error(
                    line,
                    f"unknown channel {_shown(word)}; BVH channels are {', '.join(CHANNEL_NAMES)}",
                )
            if channel in channels:
                raise _error(line, f"channel {channel} is listed twice")
            channels.append(channel)
        return tuple(channels)

    def parse_end_site(self, joint: _Joint, line: int) -> None:
        at, token = self.take("'Site' after 'End'")
        if token != "Site":
            raise _error(at, f"expected 'End Site', found {_shown('End ' + token)}")
        self.expect_open("End Site")
        at, token = self.take("OFFSET in End Site")
        if token != "OFFSET":
            raise _error(at, f"expected OFFSET in End Site, found {_shown(token)}")
        offset = self.parse_offset(at)
        at, token = self.take("'}' closing End Site")
        if token != "}":
            raise _error(at, f"expected '}}' closing End Site (line {line}), found {_shown(token)}")
        if any(v != 0.0 for v in offset):
            self.add(_Joint(name="", parent=joint, line=line, offset=offset, is_end_site=True))


def _joint_names(joints: list[_Joint], parents: NDArray[np.int64]) -> list[str]:
    """File names made unique (``_2``, ``_3`` … on repeats); an End Site is
    ``<parent>_End``, numbered the same way if a joint already has that name."""
    names = _unique([j.name for j in joints if not j.is_end_site], suffix="_")
    real = iter(names)
    out = [next(real) if not j.is_end_site else "" for j in joints]
    taken = set(out)
    for i, joint in enumerate(joints):
        if joint.is_end_site:
            base = out[int(parents[i])] + "_End"
            name, k = base, 2
            while name in taken:
                name, k = f"{base}_{k}", k + 1
            out[i] = name
            taken.add(name)
    return out


def _number(text: str, line: int, what: str) -> float:
    """A BVH number: plain ASCII decimal, finite, within ±MAX_MAGNITUDE."""
    if _DECIMAL.match(text) is None:
        try:
            special = not np.isfinite(float(text))
        except (ValueError, OverflowError):
            special = False
        if special:
            raise _error(line, f"{what} {_shown(text)} is not a finite number")
        raise _error(line, f"{what} {_shown(text)} is not a number")
    value = float(text)
    if not np.isfinite(value):
        raise _error(line, f"{what} {_shown(text)} is not a finite number")
    if abs(value) > MAX_MAGNITUDE:
        raise _error(line, f"{what} {_shown(text)} is beyond ±{MAX_MAGNITUDE:g}")
    return value


_FRAMES = re.compile(r"^\s*Frames\s*:\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*Frame\s+Time\s*:\s*(\S+)\s*$", re.IGNORECASE)


def _parse_motion(
    lines: list[str], motion_line: int, n_channels: int, limits: Limits = DEFAULT_LIMITS
) -> tuple[FloatArray, float]:
    """The MOTION table ``(F, C)`` and the frame time: exactly ``Frames:`` rows of exactly
    ``n_channels`` numbers, counted before the table is allocated."""
    if lines[motion_line - 1].split() != ["MOTION"]:
        raise _error(motion_line, "MOTION must stand alone on its line")
    rows = [
        (n, line)
        for n, line in enumerate(lines[motion_line:], start=motion_line + 1)
        if line.strip()
    ]
    cursor = 0

    def header(pattern: re.Pattern[str], what: str) -> tuple[int, str]:
        nonlocal cursor
        if cursor >= len(rows):
            raise _error(len(lines), f"the file ends where '{what}' was expected")
        n, line = rows[cursor]
        cursor += 1
        match = pattern.match(line)
        if match is None:
            raise _error(n, f"expected '{what}', found {_shown(line.strip())}")
        return n, match.group(1)

    frames_line, text = header(_FRAMES, "Frames: <count>")
    n = frames_line
    if not (text.isascii() and text.lstrip("+-").isdigit() and len(text) < 20):
        raise _error(n, f"Frames: {_shown(text)} is not a whole number")
    n_frames = int(text)
    if n_frames < 0:
        raise _error(n, f"Frames: {n_frames} is negative")
    check_limit(limits, "max_frames", n_frames, what="the MOTION section", where=f"line {n}")
    n, text = header(_FRAME_TIME, "Frame Time: <seconds>")
    frame_time = _number(text, n, "Frame Time")
    if not frame_time > 0:
        raise _error(n, f"Frame Time {text} is not positive")
    if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
        raise _error(
            n,
            f"Frame Time {text} s is outside {MIN_FRAME_TIME:g} s to {MAX_FRAME_TIME:g} s "
            f"(at most {1 / MIN_FRAME_TIME:g} frames per second)",
        )

    body = rows[cursor : cursor + n_frames]
    if n_channels == 0 and n_frames > 0:
        # A hierarchy without channels: each frame is an empty row, which is a blank line.
        body = []
    elif len(body) < n_frames:
        last = body[-1][0] if body else n
        raise _error(
            last,
            f"the file is truncated: Frames: {n_frames} but it ends after {len(body)} motion rows",
        )
    extra = cursor + len(body)
    if n_channels and extra < len(rows):
        raise _error(
            rows[extra][0],
            f"a motion row past the {n_frames} frames 'Frames:' declares (line {frames_line})",
        )
    if n_channels == 0:
        return np.zeros((n_frames, 0)), frame_time
    frames = np.empty((n_frames, n_channels))
    for start in range(0, n_frames, FRAME_CHUNK):
        chunk = body[start : start + FRAME_CHUNK]
        frames[start : start + len(chunk)] = _motion_values(chunk, n_channels, rows[-1][0])
    return frames, frame_time


def _motion_values(rows: list[tuple[int, str]], n_channels: int, last: int) -> FloatArray:
    """Rows of exactly ``n_channels`` plain decimal numbers, ``(len(rows), n_channels)``;
    the first bad row or value is reported with its line (``last``: the file's last line,
    where a short row means the file is truncated)."""
    tokens: list[str] = []
    for number, line in rows:
        values = line.split()
        if len(values) != n_channels:
            cut = number == last and len(values) < n_channels
            raise _error(
                number,
                f"{len(values)} values, the hierarchy has {n_channels} channels"
                + (" (the file is truncated)" if cut else ""),
            )
        tokens.extend(values)
    values = None
    if _NOT_NUMERIC.search(" ".join(line for _, line in rows)) is None:
        try:
            values = np.array(tokens, dtype=np.float64).reshape(len(rows), n_channels)
        except ValueError:
            values = None
    if values is not None and np.all(np.abs(values) <= MAX_MAGNITUDE):
        return values
    for number, line in rows:  # slow, only to name what is wrong
        for token in line.split():
            _number(token, number, "motion value")
        odd = _NOT_NUMERIC.search(line)
        if odd is not None:  # between the numbers: a separator other than spaces and tabs
            raise _error(
                number,
                f"{odd.group()!r} (U+{ord(odd.group()):04X}) separates motion values; "
                "BVH separates them with spaces or tabs",
            )
    raise AssertionError("a motion row that does not parse passed every check")


def motion_clip_bvh(character: Character, *, limits: Limits = DEFAULT_LIMITS) -> Clip:
    """The file's own MOTION as a :class:`Clip` on ``character.skeleton``.

    Position channels replace the OFFSET's components for that frame; rotation channels
    compose in their listed order (``Zrotation Xrotation Yrotation``: ``Rz · Rx · Ry``).
    Frame ``k`` is at ``k × Frame Time``; a file with ``Frames: 0`` gives one frame at rest.
    The frames and joints are checked against ``limits`` before the clip is allocated.
    """
    source = character.source
    if character.source_format != "bvh" or not isinstance(source, BvhSource):
        raise InputError(f"has no BVH motion (it was read from {character.source_format})")
    skeleton = character.skeleton
    frames = source.frames
    n_frames, n_joints = max(source.n_frames, 1), skeleton.n_joints
    check_limit(limits, "max_frames", n_frames, what="the MOTION section")
    check_limit(limits, "max_joints", n_joints, what="the hierarchy")
    channels_of = source.channels if source.n_frames else ((),) * n_joints
    translations = np.empty((n_frames, n_joints, 3))
    translations[:] = skeleton.translations
    rotations = np.empty((n_frames, n_joints, 4))
    rotations[:] = (0.0, 0.0, 0.0, 1.0)
    column = 0
    # One Rotation.from_euler per rotation order, not per joint (65 calls cost 50 ms).
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    for j, channels in enumerate(channels_of):
        order = ""
        angle_columns = []
        for channel in channels:
            if channel in POSITION_CHANNELS:
                translations[:, j, "XYZ".index(channel[0])] = frames[:, column]
            else:
                order += channel[0]
                angle_columns.append(column)
            column += 1
        if order:
            joints, columns = by_order.setdefault(order, ([], []))
            joints.append(j)
            columns.append(angle_columns)
    for order, (joints, columns) in by_order.items():
        angles = frames[:, np.array(columns)]  # (F, joints, len(order))
        quats = Rotation.from_euler(order, angles.reshape(-1, len(order)), degrees=True).as_quat()
        rotations[:, joints] = quats.reshape(n_frames, len(joints), 4)
    return Clip(
        fps=source.fps,
        times=np.arange(n_frames) * source.frame_time,
        rotations=make_hemisphere_continuous(rotations, axis=0),
        translations=translations,
        scales=np.ones((n_frames, n_joints, 3)),
        joint_names=skeleton.names,
    )


# writing ------------------------------------------------------------------------------------


def write_clip_bvh(
    path: str | Path,
    character: Character,
    clip: Clip,
    *,
    rotation_order: str = DEFAULT_ROTATION_ORDER,
    stretch_scale_warning: bool = False,
) -> tuple[str, ...]:
    """Write ``clip`` on ``character``'s skeleton as a BVH file; return the warnings. The
    motion is streamed to the file :data:`FRAME_CHUNK` frames at a time."""
    notes, pieces = _bvh_pieces(
        character,
        clip,
        rotation_order=rotation_order,
        stretch_scale_warning=stretch_scale_warning,
    )
    write_atomically(path, pieces)
    return notes


def encode_clip_bvh(
    character: Character,
    clip: Clip,
    *,
    rotation_order: str = DEFAULT_ROTATION_ORDER,
    stretch_scale_warning: bool = False,
) -> tuple[bytes, tuple[str, ...]]:
    """The bytes of a BVH file holding ``clip``, and the warnings of what BVH lost.

    Any character will do (glTF, USD, BVH): only its skeleton is used. Only the clip's
    frames on the grid ``k / clip.fps`` are written (BVH has one frame time); key times off
    the grid are dropped. ``stretch_scale_warning`` (``--stretch scale`` asked for) adds
    :data:`SCALE_WARNING` even when no scale in the clip leaves 1.
    """
    notes, pieces = _bvh_pieces(
        character,
        clip,
        rotation_order=rotation_order,
        stretch_scale_warning=stretch_scale_warning,
    )
    return b"".join(pieces), notes


def _bvh_pieces(
    character: Character,
    clip: Clip,
    *,
    rotation_order: str,
    stretch_scale_warning: bool,
) -> tuple[tuple[str, ...], Iterator[bytes]]:
    """The warnings, and the file's bytes as they are made: the hierarchy, then the motion
    :data:`FRAME_CHUNK` frames at a time. A first pass over the frames finds the stretched
    joints (which get position channels) before any byte is made."""
    order = rotation_order.upper()
    if order not in ROTATION_ORDERS:
        raise ValueError(
            f"rotation_order must be one of {', '.join(ROTATION_ORDERS)}, not {rotation_order!r}"
        )
    skeleton = character.skeleton
    if clip.joint_names != skeleton.names:
        raise ValueError("the clip is not for this character's skeleton")
    if skeleton.n_joints == 0:
        raise OutputError("cannot write BVH for a skeleton without joints")
    selected = _grid_frames(clip)
    notes: list[str] = []
    if len(selected) < clip.n_frames:
        off = np.delete(clip.times, selected)
        shown = ", ".join(f"{t:.4g} s" for t in off[:4]) + (", …" if len(off) > 4 else "")
        notes.append(
            f"BVH holds one frame every 1/{clip.fps:g} s: {len(off)} key or added "
            f"time{'s' if len(off) != 1 else ''} off that grid ({shown}) "
            f"{'are' if len(off) != 1 else 'is'} not written"
        )

    frames = _BvhFrames(skeleton, clip, selected)
    size = frames.size
    stretched = np.zeros(skeleton.n_joints, dtype=bool)
    scaled = bool(np.any(np.abs(skeleton.scales - 1.0) > BVH_SCALE_TOLERANCE))
    for chunk in frames.chunks():
        moves, _ = frames.local(chunk)
        stretched |= np.abs(moves - frames.offsets).max(axis=(0, 2)) > BVH_STRETCH_TOLERANCE * size
        scaled = scaled or bool(np.any(np.abs(clip.scales[chunk] - 1.0) > BVH_SCALE_TOLERANCE))
    if stretch_scale_warning or scaled:
        notes.append(SCALE_WARNING)

    parents = skeleton.parents
    is_root = parents < 0
    n_roots = int(np.count_nonzero(is_root))
    forest = n_roots > 1
    with_position = stretched | (is_root & (not forest))
    names = _unique([_sanitise(n) for n in skeleton.names], suffix="_")
    node_parents = parents
    offsets = frames.offsets
    if forest:
        root_name = _unique([*names, SYNTHETIC_ROOT], suffix="_")[-1]
        notes.append(
            f"the skeleton has {n_roots} roots and BVH one ROOT: its trees are written under "
            f"a ROOT {root_name!r} added at the origin"
        )
        names = [root_name, *names]
        node_parents = np.concatenate([[-1], np.where(is_root, 0, parents + 1)])
        offsets = np.vstack([np.zeros((1, 3)), offsets])
        with_position = np.concatenate([[True], with_position])
    offsets = _snap(offsets, 1e-12 * size)
    if not np.all(np.isfinite(offsets)):
        raise FloatingPointError("the BVH OFFSETs would hold a non-finite value (NaN or infinity)")
    hierarchy, columns = _hierarchy_text(names, node_parents, offsets, with_position, order)
    header = "".join(
        [
            hierarchy,
            "MOTION\n",
            f"Frames: {len(selected)}\n",
            f"Frame Time: {FRAME_TIME_FORMAT % (1.0 / clip.fps)}\n",
        ]
    )

    def pieces() -> Iterator[bytes]:
        yield header.encode("ascii")
        row = " ".join([MOTION_FORMAT] * len(columns)) + "\n"
        tiny = np.where(columns[:, 1] < 3, 1e-12 * size, 1e-10)
        unwrap = _Unwrapper()
        for chunk in frames.chunks():
            moves, local_rotations = frames.local(chunk)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # scipy's "Gimbal lock detected"
                angles = Rotation.from_matrix(local_rotations.reshape(-1, 3, 3)).as_euler(order)
            angles = unwrap(angles.reshape(local_rotations.shape[:2] + (3,)))
            values = np.concatenate([moves, np.degrees(angles)], axis=2)  # (t, J, 6)
            if forest:
                values = np.concatenate([np.zeros((values.shape[0], 1, 6)), values], axis=1)
            motion = _snap(values[:, columns[:, 0], columns[:, 1]], tiny)  # (t, C)
            if not np.all(np.isfinite(motion)):
                # The readers and the engine keep every value finite: this is a bug.
                raise FloatingPointError(
                    "the BVH motion would hold a non-finite value (NaN or infinity)"
                )
            yield "".join(row % tuple(r) for r in motion.tolist()).encode("ascii")

    return tuple(notes), pieces()


class _BvhFrames:
    """The clip's written frames, one chunk at a time, reduced to what BVH holds: per
    joint a local rotation (orthonormal, relative to the rest-aligned frames) and a local
    offset (module docstring)."""

    def __init__(self, skeleton: Skeleton, clip: Clip, selected: NDArray[np.int64]):
        self.skeleton = skeleton
        self.clip = clip
        self.selected = selected
        self.size = _rest_size(skeleton)
        parents = skeleton.parents
        self.is_root = parents < 0
        self.up = np.where(self.is_root, 0, parents)
        rest_linear = skeleton.rest_world_matrices()[None, :, :3, :3]
        # BVH frames are aligned with the world at rest (Blender's convention): all channels
        # zero is the rest pose, so a written file read back has the same rest pose.
        self.rest_axes_t = _rotation_parts(rest_linear)[0].swapaxes(-1, -2)
        self.offsets = self._reduce(rest_linear, skeleton.translations[None])[0][0]

    def chunks(self) -> Iterator[NDArray[np.int64]]:
        """The clip frame indices of each chunk of written frames."""
        for start in range(0, len(self.selected), FRAME_CHUNK):
            yield self.selected[start : start + FRAME_CHUNK]

    def local(self, chunk: NDArray[np.int64]) -> tuple[FloatArray, FloatArray]:
        """Local offsets ``(t, J, 3)`` and local rotations ``(t, J, 3, 3)`` of the clip
        frames ``chunk``."""
        clip = self.clip
        linear = world_matrices(
            self.skeleton, clip.rotations[chunk], clip.translations[chunk], clip.scales[chunk]
        )[..., :3, :3]
        return self._reduce(linear, clip.translations[chunk])

    def _reduce(
        self, linear: FloatArray, translations: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Offsets and rotations from world linear parts ``(t, J, 3, 3)`` and local
        translations ``(t, J, 3)``."""
        axes = _rotation_parts(linear) @ self.rest_axes_t[None]
        parent_axes_t = axes[:, self.up].swapaxes(-1, -2)  # U_parent^T
        parent_axes_t[:, self.is_root] = np.eye(3)
        parent_linear = linear[:, self.up]
        parent_linear[:, self.is_root] = np.eye(3)
        # p_j - p_parent is the parent's world linear part times j's local translation:
        # taking it so (not as a difference of positions) keeps OFFSETs free of cancellation.
        offsets = np.einsum(
            "tjki,tjk->tji",
            parent_axes_t.swapaxes(-1, -2),
            np.einsum("tjik,tjk->tji", parent_linear, translations),
        )
        return offsets, parent_axes_t @ axes


class _Unwrapper:
    """``np.unwrap`` along frames (period 2π), fed one chunk at a time: the same values as
    one call over the whole clip (its phase corrections accumulated in the same order)."""

    def __init__(self) -> None:
        self.last: FloatArray | None = None  # the previous chunk's last raw row
        self.correction: FloatArray | None = None  # the correction accumulated up to it

    def __call__(self, p: FloatArray) -> FloatArray:
        out = np.array(p, dtype=np.float64)
        if self.last is None or self.correction is None:
            carry = np.zeros_like(out[0])
            steps, moved = _phase_corrections(out), out[1:]
        else:
            carry = self.correction
            steps, moved = _phase_corrections(np.concatenate([self.last[None], out])), out
        if len(steps):
            total = np.cumsum(np.concatenate([carry[None], steps]), axis=0)[1:]
            moved += total
            carry = total[-1]
        self.last, self.correction = np.array(p[-1], dtype=np.float64), carry
        return out


def _phase_corrections(p: FloatArray) -> FloatArray:
    """The per-step corrections ``np.unwrap`` (period 2π) adds along axis 0, ``(n − 1, …)``."""
    dd = np.diff(p, axis=0)
    ddmod = np.mod(dd + np.pi, 2 * np.pi) - np.pi
    np.copyto(ddmod, np.pi, where=(ddmod == -np.pi) & (dd > 0))
    correction = ddmod - dd
    np.copyto(correction, 0, where=np.abs(dd) < np.pi)
    return correction


def _grid_frames(clip: Clip) -> NDArray[np.int64]:
    """Indices of the clip frames at ``k / fps`` for ``k = 0, 1, …`` (consecutive)."""
    if not (np.isfinite(clip.fps) and clip.fps > 0):
        raise OutputError(f"cannot write BVH at {clip.fps} fps")
    if clip.n_frames == 0:
        raise OutputError("cannot write BVH for a clip without frames")
    k = np.rint(clip.times * clip.fps)
    on_grid = np.abs(clip.times - k / clip.fps) <= BVH_GRID_TOLERANCE
    selected = np.flatnonzero(on_grid)
    if not np.array_equal(k[selected], np.arange(len(selected))):
        raise OutputError(
            "BVH needs one frame every 1/fps s from 0: the clip's frames on the "
            f"{clip.fps:g} fps grid are not consecutive from time 0"
        )
    return selected


def _rest_size(skeleton: Skeleton) -> float:
    """The largest side of the rest joints' bounding box (1 for a single point)."""
    size = float(np.ptp(skeleton.rest_positions(), axis=0).max())
    return size if size > 0 else 1.0


def _rotation_parts(linear: FloatArray) -> FloatArray:
    """Proper rotations ``(..., 3, 3)`` nearest the linear parts of world matrices.

    Columns are normalised (removing scale); a mirror flips the x axis back; where scale
    has sheared the axes, the orthonormal polar factor (SVD) is taken instead.
    """
    columns = np.ascontiguousarray(linear.swapaxes(-1, -2))  # (..., axis, xyz)
    norms = np.sqrt(np.einsum("...ij,...ij->...i", columns, columns))
    columns /= np.maximum(norms, 1e-300)[..., None]
    x, y, z = columns[..., 0, :], columns[..., 1, :], columns[..., 2, :]
    # np.linalg.det costs ~10x more than these products on (T, J) stacks of 3x3
    det = (
        x[..., 0] * (y[..., 1] * z[..., 2] - y[..., 2] * z[..., 1])
        - x[..., 1] * (y[..., 0] * z[..., 2] - y[..., 2] * z[..., 0])
        + x[..., 2] * (y[..., 0] * z[..., 1] - y[..., 1] * z[..., 0])
    )
    x *= np.where(det < 0, -1.0, 1.0)[..., None]
    skew = np.maximum(
        np.abs(np.einsum("...i,...i->...", x, y)),
        np.maximum(
            np.abs(np.einsum("...i,...i->...", x, z)), np.abs(np.einsum("...i,...i->...", y, z))
        ),
    )
    axes = columns.swapaxes(-1, -2)
    sheared = (skew > 1e-9) | (norms.min(axis=-1) < 1e-300)
    if np.any(sheared):
        u, _, vt = np.linalg.svd(linear[sheared])
        flip = np.linalg.det(u @ vt) < 0
        u[flip, :, 2] *= -1.0
        axes[sheared] = u @ vt
    return axes


def _snap(values: FloatArray, tiny: float | FloatArray) -> FloatArray:
    """Zero what is below ``tiny`` (rounding noise) and turn ``-0.0`` into ``0.0``."""
    return np.where(np.abs(values) < tiny, 0.0, values) + 0.0


def _sanitise(name: str) -> str:
    """``mixamorig:Hips`` -> ``mixamorig_Hips``: spaces, ``:`` and any character outside
    ``[A-Za-z0-9_.-]`` become ``_``."""
    return _UNSAFE_NAME.sub("_", name) or "_"


def _unique(names: list[str], *, suffix: str) -> list[str]:
    """Names made unique: the first of each keeps it, later ones get ``_2``, ``_3`` … (never
    a name another joint has)."""
    taken = set(names)
    seen: set[str] = set()
    out = []
    for name in names:
        if name in seen:
            k = 2
            while f"{name}{suffix}{k}" in taken:
                k += 1
            name = f"{name}{suffix}{k}"
            taken.add(name)
        seen.add(name)
        out.append(name)
    return out


def _hierarchy_text(
    names: list[str],
    parents: NDArray[np.int64],
    offsets: FloatArray,
    with_position: NDArray[np.bool_],
    order: str,
) -> tuple[str, NDArray[np.int64]]:
    """The HIERARCHY section, depth-first, and the ``(node, value)`` of every motion column
    (value 0-2: position x y z, 3-5: the angles in ``order``)."""
    children: list[list[int]] = [[] for _ in names]
    for j, p in enumerate(parents):
        if p >= 0:
            children[int(p)].append(j)
    rotation_channels = " ".join(f"{axis}rotation" for axis in order)
    out = ["HIERARCHY\n"]
    columns: list[tuple[int, int]] = []
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]
    while stack:
        j, depth, closing = stack.pop()
        pad = "\t" * depth
        if closing:
            out.append(f"{pad}}}\n")
            continue
        offset = " ".join(OFFSET_FORMAT % v for v in offsets[j])
        if with_position[j]:
            channels = f"6 Xposition Yposition Zposition {rotation_channels}"
            columns.extend((j, c) for c in range(6))
        else:
            channels = f"3 {rotation_channels}"
            columns.extend((j, c) for c in range(3, 6))
        out.append(
            f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {names[j]}\n{pad}{{\n"
            f"{pad}\tOFFSET {offset}\n{pad}\tCHANNELS {channels}\n"
        )
        if not children[j]:
            out.append(f"{pad}\tEnd Site\n{pad}\t{{\n{pad}\t\tOFFSET 0 0 0\n{pad}\t}}\n")
        stack.append((j, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(children[j]))
    return "".join(out), np.array(columns, dtype=np.int64).reshape(-1, 2)
