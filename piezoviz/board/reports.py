"""A board's state, and what it says of it: acks, heartbeats, telemetry and refusals.

:class:`BoardReports` holds what a board is (its id, the robot's pose after its last step,
the run's lease and counts) for readers in any thread, and sends what it says of that on
its transport.  What is acknowledged is saved first, with a state file
(:mod:`piezoviz.board.state`): a save that fails is a fault (:class:`BoardFaultError`).
The protocol (:mod:`piezoviz.board.core`) and the execution of a batch
(:mod:`piezoviz.board.batch`) build on it.
"""

from __future__ import annotations

import math
import random
import secrets
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, NoReturn

from piezoviz.board.config import BoardConfig
from piezoviz.board.lease import Lease
from piezoviz.board.physics import Drive, Pose, motion, sector_drive
from piezoviz.board.state import SavedState, StateFile, StateLock, read_state
from transports.base import Transport
from transports.messages import Ack, Heartbeat, Message, Reject, Stop, Telemetry
from transports.protocol import ALL_SECTORS, NO_RUN, RejectCode, Role, Status, StepKind

__all__ = ["BoardFaultError", "BoardReports", "RunCounts"]


class BoardFaultError(Exception):
    """The board cannot go on (the reason in one line); it has reported ``fault``."""


_STATUS_OF_KIND: Final = {
    StepKind.START: Status.IDLE,
    StepKind.ROTATE: Status.ROTATING,
    StepKind.MOVE: Status.MOVING,
}


@dataclass(slots=True)
class RunCounts:
    """What a board did with one run's steps."""

    executed: int = 0
    duplicates: int = 0
    rejected: int = 0
    syncs: int = 0


@dataclass(slots=True)
class _Robot:
    """Where the robot is: after step ``last`` of the current run."""

    last: int = -1
    pose: Pose = field(default_factory=lambda: Pose(0.0, 0.0, 0.0))  # one tuple: seen whole
    time_s: float = 0.0
    done: tuple[int, int, int] = (StepKind.START, 0, 0)  # kind, actuator, direction of `last`


class BoardReports(ABC):
    """A board's state on one transport endpoint, and its answers (see the module doc).

    ``record`` keeps the executed steps as ``(run, first_seq, last_seq)``
    segments in :attr:`executed_log`; ``clock`` (s, monotonic) times the lease;
    ``state_file`` keeps the state across a crash (``state_reset``: start afresh
    on a file that fails its check), locked for this board alone (``state_lock``: the
    file's :class:`~piezoviz.board.state.StateLock`, taken already by the caller).
    """

    def __init__(
        self,
        transport: Transport,
        config: BoardConfig | None = None,
        *,
        record: bool = False,
        state_file: str | Path | None = None,
        state_reset: bool = False,
        state_lock: StateLock | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.transport = transport
        self.config = config or BoardConfig()
        self._clock = clock
        c = self.config
        self._integrate = motion(
            c.actuators,
            c.angular_speed_dps,
            c.linear_speed_mm_s,
            slip=c.slip,
            noise=c.noise,
            noise_model=c.noise_model,
            rng=random.Random(c.seed) if c.imperfect else None,
        )
        self._lease = Lease(c.lease_s)
        if not c.as_fast_as_possible:
            transport.stops_first = True  # a Stop overtakes the queue of a paced board
        self._robot = _Robot()
        self._counts: dict[int, RunCounts] = {}
        #: Random at a board's first start, kept in its state file (0 is never an id).
        self.board_id = secrets.randbelow(0xFFFF_FFFF) + 1
        #: Random for each board object: tells apart two boards of one id (a state file
        #: copied or shared) on the wire (0 is never an instance).
        self.instance = secrets.randbelow(0xFFFF_FFFF) + 1
        self.plan = 0  # the current run's plan fingerprint (0: not known)
        self.state_file = None if state_file is None else Path(state_file)
        #: Why the board cannot go on (None: it can); see :class:`BoardFaultError`.
        self.fault: str | None = None
        self._state: StateFile | None = None
        if self.state_file is not None:
            self._open_state(self.state_file, reset=state_reset, lock=state_lock)
        self._stop = threading.Event()
        self._record = record
        self.executed_log: list[tuple[int, int, int]] = []
        #: Messages the board does not take (acks, telemetry of others): counted, dropped.
        self.ignored = 0
        self.acks_sent = 0
        self.telemetry_sent = 0
        self.heartbeats_sent = 0
        self.rejects_sent = 0
        #: Messages refused as ``busy``: another run tried to take the board while one held it.
        self.busy_refusals = 0
        #: Resumes refused as ``held``: they came while the run's planner drove it (within the
        #: lease); a resuming planner asks again until that planner has fallen silent.
        self.held_refusals = 0
        #: Messages of a stopped run refused ``stopped``: a planner's batches still on the way
        #: when its Stop arrived, or a planner that goes on without resuming.
        self.stopped_refusals = 0
        self.on_reject: Callable[[Reject], None] | None = None
        self._tel_due = False  # an idle telemetry is owed
        #: Messages taken off the wire while a paced batch ran, handled after it.
        self._pending: deque[Message] = deque()
        self._replayed = False  # the message being handled comes from _pending
        #: While set, a batch's ack is owed instead of sent (see VirtualBoard._serve).
        self._defer_ack = False
        self._ack_owed = False
        #: A Stop seen inside a batch: the batch ends at the next step boundary.
        self._halt: Stop | None = None
        self._halt_take_over = False  # ... for a take-over (and no Stop besides)
        #: When the paced step in progress ends (s, monotonic; 0: none is long).
        self._long_step_end = 0.0
        #: Steps and syncs of a run dropped from the queue by a Stop or a lapsed lease.
        self.dropped_on_stop = 0
        #: Why the board is stopping (a Stop, or the lease lapsing mid-queue).
        self.stop_reason = ""
        #: How often the board stopped, and why (the last ten).
        self.stopped_count = 0
        self.stops: list[str] = []
        self._last_tel = -math.inf
        self._last_hb = -math.inf
        self._last_ack = -math.inf

    # -- state, for readers (any thread) -------------------------------------------
    @property
    def pose(self) -> Pose:
        return self._robot.pose

    @property
    def run(self) -> int:
        return self._lease.run

    @property
    def holder(self) -> int:
        """The run that holds the board now (its lease is live), or :data:`NO_RUN`."""
        lease = self._lease
        return lease.run if lease.live(self._clock()) else NO_RUN

    @property
    def last_seq(self) -> int:
        """The last executed step of the current run (-1: none)."""
        return self._robot.last

    @property
    def bench_time_s(self) -> float:
        """Bench time (s): simulated when as fast as possible."""
        return self._robot.time_s

    @property
    def status(self) -> Status:
        """What the board does now: in fault, stopped, driving (inside a batch) or idle."""
        if self.fault is not None:
            return Status.FAULT
        if self._lease.stopped:
            return Status.STOPPED
        if self._lease.executing:
            return _STATUS_OF_KIND[StepKind(self._robot.done[0])]
        return Status.IDLE

    @property
    def counts(self) -> dict[int, RunCounts]:
        """Per run id: executed, duplicates, rejected, syncs."""
        return {
            run: RunCounts(c.executed, c.duplicates, c.rejected, c.syncs)
            for run, c in list(self._counts.items())
        }

    @property
    def drive(self) -> Drive:
        """The drive of the last executed step."""
        c = self.config
        return sector_drive(
            *self._robot.done,
            actuators=c.actuators,
            amplitude_v=c.amplitude_v,
            frequency_hz=c.frequency_hz,
        )

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    @abstractmethod
    def handle(self, msg: Message) -> None:
        """Handle one received message (:class:`~piezoviz.board.core.BoardCore`)."""

    # -- answers ------------------------------------------------------------------------
    def heartbeat(self, status: Status | None = None) -> None:
        """Announce the board: role, status (:attr:`status` unless given), run, last seq."""
        self._last_hb = time.monotonic()
        self.transport.send(
            Heartbeat(
                Role.BOARD,
                status or self.status,
                self._lease.run,
                self._robot.last,
                self.board_id,
                self.plan,
                self.instance,
            )
        )
        self.heartbeats_sent += 1

    def _counts_of(self, run: int) -> RunCounts:
        counts = self._counts.get(run)
        if counts is None:
            counts = self._counts[run] = RunCounts()
        return counts

    def _reject(self, run: int, seq: int, code: RejectCode, detail: str) -> None:
        if run in self._counts:
            self._counts[run].rejected += 1
        reject = Reject(run, seq, code, detail, self.board_id)
        self.transport.send(reject)
        self.rejects_sent += 1
        if self.on_reject is not None:
            self.on_reject(reject)

    def _ack(self) -> None:
        self._ack_owed = False
        robot = self._robot
        if self._state is not None:
            self._keep_state()  # before the ack: what is acknowledged survives a crash
        self.transport.send(Ack(self._lease.run, robot.last, *robot.pose, self.board_id))
        self.acks_sent += 1
        self._last_ack = time.monotonic()

    def _after_batch(self) -> None:
        if time.monotonic() - self._last_tel >= self.config.telemetry_interval_s:
            self._send_telemetry(idle=False)
        self._tel_due = True  # the idle state follows once the board is quiet

    def _send_telemetry(self, *, idle: bool) -> None:
        """What the board drives (``idle``: its idle state); inside a long paced step, with
        the seconds until the step ends (``eta_s``), so that whoever waits for it (a planner
        for its ack, ``piezoviz stop`` for the stop) knows how long."""
        robot, c = self._robot, self.config
        eta_s = 0.0 if idle or not self._long_step_end else self._long_step_end - time.monotonic()
        kind, actuator, _ = robot.done
        if idle:
            sector, voltages = 0, [0.0] * c.actuators
            status = Status.STOPPED if self._lease.stopped else Status.IDLE
            self._tel_due = False
        else:
            status = _STATUS_OF_KIND[StepKind(kind)]
            sector = (
                ALL_SECTORS
                if kind == StepKind.ROTATE
                else (actuator if kind == StepKind.MOVE else 0)
            )
            voltages = list(self.drive.amplitudes)
        self._last_tel = time.monotonic()
        self.transport.send(
            Telemetry(
                self._lease.run,
                robot.last,
                robot.time_s,
                *robot.pose,
                sector,
                voltages,
                status,
                max(eta_s, 0.0),
                self.board_id,
            )
        )
        self.telemetry_sent += 1

    # -- the state file -------------------------------------------------------------------
    def _open_state(self, path: Path, *, reset: bool, lock: StateLock | None) -> None:
        """Continue from ``path`` if it holds a state; keep it up to date from now on.
        The file is locked before it is read: no other board reads or writes it meanwhile."""
        self._state = StateFile(path, lock)
        try:
            saved = read_state(path, reset=reset)
        except BaseException:
            self.close_state()
            raise
        if saved is None:
            self._save_state()  # a fresh board's id is kept from its first start
            return
        robot = self._robot
        self.board_id, self.plan = saved.board_id, saved.plan
        robot.last, robot.pose, robot.time_s = (
            saved.last,
            Pose(saved.x, saved.y, saved.alpha),
            saved.time_s,
        )
        if saved.run != NO_RUN:
            self._lease.restore(saved.run, self._clock(), stopped=saved.stopped)
            self._counts[saved.run] = RunCounts()

    def _save_state(self) -> None:
        assert self._state is not None
        robot, lease = self._robot, self._lease
        self._state.save(
            SavedState(
                lease.run, robot.last, *robot.pose, robot.time_s, self.board_id, self.plan,
                lease.stopped,
            )
        )  # fmt: skip

    def _keep_state(self) -> None:
        """Save the state while serving; a save that fails is a fault (:meth:`_fault`)."""
        try:
            self._save_state()
        except OSError as exc:
            self._fault(exc)

    def _fault(self, exc: OSError) -> NoReturn:
        """The state file could not be saved: say ``fault`` and raise :class:`BoardFaultError`."""
        why = exc.strerror or str(exc)
        self.fault = f"cannot save the board state file {self.state_file}: {why}"
        self.heartbeat()  # status fault: the planner stops at once
        raise BoardFaultError(self.fault) from exc

    def close_state(self) -> None:
        """Close the state file (the board keeps working without it)."""
        state, self._state = self._state, None
        if state is not None:
            state.close()
