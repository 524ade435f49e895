"""Run a virtual driver board for one bench in the foreground, until SIGINT or SIGTERM.

The board executes the step commands a planner (``piezoviz run --board
external``) sends on the bench, acknowledges them, publishes telemetry and
heartbeats, and refuses what it cannot do.  It prints one line when it is ready,
naming where it listens and connects (``board bench1 ready on zenoh: peer,
listening on ...``), and a summary when it stops.

One board per bench: before it serves, a board listens for another board of
its bench (zenoh: a liveliness token of another id; CAN: any board frame on its
node, which may also come from another bench whose name maps to the same
node) and refuses to start, naming it (exit 2).  One planner at a time: a run
holds the board until its planner says it is done or has been silent for
``--lease`` s (2 s); meanwhile another run is refused as ``busy``; a paced
board whose planner falls silent for the lease in the middle of its queue stops
there.  ``--state FILE`` makes execution exactly-once across a crash of the
board (see :mod:`piezoviz.board`); a file that is not a board's state, or fails
its check, is refused before the wire is opened (``--state-reset`` starts
afresh).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import Final

from piezoviz.board import DEFAULT_LEASE_S, StateFileError, StateLock, VirtualBoard, read_state
from piezoviz.errors import PiezovizError, UsageError
from piezoviz.options.board import add_board_arguments, board_config_from_args
from piezoviz.options.numbers import seconds
from piezoviz.options.transport import add_transport_arguments, wire_from_args
from transports.base import BoardConflictError
from transports.protocol import Role


def _lease(text: str) -> float:
    """--lease: 0 (off) or at least 0.5 s (a planner renews its lease every 0.25 s)."""
    value = seconds(text)
    if 0.0 < value < 0.5:
        raise argparse.ArgumentTypeError(
            f"a lease is 0 (off) or at least 0.5 s (planners renew it every 0.25 s), not {text!r}"
        )
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_transport_arguments(parser)
    add_board_arguments(parser)
    parser.add_argument(
        "--state",
        metavar="FILE",
        help="keep the board's state (run, last step, pose) in FILE and continue from it "
        "when restarted: exactly-once execution across a board crash; a FILE that fails "
        "its check is refused",
    )
    parser.add_argument(
        "--state-reset",
        action="store_true",
        help="start afresh on a --state FILE that fails its check (forgetting its run)",
    )
    parser.add_argument(
        "--lease",
        type=_lease,
        default=DEFAULT_LEASE_S,
        metavar="S",
        help="one planner at a time: a run holds the board until its planner is done or "
        f"silent for S s; other runs are refused as busy meanwhile (default {DEFAULT_LEASE_S:g}; "
        "0: no lease, a new run takes over at once)",
    )


def counts_summary(board: VirtualBoard) -> str:
    """One line per run (executed, duplicates, rejected), the pose and counts, the stops."""
    lines = [
        f"run {run:#010x}: {c.executed} executed, {c.duplicates} duplicates, "
        f"{c.rejected} rejected, {c.syncs} syncs"
        for run, c in board.counts.items()
    ]
    x, y, a = board.pose
    lines.append(
        f"pose x={x:.6f} y={y:.6f} α={a:.6f}°, bench time {board.bench_time_s:.3f} s, "
        f"{board.acks_sent} acks, {board.rejects_sent} rejects "
        f"({board.busy_refusals} busy, {board.held_refusals} held, "
        f"{board.stopped_refusals} after a stop), "
        f"{board.transport.rejected} undecodable messages"
    )
    lines += [f"stopped {why}" for why in board.stops]
    return "\n".join(lines)


STOP_SIGNALS: Final = (signal.SIGINT, signal.SIGTERM)
#: After a stop signal the board has this long to finish and close its wire.
STOP_GRACE_S: Final = 5.0


class _Once:
    """Call ``fn`` the first time only (from whichever thread gets there)."""

    def __init__(self, fn: Callable[[], None]) -> None:
        self._fn = fn
        self._lock = threading.Lock()
        self._done = False

    def __call__(self) -> None:
        with self._lock:
            if not self._done:
                self._done = True
                self._fn()


def _ignore(signum: int, frame: FrameType | None) -> None:
    """The stop signals' Python-level handler: the wakeup fd does the work."""


def _stop_on_signal(
    wake: int, board: VirtualBoard, closed: threading.Event, summary: _Once
) -> None:
    """Stop the board when a stop signal arrives, and exit anyway if its wire hangs.

    Python's own handlers run only when the main thread runs Python code; the
    wakeup fd is written by the C handler in whatever thread the signal lands,
    so this works even with the main thread stuck in the wire.
    """
    os.read(wake, 1)  # a signal's number, or our own byte once the board is done
    if closed.is_set():
        return
    board.stop()
    if closed.wait(STOP_GRACE_S):
        return
    summary()
    print(
        f"piezoviz board: the wire did not close within {STOP_GRACE_S:g} s of the stop "
        "signal; exiting anyway (the state file is written before every ack)",
        file=sys.stderr,
        flush=True,
    )
    os._exit(0)


def _lock_state(path: str, *, reset: bool) -> StateLock:
    """The lock of the state file ``path``, once it is known to be usable."""
    try:
        lock = StateLock(path)
    except StateFileError as exc:
        raise UsageError(f"piezoviz board: {exc}") from None
    try:
        read_state(path, reset=reset)
    except StateFileError as exc:
        lock.close()
        raise UsageError(f"piezoviz board: {exc}") from None
    return lock


def run(args: argparse.Namespace) -> int:
    config = board_config_from_args(args)
    wire = wire_from_args(args)
    if args.state_reset and args.state is None:
        raise UsageError("piezoviz board: --state-reset needs --state FILE")
    # A state file held by another board, or a bad one, is refused before the wire is
    # opened; the lock is held from here to the board's end.
    lock = None if args.state is None else _lock_state(args.state, reset=args.state_reset)
    try:
        wire.refuse_in_process("piezoviz board", "a board alone in a process has no planner")
    except UsageError:
        if lock is not None:
            lock.close()
        raise
    with wire.open(Role.BOARD) as transport:
        try:
            board = VirtualBoard(
                transport,
                config,
                state_file=args.state,
                state_reset=args.state_reset,
                state_lock=lock,
            )
        except StateFileError as exc:
            raise UsageError(f"piezoviz board: {exc}") from None
        try:
            board.claim_bench()
        except BoardConflictError as exc:
            board.close_state()
            raise UsageError(f"piezoviz board: {exc}") from None
        # Stop signals reach a thread of ours through the wakeup fd (see
        # _stop_on_signal); the Python-level handler does nothing, so it can
        # neither deadlock (Event.set() inside an interrupted Event.wait()) nor
        # wait for a main thread stuck in the wire.
        wake_r, wake_w = os.pipe()
        os.set_blocking(wake_w, False)
        previous_fd = signal.set_wakeup_fd(wake_w)
        previous = {sig: signal.signal(sig, _ignore) for sig in STOP_SIGNALS}
        closed = threading.Event()
        summary = _Once(lambda: print(counts_summary(board), flush=True))
        watcher = threading.Thread(
            target=_stop_on_signal, args=(wake_r, board, closed, summary), name="board-signals"
        )
        watcher.start()
        try:
            where = wire.describe(transport)
            print(f"board {transport.bench} ready on {transport.name}: {where}", flush=True)
            board.serve_forever()
            if board.fault is not None:
                raise PiezovizError(
                    f"{board.fault}; the board stopped in fault after step {board.last_seq}"
                )
        finally:
            board.close_state()
            summary()
            transport.close()
            closed.set()
            os.write(wake_w, b"\0")  # let the watcher see that we are done
            watcher.join()
            signal.set_wakeup_fd(previous_fd)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            os.close(wake_r)
            os.close(wake_w)
    return 0
