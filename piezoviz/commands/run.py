"""Plan a path, stream its step events to a board, wait for every ack and print a summary.

With ``--board internal`` (the default) the board runs in this process, on
the same kind of wire (two zenoh sessions over tcp/127.0.0.1, or the same CAN
bus), so one command needs nothing else; with ``--board external`` it talks
to a ``piezoviz board`` running elsewhere.  Flow control: at most ``--window``
steps unacknowledged, ``--batch`` steps a message, a resend after
``--ack-timeout`` s without progress (a board executing a long step says when
it will end, and the planner waits that long).  The exit code is 0 only when
every step was acknowledged; a board that never answers is an error after
``--board-timeout`` s.

Ctrl-C or SIGTERM stops the board (a Stop of this run: it halts at its next
step boundary and drops the rest) before the command exits with 130; only
``--resume`` continues that run, and only with the same plan (its fingerprint
is checked: another plan is refused, exit 2, nothing moved).  One run, one
planner: a resume of a run whose planner is alive and driving it is refused
naming the run (exit 1) after waiting a few seconds for it to fall silent (a
planner that crashed does), unless ``--take-over`` takes the run from it (the
board stops the run for that planner first).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager

from piezoviz.board import VirtualBoard
from piezoviz.commands.board import add_board_arguments, board_config_from_args
from piezoviz.errors import UsageError
from piezoviz.flow import FlowControl
from piezoviz.options.curve import add_curve_arguments, plan_blocks_from_args
from piezoviz.options.numbers import number, positive_seconds
from piezoviz.options.sinks import add_sink_arguments, recording_from_args, sink_from_args
from piezoviz.options.transport import (
    add_transport_arguments,
    refuse_in_process,
    transport_from_args,
    wire_from_args,
)
from piezoviz.plansource import PlanSource
from piezoviz.ports import free_port
from piezoviz.resume import board_state, resume_point
from piezoviz.runresult import BenchError, RunResult
from piezoviz.signals import on_signals
from piezoviz.streaming import DEFAULT_FLOW, stream_plan
from piezoviz.wiring import internal_pair as wire_pair
from transports.base import Transport
from transports.messages import Message, Sync

__all__ = ["add_arguments", "flow_from_args", "free_port", "internal_pair", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_curve_arguments(parser)
    add_transport_arguments(parser)
    parser.add_argument(
        "--board",
        choices=("internal", "external"),
        default="internal",
        help="run the board in this process (default) or use a `piezoviz board` elsewhere",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the run the (external) board is in, from its last step, "
        "instead of starting anew (after a planner crash)",
    )
    parser.add_argument(
        "--take-over",
        action="store_true",
        help="with --resume: take the run from the planner that drives it now (the board "
        "stops the run for that planner first); without it such a resume is refused",
    )
    loop = parser.add_argument_group("closed loop")
    loop.add_argument(
        "--closed-loop",
        action="store_true",
        help="plan each step from the board's measured pose (its ack) instead of streaming "
        "the open-loop plan: slip and noise no longer add up",
    )
    loop.add_argument(
        "--look-ahead",
        type=number(int, 0),
        default=0,
        metavar="N",
        help="closed loop: N more steps in flight, planned from the last measured pose "
        "carried forward (faster; a correction comes N steps later; default 0)",
    )
    flow = parser.add_argument_group("flow control")
    flow.add_argument(
        "--window",
        type=number(int, 1),
        default=DEFAULT_FLOW.window,
        metavar="N",
        help=f"most steps unacknowledged (default {DEFAULT_FLOW.window})",
    )
    flow.add_argument(
        "--batch",
        type=number(int, 1),
        default=DEFAULT_FLOW.batch,
        metavar="N",
        help=f"steps per message (default {DEFAULT_FLOW.batch})",
    )
    flow.add_argument(
        "--ack-timeout",
        type=positive_seconds,
        default=DEFAULT_FLOW.ack_timeout,
        metavar="S",
        help=f"resend after S s without an ack (default {DEFAULT_FLOW.ack_timeout:g})",
    )
    flow.add_argument(
        "--resend-limit",
        type=number(int, 0),
        default=DEFAULT_FLOW.resend_limit,
        metavar="N",
        help=f"give up after N resends in a row (default {DEFAULT_FLOW.resend_limit})",
    )
    flow.add_argument(
        "--board-timeout",
        type=positive_seconds,
        default=DEFAULT_FLOW.board_timeout,
        metavar="S",
        help=f"give up when no board is heard for S s (default {DEFAULT_FLOW.board_timeout:g})",
    )
    add_board_arguments(parser, title="internal board", actuators=False)
    add_sink_arguments(parser)  # after the transport: zenoh keeps --connect


def flow_from_args(args: argparse.Namespace) -> FlowControl:
    """The flow control the options ask for."""
    return FlowControl(
        args.window, args.batch, args.ack_timeout, args.resend_limit, args.board_timeout
    )


@contextmanager
def internal_pair(args: argparse.Namespace) -> Iterator[tuple[Transport, Transport]]:
    """A (planner, board) pair of the transport the options describe, both in this process
    (:func:`piezoviz.wiring.internal_pair`)."""
    with wire_pair(wire_from_args(args), args.bench) as pair:
        yield pair


def _note(text: str) -> None:
    print(f"piezoviz run: {text}", file=sys.stderr, flush=True)


def run_plan(
    plan: PlanSource,
    transport: Transport,
    args: argparse.Namespace,
    resume: Sync | None = None,
    recording: Callable[[Message], None] | None = None,
    on_resend: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Stream ``plan`` on ``transport`` with the options' flow control; ``recording``
    observes the board's messages, ``on_resend`` hears which steps are sent again."""
    return stream_plan(
        plan,
        transport,
        flow_from_args(args),
        resume=resume,
        observer=recording,
        on_note=_note,
        linger=0.0 if recording is None else 0.2,  # let an observer see the final telemetry
        on_resend=on_resend,
    )


def _run(
    plan: PlanSource,
    args: argparse.Namespace,
    recording: Callable[[Message], None] | None,
    on_resend: Callable[[int, int], None] | None = None,
) -> RunResult:
    if args.board == "internal":
        config = board_config_from_args(args, actuators=plan.actuators)
        with (
            internal_pair(args) as (planner, board_transport),
            VirtualBoard(board_transport, config),
        ):
            return run_plan(plan, planner, args, recording=recording, on_resend=on_resend)
    with transport_from_args(args, "planner") as planner:
        resume = None
        if args.resume:
            heartbeat = board_state(planner, args.board_timeout)
            resume = resume_point(plan, heartbeat, take_over=args.take_over)
            if resume.seq == plan.events - 1:
                _note(
                    f"run {resume.run:#010x} is complete: the board has executed all "
                    f"{plan.events} of its events; nothing to resume"
                )
            else:
                how = ", taking it over" if args.take_over else ""
                _note(f"resuming run {resume.run:#010x} after step {resume.seq}{how}")
        return run_plan(plan, planner, args, resume, recording, on_resend)


def run(args: argparse.Namespace) -> int:
    with on_signals():  # SIGTERM as Ctrl-C: the planner stops the board, then exits 130
        return _run_command(args)


def _refuse_external_loopback(args: argparse.Namespace) -> None:
    if args.board == "external":
        refuse_in_process(args, "piezoviz run --board external", "the board is elsewhere")


def _run_command(args: argparse.Namespace) -> int:
    if args.take_over and not args.resume:
        raise UsageError("piezoviz run: --take-over takes a run over when it resumes it (--resume)")
    if args.closed_loop:
        from piezoviz.commands.closed_loop import closed_loop_from_args, run_closed

        closed_loop_from_args(args)  # its own refusals (--resume, --max-error) first
        _refuse_external_loopback(args)
        return run_closed(args)
    if args.resume and args.board == "internal":
        raise UsageError("piezoviz run: --resume continues on an external board (--board external)")
    _refuse_external_loopback(args)
    try:
        with ExitStack() as stack:
            # Planned once to learn its length, fingerprint and end, then again block by
            # block as the window takes it (and as a recording logs it): never held whole.
            source = PlanSource.scan(lambda: plan_blocks_from_args(args))
            if sink_from_args(args):  # rerun is imported only when a sink is asked for
                from piezoviz.viz.runlog import record_result, run_recording

                recording = stack.enter_context(run_recording(recording_from_args(args), source))
                # The planner's resends go into the recording, also of a failed run.
                try:
                    on_resend = recording.record_resent if recording is not None else None
                    result = _run(source, args, recording, on_resend)
                except BenchError as exc:
                    record_result(recording, exc.result)
                    raise
                record_result(recording, result)
            else:
                result = _run(source, args, None)
    except BenchError as exc:
        if exc.result is not None and exc.result.acknowledged:
            print(exc.result.summary(), flush=True)  # what the run achieved before it failed
        raise
    print(result.summary(), flush=True)
    return 0 if result.complete else 1
