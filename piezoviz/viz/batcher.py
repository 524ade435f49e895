"""The recorder's live batching: what is heard waits in a :class:`LiveBuffer`, and a
:class:`Ticker` thread sends it every ``interval`` seconds as columns (or a :class:`Pacer`
that several recorders showing in one viewer share: one budget of chunks a second).

Messages are handed over by the thread that hears them (cheap: a list append, wire
steps compacted at once to 72 bytes a step) and taken all at once by the batch
(:meth:`LiveBuffer.take`), under one lock.  Wire steps are bounded by bytes: past
``max_bytes`` the oldest batches are let go and listed (:attr:`Batch.let_go`), so a
recorder that falls behind records a gap instead of holding a backlog.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from piezoviz.viz.scene import FloatArray
from transports.messages import Ack, Telemetry

#: A line of the event log: (step, bench time, level, text).
Text = tuple[int, float, str, str]


@dataclass
class Batch:
    """What one live batch takes: messages heard since the last."""

    telemetry: list[Telemetry] = field(default_factory=list)
    acks: list[Ack] = field(default_factory=list)
    #: Wire steps as ``(n, 9)`` rows (see :func:`piezoviz.viz.columns.step_rows`).
    steps: list[FloatArray] = field(default_factory=list)
    #: Batches of wire steps let go unread: (first seq, last seq, steps).
    let_go: list[tuple[int, int, int]] = field(default_factory=list)
    #: The planner's go-backs: steps ``first`` .. ``end − 1`` sent again.
    resent_ranges: list[tuple[int, int]] = field(default_factory=list)
    #: The resend count changed.
    resends_dirty: bool = False
    #: The last step the board says it executed in a heartbeat (-1: none said).
    executed: int = -1


class LiveBuffer:
    """Messages heard and not yet sent, under one lock (see the module doc)."""

    def __init__(self, max_bytes: int) -> None:
        #: Held by every change of what waits (and by whoever reads state it guards).
        self.lock = threading.Lock()
        self.max_bytes = max_bytes
        self._batch = Batch()
        self._bytes = 0
        self._texts: list[Text] = []

    @property
    def steps_bytes(self) -> int:
        """Bytes of wire steps waiting."""
        return self._bytes

    # Callers hold :attr:`lock` for the methods below (the recorder reads its own state
    # beside them under the same lock).
    def add_telemetry(self, msg: Telemetry) -> None:
        self._batch.telemetry.append(msg)

    def add_ack(self, msg: Ack) -> None:
        self._batch.acks.append(msg)

    def add_steps(self, rows: FloatArray) -> None:
        """Wire steps (compact rows); the oldest waiting go past :attr:`max_bytes`."""
        steps = self._batch.steps
        steps.append(rows)
        self._bytes += rows.nbytes
        while self._bytes > self.max_bytes and len(steps) > 1:
            old = steps.pop(0)
            self._bytes -= old.nbytes
            self._batch.let_go.append((int(old[0, 0]), int(old[-1, 0]), len(old)))

    def add_executed(self, seq: int) -> None:
        """The board says (a heartbeat) it executed every step up to ``seq``."""
        self._batch.executed = max(self._batch.executed, seq)

    def add_text(self, text: Text) -> None:
        self._texts.append(text)

    def add_resent_range(self, first: int, end: int) -> None:
        self._batch.resent_ranges.append((first, end))
        self._batch.resends_dirty = True

    def mark_resends(self) -> None:
        self._batch.resends_dirty = True

    def take(self) -> Batch:
        """Everything waiting but the texts (takes the lock)."""
        with self.lock:
            batch, self._batch, self._bytes = self._batch, Batch(), 0
        return batch

    def take_texts(self) -> list[Text]:
        """The event log's lines waiting (takes the lock)."""
        with self.lock:
            texts, self._texts = self._texts, []
        return texts


class Ticker:
    """A thread calling ``flush`` every ``interval`` s at a fixed rate (the time a batch
    takes counts against the next wait), or sooner when woken (:meth:`wake`: enough
    waits), one batch at a time (:meth:`exclusive`)."""

    def __init__(self, flush: Callable[[], None], interval: float, name: str) -> None:
        self._flush = flush
        self.interval = interval
        self._name = name
        self._lock = threading.Lock()  # one batch at a time
        self._stop = threading.Event()
        self._woken = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
            self._thread.start()

    def wake(self) -> None:
        """Start the next batch now rather than when it is due (cheap; any thread)."""
        self._woken.set()

    def _run(self) -> None:
        due = time.monotonic() + self.interval
        while True:
            self._woken.wait(max(0.0, due - time.monotonic()))
            self._woken.clear()
            if self._stop.is_set():
                return
            self.flush_now()
            due = max(due + self.interval, time.monotonic())

    def flush_now(self) -> None:
        """One batch now, in the caller's thread."""
        with self._lock:
            self._flush()

    @contextlib.contextmanager
    def exclusive(self) -> Iterator[None]:
        """No batch runs meanwhile."""
        with self._lock:
            yield

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread (a batch in progress completes)."""
        self._stop.set()
        self._woken.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
            self._thread = None


class Pacer:
    """One thread sending the batches of several recorders in turn within one budget of
    chunks a second (a viewer's: it takes in so many a second whatever sends them).

    Each member is a callable that sends its batch and returns the chunks it sent; the next
    member's batch starts once those chunks have had their time of the budget (counted from the
    start of the batch), so ``n`` busy members
    each send every ``n`` times as long, and an idle one (nothing to send) costs nothing.
    A round of all members takes at least ``floor_s`` (a lone member's batch period).
    """

    def __init__(self, chunks_per_s: float, floor_s: float, name: str) -> None:
        self.chunks_per_s = chunks_per_s
        self.floor_s = floor_s
        self._name = name
        self._members: list[Callable[[], int]] = []
        self._lock = threading.Lock()  # the members' list
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add(self, member: Callable[[], int]) -> None:
        """Send ``member``'s batches from now on (the thread starts with the first)."""
        with self._lock:
            self._members.append(member)
            if self._thread is None and not self._stop.is_set():
                self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
                self._thread.start()

    def remove(self, member: Callable[[], int]) -> None:
        """Send no more of ``member``'s batches (a batch of it in progress completes)."""
        with self._lock, contextlib.suppress(ValueError):
            self._members.remove(member)

    def _run(self) -> None:
        while not self._stop.is_set():
            began = time.monotonic()
            with self._lock:
                members = list(self._members)
            for member in members:
                with self._lock:
                    if member not in self._members:
                        continue
                sent_at = time.monotonic()
                sent = member()
                # The batch's own time counts against its share of the budget.
                share = sent_at + sent / self.chunks_per_s - time.monotonic()
                if sent and self._stop.wait(max(0.0, share)):
                    return
            self._stop.wait(max(0.0, began + self.floor_s - time.monotonic()))

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread (a batch in progress completes)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
            self._thread = None

    def __enter__(self) -> Pacer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
