"""The joints the optimiser pins (eq 4.6): the file's ``contacts``, and joints of a line of
action on the ground line ``"ground": y``.

A *pin* holds one joint's world position and orientation over some frames. Its target is
the pose the joint has at the pin's first frame in the planar solve (the first of the two
steps of §4.3.1), as the exact path's contacts hold a foot where it is at ``from``
(:mod:`sketchanim.engine.contacts`, whose checks the file's contacts pass through here too).

Ground: ``y`` is a canvas row (pixels, +y down) in each line's own view. A joint of a line
is *on the ground* at a frame when the line of action at the joint's parameter lies on or
below that row, within :data:`GROUND_TOUCH_FRACTION` of the line's projected length; every
run of consecutive frames on the ground (at least two) pins the joint, at the point where
it came down (its position at the run's first frame moved along the view's up axis onto the
ground row) and with the orientation it had there. A joint the file's contacts pin is left
to them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .body_line import BodyLine
from .contacts import resolve_contacts
from .skeleton import Skeleton
from .sketch import Contact
from .tolerances import TIME_TOLERANCE
from .view import View

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

GROUND_TOUCH_FRACTION = 0.01
"""A line of action within this fraction of its projected rest length above the ground row
touches the ground (a stroke drawn along the ground is never exactly on it)."""


@dataclass(frozen=True)
class PinPlan:
    """Where and when a joint is pinned, before the planar solve says where it is.

    Attributes
    ----------
    joint : int
    frames : (T,) bool
        The frames it is held on.
    limb : tuple of int
        The joints the 3D step frees so it can be held: the joint and the two bones above
        it (as the exact path's IK turns them), fewer near the skeleton's root.
    view : View or None
        For a ground pin, the view of its line (the ground row is in it).
    ground : float or None
        The ground row, pixels (None for a file's contact).
    where : str
        For messages: ``contacts[0]`` or ``ground (Hips:LeftFoot, LeftFoot)``.
    """

    joint: int
    frames: BoolArray
    limb: tuple[int, ...]
    view: View | None
    ground: float | None
    where: str

    @property
    def first(self) -> int:
        return int(np.argmax(self.frames))


@dataclass(frozen=True)
class Pin:
    """A pin with its target: world ``position (3,)`` metres and ``frame (3, 3)``."""

    plan: PinPlan
    position: FloatArray
    frame: FloatArray


def plan_contact_pins(
    skeleton: Skeleton, contacts: Sequence[Contact], times: FloatArray
) -> list[PinPlan]:
    """Pins for the file's ``contacts`` (checked as the exact path checks them: an unknown
    joint, one without two bones above it or an interval outside the clip is an
    :class:`~sketchanim.engine.errors.InputError` naming the contact)."""
    duration = float(times[-1] - times[0]) if len(times) else 0.0
    plans = []
    for contact, joint in resolve_contacts(skeleton, contacts, duration):
        inside = (times >= contact.start - TIME_TOLERANCE) & (times <= contact.end + TIME_TOLERANCE)
        if not np.any(inside):
            continue
        knee = int(skeleton.parents[joint])
        hip = int(skeleton.parents[knee])
        plans.append(
            PinPlan(
                joint=joint,
                frames=inside,
                limb=(hip, knee, joint),
                view=None,
                ground=None,
                where=f"{contact.where} ({contact.joint})",
            )
        )
    return plans


def plan_ground_pins(
    skeleton: Skeleton,
    lines: Sequence[tuple[BodyLine, View, FloatArray]],
    ground: float,
    taken: set[int],
) -> list[PinPlan]:
    """Pins where lines of action touch the ground row ``ground``: ``lines`` are each body
    line with its view and its line of action at its groups ``(T, G, 2)`` pixels; joints in
    ``taken`` (pinned by the file's contacts) are skipped, and a joint of several lines is
    pinned by the first."""
    plans = []
    seen = set(taken)
    for line, view, points in lines:
        touch = ground - GROUND_TOUCH_FRACTION * line.projected_length
        for g, group in enumerate(line.groups):
            joint = group[0]
            if joint in seen:
                continue
            on = points[:, g, 1] >= touch
            for start, stop in _runs(on):
                if stop - start < 2:
                    continue
                frames = np.zeros(len(on), dtype=bool)
                frames[start:stop] = True
                plans.append(
                    PinPlan(
                        joint=joint,
                        frames=frames,
                        limb=_limb(skeleton, joint),
                        view=view,
                        ground=float(ground),
                        where=f"ground ({line.label}, {skeleton.names[joint]})",
                    )
                )
                seen.add(joint)
    return plans


def ground_contacts(
    skeleton: Skeleton,
    lines: Sequence[tuple[BodyLine, View, FloatArray]],
    ground: float,
    times: FloatArray,
    taken: Sequence[Contact] = (),
) -> list[Contact]:
    """The exact path's contacts (:func:`~sketchanim.engine.contacts.pin_contacts`) where
    lines of action touch the ground row, as :func:`plan_ground_pins` finds them (``lines``
    at ``times``): a joint held from the first frame of each run on the ground to its last.
    Joints the file's contacts (``taken``) pin are left to them, and so are joints without
    two bones above them, which two-bone IK cannot hold (a line's root on the ground)."""
    names = list(skeleton.names)
    pinned = {names.index(c.joint) for c in taken if c.joint in names}
    found = []
    for plan in plan_ground_pins(skeleton, lines, ground, pinned):
        if len(plan.limb) < 3:
            continue
        frames = np.flatnonzero(plan.frames)
        found.append(
            Contact(
                joint=names[plan.joint],
                start=float(times[frames[0]]),
                end=float(times[frames[-1]]),
                where="ground",  # (the warnings name the joint after it)
            )
        )
    return found


def _limb(skeleton: Skeleton, joint: int) -> tuple[int, ...]:
    """A pinned joint and up to two bones above it: what turns to hold it."""
    limb = [joint]
    for _ in range(2):
        parent = int(skeleton.parents[limb[0]])
        if parent < 0:
            break
        limb.insert(0, parent)
    return tuple(limb)


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """``[start, stop)`` of each run of True in ``mask``."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def pin_targets(plans: Sequence[PinPlan], positions: FloatArray, frames: FloatArray) -> list[Pin]:
    """Each pin's target from a pose ``positions (T, J, 3)``, ``frames (T, J, 3, 3)``: the
    joint's pose at the pin's first frame, a ground pin's position moved onto the ground."""
    pins = []
    for plan in plans:
        k = plan.first
        position = np.array(positions[k, plan.joint])
        if plan.view is not None and plan.ground is not None:
            pixel = plan.view.project(position)
            position = plan.view.unproject(np.array([pixel[0], plan.ground]), position)
        pins.append(Pin(plan, position, np.array(frames[k, plan.joint])))
    return pins
