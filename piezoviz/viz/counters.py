"""What a recorder has counted of a run, and how it tells a resend from a fresh step.

A recorder's counts are written by its live thread and by whoever hands it messages
(the planner's resend callback, a monitor), and read by anyone (the stop lines, review
at the end): :class:`Counters` holds them all and changes them only in its methods, each
under one lock.  :func:`fresh_steps` is the resend rule: a step seen on the wire is fresh
if its seq is beyond every seq seen before it, and a resend otherwise (a planner going
back sends the same seqs again).
"""

from __future__ import annotations

import threading
from typing import Protocol, overload

import numpy as np
import numpy.typing as npt


def fresh_steps(seq: npt.NDArray[np.int64], seen: int) -> npt.NDArray[np.bool_]:
    """Which of the steps ``seq`` (in wire order) are fresh, after ``seen`` (the highest
    seq seen before them; -1: none): those beyond every seq before them."""
    if not len(seq):
        return np.zeros(0, dtype=bool)
    before = np.maximum.accumulate(np.concatenate([[seen], seq[:-1]]))
    return np.asarray(seq > before)


class Counters:
    """A recorder's counts of one run (see the module doc); read them as attributes."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        #: Highest seq acknowledged (cumulative; -1: none yet).
        self.acked_top = -1
        #: Highest seq of a step seen on the wire (-1: none yet).
        self.seen = -1
        #: Steps sent again (seen twice on the wire, or counted by the planner).
        self.resent = 0
        #: Steps logged (each once: resends are not counted again).
        self.steps_logged = 0
        #: Steps the board executed that were never heard on the wire (a monitor's gaps).
        self.missed = 0
        #: Steps recorded without their scene (heard too far ahead of their acks).
        self.spilled = 0
        #: Wire steps let go unread (the recorder behind by more than its byte bound).
        self.let_go = 0
        #: Executed steps recorded without their scene (the recorder too far behind).
        self.behind = 0

    def advance_acked(self, top: int) -> int:
        """The board has executed up to ``top`` (cumulative): returns the first step new
        (``top`` + 1 or more when none is)."""
        with self._lock:
            lo, self.acked_top = self.acked_top + 1, max(self.acked_top, top)
        return lo

    def see(self, seq: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
        """Steps ``seq`` seen on the wire: which are fresh (:func:`fresh_steps`); the rest
        are counted as resent."""
        with self._lock:
            fresh = fresh_steps(seq, self.seen)
            self.resent += int(np.count_nonzero(~fresh))
            if len(seq):
                self.seen = max(self.seen, int(seq.max()))
        return fresh

    def add(
        self,
        *,
        resent: int = 0,
        steps_logged: int = 0,
        missed: int = 0,
        spilled: int = 0,
        let_go: int = 0,
        behind: int = 0,
    ) -> None:
        """Add to the counts."""
        with self._lock:
            self.resent += resent
            self.steps_logged += steps_logged
            self.missed += missed
            self.spilled += spilled
            self.let_go += let_go
            self.behind += behind

    def continue_from(self, previous: Counters) -> None:
        """Continue ``previous``'s run: what it saw on the wire and the resends it counted."""
        with previous._lock:
            seen, resent = previous.seen, previous.resent
        with self._lock:
            self.seen, self.resent = seen, resent


class _Counted(Protocol):
    counts: Counters


class CountOf:
    """A read-only attribute of an object with :class:`Counters` (``counts``): the count
    of the same name (a recorder's ``missed`` is its ``counts.missed``; the count's
    doc says what it counts)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> CountOf: ...
    @overload
    def __get__(self, obj: _Counted, owner: type | None = None) -> int: ...
    def __get__(self, obj: _Counted | None, owner: type | None = None) -> int | CountOf:
        if obj is None:
            return self
        count: int = getattr(obj.counts, self.name)
        return count
