"""A run's announcement on the wire: its plan, so that a monitor records it as the run does.

The planner sends :func:`run_info` (a :class:`~transports.messages.RunInfo`)
before a run's first steps: the plan's inputs as its ``meta`` has them (the
curve described, α, Δs, c, D, max_error, ...), its event count and its
:func:`~transports.fingerprint.plan_fingerprint`.  A monitor plans the run again from them
(:func:`replan`): the same planner on the same inputs gives the same plan,
which the fingerprint confirms, so that the monitor has what the wire does not
carry (the planned ε of every move, the curve to draw and to measure the
tracking error against) and records the run as the run's own ``--save`` does.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from planner import (
    Curve,
    ExplicitCurve,
    ImplicitCurve,
    ParametricCurve,
    Plan,
    PlanError,
    plan,
    plan_blocks,
)
from transports.fingerprint import plan_fingerprint
from transports.messages import RunInfo

#: The largest plan a monitor plans again (the planner's own default bound).
MAX_EVENTS: Final = 20_000_000
#: Events per block of a plan planned again in blocks (:func:`replan_blocks`).
WINDOW_BLOCK: Final = 16_384


def run_info(p: Plan, run_id: int, fingerprint: int | None = None) -> RunInfo:
    """The announcement of run ``run_id`` of plan ``p`` (``fingerprint``: the plan's, when
    already computed)."""
    fp = plan_fingerprint(p) if fingerprint is None else fingerprint
    return announcement(p.meta or {}, len(p), run_id, fp)


def announcement(meta: Mapping[str, Any], events: int, run_id: int, fingerprint: int) -> RunInfo:
    """The announcement of run ``run_id`` of a plan of ``events`` events with this ``meta``
    and ``fingerprint`` (a streamed plan's, known before its blocks are held)."""
    properties = {**dict(meta), "events": events}
    text = json.dumps(properties, allow_nan=False, default=_plain, separators=(",", ":"))
    return RunInfo(run_id, fingerprint, text)


def _plain(value: Any) -> Any:
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    if isinstance(value, (tuple, set)):
        return list(value)
    return str(value)


def properties_of(info: RunInfo) -> dict[str, Any]:
    """The announced properties (empty when the text is not a JSON object)."""
    try:
        value = json.loads(info.properties)
    except ValueError:
        return {}
    return value if isinstance(value, dict) else {}


_EXPLICIT: Final = re.compile(r"y = (?P<f>.+)")
_PARAMETRIC: Final = re.compile(r"x\(t\) = (?P<x>.+); y\(t\) = (?P<y>.+)")
_IMPLICIT: Final = re.compile(r"(?P<F>.+) = 0")


def curve_of(described: Any) -> Curve | None:
    """The curve a plan's ``meta["curve"]`` describes (None: a callable, or a custom label)."""
    if not isinstance(described, dict):
        return None
    label, kind = str(described.get("curve", "")), described.get("type")
    try:
        if kind == "explicit" and (m := _EXPLICIT.fullmatch(label)):
            return ExplicitCurve(m["f"], float(described["x0"]), float(described["x_end"]))
        if kind == "parametric" and (m := _PARAMETRIC.fullmatch(label)):
            return ParametricCurve(m["x"], m["y"], float(described["t0"]), float(described["t1"]))
        if kind == "implicit" and (m := _IMPLICIT.fullmatch(label)):
            start = described["start"]
            end = described.get("end")
            return ImplicitCurve(
                m["F"],
                start=(float(start[0]), float(start[1])),
                end=None if end is None else (float(end[0]), float(end[1])),
                orientation=described.get("orientation"),
                laps=float(described.get("laps", 1.0)),
            )
    except (PlanError, KeyError, TypeError, ValueError, IndexError):
        return None
    return None


def _inputs(info: RunInfo) -> tuple[Curve, dict[str, Any]] | None:
    """The curve and the planner's keyword arguments ``info`` announces (None: it cannot
    say them: an undescribed curve, inputs missing or of the wrong type)."""
    props = properties_of(info)
    curve = curve_of(props.get("curve"))
    if curve is None:
        return None
    max_error = props.get("max_error")
    events = props.get("events")
    bound = min(events, MAX_EVENTS) if isinstance(events, int) and events > 0 else MAX_EVENTS
    try:
        return curve, {
            "alpha_deg": float(props["alpha_deg"]),
            "ds": float(props["ds"]),
            "actuators": int(props["actuators"]),
            "direction": int(props["direction"]),
            "land_on_end": bool(props.get("land_on_end", False)),
            "max_error": None if max_error is None else float(max_error),
            "max_steps": bound,
        }
    except (KeyError, TypeError, ValueError, OverflowError):
        return None


def replan(info: RunInfo) -> tuple[Plan, Curve] | None:
    """The plan ``info`` announces, planned again, and its curve; None when it cannot be
    (an undescribed curve, inputs the announcement lacks) or comes out another plan."""
    inputs = _inputs(info)
    if inputs is None:
        return None
    curve, kwargs = inputs
    try:
        again = plan(curve, **kwargs)
    except (PlanError, TypeError, ValueError, OverflowError):
        return None
    if plan_fingerprint(again) != info.fingerprint:
        return None
    if not all(math.isfinite(v) for v in again.final_pose()):
        return None
    return again, curve


@dataclass(frozen=True)
class Replanned:
    """An announced plan to be planned again in blocks as it is needed (never whole): its
    curve, what it says of itself (``meta``: the run's own plan's, ``events``, c, the
    ``fingerprint`` to check), and its ``blocks``."""

    curve: Curve
    meta: Mapping[str, Any]
    events: int
    actuators: int
    fingerprint: int
    blocks: Iterator[Plan]


def replan_blocks(info: RunInfo) -> Replanned | None:
    """:func:`replan` in blocks: the announced plan's inputs checked now, its blocks planned
    as they are pulled, its fingerprint to be checked against theirs (see
    :class:`~piezoviz.viz.planwindow.PlanWindow`); None when it cannot be planned again."""
    inputs = _inputs(info)
    props = properties_of(info)
    events = props.pop("events", None)
    if inputs is None or not isinstance(events, int) or events < 1:
        return None
    curve, kwargs = inputs
    try:
        blocks = plan_blocks(curve, **kwargs, block=WINDOW_BLOCK)
    except (PlanError, TypeError, ValueError, OverflowError):
        return None
    return Replanned(curve, props, events, int(kwargs["actuators"]), info.fingerprint, blocks)
