"""Step events: the contract every later part of piezoviz carries.

A plan is columnar: one numpy array per field, one row per event.  A
:class:`StepEvent` is a read-only view of one row, built on demand; iterating a
:class:`Plan` yields them in order.  Building a plan therefore costs a few array
operations, not one Python object per event.

Frames and units: the bench plane is the paper's (x, y) plane, units are those
of the curve (the paper's are arbitrary; the bench's are millimetres); angles
are degrees, counterclockwise positive from the x axis.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Final, Literal, NamedTuple, TypeVar, cast, overload

import numpy as np
import numpy.typing as npt


class StepKind(IntEnum):
    """What a step does: its code in a plan's ``kind`` column and on the wire."""

    START = 0  # place the robot at the step's planned pose
    ROTATE = 1  # all sectors, a travelling wave: turn on the spot by θ
    MOVE = 2  # one sector: slide Δs along its actuator's axis

    @classmethod
    def _missing_(cls, value: object) -> StepKind | None:
        return _unnamed(cls, value)


class Direction(IntEnum):
    """Which way a rotate turns: its code in a plan's ``direction`` column and on the wire."""

    NONE = 0
    CW = 1  # m = 1 in the paper's rotation matrix (eq. 9)
    CCW = 2  # m = 2 (eq. 10)

    @classmethod
    def _missing_(cls, value: object) -> Direction | None:
        return _unnamed(cls, value)


CodeT = TypeVar("CodeT", StepKind, Direction)


def _unnamed(cls: type[CodeT], value: object) -> CodeT | None:
    """A code that names no member, kept as a member without a name (``StepKind(7)``): a
    step of another planner decodes whatever its codes, so that a board refuses it by
    reason (an unknown kind, a bad direction) instead of the wire dropping it unread."""
    if not isinstance(value, int) or isinstance(value, bool):
        return None
    code = int.__new__(cls, value)
    code._name_ = None  # type: ignore[assignment]
    code._value_ = value
    return code


#: A step event's kind and direction by name (``StepEvent.kind``, the jsonl/csv text).
KindName = Literal["start", "rotate", "move"]
DirectionName = Literal["cw", "ccw"]
#: The name of each code: the member's, in lower case (no name for ``Direction.NONE``).
KINDS: Final = cast(tuple[KindName, ...], tuple(k.name.lower() for k in StepKind))
DIRECTIONS: Final = cast(
    tuple[DirectionName | None, ...],
    tuple(None if d is Direction.NONE else d.name.lower() for d in Direction),
)

# The codes under their column names (the same members).
KIND_START: Final = StepKind.START
KIND_ROTATE: Final = StepKind.ROTATE
KIND_MOVE: Final = StepKind.MOVE
DIR_NONE: Final = Direction.NONE
DIR_CW: Final = Direction.CW
DIR_CCW: Final = Direction.CCW

#: Field names of a step event, in order (also the jsonl/csv column names).
FIELDS: Final = (
    "seq",
    "kind",
    "actuator",
    "direction",
    "theta_deg",
    "ds",
    "x",
    "y",
    "alpha_deg",
    "error",
)


class StepEvent(NamedTuple):
    """One event of a plan.

    ``x``, ``y`` and ``alpha_deg`` are the robot's centre and actuator 1's axis
    *after* the event.  On a rotate, ``actuator`` is the actuator the following
    move uses and ``theta_deg`` the turn θ_min (degrees, > 0) in ``direction``;
    on a move, ``ds`` is the straight step and ``error`` the largest distance
    between that chord and the curve (the paper's deflection ε).
    """

    seq: int
    kind: KindName
    actuator: int
    direction: DirectionName | None
    theta_deg: float
    ds: float
    x: float
    y: float
    alpha_deg: float
    error: float

    def as_dict(self) -> dict[str, Any]:
        """The event as a plain dict with the contract's field names."""
        return self._asdict()


FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
CodeArray = npt.NDArray[np.int8]


@dataclass(frozen=True, slots=True, eq=False)
class Plan:
    """A plan as columns; events are a view on it.

    Every array has one row per event.  ``kind`` and ``direction`` hold the
    codes of :class:`StepKind` and :class:`Direction`; use
    :meth:`event` or iteration for the named values.  The arrays are made
    read-only so that a plan, once built, cannot change under its users.
    """

    kind: CodeArray
    actuator: IntArray
    direction: CodeArray
    theta_deg: FloatArray
    ds: FloatArray
    x: FloatArray
    y: FloatArray
    alpha_deg: FloatArray
    error: FloatArray
    actuators: int = 3
    meta: Mapping[str, Any] | None = None
    first: int = 0  # seq of the first row: a block of a streamed plan starts where the last ended

    def __post_init__(self) -> None:
        n = len(self.kind)
        for name in FIELDS[1:]:
            column = getattr(self, name)
            if len(column) != n:
                raise ValueError(f"column {name!r} has {len(column)} rows, expected {n}")
            column.flags.writeable = False

    # -- sizes -----------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.kind)

    @property
    def seq(self) -> IntArray:
        """Sequence numbers: ``first`` .. ``first`` + len - 1."""
        return np.arange(self.first, self.first + len(self.kind), dtype=np.int64)

    @property
    def moves(self) -> int:
        return int(np.count_nonzero(self.kind == StepKind.MOVE))

    @property
    def rotations(self) -> int:
        return int(np.count_nonzero(self.kind == StepKind.ROTATE))

    @property
    def total_rotation_deg(self) -> float:
        return float(self.theta_deg.sum())

    @property
    def max_error(self) -> float:
        return float(self.error.max()) if len(self.error) else 0.0

    # -- events ----------------------------------------------------------------
    def event(self, i: int) -> StepEvent:
        """Event ``i`` (negative indices count from the end)."""
        n = len(self.kind)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"event {i} out of range for a plan of {n} events")
        return StepEvent(
            self.first + i,
            KINDS[self.kind[i]],
            int(self.actuator[i]),
            DIRECTIONS[self.direction[i]],
            float(self.theta_deg[i]),
            float(self.ds[i]),
            float(self.x[i]),
            float(self.y[i]),
            float(self.alpha_deg[i]),
            float(self.error[i]),
        )

    @overload
    def __getitem__(self, i: int) -> StepEvent: ...
    @overload
    def __getitem__(self, i: slice) -> list[StepEvent]: ...
    def __getitem__(self, i: int | slice) -> StepEvent | list[StepEvent]:
        if isinstance(i, slice):
            return [self.event(k) for k in range(*i.indices(len(self)))]
        return self.event(i)

    def __iter__(self) -> Iterator[StepEvent]:
        kinds = [KINDS[k] for k in self.kind.tolist()]
        directions = [DIRECTIONS[d] for d in self.direction.tolist()]
        columns = zip(
            range(self.first, self.first + len(self.kind)),
            kinds,
            self.actuator.tolist(),
            directions,
            self.theta_deg.tolist(),
            self.ds.tolist(),
            self.x.tolist(),
            self.y.tolist(),
            self.alpha_deg.tolist(),
            self.error.tolist(),
            strict=True,
        )
        return (StepEvent._make(row) for row in columns)

    def points(self) -> tuple[FloatArray, FloatArray]:
        """The robot's centres: the start and the end of every move."""
        keep = self.kind != StepKind.ROTATE
        return self.x[keep], self.y[keep]

    def final_pose(self) -> tuple[float, float, float]:
        """(x, y, α°) after the last event."""
        return float(self.x[-1]), float(self.y[-1]), float(self.alpha_deg[-1])

    def slice(self, start: int, stop: int | None = None) -> Plan:
        """Events ``start`` .. ``stop`` - 1 (row indices) as a plan (copies nothing but views)."""
        sl = slice(start, stop)
        begin = sl.indices(len(self.kind))[0]
        return Plan(
            self.kind[sl],
            self.actuator[sl],
            self.direction[sl],
            self.theta_deg[sl],
            self.ds[sl],
            self.x[sl],
            self.y[sl],
            self.alpha_deg[sl],
            self.error[sl],
            actuators=self.actuators,
            meta=self.meta,
            first=self.first + begin,
        )

    @classmethod
    def concat(cls, blocks: Sequence[Plan]) -> Plan:
        """Consecutive blocks of one plan as one plan (the first block's meta and ``first``)."""
        if not blocks:
            raise ValueError("no blocks to join")
        for a, b in itertools.pairwise(blocks):
            if b.first != a.first + len(a):
                raise ValueError(f"block at seq {b.first} does not follow {a.first} + {len(a)}")
        cols = [np.concatenate([getattr(b, name) for b in blocks]) for name in FIELDS[1:]]
        return cls(
            cols[0],
            cols[1],
            cols[2],
            cols[3],
            cols[4],
            cols[5],
            cols[6],
            cols[7],
            cols[8],
            actuators=blocks[0].actuators,
            meta=blocks[0].meta,
            first=blocks[0].first,
        )

    @classmethod
    def from_events(
        cls,
        events: list[StepEvent],
        *,
        actuators: int = 3,
        meta: Mapping[str, Any] | None = None,
    ) -> Plan:
        """Build a plan from events (the inverse of iteration; ``seq`` is implied)."""
        kind_code = {k: c for c, k in enumerate(KINDS)}
        dir_code = {d: c for c, d in enumerate(DIRECTIONS)}
        return cls(
            np.array([kind_code[e.kind] for e in events], dtype=np.int8),
            np.array([e.actuator for e in events], dtype=np.int64),
            np.array([dir_code[e.direction] for e in events], dtype=np.int8),
            np.array([e.theta_deg for e in events], dtype=np.float64),
            np.array([e.ds for e in events], dtype=np.float64),
            np.array([e.x for e in events], dtype=np.float64),
            np.array([e.y for e in events], dtype=np.float64),
            np.array([e.alpha_deg for e in events], dtype=np.float64),
            np.array([e.error for e in events], dtype=np.float64),
            actuators=actuators,
            meta=meta,
        )
