"""The engine's numeric tolerances and thresholds, in one place.

Each constant says what it decides and in what unit. Changing one changes outputs: the
golden-output and exactness tests are the place to see by how much. Three kinds:

- *thresholds* decide what a stroke or a motion is (a contact, a long stroke, a shallow
  take-off); they are part of the method and are documented for users;
- *tolerances* say when two numbers are the same (two times on one frame, a bone seen
  end-on, a chord of no length);
- *guards* keep a division or a logarithm defined where its operand may be exactly zero
  (:data:`TINY`); they never change a result that is defined without them.

The writers' tolerances (formats/) are here too, at the end: one place to look for every
"close enough" of sketchanim.
"""

from __future__ import annotations

# Guards -----------------------------------------------------------------------------------

TINY = 1e-300
"""A positive number below any length, time, area or weight the engine divides by:
``max(x, TINY)`` keeps a quotient defined where ``x`` is exactly zero (and the numerator
then is too, or the result is masked)."""

# Time (seconds) ---------------------------------------------------------------------------

TIME_TOLERANCE = 1e-4
"""Seconds: a key time this close to a frame of the output grid is on the grid, and two
output times this close are one."""

GRID_ROUNDING = 1e-9
"""Frames: a clip end within this fraction of a frame below a grid frame still includes
that frame (``2.0 s × 30 fps`` computed as ``59.99999999`` keeps frame 60)."""

KEY_TIME_NUDGE = 1e-6
"""Seconds: keys that share a time (a contact of no duration) are moved this far apart so
the Hermite spline through them is defined."""

MIN_DURATION = 1e-12
"""Seconds: the shortest span a roll's phases (take-off to loop, the loop, loop to
landing) are divided by."""

MIN_CONTACT = 1e-3
"""Seconds of drawing: the least time between a landing and the take-off after it (a cusp
the pen did not rest on still gets a contact this long)."""

# Canvas geometry (pixels) -----------------------------------------------------------------

ZERO_LENGTH_PX = 1e-12
"""Pixels: a stroke chord or a polyline shorter than this has no direction to follow and no
centre of mass of its own."""

ZERO_TRAVEL_PX = 1e-9
"""Pixels: a ballistic hop whose landing is this close to its take-off has no travel
direction (it goes straight up and down)."""

DEGENERATE_SEGMENT_FRACTION = 1e-12
"""Of the longest segment of a polyline: a shorter segment has no angle of its own (the
polar form gives it its neighbour's)."""

PARALLEL_FRACTION = 1e-12
"""Of the product of their lengths: two stroke segments whose cross product is this small
are parallel (they do not cross)."""

ARC_NUDGE_FRACTION = 1e-9
"""Of a stroke's length: repeated arc-length values are moved apart by this
much per sample so time can be interpolated along the arc."""

NEIGHBOUR_SLACK_PX = 1e-9
"""Pixels added to the k-d tree's search radius so segments that exactly touch are still
compared (a floor against rounding, far below any pen's resolution: it changes nothing for
a stroke scaled down ×0.25 or up ×4)."""

# Flight (canvas, seconds) ------------------------------------------------------------------

FLAT_PARABOLA = 1e-12
"""Pixels per second squared: a ballistic fit whose quadratic term is this small is a
straight, uniform motion (it has no turning point to check)."""

APEX_TIME_MARGIN = 1e-6
"""The least part of a hop's duration between its apex and a contact: an apex drawn closer
(a few ulps of time after a take-off) has no time of its own, and the parabola through it
would be a numerically singular fit; it is placed at the hop's middle. A hop shorter than
this part of its own time stamps is drawn in no time: it moves straight."""

TIE_RAD = 1e-9
"""Radians: two windings of a bounce key whose costs differ by less are a tie (the first,
the nearest, wins)."""

# Matching (the matcher's closed forms) ----------------------------------------------------

END_ON_FRACTION = 1e-9
"""Of a bone's length: a bone whose projection on the canvas is shorter is seen end-on and
keeps its direction."""

CONE_DISCRIMINANT_FRACTION = 1e-9
"""Of the perspective quadratic's size: a discriminant this far below zero is rounding, and
the ray touches the bone's cone."""

CONE_LINEAR_FRACTION = 1e-12
"""Of the perspective quadratic's size: a leading coefficient this small makes the
equation linear (the ray runs along the cone)."""

CONE_BEHIND_FRACTION = 1e-9
"""Of the pivot's depth (plus 1 m): how far a perspective solution may lie on the wrong
nappe of the cone and still count (rounding)."""

MIN_DEPTH_FRACTION = 1e-6
"""Of the pivot's depth: the least depth a child placed on its target ray (where the ray
misses the cone) keeps in front of the eye."""

# Views (metres) ---------------------------------------------------------------------------

SAME_POINT_M = 1e-12
"""Metres: a view whose eye and target are closer is an input error."""

PARALLEL_UP_FRACTION = 1e-9
"""Of ``|target − eye| · |up|``: a view whose up vector is this close to its viewing
direction is an input error."""

MIN_FRAMING_HEIGHT = 1e-9
"""Metres: a built-in framing of a rest pose smaller than this (a single point) spans 1 m
instead."""

TIE_PX = 1e-9
"""Pixels: two candidate chains this close in distance to a stroke are a tie, and the first
(in the skeleton's order) wins."""

SAME_KEY_TIME = 1e-9
"""Seconds: two keys of one body line this close in time are at the same time (an error)."""

DISTINCT_PARAMETER = 1e-12
"""Line parameter ``s``: two sample parameters this close are one."""

DUPLICATE_TOLERANCE_PX = 1e-9
"""Pixels: a stroke sample this close to the one before repeats it and is dropped; a stroke
whose samples all lie this close to its first is a tap."""

# Body lines (fractions of the line's own length) ------------------------------------------

COINCIDENT_FRACTION = 1e-4
"""Of the body line's 3D rest length: a path joint this close to its path parent is merged
with it (CMU's ``LHipJoint`` on ``Hips``)."""

DEGENERATE_FRACTION = 1e-3
"""Of the line's projected rest length: a segment shorter than this on the canvas points at
the camera; it keeps its rest rotation and takes no stretch."""

UNSEEN_CHAIN_PX = 1e-6
"""Pixels: a chain whose projected rest length is this short is seen end-on and is no
candidate for ``"body_line": "auto"``."""

# Space-time analysis (fractions of the stroke's own size, speed and duration) -------------
#
# Every threshold that finds a cusp, a contact pause, a hook or a loop, or that classifies a
# curve, is a ratio: of the stroke's size ``D`` (the diagonal of its bounding box), of its
# arc length ``L``, of its width ``W`` across its principal direction, of the noise its
# samples show, of the jitter scale ``σ`` and chord scale ``δ`` derived from them, or of its
# median pen speed. A stroke scaled uniformly about any point, or drawn uniformly faster or
# slower, therefore analyses to the same cusps, loops and hops (at the same ``u``), and its
# dwell times scale with its clock. The only absolute quantities are the numerical floors
# above (:data:`PARALLEL_FRACTION`, :data:`NEIGHBOUR_SLACK_PX`, :data:`ARC_NUDGE_FRACTION`),
# far below any pixel a pen records.

JITTER_FRACTION = 0.0025
"""Of the stroke's size ``D``: the least pen jitter smoothed away (the Gaussian's sigma,
``σ``; 2.5 px on a 1000 px stroke). Samples that stay within ``3σ`` of their running
centroid (the pen crawling or resting) are merged first, so a rest adds no arc length."""

NOISE_JITTERS = 0.5
"""``σ`` is at least this many times the noise the samples themselves show (the median
distance of a sample from the midpoint of its neighbours): jitter, or a tablet's integer
units on a stroke only a few dozen units long. A length read from the stroke, so as scale
free as ``D``."""

MAX_JITTER_FRACTION = 0.01
"""Of ``D``: the most ``σ`` grows with the samples' noise (sparse samples of a curve look
rough without being noisy)."""

RESAMPLE_STEP_FRACTION = 0.6
"""Of ``σ``: the step of the constant-arc-length resampling the geometry is read on (64 to
6000 samples)."""

SCALE_FRACTION = 0.025
"""Of the stroke's arc length ``L``: the chord scale ``δ`` over which turning is measured,
at least :data:`SCALE_MIN_JITTERS` times ``σ`` and at most :data:`SCALE_MAX_FRACTION` of
the stroke's width ``W``."""

SCALE_MIN_JITTERS = 3.2
"""Of ``σ``: the least chord scale ``δ`` (8 px on a 1000 px stroke): turning over a shorter
chord is the noise the smoothing leaves."""

SCALE_MAX_FRACTION = 0.25
"""Of the stroke's width ``W`` (its extent across its principal direction): the largest
chord scale ``δ``. A row of many hops is long but no wider than one hop, so its hops are
looked at as closely as a single hop's."""

CUSP_TURN_DEG = 90.0
"""Degrees: the least turn between the chords ``c(s) − c(s − δ)`` and ``c(s + δ) − c(s)``
that is a cusp whatever the pen's timing."""

PAUSED_CUSP_TURN_DEG = 40.0
"""Degrees: a sharper turn than this (but below :data:`CUSP_TURN_DEG`) is a cusp when the pen
pauses on it (:data:`PAUSE_SCALES`): a shallow hop, taking off at 30–47°, with a contact
pause is a bounce, not a path with corners."""

PAUSE_SCALES = 2.0
"""A pause at a corner: the pen rests within ``3σ`` of one point for at least the time it
takes, at the stroke's median speed, to draw this many chord scales ``δ``
(``rest × median speed ≥ PAUSE_SCALES × δ``: 60 px of drawing on a 1000 px stroke, about
0.04 s at 1500 px/s). A ratio of times, so the same whatever the drawing speed."""

HOOK_FRACTION = 0.06
"""Of the stroke's arc length (at least ``2δ``): a cusp this near an end is a hook, and that
end is trimmed."""

LOOP_EFFICIENCY = 0.2
"""A self-intersection closes a loop when the sub-curve between its passes, at least ``4δ``
long, encloses at least this fraction of the area of a circle of the same perimeter (not a
thin there-and-back). Nothing else bounds a loop's size: a loop small against the stroke or
the body is a loop."""

HAIRPIN_LOOP_EFFICIENCY = 0.4
"""A loop round a sharp reversal (a turn above :data:`CUSP_TURN_DEG` inside it) must be
rounder: at least this fraction of a circle's area for its perimeter. Half a pixel of noise
makes the two passes of a Quick, Draw! bee's hairpin cross round a sliver (at most 0.24
measured over 400 noise seeds), which is the cusp, not a loop; cursive l's, thin loops with
a sharp top, measure 0.52–0.65."""

# Thresholds of the method -----------------------------------------------------------------

LONG_STROKE_RATIO = 2.0
"""An ``auto`` stroke this many times longer than its body line's projected rest length is
a space-time curve."""

SHALLOW_TAKEOFF_DEG = 30.0
"""Degrees above the canvas horizontal: a take-off or landing below this moves the body's
lower tip along the trajectory; steeper ones move a point up to the middle of the line
(§5.2.2, bounce)."""

DEFAULT_STRETCH_LIMITS = (0.5, 2.0)
"""A body's length stays within these times its projected rest length unless
``--stretch-limits`` says (softly: :mod:`~sketchanim.engine.stretch_limits`). Here rather
than there so that ``batch``'s parent, which only plans jobs, needs no numpy."""

MIN_SCALE = 1e-3
"""The smallest scale factor ``--stretch scale`` writes (a bone squashed to nothing would
make its frame singular)."""

STRETCH_WARNING = 3.0
"""A body line whose 3D length goes beyond this many times its rest length at some frame is
warned about: the stroke is likely not a line of action (an outline, several strokes drawn
as one)."""

# Writers (formats/) -----------------------------------------------------------------------

CHANNEL_TOLERANCE = 1e-7
"""glTF: a joint's translation, rotation or scale channel is written only when its value
leaves the rest pose by more than this (metres, quaternion components or scale)."""

BIND_TOLERANCE = 1e-6
"""USD: the geomBindTransforms a mesh's joints imply agree within this (relative to the
mesh's size), else the mesh gets a Skeleton of its own bind pose."""

BVH_STRETCH_TOLERANCE = 1e-6
"""BVH: of the rig's rest size; a joint whose local offset moves away from its OFFSET by
more than this in some frame (a stretched bone) gets position channels."""

BVH_SCALE_TOLERANCE = 1e-6
"""BVH: a joint scale further than this from 1 cannot be written (a warning says so)."""

BVH_GRID_TOLERANCE = 1e-6
"""BVH: seconds; a clip time this close to ``k / fps`` is on the frame grid."""

LOOP_MIN_SCALES = 2.0
"""A loop's arc is at least this many chord scales ``δ`` (``δ`` is a fraction of the whole
stroke, so a long stroke of many hops would otherwise lose its small loops)."""

SMALL_LOOP_SIGMAS = 8.0
"""A loop shorter than :data:`LOOP_MIN_SCALES` chord scales (drawn small and fast: a few
samples at 60 Hz) turns like a cusp; where that cusp's tip points up the canvas and the
pen's own samples close a round loop at least this many smoothing widths ``σ`` long round
it (jitter cannot close one that long), it is the loop."""
