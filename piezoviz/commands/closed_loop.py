"""``piezoviz run --closed-loop``: the run command's closed-loop mode.

Builds a :class:`planner.closedloop.ClosedLoop` from the path and robot options
and follows it with :func:`piezoviz.closedloop.run_closed_loop` on the internal
or external board of the run command; ``--look-ahead N`` lets N more steps be
in flight.  The exit codes are the run command's.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from contextlib import ExitStack

from piezoviz.board import VirtualBoard
from piezoviz.closedloop import ClosedLoopResult, run_closed_loop
from piezoviz.commands.board import board_config_from_args
from piezoviz.commands.run import flow_from_args
from piezoviz.errors import UsageError
from piezoviz.options.curve import curve_from_args, robot_from_args
from piezoviz.options.sinks import recording_from_args, sink_from_args
from piezoviz.options.transport import transport_from_args
from piezoviz.runresult import BenchError
from planner.closedloop import ClosedLoop
from transports.base import Transport
from transports.messages import Message
from transports.protocol import Role


def closed_loop_from_args(args: argparse.Namespace) -> ClosedLoop:
    """The closed loop the path and robot options describe."""
    if args.resume:
        raise UsageError("piezoviz run: --resume continues an open-loop run; not --closed-loop")
    if args.max_error is not None:
        raise UsageError(
            "piezoviz run: --max-error shortens the steps of an open-loop plan; "
            "--closed-loop plans steps of Δs"
        )
    return ClosedLoop(curve_from_args(args), **robot_from_args(args))


def _note(text: str) -> None:
    print(f"piezoviz run: {text}", file=sys.stderr, flush=True)


def _follow(
    loop: ClosedLoop,
    planner: Transport,
    args: argparse.Namespace,
    observer: Callable[[Message], None] | None,
) -> ClosedLoopResult:
    return run_closed_loop(
        loop,
        planner,
        flow_from_args(args),
        look_ahead=args.look_ahead,
        observer=observer,
        on_note=_note,
    )


def run_closed(args: argparse.Namespace) -> int:
    """The run command with ``--closed-loop``."""
    from piezoviz.commands.run import internal_pair

    loop = closed_loop_from_args(args)
    with ExitStack() as stack:
        recorder = None
        if sink_from_args(args):  # rerun is imported only when a sink is asked for
            from piezoviz.viz.closedloop_log import closed_loop_recording

            recorder = stack.enter_context(closed_loop_recording(recording_from_args(args), loop))
        observer = None if recorder is None else recorder.observe
        try:
            if args.board == "internal":
                config = board_config_from_args(args, actuators=loop.actuators)
                with (
                    internal_pair(args) as (planner, board_transport),
                    VirtualBoard(board_transport, config),
                ):
                    result = _follow(loop, planner, args, observer)
            else:
                with transport_from_args(args, Role.PLANNER) as planner:
                    result = _follow(loop, planner, args, observer)
        except BenchError as exc:
            if recorder is not None and isinstance(exc.result, ClosedLoopResult):
                recorder.log_result(exc.result)
            if exc.result is not None and exc.result.acknowledged:
                print(exc.result.summary(), flush=True)  # what the run achieved before it failed
            raise
        if recorder is not None:
            recorder.log_result(result)
    print(result.summary(), flush=True)
    return 0 if result.complete and loop.done else 1
