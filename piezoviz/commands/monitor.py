"""Record whatever runs on one bench or on all benches, passively.

Subscribes as a ``monitor`` (zenoh by default: peer or client of a router)
and logs each bench under ``benches/<bench>/``: the planner's steps, the
board's acks and telemetry, rejects, and the board coming and going.  Start
it before or after the planner and the board; it keeps listening while they
come and go, until Ctrl-C (or SIGTERM, or ``--duration``).  With ``--serve-web``
it then keeps serving the viewer until a second Ctrl-C; SIGTERM stops both.  The recording is
flushed every half second, so a killed monitor leaves a reviewable file.  When it
stops it first takes what its transport still holds, then prints one line per bench:
runs heard, steps and acks recorded, resends, steps executed that it did not record,
and the bench's messages its transport let go.

A monitor that falls behind says so on stderr ("piezoviz monitor: warning: ...") and
in the recording's event log: messages its transport let go, by bench (steps and
telemetry only: acks, heartbeats and announcements are kept), and a gap in a run's
sequence numbers (steps the board executed that it could not record).

In a viewer the robot is drawn where the board says it is (acks and telemetry), at
the step it has executed; what is sent but not executed yet is the path ahead, and
the plan's series as far as heard are under ``plan/`` on the ``plan_step`` timeline.

Recording only to a file it logs fewer, larger batches than for a viewer (one each
flush, sooner when many steps wait): rerun's file sink keeps an index entry per chunk
it writes, so fewer, larger chunks keep a long recording's memory flat.
"""

from __future__ import annotations

import argparse
import sys
from contextlib import AbstractContextManager, ExitStack, nullcontext
from typing import TYPE_CHECKING

from piezoviz.signals import on_signals

if TYPE_CHECKING:
    import rerun.blueprint as rrb

    from piezoviz.viz.batcher import Pacer
    from piezoviz.viz.monitor import Monitor
    from piezoviz.viz.sinks import SinkSpec
from transports.protocol import ANY_BENCH, Role


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from piezoviz.options.numbers import ACTUATOR_COUNT, positive_seconds
    from piezoviz.options.sinks import add_sink_arguments
    from piezoviz.options.transport import add_transport_arguments

    add_transport_arguments(parser)  # --bench NAME, or '*' for every bench
    # After the transport, as in `piezoviz run`: zenoh keeps --connect, rerun's is --rerun-connect.
    add_sink_arguments(parser)
    parser.add_argument(
        "--duration",
        type=positive_seconds,
        metavar="S",
        help="stop after S seconds (default: never)",
    )
    parser.add_argument(
        "--actuators",
        type=ACTUATOR_COUNT,
        default=3,
        metavar="C",
        help="robots' c until telemetry says",
    )


def _print_summary(monitor: Monitor) -> None:
    print(
        f"heard {monitor.messages} messages from {len(monitor.benches)} bench(es): "
        f"{', '.join(sorted(monitor.benches)) or 'none'}",
        flush=True,
    )
    for line in monitor.summary():
        print(f"  {line}", flush=True)


def _opening(named: list[str], *, live: bool) -> rrb.Blueprint:
    """The layout a monitor's sink opens with: that of the bench it is told to hear, laid
    out while nothing arrives (a viewer that meets a bench's entities before their layout
    makes views of its own for them, and its frames are slow while it does, as the run
    starts); for every bench (``'*'``), none yet."""
    from piezoviz.viz.blueprint import default_blueprint
    from piezoviz.viz.monitor import Monitor

    return default_blueprint([Monitor.prefix(b) for b in named], names=named, live=live)


def _shared_budget(spec: SinkSpec) -> AbstractContextManager[Pacer | None]:
    """The pacer of a viewer alone (stopped at the end of the block): a viewer takes in so
    many chunks a second however many benches send them, so the benches share them; None
    beside a file or without a viewer."""
    from piezoviz.viz.recorder import viewer_pacer

    if spec.viewer and spec.save is None:
        return viewer_pacer("piezoviz-monitor-viewer")
    return nullcontext(None)


def run(args: argparse.Namespace) -> int:
    from piezoviz.viz.sinks import return_freed_memory_at_once

    return_freed_memory_at_once()  # before rerun is imported
    from piezoviz.errors import UsageError
    from piezoviz.options.sinks import sink_from_args
    from piezoviz.options.transport import wire_from_args
    from piezoviz.viz.monitor import Monitor
    from piezoviz.viz.recorder import live_interval, live_scene_rate
    from piezoviz.viz.sinks import open_sink

    wire = wire_from_args(args)
    wire.refuse_in_process("piezoviz monitor", "no board or planner is in the monitor's")
    spec = sink_from_args(args)
    if not spec:
        raise UsageError("piezoviz monitor: say where to record: --save FILE.rrd (or another sink)")
    stopping = [False]

    def stop(signum: int) -> None:
        stopping[0] = True

    def warn(text: str) -> None:
        print(f"piezoviz monitor: warning: {text}", file=sys.stderr, flush=True)

    signals = ExitStack()
    signals.enter_context(on_signals(stop))  # SIGTERM: end the recording as Ctrl-C does
    try:
        name = f"piezoviz monitor {wire.bench}"
        named = [] if wire.bench == ANY_BENCH else [wire.bench]
        sink = open_sink(spec, recording_name=name, blueprint=_opening(named, live=spec.viewer))
        linger = False
        try:
            with wire.open(Role.MONITOR) as transport, _shared_budget(spec) as pacer:
                if sink.server is not None:
                    print(f"web viewer: {sink.server.url}", flush=True)
                monitor = Monitor(
                    sink.stream,
                    transport,
                    actuators=args.actuators,
                    on_blueprint=sink.send_blueprint,
                    interval=live_interval(spec.viewer, monitor=True, file=spec.save is not None),
                    on_warning=warn,
                    live=spec.viewer,
                    scene_rate=live_scene_rate(spec.viewer, file=spec.save is not None),
                    pacer=pacer,
                    laid_out=named,
                )
                where = wire.describe(transport)
                print(
                    f"monitoring bench {wire.bench!r} on {wire.transport} ({where}); "
                    "Ctrl-C to stop",
                    flush=True,
                )
                try:
                    monitor.run(duration=args.duration, should_stop=lambda: stopping[0])
                except KeyboardInterrupt:
                    pass
                finally:
                    monitor.close()
                _print_summary(monitor)
            # Ctrl-C (or --duration): a web viewer keeps serving until the next Ctrl-C;
            # SIGTERM means stop, serving included.
            linger = not stopping[0]
        finally:
            signals.enter_context(on_signals())  # a SIGTERM while serving ends it
            sink.close(linger=linger)
        if spec.save is not None:
            print(f"recorded to {spec.save}: `piezoviz review {spec.save}`", file=sys.stdout)
    finally:
        signals.close()
    return 0
