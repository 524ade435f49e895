"""Which run holds the board: the lease and run logic as a pure state machine.

No clock, no lock, no wire: every input is an event with the one clock reading
(s, monotonic) it is decided at, so a decision can never see two different
times, and the board's thread is the only one that changes it.

* A run **holds** the board from its first message (:meth:`Lease.begin`) until
  its planner releases it (:meth:`Lease.release`: an empty batch, "end of
  run"), the board is stopped (:meth:`Lease.stop`), or ``lease_s`` pass without
  a word from its planner (:meth:`Lease.heard`) while the board is not
  executing its steps.  Executing counts as holding: no other run begins in the
  middle of a batch.
* While a run holds the board, a message of another run is ``BUSY``; a run the
  board has left is ``STALE`` for ever (a late duplicate never restarts it); a
  stopped run continues only by an explicit resume.
* :meth:`Lease.lapsed` says the holder's planner has been silent for the
  lease: a board executing a queue then stops at the next step boundary (a dead
  planner moves the robot at most one step and ``lease_s`` after its last word).
* :meth:`Lease.driven` says a planner of the current run has spoken within the
  lease: a resume of the run from elsewhere would make two planners drive it.
  A board restarted on its state has heard no planner yet.

``lease_s = 0`` turns the lease off: any new run takes over at once, and
nothing lapses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from transports.protocol import NO_RUN

__all__ = ["Lease", "Verdict"]


class Verdict(Enum):
    """What a message of some run may do to the board."""

    CONTINUE = "continue"  # the current run: go on
    BEGIN = "begin"  # a new run, and the board is free: it may begin
    BUSY = "busy"  # another run holds the board
    STALE = "stale"  # a run the board has left
    STOPPED = "stopped"  # the current run was stopped: only a resume continues it


@dataclass(slots=True)
class Lease:
    """The run the board is in and whether it holds the board (see the module doc)."""

    lease_s: float
    run: int = NO_RUN
    heard_at: float = -math.inf  # when the current run's planner last spoke
    released: bool = False  # its planner said it is done
    stopped: bool = False  # halted by a Stop or a lapsed lease
    executing: bool = False  # inside a batch of the current run
    planner_heard: bool = False  # a planner of the current run spoke since it began here
    left: set[int] = field(default_factory=set)

    # -- questions (pure) -------------------------------------------------------
    def live(self, now: float) -> bool:
        """Whether the current run holds the board at ``now``."""
        if self.run == NO_RUN or self.released or self.stopped:
            return False
        return self.executing or now - self.heard_at < self.lease_s

    def lapsed(self, now: float) -> bool:
        """Whether the holder's planner has been silent for the lease at ``now``."""
        return (
            self.lease_s > 0.0
            and self.run != NO_RUN
            and not self.released
            and not self.stopped
            and now - self.heard_at >= self.lease_s
        )

    def driven(self, now: float) -> bool:
        """Whether a planner drives the current run at ``now``: it spoke within the lease."""
        return (
            self.planner_heard
            and self.run != NO_RUN
            and not self.released
            and not self.stopped
            and now - self.heard_at < self.lease_s
        )

    def admit(self, run: int, now: float, *, resume: bool = False) -> Verdict:
        """What a message of ``run`` (not :data:`NO_RUN`) may do at ``now``."""
        if run == self.run:
            return Verdict.STOPPED if self.stopped and not resume else Verdict.CONTINUE
        if run in self.left:
            return Verdict.STALE
        if self.live(now):
            return Verdict.BUSY
        return Verdict.BEGIN

    # -- events ------------------------------------------------------------------
    def begin(self, run: int, now: float) -> None:
        """``run`` takes the board (after :meth:`admit` said ``BEGIN``)."""
        if self.run not in (NO_RUN, run):
            self.left.add(self.run)
        self.run = run
        self.released = self.stopped = self.executing = False
        self.heard_at = now
        self.planner_heard = True

    def restore(self, run: int, now: float, *, stopped: bool) -> None:
        """A board restarted on its state: the saved run holds it for a lease from ``now``
        (its planner gets time to come back), unless it was stopped."""
        self.run, self.stopped, self.released = run, stopped, False
        self.heard_at = now
        self.planner_heard = False

    def heard(self, now: float) -> None:
        """The current run's planner spoke at ``now``."""
        if not self.released:
            self.heard_at = now
            self.planner_heard = True

    def resume(self, now: float) -> None:
        """An explicit resume of the current run: it holds the board again."""
        self.stopped = self.released = False
        self.heard_at = now
        self.planner_heard = True

    def release(self) -> None:
        """The current run's planner is done: the board is free at once."""
        self.released = True

    def stop(self) -> None:
        """The board halts: the run stays (for a resume) but holds nothing."""
        self.stopped = True
        self.executing = False

    def executing_batch(self, executing: bool) -> None:
        """The board begins (True) or ends (False) a batch of the current run."""
        self.executing = executing
