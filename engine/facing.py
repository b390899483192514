"""Which way a character faces, and turning it round to face a path's travel.

A space-time path lays the body line along the stroke with one end leading (§5.2.2,
eq 5.5). Which end leads is the orientation rule's (the end the rest chord points to along
the travel) — so a path drawn against the character's facing made it travel tail first,
a dragon flying backwards. DESIGN.md "Decisions added 2026-12-15": such a path yaws the
character 180° about its up axis instead, so it faces its travel and its head leads.

The facing is the glTF convention the engine glossary states: a character faces +Z, up +Y.
A body line has a *front end* when its rest chord runs front to back: the end further along
+Z, where the chord is within :data:`FRONT_TO_BACK_DEG` of the Z axis (the dragon's
``HeadTip:Tail7``). An upright line (a spine, a lamp, a worm standing) has none, and its
path keeps the orientation rule.

The yaw is a turn of the whole skeleton about +Y through the body line's root joint, made
on the rest pose before the lines are planned, because it changes what the planning fixes
from the rest pose: the projected rest chord mirrors left-right (so the mapping and
orientation of every line are those of the turned character) while the action plane, which
passes through the line's root, stays where it was. The matcher then starts every frame
from the turned rest pose, so the clip's root rotation carries the yaw and the offset rule
at the hips and all secondary lines work as for any other rest pose.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .body_line import BodyLine
from .skeleton import Skeleton
from .sketch import Stroke
from .view import View

FloatArray = NDArray[np.float64]

#: The character's up and facing axes (the engine glossary: +Y up, facing +Z).
UP = np.array([0.0, 1.0, 0.0])
FACING = np.array([0.0, 0.0, 1.0])

#: A body line runs front to back when its rest chord is within this angle of the facing
#: axis; only then does it have a head to lead with.
FRONT_TO_BACK_DEG = 60.0

#: A view looks along the up axis (a top view) when its direction is within this angle of
#: it. There a yaw is a turn in the drawing plane, which the matcher makes anyway as the
#: body follows the path, so the head leads by the choice of the leading end alone.
LOOKS_ALONG_UP_DEG = 45.0


def front_end(skeleton: Skeleton, line: BodyLine) -> int:
    """Which end of a body line is the character's front: ``+1`` its ``to`` joint, ``-1``
    its ``from`` joint, ``0`` none (the line does not run front to back)."""
    rest = skeleton.rest_positions()
    chord = rest[line.joints[-1]] - rest[line.joints[0]]
    length = float(np.linalg.norm(chord))
    if length <= 0:
        return 0
    along = float(chord @ FACING) / length
    if abs(along) < np.cos(np.radians(FRONT_TO_BACK_DEG)):
        return 0
    return 1 if along > 0 else -1


def looks_along_up(view: View) -> bool:
    """Whether the view looks (nearly) straight down or up the character's up axis."""
    return abs(float(view.forward @ UP)) > np.cos(np.radians(LOOKS_ALONG_UP_DEG))


def turned_around(skeleton: Skeleton, pivot: FloatArray) -> Skeleton:
    """The skeleton's rest pose yawed 180° about +Y through ``pivot (3,)`` (world metres).

    Every tree root turns about the same vertical axis, so the character turns rigidly;
    the joints below keep their local transforms.
    """
    yaw = Rotation.from_rotvec(np.pi * UP)
    roots = np.flatnonzero(skeleton.parents < 0)
    rotations = np.array(skeleton.rotations)
    translations = np.array(skeleton.translations)
    rotations[roots] = (yaw * Rotation.from_quat(rotations[roots])).as_quat()
    translations[roots] = pivot + yaw.apply(translations[roots] - pivot)
    return dataclasses.replace(skeleton, rotations=rotations, translations=translations)


def yawed_strokes(
    strokes: Sequence[Stroke],
    keep: Sequence[Stroke],
    views: dict[str, View],
    default_view: str,
    pivot: FloatArray,
) -> tuple[Stroke, ...]:
    """``strokes`` as drawn over the turned character: every stroke but those of ``keep``
    (the primary path, which says where the character travels) turned with it — each
    point unprojected onto the plane through ``pivot`` facing its view, yawed 180° about
    +Y through ``pivot``, projected back — so that a wing drawn over the unturned dragon
    stays on that wing. In an orthographic view whose up is +Y that is a mirror about the
    pivot's pixel column; in a top view a half turn about its pixel."""
    kept = {s.where for s in keep}
    yaw = Rotation.from_rotvec(np.pi * UP)
    out = []
    for stroke in strokes:
        view = views.get(stroke.view or default_view)
        if stroke.where in kept or view is None:
            out.append(stroke)
            continue
        world = view.unproject(np.asarray(stroke.points, dtype=np.float64), pivot)
        turned = yaw.apply(world - pivot) + pivot
        pixels = view.project(turned)
        if not np.all(np.isfinite(pixels)):  # behind a perspective eye: leave it as drawn
            out.append(stroke)
            continue
        out.append(dataclasses.replace(stroke, points=pixels))
    return tuple(out)
