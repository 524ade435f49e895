"""Test helper: recordings of real runs (a virtual board over loopback), as `demo` makes them."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.runresult import RunResult
from piezoviz.streaming import stream_plan
from piezoviz.viz import Recorder, default_blueprint
from planner import Curve, Plan
from transports.loopback import LoopbackTransport

_channels = itertools.count()


@dataclass(frozen=True)
class Bench:
    """One run to record: under ``prefix``, ``plan`` of ``curve`` on a board with ``slip``."""

    prefix: str
    plan: Plan
    curve: Curve
    slip: float = 0.0


def record_runs(path: Path, benches: Sequence[Bench]) -> list[RunResult]:
    """Run each bench (an ack per step) and record it live to ``path``, one after another."""
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path), default_blueprint=default_blueprint([b.prefix for b in benches]))
    results = []
    for bench in benches:
        channel = f"rec-{next(_channels)}"
        config = BoardConfig(actuators=bench.plan.actuators, ack_every=1, slip=bench.slip, seed=1)
        with Recorder.for_plan(
            stream, bench.plan, curve=bench.curve, prefix=bench.prefix, transport="loopback"
        ) as recorder:
            recorder.start_live(bench.plan)
            with (
                LoopbackTransport("b", "planner", channel=channel) as planner,
                LoopbackTransport("b", "board", channel=channel) as wire,
                VirtualBoard(wire, config),
            ):
                result = stream_plan(bench.plan, planner, observer=recorder.observe, linger=0.2)
            if result.resent:
                recorder.count_resends(result.resent)
        results.append(result)
    stream.disconnect()
    return results


def record_plan(path: Path, plan: Plan, curve: Curve, *, blueprint: bool = False) -> Path:
    """``plan`` recorded whole (no board): what ``Recorder.log_plan`` writes."""
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path), default_blueprint=default_blueprint() if blueprint else None)
    with Recorder.for_plan(stream, plan, curve=curve) as recorder:
        recorder.log_plan(plan)
    stream.disconnect()
    return path
