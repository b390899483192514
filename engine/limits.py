"""Resource limits: how much one input may ask for, checked before anything is allocated.

Files come from others; a 300-byte stroke file can ask for 10⁹ frames. Every reader and
the pipeline check the sizes an input declares against these limits *before* allocating
for them, and refuse with an :class:`~sketchanim.engine.errors.InputError` (exit status 3)
that names the file, the element, the size asked for, the limit and the option that
raises it. The defaults are generous: real work never meets them.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import InputError

GIB = 1 << 30


@dataclass(frozen=True)
class Limits:
    """The largest input sketchanim accepts; each field has a command-line option.

    Attributes
    ----------
    max_samples : int
        Samples in one stroke file, each stroke and all its strokes together (an SVG's
        curves as sampled, its ``<use>`` copies included) (``--max-samples``).
    max_strokes : int
        Strokes in one stroke file, an SVG's ``<use>`` copies included (``--max-strokes``).
    max_frames : int
        Frames of one clip, duration × fps (``--max-frames``).
    max_joints : int
        Joints (or nodes) of one rig (``--max-joints``).
    max_file_bytes : int
        Bytes of one input file (``--max-file-size``).
    """

    max_samples: int = 1_000_000
    max_strokes: int = 100_000
    max_frames: int = 1_000_000
    max_joints: int = 10_000
    max_file_bytes: int = 2 * GIB

    def __post_init__(self) -> None:
        for name in ("max_samples", "max_strokes", "max_frames", "max_joints", "max_file_bytes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1")


DEFAULT_LIMITS = Limits()

#: The option that raises each limit, named in the refusal.
OPTIONS = {
    "max_samples": "--max-samples",
    "max_strokes": "--max-strokes",
    "max_frames": "--max-frames",
    "max_joints": "--max-joints",
    "max_file_bytes": "--max-file-size",
}

#: What each limit counts, for the refusal's wording.
UNITS = {
    "max_samples": "samples",
    "max_strokes": "strokes",
    "max_frames": "frames",
    "max_joints": "joints",
    "max_file_bytes": "bytes",
}


def check_limit(
    limits: Limits,
    name: str,
    asked: float,
    *,
    what: str = "",
    where: str | None = None,
) -> None:
    """Refuse ``asked`` when it exceeds the limit ``name`` (a field of :class:`Limits`).

    Parameters
    ----------
    limits : Limits
        The limits in force.
    name : str
        The field, e.g. ``"max_frames"``.
    asked : float
        The size the input asks for (a float, so a count computed as duration × fps that
        overflows an integer is still compared, not converted).
    what : str
        What asks, for the message (``"the clip"``, ``"stroke 'arc'"``); default: the
        element named by ``where``.
    where : str or None
        The element within the file (a JSON pointer, a stroke id, a node index).

    Raises
    ------
    InputError
        ``… asks for N frames; the limit is M, set by --max-frames`` (exit status 3).
    """
    limit = getattr(limits, name)
    if not asked > limit and asked == asked:  # NaN is refused too
        return
    subject = f"{what} asks" if what else "asks"
    raise InputError(
        f"{subject} for {_count(asked)} {UNITS[name]}; the limit is {limit}, "
        f"set by {OPTIONS[name]}",
        where=where,
    )


def _count(asked: float) -> str:
    """``asked`` as a user reads it: an integer when it is one, else 3 significant digits."""
    if asked != asked:
        return "an undefined number of"
    if asked == float("inf"):
        return "infinitely many"
    if float(asked).is_integer() and abs(asked) < 1e15:
        return str(int(asked))
    return f"{asked:.3g}"
