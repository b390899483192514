"""``sketchanim classify``: what the engine understood of each stroke."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sketchanim.engine.classification import StrokeClassification
from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits
from sketchanim.engine.pipeline import classify_strokes
from sketchanim.engine.sketch import WAVE, Stroke
from sketchanim.formats.registry import read_character, read_sketch

from .convert import body_line_option


def describe_strokes(
    strokes_path: Path,
    *,
    character: Path | None = None,
    view: str | None = None,
    body_line: str | None = None,
    drawing: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> dict[str, Any]:
    """A JSON-ready account of every stroke — kind, behaviour, hops and events, the body
    line it lands on, or why ``convert`` passes it over — and ``convert``'s warnings about
    them (``--view``, ``--body-line`` and ``--drawing`` mean what they mean there), the
    files read within ``limits``."""
    sketch = read_sketch(strokes_path, drawing=drawing, limits=limits)
    skeleton = None
    if character is not None:
        skeleton = read_character(character, limits=limits).skeleton
    default_body_line = None
    if skeleton is not None:
        default_body_line = body_line_option(body_line, skeleton, sketch)
    try:
        plans, warnings = classify_strokes(
            sketch, skeleton, default_view=view, default_body_line=default_body_line
        )
    except InputError as err:
        raise err.located(file=str(strokes_path)) from None
    out = []
    for plan in plans:
        stroke = plan.stroke
        entry: dict[str, Any] = {"id": stroke.id, "where": stroke.where}
        if plan.classification is not None:
            entry.update(_classification(plan.classification))
        elif stroke.kind == WAVE and not plan.skipped:
            entry.update(_wave(stroke, plan.line.label if plan.line is not None else None))
        else:
            entry["kind"] = stroke.kind
            if stroke.kind == "reference":
                entry["note"] = "a reference: its body line's joints map to their closest points"
                if plan.line is not None:
                    entry["mapping"] = [_r(s) for s in plan.line.s]
            elif not plan.skipped:
                entry["note"] = "not classified: this kind is not animated by this version"
        if plan.line is not None:
            entry["body_line"] = plan.line.label
        if plan.overdrawn is not None:  # §5.3.1: a key drawn over a space-time curve
            key = plan.overdrawn
            entry["key_time"] = _r(key.time)
            entry["key_time_found"] = key.found
            entry["influence"] = [_r(key.interval[0]), _r(key.interval[1])]
        if plan.loop_period is not None:
            entry["loop_period"] = _r(plan.loop_period)
        if stroke.track is not None:  # §4.3: keys whose body lines change
            entry["track"] = stroke.track
            if stroke.key_time is not None:
                entry["key_time"] = _r(stroke.key_time)
            if stroke.body_line is not None:  # as written: --character resolves it
                entry["body_line_named"] = stroke.body_line.describe()
        if (
            plan.overdrawn is None
            and stroke.kind == "key"
            and stroke.key_time is None
            and stroke.track is None
        ):
            entry["note"] = (
                "a key without key_time: its time is found on the space-time curve it is "
                "drawn over (give --character to see it)"
            )
        if plan.skipped:
            entry["skipped"] = plan.skipped
        out.append(entry)
    every_warning = dict.fromkeys((*sketch.warnings, *warnings))
    return {"file": str(strokes_path), "strokes": out, "warnings": list(every_warning)}


def _r(x: float, digits: int = 4) -> float:
    return round(float(x), digits)


def _wave(stroke: Stroke, label: str | None) -> dict[str, Any]:
    """A wave stroke's entry: what it is layered on and how it travels (§5.3.2)."""
    drawn = float(stroke.times[-1] - stroke.times[0])
    period = stroke.period if stroke.period is not None else drawn
    own = stroke.body_line.describe() if stroke.body_line is not None else "its body line"
    on = f" on body line {label}" if label is not None else ""
    return {
        "kind": WAVE,
        "period_s": _r(period),
        "gain": stroke.gain,
        "speed": stroke.speed,
        "note": f"a wave of {own} layered{on}: it travels through the line once every "
        f"{period:.4g} s, the way it was drawn, gain {stroke.gain:g}",
    }


def _classification(c: StrokeClassification) -> dict[str, Any]:
    entry: dict[str, Any] = {"kind": c.kind, "behaviour": c.summary, "reason": c.reason}
    a = c.analysis
    if a is None:
        return entry
    span = a.t_end - a.t_start

    def time_of(u: float) -> float:
        return _r(a.t_start + u * span)

    entry.update(
        {
            "length_px": _r(a.length_px, 2),
            "duration_s": _r(span),
            "trimmed_hook": {"start": a.trimmed_start, "end": a.trimmed_end},
            "hops": [
                {
                    "behaviour": h.behaviour,
                    "u_start": _r(h.u_start),
                    "u_end": _r(h.u_end),
                    "t_start": time_of(h.u_start),
                    "t_end": time_of(h.u_end),
                    "loop": None if h.loop is None else {"u1": _r(h.loop.u1), "u2": _r(h.loop.u2)},
                }
                for h in c.hops
            ],
            "cusps": [
                {
                    "u": _r(cusp.u),
                    "time": _r(cusp.time),
                    "dwell_s": _r(cusp.dwell),
                    "t_in": _r(cusp.t_in),
                    "t_out": _r(cusp.t_out),
                    "point": [_r(v, 2) for v in cusp.point],
                }
                for cusp in a.cusps
            ],
            "loops": [
                {
                    "u1": _r(loop.u1),
                    "u2": _r(loop.u2),
                    "t1": _r(loop.t1),
                    "t2": _r(loop.t2),
                    "point": [_r(v, 2) for v in loop.point],
                    "area_px2": _r(loop.area_px2, 1),
                    "direction": "counter-clockwise" if loop.turn > 0 else "clockwise",
                }
                for loop in a.loops
            ],
            "warnings": list(c.warnings),
        }
    )
    return entry


def format_strokes(d: dict[str, Any]) -> str:
    """The text form of :func:`describe_strokes`."""
    lines = [d["file"]]
    for s in d["strokes"]:
        if "note" in s:
            lines.append(f"  {s['where']}: {s['kind']} ({s['note']})")
            continue
        if "behaviour" not in s:  # passed over before it was classified (a tap)
            lines.append(f"  {s['where']}: {s['skipped']}")
            continue
        reason = f" ({s['reason']})" if s.get("reason") else ""
        if s["kind"] == "key":
            lines.append(f"  {s['where']}: key line{reason}")
            if "influence" in s:  # §5.3.1
                how = "found on the space-time curve" if s["key_time_found"] else "key_time"
                lo, hi = s["influence"]
                lines.append(
                    f"    drawn over its line's curve: at {s['key_time']:.3f} s ({how}), "
                    f"blending over {lo:.3f}–{hi:.3f} s"
                )
            if "loop_period" in s:
                lines.append(f"    its body line's keys loop every {s['loop_period']:.3f} s")
            if "track" in s:
                on = f", body line {s.get('body_line', s.get('body_line_named'))}"
                if "body_line" not in s and "body_line_named" not in s:
                    on = ""
                lines.append(f"    on track {s['track']!r} at {s['key_time']:.3f} s{on}")
            if "skipped" in s:
                lines.append(f"    {s['skipped']}")
            continue
        hops = s["hops"]
        count = f", {len(hops)} hops" if len(hops) > 1 else ""
        lines.append(
            f"  {s['where']}: space-time {s['behaviour']}{count}{reason}; "
            f"{s['length_px']:.0f} px drawn in {s['duration_s']:.3f} s"
        )
        trimmed = [end for end in ("start", "end") if s["trimmed_hook"][end]]
        if trimmed:
            lines.append(f"    hook trimmed at the {' and '.join(trimmed)}")
        cusps = iter(s["cusps"])
        for i, h in enumerate(hops, 1):
            loop = ""
            if h["loop"]:
                loop = f", loop u1 {h['loop']['u1']:.3f} u2 {h['loop']['u2']:.3f}"
            lines.append(
                f"    hop {i}: {h['behaviour']}, u {h['u_start']:.3f}–{h['u_end']:.3f} "
                f"(t {h['t_start']:.3f}–{h['t_end']:.3f} s){loop}"
            )
            cusp = next(cusps, None) if i < len(hops) else None
            if cusp is not None:
                x, y = cusp["point"]
                lines.append(
                    f"    cusp at u {cusp['u']:.3f} (t {cusp['time']:.3f} s, ({x:.1f}, {y:.1f})), "
                    f"dwell {cusp['dwell_s']:.3f} s"
                )
        for loop in s["loops"]:
            x, y = loop["point"]
            lines.append(
                f"    loop u1 {loop['u1']:.3f} u2 {loop['u2']:.3f} (t {loop['t1']:.3f}–"
                f"{loop['t2']:.3f} s), crossing at ({x:.1f}, {y:.1f}), {loop['direction']}"
            )
        for w in s["warnings"]:
            lines.append(f"    warning: {w}")
        if "skipped" in s:
            lines.append(f"    {s['skipped']}")
    return "\n".join(lines)
