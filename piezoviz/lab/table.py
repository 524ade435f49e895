"""The lab's table: what each bench heard on the wire is doing, one row per bench.

:class:`BenchTable` is fed what a listener hears — each message with its bench
(:meth:`BenchTable.hear`), the benches whose board is up
(:meth:`BenchTable.boards_up`), the Stops sent from the lab and their answers —
and gives one :class:`BenchRow` per bench (:meth:`BenchTable.rows`): its board,
its :class:`LabStatus`, the run's fingerprint and curve, its progress and
rate, the last measured pose and its tracking error.  It knows no wire and no
web page, and takes the time as an argument (s, monotonic), so that tests
drive its clock.  Every method may be called from any thread.
"""

from __future__ import annotations

import functools
import json
import math
import threading
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Final

import numpy as np

from piezoviz.driver import describe_stop
from piezoviz.runinfo import curve_of, properties_of
from piezoviz.viz.scene import PolylineDistance
from transports.messages import Ack, Heartbeat, Message, Reject, RunInfo, Telemetry
from transports.protocol import NO_RUN, Role, Status

__all__ = [
    "GONE_AFTER",
    "BenchRow",
    "BenchTable",
    "LabStatus",
    "StopAnswer",
]

#: A board not heard for this long is gone (s): boards beat every 0.2 s.
GONE_AFTER: Final = 2.0
#: The window of the events/s figure, and how long after its last executed step a board
#: that says ``idle`` still counts as running (s): a fast board says ``idle`` between batches.
RATE_WINDOW: Final = 1.0
#: Points of the polyline that stands for an announced curve (the tracking error is exact
#: for it, within its sag of the true curve).
CURVE_SAMPLES: Final = 10_000
#: Runs per bench whose announcement is kept (a board may go back to a run it held).
KEPT_RUNS: Final = 4


class LabStatus(StrEnum):
    """What the page says a bench is doing."""

    IDLE = Status.IDLE.value  # up, no run in progress
    RUNNING = "running"  # executing a run (or between its batches)
    STOPPED = Status.STOPPED.value  # halted by a Stop or a lapsed lease; waits for a resume
    FAULT = Status.FAULT.value  # the board said fault (kept after it went: what it said last)
    GONE = "gone"  # no board: its liveliness token went, or it has been silent


@dataclass(frozen=True, slots=True)
class StopAnswer:
    """What a Stop sent from the lab came to: where the board stopped, or why not."""

    ok: bool
    text: str  # one line: "stopped after step 41 at x=..., y=..., α=...°", or the failure
    board: int = 0
    run: int = NO_RUN
    seq: int = -1
    pose: tuple[float, float, float] | None = None
    #: No answer in the Stop's time (the Stop went): neither stopped nor not; the table
    #: takes the board's next word on it (``stopped`` or ``fault``) as the answer.
    waiting: bool = False


@dataclass(frozen=True, slots=True)
class BenchRow:
    """One bench as the page shows it (see :class:`BenchTable`)."""

    bench: str
    status: LabStatus
    board: int  # the board's id (0: not said)
    run: int  # NO_RUN: none
    fingerprint: int  # the run's plan fingerprint (0: not known)
    curve: str  # the announced run's curve ("": not announced)
    done: int  # events of the run executed (the last step + 1)
    events: int | None  # events of the run (None: not announced)
    rate: float  # events executed per second, over the last RATE_WINDOW s
    pose: tuple[float, float, float] | None  # the last measured x, y (curve units), α (°)
    tracking_error: float | None  # the pose's distance from the curve (None: no curve)
    silent_s: float | None  # since the board was last heard (None: never)
    note: str  # why the status is what it is, when that is not plain ("": nothing to say)
    stopping: str  # a Stop from the lab on its way: what it waits for ("": none)
    stop: StopAnswer | None  # the last Stop's answer
    advanced_at: float = -math.inf  # when its last step was heard (s, the table's clock)

    def to_json(self) -> dict[str, Any]:
        """Plain values for the page (ids in hex, as the command line prints them)."""
        return {
            "bench": self.bench,
            "status": self.status.value,
            "board": f"{self.board:#010x}" if self.board else "",
            "run": f"{self.run:#010x}" if self.run != NO_RUN else "",
            "fingerprint": f"{self.fingerprint:#018x}" if self.fingerprint else "",
            "curve": self.curve,
            "done": self.done,
            "events": self.events,
            "rate": round(self.rate, 1),
            "pose": None if self.pose is None else [round(v, 6) for v in self.pose],
            "tracking_error": (
                None if self.tracking_error is None else float(f"{self.tracking_error:.4g}")
            ),
            "note": self.note,
            "stopping": self.stopping,
            "stop": None
            if self.stop is None
            else {
                "ok": self.stop.ok,
                "text": self.stop.text,
                "seq": self.stop.seq,
                "waiting": self.stop.waiting,
            },
        }


@functools.lru_cache(maxsize=64)
def _distance_to(described: str) -> PolylineDistance | None:
    """The distance to the curve ``described`` (a plan's ``meta["curve"]`` as JSON), made
    once for every bench that runs it (benches of a lab often run one curve)."""
    curve = curve_of(json.loads(described))
    if curve is None:
        return None
    try:
        return PolylineDistance(*curve.sample(CURVE_SAMPLES))
    except (ValueError, ArithmeticError):
        return None


@dataclass
class _Run:
    """What a run announced of itself (:class:`~transports.messages.RunInfo`)."""

    fingerprint: int
    curve: str
    events: int | None
    props: dict[str, Any]
    distance: PolylineDistance | None = None
    measured: bool = False  # the distance was looked for (it may not be drawn from the curve)

    def error(self, x: float, y: float) -> float | None:
        if not self.measured:
            self.measured = True
            self.distance = _distance_to(json.dumps(self.props.get("curve"), sort_keys=True))
        if self.distance is None:
            return None
        return float(self.distance(np.array([x]), np.array([y]))[0])


@dataclass
class _Bench:
    """One bench's facts as heard (the row is derived from them at a given time)."""

    board: int = 0
    status: Status | None = None  # the board's last word (heartbeat or telemetry)
    run: int = NO_RUN
    plan: int = 0
    last: int = -1
    pose: tuple[float, float, float] | None = None
    heard_at: float | None = None
    advanced_at: float = -math.inf  # when the last step was executed (heard)
    up: bool | None = None  # its liveliness token (None: the wire cannot tell)
    reject: str = ""
    runs: dict[int, _Run] = field(default_factory=dict)
    progress: deque[tuple[float, int]] = field(default_factory=deque)  # (time, last)
    stopping: int = 0  # Stops of the lab on their way
    waiting: str = ""  # what the one on its way waits for
    stop: StopAnswer | None = None


class BenchTable:
    """The benches heard, and what each is doing (see the module doc).

    ``gone_after`` (s): a board silent this long is gone even where the wire
    cannot tell (CAN), or while its liveliness token lingers.
    """

    def __init__(self, *, gone_after: float = GONE_AFTER) -> None:
        self.gone_after = gone_after
        self._benches: dict[str, _Bench] = {}
        self._lock = threading.Lock()

    def _bench(self, bench: str) -> _Bench:
        state = self._benches.get(bench)
        if state is None:
            state = self._benches[bench] = _Bench()
        return state

    def hear(self, bench: str, msg: Message, now: float) -> None:
        """Take one message heard from ``bench`` at ``now``."""
        with self._lock:
            if isinstance(msg, RunInfo):
                self._announced(self._bench(bench), msg)
            elif isinstance(msg, Heartbeat):
                if msg.role == Role.BOARD:
                    b = self._bench(bench)
                    self._from_board(b, msg.board, msg.run, now)
                    b.status, b.plan = msg.status, msg.plan or b.plan
                    self._executed(b, msg.seq, now)
                    if b.stop is not None and b.stop.waiting and b.stopping == 0:
                        b.stop = _late_answer(msg, b.pose) or b.stop
            elif isinstance(msg, Ack | Telemetry):
                b = self._bench(bench)
                self._from_board(b, msg.board, msg.run, now)
                if isinstance(msg, Telemetry):
                    b.status = msg.status
                b.pose = (msg.x, msg.y, msg.alpha_deg)
                self._executed(b, msg.seq, now)
            elif isinstance(msg, Reject):
                b = self._bench(bench)
                self._from_board(b, msg.board, b.run, now)
                b.reject = f"refused {msg.code.value} at step {msg.seq}: {msg.detail}"

    def _announced(self, b: _Bench, info: RunInfo) -> None:
        props = properties_of(info)
        described = props.get("curve")
        label = described.get("curve", "") if isinstance(described, dict) else ""
        events = props.get("events")
        b.runs[info.run] = _Run(
            info.fingerprint,
            str(label),
            events if isinstance(events, int) and events > 0 else None,
            props,
        )
        while len(b.runs) > KEPT_RUNS:
            del b.runs[next(iter(b.runs))]

    def _from_board(self, b: _Bench, board: int, run: int, now: float) -> None:
        if board and board != b.board:  # another board on the bench (or the first heard)
            b.board, b.status, b.reject = board, None, ""
        if run != b.run:
            b.run, b.last, b.plan, b.reject = run, -1, 0, ""
            b.progress.clear()
            b.advanced_at = -math.inf
        b.heard_at = now

    @staticmethod
    def _executed(b: _Bench, last: int, now: float) -> None:
        if last > b.last:
            if b.last >= 0 or b.progress:
                b.advanced_at = now
            b.last = last
            b.progress.append((now, last))
        elif not b.progress:
            b.progress.append((now, last))
        _forget(b.progress, now)

    def boards_up(self, benches: frozenset[str], now: float) -> None:
        """The benches whose board's liveliness token is up now (the others' went)."""
        with self._lock:
            for bench in benches:
                state = self._bench(bench)
                if state.up is not True:
                    state.up = True
                    state.heard_at = state.heard_at if state.heard_at is not None else now
            for bench, state in self._benches.items():
                if bench not in benches and state.up:
                    state.up = False

    # -- Stops sent from the lab -------------------------------------------------------
    def stop_sent(self, bench: str) -> None:
        """A Stop of the lab is on its way to ``bench``."""
        with self._lock:
            state = self._bench(bench)
            state.stopping += 1
            state.waiting = "stopping…"

    def stop_waits(self, bench: str, why: str) -> None:
        """The Stop on its way to ``bench`` waits for ``why`` (a long step's end)."""
        with self._lock:
            self._bench(bench).waiting = why

    def stop_answered(self, bench: str, answer: StopAnswer) -> None:
        """What a Stop of the lab to ``bench`` came to."""
        with self._lock:
            state = self._bench(bench)
            state.stopping = max(0, state.stopping - 1)
            state.stop = answer

    # -- reading -------------------------------------------------------------------------
    def benches(self) -> list[str]:
        with self._lock:
            return sorted(self._benches)

    def rows(self, now: float) -> list[BenchRow]:
        """Every bench's row at ``now``, sorted by bench name."""
        with self._lock:
            return [self._row(name, self._benches[name], now) for name in sorted(self._benches)]

    def row(self, bench: str, now: float) -> BenchRow | None:
        with self._lock:
            state = self._benches.get(bench)
            return None if state is None else self._row(bench, state, now)

    def _row(self, bench: str, b: _Bench, now: float) -> BenchRow:
        run = b.runs.get(b.run) if b.run != NO_RUN else None
        silent = None if b.heard_at is None else max(0.0, now - b.heard_at)
        status, note = self._status(b, run, silent, now)
        error = None
        if run is not None and b.pose is not None and b.last >= 0:
            error = run.error(b.pose[0], b.pose[1])
        return BenchRow(
            bench=bench,
            status=status,
            board=b.board,
            run=b.run,
            fingerprint=run.fingerprint if run is not None else b.plan,
            curve=run.curve if run is not None else "",
            done=b.last + 1,
            events=run.events if run is not None else None,
            rate=self._rate(b, now),
            pose=b.pose,
            tracking_error=error,
            silent_s=silent,
            note=note,
            stopping=b.waiting if b.stopping > 0 else "",
            stop=b.stop,
            advanced_at=b.advanced_at,
        )

    def _status(
        self, b: _Bench, run: _Run | None, silent: float | None, now: float
    ) -> tuple[LabStatus, str]:
        gone = b.up is False or silent is None or silent > self.gone_after
        if b.status == Status.FAULT:
            return LabStatus.FAULT, "the board said fault" + (", then went" if gone else "")
        if gone:
            if b.up is False:
                return LabStatus.GONE, "its liveliness token went"
            if silent is None:
                return LabStatus.GONE, "its liveliness token is up, nothing heard yet"
            return LabStatus.GONE, f"not heard for {silent:.1f} s"
        if b.status == Status.STOPPED:
            return LabStatus.STOPPED, b.reject
        if b.status in (Status.MOVING, Status.ROTATING):
            return LabStatus.RUNNING, b.reject
        finished = run is not None and run.events is not None and b.last >= run.events - 1
        if not finished and b.run != NO_RUN and now - b.advanced_at <= RATE_WINDOW:
            return LabStatus.RUNNING, b.reject
        if b.status == Status.STARTING:
            return LabStatus.IDLE, "claiming its bench"
        if finished:
            return LabStatus.IDLE, "its run is done"
        return LabStatus.IDLE, b.reject

    @staticmethod
    def _rate(b: _Bench, now: float) -> float:
        """Events executed per second over about the last :data:`RATE_WINDOW` s."""
        _forget(b.progress, now)
        if len(b.progress) < 2:
            return 0.0
        (t0, s0), (_, s1) = b.progress[0], b.progress[-1]
        return (s1 - s0) / max(now - t0, 1e-3)


def _late_answer(beat: Heartbeat, pose: tuple[float, float, float] | None) -> StopAnswer | None:
    """The answer a board's heartbeat gives a Stop that had none in its time: ``stopped``
    (where, with the last pose heard) or ``fault``; None for any other word."""
    if beat.status == Status.STOPPED:
        where = describe_stop(beat, None if pose is None else Ack(beat.run, beat.seq, *pose))
        return StopAnswer(
            ok=True,
            text=f"stopped: {where} (its answer came after the Stop's time)",
            board=beat.board,
            run=beat.run,
            seq=beat.seq,
            pose=pose,
        )
    if beat.status == Status.FAULT:
        return StopAnswer(
            ok=False,
            text=f"the board {beat.board:#010x} is in fault after step {beat.seq}: it executes "
            "nothing more (its answer came after the Stop's time)",
            board=beat.board,
            run=beat.run,
            seq=beat.seq,
        )
    return None


def _forget(progress: deque[tuple[float, int]], now: float) -> None:
    """Keep the samples of the last :data:`RATE_WINDOW` s and the one just before them."""
    while len(progress) > 1 and progress[1][0] <= now - RATE_WINDOW:
        progress.popleft()
