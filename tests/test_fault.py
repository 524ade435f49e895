"""A board in fault: a state file that cannot be saved stops the board and the planner.

The board acknowledges nothing it could not record, says ``fault`` on the wire and
executes nothing more; the planner (open or closed loop) stops at once naming the
fault, not after its board timeout; ``piezoviz board`` exits 1 with one line that
says why and where it stopped.
"""

from __future__ import annotations

import errno
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from plan_helpers import QUARTIC as QUARTIC_CURVE
from plan_helpers import fig5_plan
from process_helpers import PIEZOVIZ, QUARTIC, Proc, spawn

from piezoviz.board import BoardConfig, BoardFaultError, StateFile, VirtualBoard, read_state
from piezoviz.board.state import SavedState
from piezoviz.closedloop import run_closed_loop
from piezoviz.flow import FlowControl, plan_steps
from piezoviz.ports import free_port
from piezoviz.runresult import BenchError
from piezoviz.streaming import stream_plan
from planner.closedloop import ClosedLoop
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Heartbeat, Message, Steps
from transports.protocol import Status

__all__ = ["spawn"]  # a fixture

#: The step after which every save fails.
FULL_AFTER = 10


@pytest.fixture
def saved(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Every save of a state file fails once the board is past step FULL_AFTER (a full
    disk); the last step of each save that succeeded is listed."""
    done: list[int] = []
    save = StateFile.save

    def save_until_full(self: StateFile, state: SavedState) -> None:
        if state.last > FULL_AFTER:
            raise OSError(errno.ENOSPC, "No space left on device")
        save(self, state)
        done.append(state.last)

    monkeypatch.setattr(StateFile, "save", save_until_full)
    return done


def test_a_state_file_that_cannot_be_saved_stops_the_board_and_the_planner(
    tmp_path: Path, saved: list[int]
) -> None:
    path = tmp_path / "board.state"
    plan = fig5_plan()
    heard: list[Message] = []
    with (
        LoopbackTransport("f1", "board", channel="fault") as board_end,
        LoopbackTransport("f1", "planner", channel="fault") as planner,
        VirtualBoard(board_end, state_file=path) as board,
    ):
        with pytest.raises(BenchError, match="reports a fault after step") as failed:
            stream_plan(
                plan, planner, FlowControl(batch=4, board_timeout=30.0), observer=heard.append
            )
        assert board.status == Status.FAULT
        assert board.fault == f"cannot save the board state file {path}: No space left on device"
    result = failed.value.result
    assert result is not None
    last_saved = max(saved)
    assert last_saved <= FULL_AFTER < len(plan) - 1
    acked = max(m.seq for m in heard if isinstance(m, Ack))
    assert acked <= last_saved  # nothing acknowledged that was not recorded
    assert result.acknowledged == acked + 1
    state = read_state(path)
    assert state is not None
    assert state.last == last_saved  # the last good record stands


def test_the_closed_loop_stops_at_once_on_a_board_in_fault(
    tmp_path: Path, saved: list[int]
) -> None:
    loop = ClosedLoop(QUARTIC_CURVE, alpha_deg=30, ds=0.2)
    with (
        LoopbackTransport("f3", "board", channel="fault-cl") as board_end,
        LoopbackTransport("f3", "planner", channel="fault-cl") as planner,
        VirtualBoard(board_end, state_file=tmp_path / "board.state") as board,
    ):
        with pytest.raises(BenchError, match="reports a fault"):
            run_closed_loop(loop, planner, FlowControl(board_timeout=30.0))
        assert board.status == Status.FAULT
    assert max(saved) <= FULL_AFTER


@pytest.mark.slow
def test_piezoviz_board_in_fault_exits_1_saying_why_and_the_run_says_fault(
    tmp_path: Path, spawn: Callable[[list[str]], Proc]
) -> None:
    """Across processes over zenoh: the board's last heartbeat reaches the planner."""
    path = tmp_path / "board.state"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    failing_board = (
        "import errno, sys\n"
        "from piezoviz.board import StateFile\n"
        "from piezoviz.cli import main\n"
        "save = StateFile.save\n"
        "def save_until_full(self, state):\n"
        f"    if state.last > {FULL_AFTER}:\n"
        "        raise OSError(errno.ENOSPC, 'No space left on device')\n"
        "    save(self, state)\n"
        "StateFile.save = save_until_full\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    board = spawn(
        [
            sys.executable,
            "-c",
            failing_board,
            "board",
            "--bench",
            "f2",
            "--listen",
            endpoint,
            "--state",
            str(path),
        ]
    )
    board.wait_for_line("ready")
    run = subprocess.run(
        [
            *PIEZOVIZ,
            "run",
            "--board",
            "external",
            "--bench",
            "f2",
            "--connect",
            endpoint,
            "--board-timeout",
            "30",
            "--batch",
            "4",
            *QUARTIC,
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert run.returncode == 1
    assert "reports a fault after step" in run.stderr.strip().splitlines()[-1], run.stderr
    assert "Traceback" not in run.stderr
    code, _, err = board.finish(timeout=30)
    assert code == 1
    last = err.strip().splitlines()[-1]
    said = re.fullmatch(
        rf"piezoviz: cannot save the board state file {re.escape(str(path))}: "
        r"No space left on device; the board stopped in fault after step (\d+)",
        last,
    )
    assert said is not None, err
    assert int(said.group(1)) > FULL_AFTER  # where the robot is: beyond the last record
    state = read_state(path)
    assert state is not None
    assert state.last <= FULL_AFTER
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "config",
    [
        BoardConfig(as_fast_as_possible=False, angular_speed_dps=3600.0, linear_speed_mm_s=200.0),
        BoardConfig(ack_every=3),
        BoardConfig(),
    ],
    ids=["paced", "ack-every", "fast"],
)
def test_a_board_in_fault_tells_one_count_and_one_pose(
    tmp_path: Path, saved: list[int], config: BoardConfig
) -> None:
    """What the board counts as executed, the step it says it stopped after, the pose it
    reports and the state file agree: the step whose record failed is not executed."""
    path = tmp_path / "board.state"
    plan = fig5_plan()
    run = 0x77
    wire = LoopbackTransport("f4", "board", channel="fault-count")
    board = VirtualBoard(wire, config, state_file=path)
    sent = LoopbackTransport("f4", "planner", channel="fault-count")
    heard = LoopbackTransport("f4", "monitor", channel="fault-count")
    with wire, sent, heard:
        with pytest.raises(BoardFaultError):  # past FULL_AFTER, inside one batch
            board.handle(Steps(run, plan_steps(plan)[:32]))
        said = []
        while (msg := heard.recv(0.0)) is not None:
            said.append(msg)
    board.close_state()
    (beat,) = [m for m in said if isinstance(m, Heartbeat) and m.status == Status.FAULT]
    state = read_state(path)
    assert state is not None
    last = board.last_seq
    assert board.counts[run].executed == last + 1  # steps 0..last, each once
    assert beat.seq == last
    if config.as_fast_as_possible:  # recorded at its acks: the file is at the last good one
        assert state.last == max(saved) <= last
    else:  # recorded as each step begins: the step whose record failed was not executed
        assert state.last == last == FULL_AFTER
        assert (state.x, state.y, state.alpha) == tuple(board.pose)
