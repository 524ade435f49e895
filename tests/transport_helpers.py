"""Test helpers for the transports: the kinds a test runs over, message comparison, a wire
that drops what it is told to, the CAN wire's view."""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

import can
import can.interfaces.virtual
import msgspec
import pytest

from transports.base import Transport
from transports.messages import Message, Reject, Step, Steps
from transports.protocol import Direction, StepKind

NAN = math.nan

#: The kinds of wire a test runs over, as a parametrize list.
TRANSPORTS = [
    "loopback",
    "zenoh",
    pytest.param(
        "can",
        marks=pytest.mark.skipif(
            importlib.util.find_spec("transports.can") is None, reason="no CAN transport yet"
        ),
    ),
]


class Dropping(Transport):
    """Wraps a transport and drops the outgoing messages that ``drop(i, msg)`` picks."""

    def __init__(self, inner: Transport, drop: Callable[[int, Message], bool]) -> None:
        super().__init__(inner.bench, inner.role)
        self.inner, self.drop, self.count, self.withheld = inner, drop, 0, 0

    def send(self, msg: Message) -> None:
        i, self.count = self.count, self.count + 1
        if self.drop(i, msg):
            self.withheld += 1
            return
        self.inner.send(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        return self.inner.recv_from(timeout)

    def peer_alive(self) -> bool | None:
        return self.inner.peer_alive()


def close_enough(a: Any, b: Any, tol: float = 1e-9) -> bool:
    """Equal messages, floats within ``tol`` (absolute), NaN equal to NaN."""
    if isinstance(a, msgspec.Struct):
        return type(a) is type(b) and close_enough(
            msgspec.structs.astuple(a), msgspec.structs.astuple(b), tol
        )
    if isinstance(a, list | tuple):
        return (
            isinstance(b, list | tuple)
            and len(a) == len(b)
            and all(close_enough(x, y, tol) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, float) or isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return bool(abs(a - b) <= tol)
    return bool(a == b)


def on_can(msg: Message) -> Message:
    """What a message looks like after a trip over CAN (fields CAN does not carry)."""
    if isinstance(msg, Steps):
        steps = []
        for s in msg.steps:
            start = s.kind == StepKind.START
            steps.append(
                Step(
                    s.seq,
                    s.kind,
                    s.actuator,
                    s.direction,
                    s.theta_deg if s.kind == StepKind.ROTATE else 0.0,
                    s.ds if s.kind == StepKind.MOVE else 0.0,
                    s.x if start else NAN,
                    s.y if start else NAN,
                    s.alpha_deg if start else NAN,
                )
            )
        return Steps(msg.run, steps)
    if isinstance(msg, Reject):
        return Reject(msg.run, msg.seq, msg.code, "", msg.board)
    return msg


def sample_steps(run: int, first: int, count: int) -> Steps:
    """A batch of plausible steps (values on the CAN grid), a start step first when first=0."""
    steps = []
    for seq in range(first, first + count):
        if seq == 0:
            steps.append(Step(0, StepKind.START, 0, Direction.NONE, 0.0, 0.0, -2.0, 4.0, 120.0))
        else:
            pose = (seq * 0.25, -seq * 0.125, seq * 7.0 % 360.0)
            if seq % 2:
                steps.append(
                    Step(
                        seq,
                        StepKind.ROTATE,
                        1 + seq % 3,
                        Direction(1 + seq // 2 % 2),
                        44.96263,
                        0.0,
                        *pose,
                    )
                )
            else:
                steps.append(Step(seq, StepKind.MOVE, 1 + seq % 3, Direction.NONE, 0.0, 1.0, *pose))
    return Steps(run, steps)


class FaultyBus(can.interfaces.virtual.VirtualBus):
    """python-can's virtual bus with injected faults.

    ``refuse_after``: the bus accepts this many frames, then every ``send`` raises
    ``can.CanOperationError`` (for ``refusals`` tries, None: for ever); ``error_every``:
    every n-th received frame is preceded by an error frame.  In a subprocess the faults
    come from the environment (``PIEZOVIZ_FAULTY_REFUSE_AFTER``, ``..._REFUSALS``,
    ``..._ERROR_EVERY``), and :data:`FAULTY_PRELUDE` registers the bus as interface
    ``faulty``.
    """

    def __init__(
        self,
        channel: Any = None,
        *,
        refuse_after: int | None = None,
        refusals: int | None = None,
        error_every: int | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(channel, **kwargs)
        env = os.environ.get

        def setting(value: int | None, name: str) -> int | None:
            text = env(f"PIEZOVIZ_FAULTY_{name}")
            return value if value is not None or text is None else int(text)

        self.refuse_after = setting(refuse_after, "REFUSE_AFTER")
        self.refusals_left = setting(refusals, "REFUSALS")
        self.error_every = setting(error_every, "ERROR_EVERY")
        self.accepted = 0
        self.refused = 0
        self.received_frames = 0
        self.errors_injected = 0
        self._owed_error = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        refusing = self.refuse_after is not None and self.accepted >= self.refuse_after
        if refusing and (self.refusals_left is None or self.refusals_left > 0):
            if self.refusals_left is not None:
                self.refusals_left -= 1
            self.refused += 1
            raise can.CanOperationError("injected: transmit buffer full")
        super().send(msg, timeout)
        self.accepted += 1

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._owed_error:
            self._owed_error = False
            self.errors_injected += 1
            return can.Message(is_error_frame=True, arbitration_id=0, dlc=0), False
        msg, filtered = super()._recv_internal(timeout)
        if msg is not None and self.error_every:
            self.received_frames += 1
            if self.received_frames % self.error_every == 0:
                self._owed_error = True
        return msg, filtered


#: ``python -c FAULTY_PRELUDE ARGS...`` runs ``piezoviz ARGS...`` with ``--can-interface faulty``.
_TESTS: Final = str(Path(__file__).parent)
FAULTY_PRELUDE: Final = (
    f"import sys; sys.path.insert(0, {_TESTS!r}); import can, can.util, can.interfaces; "
    "can.interfaces.BACKENDS['faulty'] = ('transport_helpers', 'FaultyBus'); "
    "can.util.VALID_INTERFACES = can.util.VALID_INTERFACES | {'faulty'}; "
    "from piezoviz.cli import main; sys.exit(main(sys.argv[1:]))"
)
