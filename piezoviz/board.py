"""The virtual driver board: executes step commands on a simulated robot and reports.

A :class:`VirtualBoard` owns one transport endpoint (role ``board``).  It
receives :class:`~transports.messages.Steps` and :class:`~transports.messages.Sync`,
executes each step on a simulated rotating piezorobot and answers with
cumulative :class:`~transports.messages.Ack`, rate-limited
:class:`~transports.messages.Telemetry`, periodic
:class:`~transports.messages.Heartbeat` and, for what it cannot do,
:class:`~transports.messages.Reject`.

The robot (see the paper's README in the shared notes): a ring of ``c`` sectors,
actuator ``j``'s axis at γ_j = α + β·(j − 1), β = 360°/c.

* **rotate** drives every sector with the same harmonic voltage, phases β
  apart (a travelling wave); ``ccw`` orders the phases 0, β, 2β, …, ``cw`` the
  reverse.  The robot turns on the spot: α ← α + θ (ccw) or α − θ (cw)
  (the paper's step 7).
* **move** drives actuator ``j``'s sector alone: the robot slides Δs along γ_j.
* **start** places the robot at the step's planned (x, y, α).

The pose is integrated from θ and Δs only: it is the board's own truth, and
differs from the planner's (x, y) when the board is told to be imperfect
(``slip``, ``noise``) or when a step was quantised on the wire.

Protocol, per run (a run is named by a 32-bit id, 0 meaning "no run"):

* A run begins with a ``Steps`` batch whose first step is a ``start``, or a
  ``Sync`` (which places the robot after step ``seq``: the way a fresh board
  continues a run, see :mod:`piezoviz.bench`).  Steps of a run the board is
  not in are refused (``unknown-run``); steps of a run it has left are refused
  too (``stale-run``), so a late duplicate never restarts an old run.
* Steps must come in order: the next executed step is ``last + 1``.  A step
  with ``seq <= last`` is a duplicate: it is acknowledged again and not
  executed (idempotence, hence exactly-once execution under resends).  A step
  beyond ``last + 1`` is a ``gap``; a step with an unknown kind, an actuator
  outside 1..c, a missing turn direction, a θ outside 0..360° or a Δs outside
  0..:data:`MAX_DS_MM` is refused.  A refusal leaves the state unchanged and
  ends the batch: the steps after it are not looked at (they would be gaps).
* After every batch the board sends ``Ack(run, last, pose)``, also when
  nothing new was executed (a re-acknowledgement tells a planner where the
  board is).  With ``ack_every`` or, when paced, ``ack_interval_s``, it also
  acknowledges inside a batch.
* A ``Sync`` of the current run at or before ``last`` changes nothing and is
  re-acknowledged (the board's state is newer); otherwise it sets the run,
  ``last = seq`` and the pose.

One controller per bench: the current run holds the board by a **lease**.  It
is *live* from its first message until its planner releases it (an empty
``Steps`` batch of the run: "end of run", sent after the last ack) or until
``lease_s`` (default 2 s) pass without a message of the run and without the
board executing any of its steps (a planner keeps it alive while it waits,
see :mod:`piezoviz.bench`).  While it is live, anything that would begin
another run (a start step, a ``Sync`` or steps of another run id) is refused
as ``busy`` and changes nothing, so two planners never interleave steps on one
robot; the planner of the current run may always continue (``--resume``).
A crashed planner stops sending, so its lease expires and the next run is
accepted.  A board restarted on its state file holds the saved run for a
lease from its start, which gives that run's planner time to come back.
``lease_s = 0`` turns the lease off (any new run takes over at once).

Crashes: with a ``state_file``, the board writes its run, last step, pose and
bench time there (one ``pwrite`` of 56 bytes, which survives the process being
killed) *before* every ack, and, when paced, as each step begins; a board
started on the same file continues from it.  So a board killed mid-run and
restarted executes no acknowledged step again, and none it executed but had
not yet acknowledged either: the planner's ``Sync`` with its last ack is then
older than the board's state and is only re-acknowledged.  (What is not
covered: a kill in the microseconds between a step's execution and its
``pwrite``, which repeats that step — or that batch, on a board as fast as
possible.)  Without a state file a fresh board knows nothing; the planner's
``Sync`` places it at the last *acknowledged* step and pose, and the steps the
dead board executed after its last ack (at most one window; a paced board acks
every ``ack_interval_s``) are executed again: at-least-once, not exactly-once.

Speed: ``as_fast_as_possible`` (default) executes at once and advances a
*simulated* bench time by θ/ω or Δs/v per step; otherwise the board paces the
steps in wall time at those speeds (°/s, mm/s).
"""

from __future__ import annotations

import math
import os
import random
import stat
import struct
import threading
import time
import zlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Final, NamedTuple

from transports.base import Transport, TransportError
from transports.messages import (
    ALL_SECTORS,
    DIR_CCW,
    DIR_CW,
    KIND_MOVE,
    KIND_ROTATE,
    KIND_START,
    STATUS_IDLE,
    STATUS_MOVING,
    STATUS_ROTATING,
    Ack,
    Heartbeat,
    Message,
    Reject,
    Step,
    Steps,
    Sync,
    Telemetry,
)
from transports.protocol import RejectCode, Role, Status

__all__ = [
    "REJECT_CODES",
    "BoardConfig",
    "Drive",
    "Pose",
    "RunCounts",
    "VirtualBoard",
    "open_state_file",
    "sector_drive",
    "sector_voltages",
]

#: Why a board refuses something (``Reject.code``).
REJECT_GAP: Final = RejectCode.GAP
REJECT_UNKNOWN_KIND: Final = RejectCode.UNKNOWN_KIND
REJECT_BAD_ACTUATOR: Final = RejectCode.BAD_ACTUATOR
REJECT_BAD_DIRECTION: Final = RejectCode.BAD_DIRECTION
REJECT_BAD_VALUE: Final = RejectCode.BAD_VALUE
REJECT_UNKNOWN_RUN: Final = RejectCode.UNKNOWN_RUN
REJECT_STALE_RUN: Final = RejectCode.STALE_RUN
REJECT_BUSY: Final = RejectCode.BUSY
REJECT_CODES: Final = tuple(RejectCode)

#: How long a run holds the board after its planner was last heard from (s).
DEFAULT_LEASE_S: Final = 2.0

#: The longest move a board takes (mm): a step, not a journey (and never an infinite pose).
MAX_DS_MM: Final = 1e6

#: Run id meaning "no run" (in Heartbeat/Telemetry of an idle, fresh board).
NO_RUN: Final = 0

#: The board state file: magic, crc32 of the rest, run, last seq, x, y, α, bench time.
_STATE: Final = struct.Struct("<4sIQqdddd")
_STATE_MAGIC: Final = b"PZB1"

_STATUS_OF_KIND: Final = {
    KIND_START: STATUS_IDLE,
    KIND_ROTATE: STATUS_ROTATING,
    KIND_MOVE: STATUS_MOVING,
}


class Pose(NamedTuple):
    """The robot's centre (mm) and actuator 1's axis α (°, in [0, 360))."""

    x: float
    y: float
    alpha_deg: float


class Drive(NamedTuple):
    """What the board drives on its sectors: one amplitude (V) and phase (°) each."""

    amplitudes: tuple[float, ...]
    phases_deg: tuple[float, ...]
    frequency_hz: float


def wrap_deg(angle: float) -> float:
    """``angle`` in [0, 360) (plain ``%`` gives 360.0 for tiny negative angles)."""
    wrapped = angle % 360.0
    return 0.0 if wrapped >= 360.0 else wrapped


def sector_drive(
    kind: int,
    actuator: int,
    direction: int,
    *,
    actuators: int,
    amplitude_v: float,
    frequency_hz: float,
) -> Drive:
    """The harmonic drive of one step.

    A rotate excites all ``actuators`` sectors with phases β = 360°/c apart,
    increasing with the sector number for ``ccw`` and decreasing for ``cw``;
    a move excites sector ``actuator`` alone (phase 0); anything else drives
    nothing.
    """
    c = actuators
    if kind == KIND_ROTATE:
        beta = 360.0 / c
        sign = 1.0 if direction == DIR_CCW else -1.0
        phases = tuple((sign * beta * k) % 360.0 for k in range(c))
        return Drive((amplitude_v,) * c, phases, frequency_hz)
    if kind == KIND_MOVE and 1 <= actuator <= c:
        amplitudes = tuple(amplitude_v if k == actuator - 1 else 0.0 for k in range(c))
        return Drive(amplitudes, (0.0,) * c, frequency_hz)
    return Drive((0.0,) * c, (0.0,) * c, frequency_hz)


def sector_voltages(drive: Drive, time_s: float) -> list[float]:
    """The instantaneous sector voltages (V) of ``drive`` at bench time ``time_s``."""
    omega_t = 2.0 * math.pi * drive.frequency_hz * time_s
    return [
        a * math.sin(omega_t + math.radians(p))
        for a, p in zip(drive.amplitudes, drive.phases_deg, strict=True)
    ]


@dataclass(frozen=True, slots=True)
class BoardConfig:
    """How the virtual board behaves; every default is the ideal, fast board.

    ``angular_speed_dps`` (°/s) and ``linear_speed_mm_s`` (mm/s) give each
    step's bench duration; they pace the board in wall time unless
    ``as_fast_as_possible``.  ``slip`` (a fraction, 0 ≤ slip < 1) is the share of
    every commanded θ and Δs that the robot loses; ``noise`` the standard
    deviation of a relative Gaussian error per step (on θ, on Δs, and in radians
    on a move's direction), drawn from ``random.Random(seed)``.
    """

    actuators: int = 3
    amplitude_v: float = 100.0
    frequency_hz: float = 40_000.0
    angular_speed_dps: float = 90.0
    linear_speed_mm_s: float = 10.0
    as_fast_as_possible: bool = True
    slip: float = 0.0
    noise: float = 0.0
    seed: int | None = None
    #: Also acknowledge every ``ack_every`` executed steps inside a batch (0: per batch only).
    ack_every: int = 0
    #: When paced, acknowledge at least this often inside a batch (s).
    ack_interval_s: float = 0.02
    #: Telemetry at most this often while busy (s of wall time); the idle state always follows.
    telemetry_interval_s: float = 0.02
    #: A heartbeat this often (s of wall time).
    heartbeat_interval_s: float = 0.2
    #: The current run holds the board this long after its last message (s; 0: no lease).
    lease_s: float = DEFAULT_LEASE_S

    def __post_init__(self) -> None:
        if self.actuators < 1:
            raise ValueError(f"actuators must be at least 1, not {self.actuators}")
        if not 0.0 <= self.slip < 1.0:
            raise ValueError(f"slip is a fraction in [0, 1), not {self.slip}")
        if self.noise < 0.0:
            raise ValueError(f"noise is a standard deviation (>= 0), not {self.noise}")
        if self.angular_speed_dps <= 0.0 or self.linear_speed_mm_s <= 0.0:
            raise ValueError("angular and linear speeds must be positive")
        if self.ack_every < 0:
            raise ValueError(f"ack_every must be >= 0, not {self.ack_every}")
        if min(self.ack_interval_s, self.telemetry_interval_s, self.heartbeat_interval_s) <= 0.0:
            raise ValueError("ack, telemetry and heartbeat intervals must be positive")
        if not 0.0 <= self.lease_s < math.inf:
            raise ValueError(f"lease must be a finite number of seconds >= 0, not {self.lease_s}")

    @property
    def imperfect(self) -> bool:
        return self.slip > 0.0 or self.noise > 0.0


@dataclass(slots=True)
class RunCounts:
    """What a board did with one run's steps."""

    executed: int = 0
    duplicates: int = 0
    rejected: int = 0
    syncs: int = 0


@dataclass(slots=True)
class _State:
    run: int = NO_RUN
    last: int = -1
    x: float = 0.0
    y: float = 0.0
    alpha: float = 0.0
    time_s: float = 0.0
    kind: int = KIND_START  # of the last executed step
    actuator: int = 0
    direction: int = 0
    counts: dict[int, RunCounts] = field(default_factory=dict)
    heard_at: float = -math.inf  # monotonic time the current run last held the board
    released: bool = False  # the current run's planner said it is done


def open_state_file(
    path: str | Path,
) -> tuple[int, tuple[int, int, float, float, float, float] | None]:
    """Open a board state file for reading and writing (created if missing) and read it.

    Returns the open descriptor and the saved (run, last seq, x, y, α, bench time),
    or None for a new file or one torn by a crash in mid-write (the board starts
    fresh and the planner re-syncs it).  Raises ValueError, with the reason in one
    line, for anything that is not a regular file of ours or cannot be read.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise ValueError(f"cannot open the board state file {path}: {exc.strerror}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{path} is not a regular file: not a piezoviz board state file")
        record = os.pread(fd, _STATE.size + 1, 0)
    except OSError as exc:
        os.close(fd)
        raise ValueError(f"cannot read the board state file {path}: {exc.strerror}") from None
    except ValueError:
        os.close(fd)
        raise
    if not record:
        return fd, None
    if len(record) != _STATE.size or record[:4] != _STATE_MAGIC:
        os.close(fd)
        raise ValueError(f"{path} is not a piezoviz board state file")
    _, crc, run, last, x, y, alpha, time_s = _STATE.unpack(record)
    if zlib.crc32(record[8:]) != crc:
        return fd, None
    return fd, (run, last, x, y, alpha, time_s)


class VirtualBoard:
    """A simulated driver board on one transport endpoint (see the module doc).

    Use it in a thread (:meth:`start`/:meth:`stop`, or as a context manager) or
    in the foreground (:meth:`serve_forever`, until :meth:`stop`).  The board
    does not close its transport: whoever opened it does.  ``record`` keeps the
    executed steps as ``(run, first_seq, last_seq)`` segments in
    :attr:`executed_log` (for tests and audits); ``clock`` (s, monotonic) times
    the lease.
    """

    def __init__(
        self,
        transport: Transport,
        config: BoardConfig | None = None,
        *,
        record: bool = False,
        state_file: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.transport = transport
        self.config = config or BoardConfig()
        self._clock = clock  # of the lease (s)
        self._s = _State()
        self.state_file = None if state_file is None else Path(state_file)
        self._state_fd: int | None = None
        if self.state_file is not None:
            self._open_state(self.state_file)
        self._rng = random.Random(self.config.seed) if self.config.imperfect else None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # guards the state against readers in other threads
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
        #: Failures of the wire while serving (retried with back-off), and the last one.
        self.wire_errors = 0
        self.last_wire_error = ""
        self.on_reject: Callable[[Reject], None] | None = None
        self._tel_due = False  # an idle telemetry is owed
        #: Messages taken off the wire while a paced batch ran, handled after it.
        self._pending: deque[Message] = deque()
        self._last_tel = -math.inf
        self._last_hb = -math.inf
        self._last_ack = -math.inf

    # -- state, for readers ---------------------------------------------------
    @property
    def pose(self) -> Pose:
        with self._lock:
            return Pose(self._s.x, self._s.y, self._s.alpha)

    @property
    def run(self) -> int:
        return self._s.run

    @property
    def holder(self) -> int:
        """The run that holds the board now (its lease is live), or :data:`NO_RUN`."""
        return self._s.run if self._live(self._clock()) else NO_RUN

    def _live(self, now: float) -> bool:
        s = self._s
        return s.run != NO_RUN and not s.released and now - s.heard_at < self.config.lease_s

    @property
    def last_seq(self) -> int:
        """The last executed step of the current run (-1: none)."""
        return self._s.last

    @property
    def bench_time_s(self) -> float:
        """Bench time (s): simulated when as fast as possible."""
        return self._s.time_s

    @property
    def counts(self) -> dict[int, RunCounts]:
        """Per run id: executed, duplicates, rejected, syncs."""
        with self._lock:
            return {
                run: RunCounts(c.executed, c.duplicates, c.rejected, c.syncs)
                for run, c in self._s.counts.items()
            }

    @property
    def drive(self) -> Drive:
        """The drive of the last executed step."""
        s, c = self._s, self.config
        return sector_drive(
            s.kind,
            s.actuator,
            s.direction,
            actuators=c.actuators,
            amplitude_v=c.amplitude_v,
            frequency_hz=c.frequency_hz,
        )

    # -- running ----------------------------------------------------------------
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

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def __enter__(self) -> VirtualBoard:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
        self.close_state()

    def serve_forever(self) -> None:
        """Receive and handle messages until :meth:`stop`; heartbeats keep going while idle.

        A wire that fails (a :class:`~transports.base.TransportError` on send or
        receive) is counted in :attr:`wire_errors` and retried with back-off
        (10 ms doubling to 1 s); the board stops serving when its transport is
        closed.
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
            else:
                return

    def _serve(self) -> None:
        recv = self.transport.recv
        poll = min(0.05, self.config.heartbeat_interval_s)
        self.heartbeat()
        while not self._stop.is_set():
            now = time.monotonic()
            if now - self._last_hb >= self.config.heartbeat_interval_s:
                self.heartbeat()
            timeout = poll
            if self._tel_due:
                timeout = max(
                    0.0, min(poll, self._last_tel + self.config.telemetry_interval_s - now)
                )
            msg = self._pending.popleft() if self._pending else recv(timeout)
            if msg is None:
                if (
                    self._tel_due
                    and time.monotonic() - self._last_tel >= self.config.telemetry_interval_s
                ):
                    self._send_telemetry(idle=True)
                continue
            self.handle(msg)

    # -- the protocol -------------------------------------------------------------
    def handle(self, msg: Message) -> None:
        """Handle one received message (``Steps``/``Sync``; anything else is ignored)."""
        if isinstance(msg, Steps):
            self._on_steps(msg)
        elif isinstance(msg, Sync):
            self._on_sync(msg)
        else:
            self.ignored += 1

    def heartbeat(self, status: Status = STATUS_IDLE) -> None:
        """Announce the board (role, status, run, last seq).

        Between batches the board is idle; a paced board inside a batch says
        what it drives.
        """
        s = self._s
        self._last_hb = time.monotonic()
        self.transport.send(Heartbeat(Role.BOARD, status, s.run, s.last))
        self.heartbeats_sent += 1

    def _counts(self, run: int) -> RunCounts:
        counts = self._s.counts.get(run)
        if counts is None:
            counts = self._s.counts[run] = RunCounts()
        return counts

    def _reject(self, run: int, seq: int, code: RejectCode, detail: str) -> None:
        if run in self._s.counts:
            self._s.counts[run].rejected += 1
        reject = Reject(run, seq, code, detail)
        self.transport.send(reject)
        self.rejects_sent += 1
        if self.on_reject is not None:
            self.on_reject(reject)

    def _refused_busy(self, run: int, seq: int) -> bool:
        """Refuse ``run`` (not the current one) as ``busy`` if the current run holds the board."""
        s = self._s
        if not self._live(self._clock()):
            return False
        self.busy_refusals += 1
        detail = f"bench {self.transport.bench} is busy: run {s.run:#010x} is in progress"
        self._reject(run, seq, REJECT_BUSY, detail)
        return True

    def _hold(self) -> None:
        """The current run was heard from (or executed): its lease runs from now on."""
        self._s.heard_at = self._clock()

    # -- the state file -------------------------------------------------------------
    def _open_state(self, path: Path) -> None:
        """Continue from ``path`` if it holds a state; keep it up to date from now on."""
        fd, saved = open_state_file(path)
        self._state_fd = fd
        if saved is None:
            return
        s = self._s
        s.run, s.last, s.x, s.y, s.alpha, s.time_s = saved
        s.counts[s.run] = RunCounts()
        s.heard_at = self._clock()  # the saved run's planner gets a lease to come back

    def _save_state(self) -> None:
        s = self._s
        body = _STATE.pack(_STATE_MAGIC, 0, s.run, s.last, s.x, s.y, s.alpha, s.time_s)[8:]
        assert self._state_fd is not None
        os.pwrite(self._state_fd, _STATE_MAGIC + struct.pack("<I", zlib.crc32(body)) + body, 0)

    def close_state(self) -> None:
        """Close the state file (the board keeps working without it)."""
        fd, self._state_fd = self._state_fd, None
        if fd is not None:
            os.close(fd)

    def _ack(self) -> None:
        s = self._s
        if self._state_fd is not None:
            self._save_state()  # before the ack: what is acknowledged survives a crash
        self.transport.send(Ack(s.run, s.last, s.x, s.y, s.alpha))
        self.acks_sent += 1
        self._last_ack = time.monotonic()

    def _on_sync(self, msg: Sync) -> None:
        s = self._s
        if msg.run == NO_RUN:
            self._reject(msg.run, msg.seq, REJECT_UNKNOWN_RUN, "run id 0 means no run")
            return
        if msg.run != s.run and msg.run in s.counts:
            self._reject(
                msg.run, msg.seq, REJECT_STALE_RUN, f"run {msg.run} has been left for {s.run}"
            )
            return
        if not all(map(math.isfinite, (msg.x, msg.y, msg.alpha_deg))) or msg.seq < -1:
            self._reject(msg.run, msg.seq, REJECT_BAD_VALUE, "sync pose must be finite, seq >= -1")
            return
        if msg.run != s.run and self._refused_busy(msg.run, msg.seq):
            return
        with self._lock:
            self._counts(msg.run).syncs += 1
            if msg.run != s.run:
                s.released = False
            if msg.run != s.run or msg.seq > s.last:
                s.run, s.last = msg.run, msg.seq
                s.x, s.y, s.alpha = msg.x, msg.y, wrap_deg(msg.alpha_deg)
                s.kind, s.actuator, s.direction = KIND_START, 0, 0
        if not s.released:
            self._hold()
        self._ack()
        self._after_batch()

    def _on_steps(self, msg: Steps) -> None:
        s = self._s
        steps = msg.steps
        run = msg.run
        if not steps:  # end of run: the planner releases the board
            if run == s.run and run != NO_RUN:
                s.released = True
            return
        if run != s.run:
            first = steps[0]
            if run in s.counts:
                self._reject(
                    run, first.seq, REJECT_STALE_RUN, f"run {run} has been left for {s.run}"
                )
                return
            if run != NO_RUN and self._refused_busy(run, first.seq):
                return
            if first.kind != KIND_START or run == NO_RUN:
                self._reject(
                    run,
                    first.seq,
                    REJECT_UNKNOWN_RUN,
                    f"not in run {run}: a run begins with a start step or a sync",
                )
                return
            with self._lock:
                s.run, s.last, s.released = run, first.seq - 1, False
                self._counts(run)
        if not s.released:
            self._hold()  # from its first message: a run is live while its first batch runs
        with self._lock:
            self._execute(run, steps)
        if not s.released:
            self._hold()  # after the batch: a long paced batch does not expire the lease
        self._ack()
        self._after_batch()

    def _after_batch(self) -> None:
        if time.monotonic() - self._last_tel >= self.config.telemetry_interval_s:
            self._send_telemetry(idle=False)
        self._tel_due = True  # the idle state follows once the board is quiet

    def _send_telemetry(self, *, idle: bool) -> None:
        s, c = self._s, self.config
        if idle:
            sector, voltages, status = 0, [0.0] * c.actuators, STATUS_IDLE
            self._tel_due = False
        else:
            status = _STATUS_OF_KIND[s.kind]
            sector = (
                ALL_SECTORS if s.kind == KIND_ROTATE else (s.actuator if s.kind == KIND_MOVE else 0)
            )
            voltages = list(self.drive.amplitudes)
        self._last_tel = time.monotonic()
        self.transport.send(
            Telemetry(s.run, s.last, s.time_s, s.x, s.y, s.alpha, sector, voltages, status)
        )
        self.telemetry_sent += 1

    def _check(self, step: Step) -> tuple[RejectCode, str] | None:
        """Why ``step`` cannot be executed, or None (the slow path of :meth:`_execute`)."""
        c = self.config.actuators
        kind = step.kind
        if kind not in (KIND_START, KIND_ROTATE, KIND_MOVE):
            return REJECT_UNKNOWN_KIND, f"step {step.seq}: unknown kind {kind}"
        if kind != KIND_START and not 1 <= step.actuator <= c:
            return REJECT_BAD_ACTUATOR, f"step {step.seq}: actuator {step.actuator} not in 1..{c}"
        if kind == KIND_ROTATE and step.direction not in (DIR_CW, DIR_CCW):
            return (
                REJECT_BAD_DIRECTION,
                f"step {step.seq}: a rotate needs cw or ccw, got {step.direction}",
            )
        if kind == KIND_START:
            if not all(map(math.isfinite, (step.x, step.y, step.alpha_deg))):
                return REJECT_BAD_VALUE, f"step {step.seq}: a start's pose must be finite"
        elif kind == KIND_ROTATE and not 0.0 <= step.theta_deg <= 360.0:
            return REJECT_BAD_VALUE, f"step {step.seq}: θ {step.theta_deg} not in 0..360°"
        elif kind == KIND_MOVE and not 0.0 <= step.ds <= MAX_DS_MM:
            return REJECT_BAD_VALUE, f"step {step.seq}: Δs {step.ds} not in 0..{MAX_DS_MM:g} mm"
        return None

    def _between_steps(self, due: float, since_ack: int) -> bool:
        """Inside a batch: pace until wall time ``due``, keep telemetry and heartbeats
        flowing, and acknowledge when due.  True if it acknowledged."""
        cfg = self.config
        ack = bool(cfg.ack_every) and since_ack >= cfg.ack_every
        if not cfg.as_fast_as_possible:
            self._lock.release()
            try:
                self._stop.wait(max(0.0, due - time.monotonic()))
            finally:
                self._lock.acquire()
            self._look_ahead()
            now = time.monotonic()
            if now - self._last_tel >= cfg.telemetry_interval_s:
                self._send_telemetry(idle=False)
            if now - self._last_hb >= cfg.heartbeat_interval_s:
                self.heartbeat(_STATUS_OF_KIND[self._s.kind])
            ack = ack or now - self._last_ack >= cfg.ack_interval_s
        if ack:
            self._ack()
        return ack

    def _look_ahead(self) -> None:
        """Inside a paced batch: take what has arrived; refuse another run's attempt at
        once (``busy``/``stale-run``) instead of after this run's backlog, keep the rest
        for after the batch."""
        s = self._s
        while (msg := self.transport.recv(0.0)) is not None:
            other = isinstance(msg, Steps | Sync) and msg.run not in (s.run, NO_RUN)
            if other and (msg.run in s.counts or self._live(self._clock())):
                self.handle(msg)  # a refusal: changes nothing
            else:
                self._pending.append(msg)

    def _execute(self, run: int, steps: list[Step]) -> None:
        """Execute ``steps`` of the current run in order.

        One inlined loop on purpose: this is the per-step hot path (< 0.5 µs a step).
        """
        s, cfg = self._s, self.config
        counts = s.counts[run]
        beta = 360.0 / cfg.actuators
        c = cfg.actuators
        inv_w = 1.0 / cfg.angular_speed_dps
        inv_v = 1.0 / cfg.linear_speed_mm_s
        rng = self._rng
        paced = not cfg.as_fast_as_possible
        save_each = paced and self._state_fd is not None
        ack_every = cfg.ack_every
        cos, sin, rad = math.cos, math.sin, math.radians
        last, x, y, a, t = s.last, s.x, s.y, s.alpha, s.time_s
        first_executed = last + 1
        executed = duplicates = 0
        since_ack = 0
        wall0 = time.monotonic()
        bench0 = t
        kind = actuator = direction = 0
        done = (s.kind, s.actuator, s.direction)  # of the last executed step
        reject: tuple[int, RejectCode, str] | None = None
        for step in steps:
            seq = step.seq
            if seq <= last:
                duplicates += 1
                continue
            if seq != last + 1:
                reject = (seq, REJECT_GAP, f"step {seq}: expected {last + 1}")
                break
            kind = step.kind
            if kind == KIND_MOVE:
                actuator = step.actuator
                ds = step.ds
                if not (0 < actuator <= c and 0.0 <= ds <= MAX_DS_MM):
                    why = self._check(step)
                    assert why is not None
                    reject = (seq, *why)
                    break
                axis = a + beta * (actuator - 1)
                if rng is not None:
                    ds = ds * (1.0 - cfg.slip) * (1.0 + cfg.noise * rng.gauss())
                    axis += math.degrees(cfg.noise * rng.gauss())
                axis = rad(axis)
                direction = 0
                x += ds * cos(axis)
                y += ds * sin(axis)
                t += ds * inv_v
            elif kind == KIND_ROTATE:
                theta = step.theta_deg
                direction = step.direction
                actuator = step.actuator
                if not (0 < actuator <= c and 0.0 <= theta <= 360.0) or direction not in (
                    DIR_CW,
                    DIR_CCW,
                ):
                    why = self._check(step)
                    assert why is not None
                    reject = (seq, *why)
                    break
                t += theta * inv_w
                if rng is not None:
                    theta = theta * (1.0 - cfg.slip) * (1.0 + cfg.noise * rng.gauss())
                a = (a + theta if direction == DIR_CCW else a - theta) % 360.0
                if a >= 360.0:  # -1e-20 % 360 is 360.0 in floating point
                    a = 0.0
            elif kind == KIND_START:
                why = self._check(step)
                if why is not None:
                    reject = (seq, *why)
                    break
                x, y, a = step.x, step.y, wrap_deg(step.alpha_deg)
                actuator = direction = 0
            else:
                reject = (seq, REJECT_UNKNOWN_KIND, f"step {seq}: unknown kind {kind}")
                break
            last = seq
            executed += 1
            done = (kind, actuator, direction)
            if paced or ack_every:
                since_ack += 1
                s.last, s.x, s.y, s.alpha, s.time_s = last, x, y, a, t
                s.kind, s.actuator, s.direction = done
                if save_each:
                    self._save_state()  # a paced step is recorded as it begins
                if self._between_steps(wall0 + (t - bench0), since_ack):
                    since_ack = 0
                if self._stop.is_set():
                    break
        s.last, s.x, s.y, s.alpha, s.time_s = last, x, y, a, t
        s.kind, s.actuator, s.direction = done
        counts.executed += executed
        counts.duplicates += duplicates
        if executed and self._record:
            self.executed_log.append((run, first_executed, last))
        if reject is not None:
            self._reject(run, *reject)
