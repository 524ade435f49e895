"""Test helpers for the transports: free ports, message comparison, the CAN wire's view."""

from __future__ import annotations

import math
import socket
from typing import Any

import msgspec

from transports.messages import (
    KIND_MOVE,
    KIND_ROTATE,
    KIND_START,
    Message,
    Reject,
    Step,
    Steps,
)

NAN = math.nan


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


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
            start = s.kind == KIND_START
            steps.append(
                Step(
                    s.seq,
                    s.kind,
                    s.actuator,
                    s.direction,
                    s.theta_deg if s.kind == KIND_ROTATE else 0.0,
                    s.ds if s.kind == KIND_MOVE else 0.0,
                    s.x if start else NAN,
                    s.y if start else NAN,
                    s.alpha_deg if start else NAN,
                )
            )
        return Steps(msg.run, steps)
    if isinstance(msg, Reject):
        return Reject(msg.run, msg.seq, msg.code, "")
    return msg


def sample_steps(run: int, first: int, count: int) -> Steps:
    """A batch of plausible steps (values on the CAN grid), a start step first when first=0."""
    steps = []
    for seq in range(first, first + count):
        if seq == 0:
            steps.append(Step(0, KIND_START, 0, 0, 0.0, 0.0, -2.0, 4.0, 120.0))
        else:
            pose = (seq * 0.25, -seq * 0.125, seq * 7.0 % 360.0)
            if seq % 2:
                steps.append(
                    Step(seq, KIND_ROTATE, 1 + seq % 3, 1 + seq // 2 % 2, 44.96263, 0.0, *pose)
                )
            else:
                steps.append(Step(seq, KIND_MOVE, 1 + seq % 3, 0, 0.0, 1.0, *pose))
    return Steps(run, steps)
