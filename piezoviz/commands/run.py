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
is checked: another plan is refused, exit 2, nothing moved).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from types import FrameType

from piezoviz.bench import (
    DEFAULT_ACK_TIMEOUT_S,
    DEFAULT_BATCH,
    DEFAULT_BOARD_TIMEOUT_S,
    DEFAULT_RESEND_LIMIT,
    DEFAULT_WINDOW,
    BenchError,
    RunResult,
    board_state,
    resume_point,
    stream_plan,
)
from piezoviz.board import VirtualBoard
from piezoviz.commands.board import add_board_arguments, board_config_from_args
from piezoviz.errors import UsageError
from piezoviz.options.curve import add_curve_arguments, plan_from_args
from piezoviz.options.numbers import number
from piezoviz.options.sinks import add_sink_arguments, recording_from_args, sink_from_args
from piezoviz.options.transport import (
    add_transport_arguments,
    refuse_in_process,
    transport_from_args,
)
from piezoviz.ports import free_port
from planner.events import Plan
from transports.base import Transport
from transports.fingerprint import plan_fingerprint
from transports.messages import Message, Sync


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
        default=DEFAULT_WINDOW,
        metavar="N",
        help=f"most steps unacknowledged (default {DEFAULT_WINDOW})",
    )
    flow.add_argument(
        "--batch",
        type=number(int, 1),
        default=DEFAULT_BATCH,
        metavar="N",
        help=f"steps per message (default {DEFAULT_BATCH})",
    )
    flow.add_argument(
        "--ack-timeout",
        type=number(float, 0.0, open_low=True),
        default=DEFAULT_ACK_TIMEOUT_S,
        metavar="S",
        help=f"resend after S s without an ack (default {DEFAULT_ACK_TIMEOUT_S:g})",
    )
    flow.add_argument(
        "--resend-limit",
        type=number(int, 0),
        default=DEFAULT_RESEND_LIMIT,
        metavar="N",
        help=f"give up after N resends in a row (default {DEFAULT_RESEND_LIMIT})",
    )
    flow.add_argument(
        "--board-timeout",
        type=number(float, 0.0, open_low=True),
        default=DEFAULT_BOARD_TIMEOUT_S,
        metavar="S",
        help=f"give up when no board is heard for S s (default {DEFAULT_BOARD_TIMEOUT_S:g})",
    )
    add_board_arguments(parser, title="internal board", actuators=False)
    add_sink_arguments(parser)  # after the transport: zenoh keeps --connect


@contextmanager
def internal_pair(args: argparse.Namespace) -> Iterator[tuple[Transport, Transport]]:
    """A (planner, board) pair of transports of ``args``' kind, both in this process.

    zenoh peers: the board listens on a free tcp/127.0.0.1 port and the planner
    connects to it (zenoh clients both use the router given).  CAN: both on the
    same bus (the board does not write the ``--can-log``).
    """
    board_args = argparse.Namespace(**vars(args))
    planner_args = argparse.Namespace(**vars(args))
    if args.transport == "zenoh" and args.zenoh_mode == "peer":
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        board_args.zenoh_listen = [endpoint]
        board_args.zenoh_connect = []
        planner_args.zenoh_connect = [*(args.zenoh_connect or ()), endpoint]
    if args.transport == "can":
        board_args.can_log = None
    with ExitStack() as stack:
        board = stack.enter_context(transport_from_args(board_args, "board"))
        planner = stack.enter_context(transport_from_args(planner_args, "planner"))
        yield planner, board


def _note(text: str) -> None:
    print(f"piezoviz run: {text}", file=sys.stderr, flush=True)


def run_plan(
    plan: Plan,
    transport: Transport,
    args: argparse.Namespace,
    resume: Sync | None = None,
    recording: Callable[[Message], None] | None = None,
    on_resend: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Stream ``plan`` on ``transport`` with ``args``' flow control; ``recording`` hears
    every message, ``on_resend`` which steps are sent again."""
    observer = recording
    options = {
        "resume": resume,
        "fingerprint": resume.plan if resume is not None else None,
        "window": args.window,
        "batch": args.batch,
        "ack_timeout": args.ack_timeout,
        "resend_limit": args.resend_limit,
        "board_timeout": args.board_timeout,
        "observer": observer,
        "on_note": _note,
        "linger": 0.0 if observer is None else 0.2,  # let an observer see the final telemetry
        "on_resend": on_resend,
    }
    return stream_plan(plan, transport, **options)


def _run(
    plan: Plan,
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
            resume = resume_point(plan, heartbeat, plan_fingerprint(plan))
            _note(f"resuming run {resume.run:#010x} after step {resume.seq}")
        return run_plan(plan, planner, args, resume, recording, on_resend)


def _terminated(signum: int, frame: FrameType | None) -> None:
    """SIGTERM as Ctrl-C: the planner stops the board, then the command exits 130."""
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    if threading.current_thread() is not threading.main_thread():
        return _run_command(args)  # signals reach the main thread only
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return _run_command(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _refuse_external_loopback(args: argparse.Namespace) -> None:
    if args.board == "external":
        refuse_in_process(args, "piezoviz run --board external", "the board is elsewhere")


def _run_command(args: argparse.Namespace) -> int:
    if args.closed_loop:
        from piezoviz.commands.closed_loop import closed_loop_from_args, run_closed

        closed_loop_from_args(args)  # its own refusals (--resume, --max-error) first
        _refuse_external_loopback(args)
        return run_closed(args)
    if args.resume and args.board == "internal":
        raise UsageError("piezoviz run: --resume continues on an external board (--board external)")
    _refuse_external_loopback(args)
    plan = plan_from_args(args)
    try:
        with ExitStack() as stack:
            recording = None
            if sink_from_args(args):  # rerun is imported only when a sink is asked for
                from piezoviz.viz.runlog import record_result, run_recording

                recording = stack.enter_context(run_recording(recording_from_args(args), plan))
                # The planner's resends go into the recording, also of a failed run.
                try:
                    on_resend = recording.record_resent if recording is not None else None
                    result = _run(plan, args, recording, on_resend)
                except BenchError as exc:
                    record_result(recording, exc.result)
                    raise
                record_result(recording, result)
            else:
                result = _run(plan, args, recording)
    except BenchError as exc:
        if exc.result is not None and exc.result.acknowledged:
            print(exc.result.summary(), flush=True)  # what the run achieved before it failed
        raise
    print(result.summary(), flush=True)
    return 0 if result.complete else 1
