"""``piezoviz stop`` during a long paced step: the board says at once how long its step in
progress has left, and the stop waits for it (saying so) instead of giving up at its
timeout; it returns the board's ``stopped`` answer at the step's end."""

from __future__ import annotations

import time

import pytest
from test_run_safety import bench, in_thread
from transport_helpers import TRANSPORTS

from piezoviz.bench import stream_plan
from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.commands.stop import stop_board
from planner import ExplicitCurve, plan
from transports.messages import Telemetry
from transports.protocol import Status


@pytest.mark.parametrize("kind", TRANSPORTS)
def test_a_stop_during_a_long_step_waits_for_its_announced_end(kind: str) -> None:
    path = plan(ExplicitCurve("0*x", x0=0, x_end=3), alpha_deg=0, ds=1.0)  # moves of 1 mm
    slow = BoardConfig(as_fast_as_possible=False, linear_speed_mm_s=0.5)  # 2 s each
    waits: list[Telemetry] = []
    with (
        bench(kind, "planner", "planner") as (board_end, planner, stopper),
        VirtualBoard(board_end, slow, record=True) as board,
    ):
        thread, _ = in_thread(stream_plan, path, planner)
        deadline = time.monotonic() + 20
        while board.status != Status.MOVING:  # inside the first move
            assert time.monotonic() < deadline, "the run never began"
            time.sleep(0.005)
        moving = board.last_seq
        # A stop that comes after the step's announcement: it never hears that one.
        while not isinstance(heard := stopper.recv(5.0), Telemetry) or heard.eta_s <= 0:
            assert heard is not None, "the long step was never announced"
        while stopper.recv(0.0) is not None:
            pass
        asked = time.monotonic()
        heartbeat, _ = stop_board(stopper, timeout=0.5, on_wait=waits.append)
        took = time.monotonic() - asked
        thread.join(20)
    assert heartbeat.status == Status.STOPPED
    assert heartbeat.seq == moving  # the step in progress completed, nothing after it
    assert len(waits) == 1, waits
    assert 0.0 < waits[0].eta_s <= 2.0 + 0.1
    assert took > 0.5  # beyond the timeout: the step's end was waited for
