"""Plan a path, stream its step events to a board, wait for every ack and print a summary.

With ``--board internal`` (the default) the board runs in this process, on
the same kind of wire (two zenoh sessions over tcp/127.0.0.1, or the same CAN
bus), so one command needs nothing else; with ``--board external`` it talks
to a ``piezoviz board`` running elsewhere.  Flow control: at most ``--window``
steps unacknowledged, ``--batch`` steps a message, a resend after
``--ack-timeout`` s without progress (a board executing a long step says when
it will end, and the planner waits that long).  The exit code is 0 only when
every step was acknowledged; a board that never answers is an error after
``--board-timeout`` s.  With ``--closed-loop`` each step is planned from the pose
the board measured (its ack) instead of streaming the open-loop plan
(:func:`piezoviz.closedloop.run_closed_loop`); ``--look-ahead N`` lets N more
steps be in flight.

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
from dataclasses import dataclass
from typing import TYPE_CHECKING

from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.closedloop import ClosedLoopResult, run_closed_loop
from piezoviz.errors import UsageError
from piezoviz.flow import FlowControl
from piezoviz.options.board import add_board_arguments, board_config_from_args
from piezoviz.options.curve import PathSettings, add_curve_arguments, path_from_args
from piezoviz.options.flow import add_flow_arguments, flow_from_args
from piezoviz.options.numbers import number
from piezoviz.options.sinks import add_sink_arguments, sink_from_args
from piezoviz.options.transport import WireSettings, add_transport_arguments, wire_from_args
from piezoviz.plansource import PlanSource
from piezoviz.resume import board_state, resume_point
from piezoviz.runresult import BenchError, RunResult
from piezoviz.signals import on_signals
from piezoviz.streaming import stream_plan
from piezoviz.viz.sinks import SinkSpec
from piezoviz.wiring import internal_pair
from planner.closedloop import ClosedLoop
from transports.base import Transport
from transports.messages import Message
from transports.protocol import Role

if TYPE_CHECKING:
    from piezoviz.viz.runlog import RecordingSettings

__all__ = ["RunSettings", "add_arguments", "run", "settings_from_args"]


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
    add_flow_arguments(parser)
    add_board_arguments(parser, title="internal board", actuators=False)
    add_sink_arguments(parser)  # after the transport: zenoh keeps --connect


@dataclass(frozen=True, slots=True)
class RunSettings:
    """What ``piezoviz run`` is asked to do, converted once from its options."""

    path: PathSettings
    wire: WireSettings
    flow: FlowControl
    sinks: SinkSpec
    #: The internal board's configuration (its c the path's); None: ``--board external``.
    board: BoardConfig | None
    resume: bool = False
    #: ``--take-over``: a resume takes the run from the planner driving it now.
    take_over: bool = False
    closed_loop: bool = False
    look_ahead: int = 0
    #: ``--speed``: the pace (°/s, mm/s) that dates the plan's steps in a recording.
    pace: tuple[float, float] | None = None

    @property
    def recording(self) -> RecordingSettings:
        """What the run's recording needs: the sinks, the curve, the wire's kind, the pace."""
        from piezoviz.viz.runlog import RecordingSettings

        paced = {} if self.pace is None else {"turn_rate": self.pace[0], "speed": self.pace[1]}
        return RecordingSettings(self.sinks, self.path.curve, self.wire.transport, **paced)


def settings_from_args(args: argparse.Namespace) -> RunSettings:
    """The run the options ask for; what they cannot mean together is refused here."""
    external = args.board == "external"
    if args.take_over and not args.resume:
        raise UsageError("piezoviz run: --take-over takes a run over when it resumes it (--resume)")
    if args.closed_loop:
        if args.resume:
            raise UsageError("piezoviz run: --resume continues an open-loop run; not --closed-loop")
        if args.max_error is not None:
            raise UsageError(
                "piezoviz run: --max-error shortens the steps of an open-loop plan; "
                "--closed-loop plans steps of Δs"
            )
    elif args.resume and not external:
        raise UsageError("piezoviz run: --resume continues on an external board (--board external)")
    wire = wire_from_args(args)
    if external:
        wire.refuse_in_process("piezoviz run --board external", "the board is elsewhere")
    path = path_from_args(args)
    return RunSettings(
        path,
        wire,
        flow_from_args(args),
        sink_from_args(args),
        None if external else board_config_from_args(args, actuators=path.robot["actuators"]),
        resume=args.resume,
        take_over=args.take_over,
        closed_loop=args.closed_loop,
        look_ahead=args.look_ahead,
        pace=None if args.speed is None else (float(args.speed[0]), float(args.speed[1])),
    )


def _note(text: str) -> None:
    print(f"piezoviz run: {text}", file=sys.stderr, flush=True)


@contextmanager
def _planner(settings: RunSettings) -> Iterator[Transport]:
    """The planner's end of the run's wire; the internal board, if asked for, on the other."""
    wire = settings.wire
    if settings.board is None:
        with wire.open(Role.PLANNER) as planner:
            yield planner
        return
    with (
        internal_pair(wire.wire, wire.bench) as (planner, board_transport),
        VirtualBoard(board_transport, settings.board),
    ):
        yield planner


def _run(
    plan: PlanSource,
    settings: RunSettings,
    recording: Callable[[Message], None] | None,
    on_resend: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Stream ``plan`` to the run's board with its flow control; ``recording`` observes the
    board's messages, ``on_resend`` hears which steps are sent again."""
    with _planner(settings) as planner:
        resume = None
        if settings.resume:
            heartbeat = board_state(planner, settings.flow.board_timeout)
            resume = resume_point(plan, heartbeat, take_over=settings.take_over)
            if resume.seq == plan.events - 1:
                _note(
                    f"run {resume.run:#010x} is complete: the board has executed all "
                    f"{plan.events} of its events; nothing to resume"
                )
            else:
                how = ", taking it over" if settings.take_over else ""
                _note(f"resuming run {resume.run:#010x} after step {resume.seq}{how}")
        return stream_plan(
            plan,
            planner,
            settings.flow,
            resume=resume,
            observer=recording,
            on_note=_note,
            linger=0.0 if recording is None else 0.2,  # an observer sees the final telemetry
            on_resend=on_resend,
        )


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    with on_signals():  # SIGTERM as Ctrl-C: the planner stops the board, then exits 130
        return _run_closed(settings) if settings.closed_loop else _run_open(settings)


def _run_closed(settings: RunSettings) -> int:
    """``--closed-loop``: each step planned from the board's measured pose
    (:func:`piezoviz.closedloop.run_closed_loop`), ``--look-ahead`` more in flight."""
    loop = ClosedLoop(settings.path.curve, **settings.path.robot)
    with ExitStack() as stack:
        recorder = None
        if settings.sinks:  # rerun is imported only when a sink is asked for
            from piezoviz.viz.closedloop_log import closed_loop_recording

            recorder = stack.enter_context(closed_loop_recording(settings.recording, loop))
        try:
            with _planner(settings) as planner:
                result = run_closed_loop(
                    loop,
                    planner,
                    settings.flow,
                    look_ahead=settings.look_ahead,
                    observer=None if recorder is None else recorder.observe,
                    on_note=_note,
                )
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


def _run_open(settings: RunSettings) -> int:
    try:
        with ExitStack() as stack:
            # Planned once to learn its length, fingerprint and end, then again block by
            # block as the window takes it (and as a recording logs it): never held whole.
            source = PlanSource.scan(settings.path.blocks)
            if settings.sinks:  # rerun is imported only when a sink is asked for
                from piezoviz.viz.runlog import record_result, run_recording

                recording = stack.enter_context(run_recording(settings.recording, source))
                # The planner's resends go into the recording, also of a failed run.
                try:
                    on_resend = recording.record_resent if recording is not None else None
                    result = _run(source, settings, recording, on_resend)
                except BenchError as exc:
                    record_result(recording, exc.result)
                    raise
                record_result(recording, result)
            else:
                result = _run(source, settings, None)
    except BenchError as exc:
        if exc.result is not None and exc.result.acknowledged:
            print(exc.result.summary(), flush=True)  # what the run achieved before it failed
        raise
    print(result.summary(), flush=True)
    return 0 if result.complete else 1
