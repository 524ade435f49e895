"""The virtual board at work: its receive loop, heartbeats, idle telemetry and thread.

:class:`VirtualBoard` is a :class:`~piezoviz.board.core.BoardCore` that serves
its transport: in a daemon thread (:meth:`VirtualBoard.start` /
:meth:`VirtualBoard.stop`, or as a context manager) or in the foreground
(:meth:`VirtualBoard.serve_forever`, until :meth:`VirtualBoard.stop`).  The
board does not close its transport: whoever opened it does.
"""

from __future__ import annotations

import threading
import time
from typing import Final

from piezoviz.board.core import BoardCore
from piezoviz.board.reports import BoardFaultError
from transports.base import TransportError
from transports.messages import Steps

__all__ = ["CLAIM_WAIT_S", "VirtualBoard"]

#: The longest a board with a state file executes queued batches before it acknowledges (s).
BACKLOG_S: Final = 0.02
#: How long a board listens for another board of its bench before it serves (s): three
#: heartbeat periods, so that a CAN board hears one of the other's heartbeats.
CLAIM_WAIT_S: Final = 0.6


class VirtualBoard(BoardCore):
    """A simulated driver board on one transport endpoint (see :mod:`piezoviz.board`)."""

    _thread: threading.Thread | None = None
    #: Failures of the wire while serving (retried with back-off), and the last one.
    wire_errors = 0
    last_wire_error = ""

    def claim_bench(self, wait_s: float = CLAIM_WAIT_S) -> None:
        """Before serving: make sure no other board serves this bench (or this CAN node);
        :class:`~transports.base.BoardConflictError`, naming the other, if one does.  Of
        boards claiming at the same time the lowest id serves, the others refuse (see the
        transports' ``claim_bench``).  Another board of this board's own id (its state
        file copied or shared) is another board too: told apart by :attr:`instance`."""
        self.transport.claim_bench(self.board_id, wait_s, self.instance)

    def start(self) -> VirtualBoard:
        """Serve in a daemon thread; returns self."""
        if self._thread is not None:
            raise RuntimeError("board already started")
        self._stop.clear()
        self._thread = threading.Thread(
            target=self.serve_forever, name=f"board-{self.transport.bench}", daemon=True
        )
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop serving (from any thread or a signal handler); joins the thread if any.

        The state file, if any, stays open (see :meth:`close_state`).
        """
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
            if thread.is_alive():
                raise RuntimeError(f"board thread did not stop within {timeout} s")

    def __enter__(self) -> VirtualBoard:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
        self.close_state()

    def serve_forever(self) -> None:
        """Receive and handle messages until :meth:`stop`; heartbeats keep going while idle.

        A wire that fails (a :class:`~transports.base.TransportError` on send or
        receive) is counted in :attr:`wire_errors` and retried with back-off
        (10 ms doubling to 1 s); the board stops serving when its transport is
        closed, and on a fault (:attr:`fault` says why; it has said ``fault`` on the wire).
        """
        failures = 0
        while not self._stop.is_set() and not self.transport.closed:
            try:
                self._serve()
            except TransportError as exc:
                self.wire_errors += 1
                self.last_wire_error = str(exc)
                failures += 1
                self._stop.wait(min(1.0, 0.01 * 2 ** min(failures, 7)))
            except BoardFaultError:
                return
            else:
                return

    def _handle_backlog(self, first: Steps) -> None:
        """With a state file, each ack costs a save (two fsyncs): batches already queued
        behind ``first`` are executed before one ack covers them all (acks are cumulative),
        for at most :data:`BACKLOG_S`."""
        self._defer_ack = True
        try:
            self.handle(first)
            deadline = time.monotonic() + BACKLOG_S
            while self._ack_owed and time.monotonic() < deadline:
                msg = self._next(0.0)
                if msg is None:
                    break
                self.handle(msg)
                if not isinstance(msg, Steps):
                    break
        finally:
            self._defer_ack = False
        if self._ack_owed:
            self._ack()
            self._after_batch()

    def _serve(self) -> None:
        """One message at a time; between them, the heartbeat and the owed idle telemetry."""
        cfg = self.config
        poll = min(0.05, cfg.heartbeat_interval_s)
        self.heartbeat()
        while not self._stop.is_set():
            now = time.monotonic()
            if now - self._last_hb >= cfg.heartbeat_interval_s:
                self.heartbeat()
            timeout = poll
            if self._tel_due:
                timeout = max(0.0, min(poll, self._last_tel + cfg.telemetry_interval_s - now))
            msg = self._next(timeout)
            if msg is not None and self._state is not None and isinstance(msg, Steps):
                self._handle_backlog(msg)
            elif msg is not None:
                self.handle(msg)
            elif self._tel_due and time.monotonic() - self._last_tel >= cfg.telemetry_interval_s:
                self._send_telemetry(idle=True)
