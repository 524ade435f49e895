"""The board a run is bound to: the first that answers it, until it falls silent."""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from piezoviz.runresult import RunResult
from transports.messages import (
    Ack,
    Heartbeat,
    Message,
    Reject,
    RunInfo,
    Steps,
    Stop,
    Sync,
    Telemetry,
)

__all__ = ["BOARD_SILENT_S", "BoardBinding"]

#: The board a run is bound to, silent this long while another board talks, is taken as
#: replaced (a crashed board restarted without its state file has a new id) (s).
BOARD_SILENT_S: Final = 0.5


class BoardBinding:
    """The board a run is bound to, and what the board side said.

    The first board that answers the run (an ack or a reject of it) binds it;
    another board's messages are counted (``RunResult.foreign``) and ignored,
    until the bound one has been silent for :data:`BOARD_SILENT_S` (a crashed
    board restarted without its state file has a new id): then the run binds
    to the one that talks.
    """

    def __init__(
        self, result: RunResult, run_id: int, bench: str, note: Callable[[str], None], now: float
    ) -> None:
        self.result, self.run_id, self.bench, self.note = result, run_id, bench, note
        self.heard_at = now  # when the board side last said anything
        self.bound_heard_at = now  # when the bound board last said anything
        self.other_run = 0  # the last other run the board was heard in
        self.accepted = False  # the board acknowledged something of this run

    def unbind(self) -> None:
        self.result.board_id = 0

    def admit(self, msg: Message, now: float) -> bool:
        """Whether ``msg`` is from the bound board (or binds it); notes who holds the board."""
        if isinstance(msg, Steps | Sync | Stop | RunInfo):  # a planner's: not the board's
            return True
        if msg.board and not self.bound(msg, now):
            return False
        if isinstance(msg, Ack | Telemetry | Heartbeat) and msg.run not in (0, self.run_id):
            self.other_run = msg.run
        self.heard_at = now
        return True

    def bound(self, msg: Ack | Reject | Telemetry | Heartbeat, now: float) -> bool:
        r = self.result
        if not r.board_id and isinstance(msg, Ack | Reject) and msg.run == self.run_id:
            r.board_id = msg.board  # bound to the board that answered first
        elif r.board_id and msg.board != r.board_id:
            if now - self.bound_heard_at < BOARD_SILENT_S:
                r.foreign += 1
                if r.foreign == 1:
                    self.note(
                        f"another board ({msg.board:#010x}) is on bench {self.bench}: ignoring "
                        f"it, this run is bound to board {r.board_id:#010x}"
                    )
                return False
            self.note(
                f"board {r.board_id:#010x} silent for {BOARD_SILENT_S:g} s: this run is "
                f"now bound to board {msg.board:#010x}"
            )
            r.board_id = 0 if not isinstance(msg, Ack | Reject) else msg.board
        if msg.board == r.board_id:
            self.bound_heard_at = now
        return True
