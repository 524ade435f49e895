"""Hear every bench into the lab's table, and stop a bench from it.

:class:`Lab` listens on one transport endpoint — a ``monitor`` of one bench or
of every bench (``'*'``) — in a thread of its own, feeding a
:class:`~piezoviz.lab.table.BenchTable` with what it hears and with the
benches whose board is up.  :meth:`Lab.stop` stops one bench with the Stop of
``piezoviz stop`` (:func:`~piezoviz.driver.stop_board`) on a wire of that
bench alone: it sends through an endpoint of that bench that only sends (made
ready, without sending anything, once the bench is first heard, and kept while
the lab runs, so that a Stop goes at once), and hears the board's answer
in what the lab hears of the bench (no second subscription).  It cannot reach
another bench.  A second Stop of a bench while one is on its way waits for that
one's answer; after it, a Stop is sent anew (a stopped board stays where it
stopped).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Final, Self

from piezoviz.driver import STOP_TIMEOUT_S, BoardInFaultError, describe_stop, stop_board
from piezoviz.errors import PiezovizError
from piezoviz.lab.table import BenchRow, BenchTable, LabStatus, StopAnswer
from piezoviz.runresult import BenchError
from piezoviz.service import Service
from transports.base import Inbox, Transport, TransportError
from transports.messages import Heartbeat, Message, Stop
from transports.protocol import ANY_BENCH, Role, Status

__all__ = ["Lab"]

#: How often the benches whose board is up are looked at (s).
LIVELINESS_POLL_S: Final = 0.1
#: Messages of its bench a Stop on its way holds (the lab drops the oldest news beyond).
TAP_QUEUE: Final = 4096

#: Each Stop's way at DEBUG (asked, put on the wire, answered), to time its parts.
log = logging.getLogger(__name__)


class _BenchWire(Transport):
    """One bench's wire as :func:`~piezoviz.driver.stop_board` needs it: sends through
    ``sender`` (that bench's), receives what the lab hears of the bench from now on, and
    says the board is up as the lab's table does."""

    name = "lab"

    def __init__(
        self,
        bench: str,
        sender: Transport,
        alive: Callable[[], bool],
        answered: Callable[[], None],
    ) -> None:
        super().__init__(bench, Role.PLANNER)
        self._sender = sender
        self._alive = alive
        self._answered = answered
        self._inbox: Inbox[tuple[str, Message]] = Inbox(TAP_QUEUE, lossy=True)

    def hear(self, bench: str, msg: Message) -> None:
        if isinstance(msg, Heartbeat) and msg.status in (Status.STOPPED, Status.FAULT):
            log.debug("bench %s: heard the board say %s", bench, msg.status.value)
            self._answered()  # the table has it already: on the page at once
        self._inbox.put((bench, msg))

    def send(self, msg: Message) -> None:
        self._sender.send(msg)
        self.sent += 1
        log.debug("bench %s: %s put on the wire", self.bench, type(msg).__name__)

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        return self._inbox.get(timeout)

    def peer_alive(self) -> bool | None:
        return self._alive()

    def _close(self) -> None:
        self._inbox.close()


class Lab(Service):
    """The benches heard on ``transport`` (role ``monitor``), and their Stops.

    ``bench``: only that bench is shown and stopped (``'*'``: every bench).
    ``stop_timeout`` (s): how long a Stop waits for its board's answer.
    ``clock`` (s, monotonic) stamps what is heard.  Use as a context manager, or
    :meth:`start` and :meth:`close`.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        stop_timeout: float = STOP_TIMEOUT_S,
        table: BenchTable | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if transport.role != Role.MONITOR:
            raise ValueError(f"the lab listens as a monitor, not as a {transport.role}")
        self.transport = transport
        self.table = table or BenchTable()
        self.stop_timeout = stop_timeout
        self.clock = clock
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._stops: dict[str, Future[StopAnswer]] = {}
        self._stops_lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=8, thread_name_prefix="lab-stop")
        self._senders: dict[str, Transport] = {}  # by bench: endpoints that only send
        self._senders_lock = threading.Lock()
        # makes each bench's sender ready as it is first heard (apart: no Stop waits for it)
        self._readying = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lab-ready")
        self._heard: set[str] = set()  # the benches whose sender was asked for (listen thread)
        self._taps: dict[str, list[_BenchWire]] = {}  # by bench: the Stops on their way
        self._news: list[Callable[[], None]] = []
        #: Why the listening thread ended early (None: it did not).
        self.failure: str | None = None

    # -- hearing -------------------------------------------------------------------------
    def start(self) -> Self:
        if self._thread is not None:
            raise RuntimeError("the lab already listens")
        self._running.set()
        self._thread = threading.Thread(target=self._listen, name="lab-listen", daemon=True)
        self._thread.start()
        return self

    def _listen(self) -> None:
        looked = -LIVELINESS_POLL_S
        try:
            while self._running.is_set():
                got = self.transport.recv_from(timeout=LIVELINESS_POLL_S / 2)
                now = self.clock()
                if got is not None:
                    self.table.hear(*got, now)
                    for tap in self._taps.get(got[0], ()):
                        tap.hear(*got)
                    self._ready(got[0])
                if now - looked >= LIVELINESS_POLL_S:
                    looked = now
                    up = self.transport.boards_up()
                    if up is not None:
                        self.table.boards_up(up, now)
                        for bench in up:
                            self._ready(bench)
        except TransportError as exc:
            if self._running.is_set():
                self.failure = f"the lab stopped hearing the benches: {exc}"

    def rows(self) -> list[BenchRow]:
        """Every bench heard, now (sorted by name)."""
        return self.table.rows(self.clock())

    # -- stopping ------------------------------------------------------------------------
    def on_stop_news(self, call: Callable[[], None]) -> None:
        """Call ``call`` (from any thread) when a Stop went, when its board's answer was
        heard, and when it was answered: the table has changed."""
        self._news.append(call)

    def _stop_news(self) -> None:
        for call in self._news:
            call()

    def _own(self, bench: str) -> None:
        if bench not in self.table.benches():
            raise PiezovizError(f"no bench {bench!r} has been heard here")
        if self.transport.bench not in (ANY_BENCH, bench):
            raise PiezovizError(f"this lab shows bench {self.transport.bench!r} only")

    def stop(self, bench: str) -> StopAnswer:
        """Stop ``bench``'s board and wait for its answer (or the failure, said in it)."""
        self._own(bench)
        return self._stop_future(bench).result()

    def stop_all(self) -> dict[str, StopAnswer]:
        """Stop every bench whose board is not gone, at once; their answers by bench."""
        now = self.clock()
        benches = [r.bench for r in self.table.rows(now) if r.status != LabStatus.GONE]
        futures = {bench: self._stop_future(bench) for bench in benches}
        return {bench: future.result() for bench, future in futures.items()}

    def _stop_future(self, bench: str) -> Future[StopAnswer]:
        """The Stop of ``bench`` on its way, or a new one."""
        with self._stops_lock:
            future = self._stops.get(bench)
            log.debug(
                "bench %s: Stop asked (%s)", bench, "joins the one on its way" if future else "new"
            )
            if future is None:
                self.table.stop_sent(bench)
                future = self._stops[bench] = self._pool.submit(self._send_stop, bench)
        self._stop_news()
        return future

    def _ready(self, bench: str) -> None:
        """Have ``bench``'s sender made ready, once (the listening thread's)."""
        if bench not in self._heard and self.transport.bench in (ANY_BENCH, bench):
            self._heard.add(bench)
            self._readying.submit(self._ready_sender, bench)

    def _ready_sender(self, bench: str) -> None:
        try:
            self._sender(bench)
        except TransportError as exc:  # a Stop asks again (and says why, if it fails)
            log.debug("bench %s: its Stop's wire is not ready: %s", bench, exc)

    def _sender(self, bench: str) -> Transport:
        """``bench``'s endpoint that only sends, ready to send a Stop at once."""
        with self._senders_lock:
            sender = self._senders.get(bench)
            if sender is None:
                sender = self.transport.sibling(bench, Role.PLANNER, listens=False)
                try:
                    sender.ready_to_send(Stop)
                except TransportError:
                    sender.close()
                    raise
                self._senders[bench] = sender
                log.debug("bench %s: its Stop's wire made ready", bench)
            return sender

    def _board_up(self, bench: str) -> bool:
        row = self.table.row(bench, self.clock())
        return row is not None and row.status != LabStatus.GONE

    def _send_stop(self, bench: str) -> StopAnswer:
        tap: _BenchWire | None = None
        try:
            sender = self._sender(bench)
            log.debug("bench %s: its Stop's wire is ready", bench)
            tap = _BenchWire(bench, sender, lambda: self._board_up(bench), self._stop_news)
            with self._stops_lock:
                self._taps[bench] = [*self._taps.get(bench, ()), tap]
            try:
                heartbeat, ack = stop_board(
                    tap,
                    self.stop_timeout,
                    lambda tel: self.table.stop_waits(
                        bench, f"stopping after the step in progress, {tel.eta_s:.1f} s"
                    ),
                )
            finally:
                with self._stops_lock:
                    self._taps[bench] = [t for t in self._taps[bench] if t is not tap]
                tap.close()
            answer = StopAnswer(
                ok=True,
                text=f"stopped: {describe_stop(heartbeat, ack)}",
                board=heartbeat.board,
                run=heartbeat.run,
                seq=heartbeat.seq,
                pose=None if ack is None else (ack.x, ack.y, ack.alpha_deg),
            )
        except BoardInFaultError as exc:
            answer = StopAnswer(ok=False, text=str(exc))
        except BenchError as exc:
            if tap is None or tap.sent == 0:  # no board was up: the Stop did not go
                answer = StopAnswer(ok=False, text=str(exc))
            else:
                answer = self._unanswered()
        except (PiezovizError, TransportError) as exc:
            answer = StopAnswer(ok=False, text=str(exc))
        with self._stops_lock:
            self.table.stop_answered(bench, answer)
            del self._stops[bench]
        log.debug("bench %s: Stop answered: %s", bench, answer.text)
        self._stop_news()
        return answer

    def _unanswered(self) -> StopAnswer:
        """A Stop that went and had no answer in its time.  That is not "not stopped": a lab
        behind its benches hears the board's answer later (the table takes the board's
        next word on it as the answer)."""
        return StopAnswer(
            ok=False,
            text=f"no answer yet: the Stop went, its board has not said stopped within "
            f"{self.stop_timeout:g} s (shown here when it does)",
            waiting=True,
        )

    # -- closing -------------------------------------------------------------------------
    def close(self) -> None:
        """Stop listening (Stops on their way are answered first); the transport stays open."""
        self._pool.shutdown(wait=True)
        self._running.clear()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(5.0)
        self._readying.shutdown(wait=True, cancel_futures=True)
        with self._senders_lock:
            senders, self._senders = list(self._senders.values()), {}
        for sender in senders:
            sender.close()
