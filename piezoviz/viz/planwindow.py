"""A long plan read forward in blocks, holding only the events still needed.

A monitor plans an announced run again (:mod:`piezoviz.runinfo`) to record it as
the run does, but a run of millions of events would cost it ~60 bytes an event
if held whole.  A :class:`PlanWindow` pulls the planner's blocks
(:func:`planner.plan_blocks`) as rows are asked for and forgets those below
:meth:`PlanWindow.release`: what it holds is the rows between the last step
logged and the furthest row asked for (the path ahead), a few blocks.  It
checks the plan's fingerprint as it goes (:attr:`PlanWindow.verified`, known once
the last block is pulled) and keeps the robot's centres for the planned path,
thinned to at most :data:`PATH_POINTS` (:meth:`PlanWindow.path`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from planner.errors import PlanError
from planner.events import Plan
from transports.fingerprint import PlanFingerprint

#: Points of the planned path a window keeps at most (every k-th centre beyond that).
PATH_POINTS: Final = 131_072


class PlanWindow:
    """Rows of a plan of ``events`` events on ``actuators`` sectors, from ``blocks`` (its
    consecutive blocks, first at seq 0).  ``on_block`` is called with each block as it
    is pulled (the recorder logs the plan's series from it); ``fingerprint`` is the one
    announced, checked when the last block is pulled."""

    def __init__(
        self,
        blocks: Iterator[Plan],
        *,
        events: int,
        actuators: int,
        on_block: Callable[[Plan], None] | None = None,
        fingerprint: int | None = None,
    ) -> None:
        self._blocks = blocks
        self._events = events
        self.actuators = actuators
        self.on_block = on_block
        self._held: deque[Plan] = deque()
        self._end = 0  # seq after the last row pulled
        self._released = 0  # rows below this were let go
        self._announced = fingerprint
        self._fingerprint = PlanFingerprint(actuators)
        #: True/False once the whole plan is pulled: whether it is the one announced.
        self.verified: bool | None = None
        #: Why planning again stopped short (None: it did not).
        self.problem: str | None = None
        self._stride = 1  # every k-th centre kept for the path
        self._path: list[npt.NDArray[np.float64]] = []  # (n, 2) centres
        self._path_points = 0
        self._centres = 0  # centres seen
        self._last = np.empty((0, 2))  # the last one

    def __len__(self) -> int:
        return self._events

    @property
    def pulled(self) -> int:
        """Rows pulled from the planner so far."""
        return self._end

    def _pull_to(self, stop: int) -> None:
        while self._end < stop:
            try:
                block = next(self._blocks, None)
            except (PlanError, ValueError, OverflowError) as e:  # planning again failed
                self.problem = str(e)
                block = None
            if block is None:  # fewer events than announced: the plan ends here
                self._events = self._end
                self._finish()
                return
            self._held.append(block)
            self._end += len(block)
            self._fingerprint.update(block)
            self._keep_path(block)
            if self._end >= self._events:
                self._finish()
            if self.on_block is not None:
                self.on_block(block)

    def _finish(self) -> None:
        if self.verified is None:
            same = self._announced is None or self._fingerprint.digest() == self._announced
            self.verified = same and self.problem is None

    @property
    def finished(self) -> bool:
        """Whether the whole plan has been pulled."""
        return self.verified is not None

    def _keep_path(self, block: Plan) -> None:
        x, y = block.points()
        first = (-self._centres) % self._stride  # the next kept centre's index in the block
        self._centres += len(x)
        self._path.append(np.column_stack([x[first :: self._stride], y[first :: self._stride]]))
        self._path_points += len(self._path[-1])
        if self._path_points > PATH_POINTS:  # keep every other one from now on
            whole = np.concatenate(self._path)[::2]  # centres 0, 2k, 4k, ...
            self._path, self._path_points, self._stride = [whole], len(whole), 2 * self._stride
        if len(x):
            self._last = np.array([[x[-1], y[-1]]])

    def path(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """The robot's centres pulled so far: every k-th (at most :data:`PATH_POINTS`), and
        the last."""
        whole = np.concatenate([*self._path, self._last])
        if len(whole) > 1 and np.array_equal(whole[-1], whole[-2]):
            whole = whole[:-1]
        return whole[:, 0], whole[:, 1]

    def _parts(self, start: int, stop: int | None) -> list[Plan]:
        """The held blocks' views of events ``start`` .. ``stop`` - 1 (pulled as needed)."""
        stop = self._events if stop is None else min(stop, self._events)
        if start < self._released:
            raise ValueError(f"rows below #{self._released} were released (asked #{start})")
        self._pull_to(stop)
        return [
            b.slice(max(start - b.first, 0), stop - b.first)
            for b in self._held
            if b.first < stop and b.first + len(b) > start
        ]

    def slice(self, start: int, stop: int | None = None) -> Plan:
        """Events ``start`` .. ``stop`` - 1 (clipped to the plan); ``start`` must not be
        below what was released."""
        parts = self._parts(start, stop)
        if not parts:
            return _empty(self.actuators)
        return parts[0] if len(parts) == 1 else Plan.concat(parts)

    def columns(self, start: int, stop: int, *names: str) -> list[npt.NDArray[Any]]:
        """The columns ``names`` of events ``start`` .. ``stop`` - 1 (as :meth:`slice`, but
        joining only these columns across blocks)."""
        parts = self._parts(start, stop) or [_empty(self.actuators)]
        if len(parts) == 1:
            return [getattr(parts[0], name) for name in names]
        return [np.concatenate([getattr(b, name) for b in parts]) for name in names]

    def release(self, below: int) -> None:
        """Rows below ``below`` will not be asked for again: let go the blocks wholly below."""
        self._released = max(self._released, below)
        while self._held and self._held[0].first + len(self._held[0]) <= self._released:
            self._held.popleft()

    def drain(self) -> None:
        """Pull the rest of the plan, a block at a time, letting each go once pulled (what
        is kept: :attr:`on_block`'s doing, the thinned path, the fingerprint's check)."""
        while not self.finished and self._end < self._events:
            self.release(self._end)
            self._pull_to(self._end + 1)  # the next block
        self.release(self._end)

    @property
    def released(self) -> int:
        """Rows below this were let go."""
        return self._released

    def held(self) -> int:
        """Rows held now."""
        return sum(len(b) for b in self._held)


def _empty(actuators: int) -> Plan:
    import numpy as np

    i8, i64, f8 = np.int8, np.int64, np.float64
    z = np.empty
    return Plan(
        z(0, i8), z(0, i64), z(0, i8), z(0, f8), z(0, f8), z(0, f8), z(0, f8), z(0, f8), z(0, f8),
        actuators=actuators,
    )  # fmt: skip
