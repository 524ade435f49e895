"""Crashes across processes: ``kill -9`` of a board or of a planner mid-run.

Over a zenoh router (both ends its clients) and over a python-can-remote bus.

A board restarted on its ``--state`` file continues where it was and the planner, which
paused while the board was gone, re-synchronises and finishes: every step executed
exactly once over both boards.  A planner killed mid-run is replaced by
``piezoviz run --resume``, which continues from the board's last step.
"""

from __future__ import annotations

import re
import struct
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from test_run_processes import PIEZOVIZ, Proc, can_remote_bus, spawn  # noqa: F401 - a fixture

from piezoviz.commands.run import free_port
from planner import ExplicitCurve, plan

pytestmark = pytest.mark.slow

#: A path of ~970 steps; a paced board takes ~1-2 s for it.
CURVE = ["--curve", "sin(x)", "--x0", "0", "--x-end", "40", "--ds", "0.1", "--alpha", "0"]
PACE = ["--speed", "3600", "50"]


def curve_steps() -> int:
    return len(plan(ExplicitCurve("sin(x)", x0=0, x_end=40), alpha_deg=0, ds=0.1))


def state_last_seq(path: Path) -> int:
    data = path.read_bytes() if path.exists() else b""
    if len(data) < 24:
        return -1
    last: int = struct.unpack_from("<q", data, 16)[0]
    return last


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def executed_counts(board_out: str) -> list[tuple[int, int, int]]:
    found = re.findall(r"run \S+: (\d+) executed, (\d+) duplicates, (\d+) rejected", board_out)
    return [(int(a), int(b), int(c)) for a, b, c in found]


@pytest.fixture(params=["zenoh", "can"])
def router(request: pytest.FixtureRequest, spawn: Callable[[list[str]], Proc]) -> list[str]:  # noqa: F811
    """The wire's options: clients of a zenoh router, or a python-can-remote bus."""
    if request.param == "can":
        url = can_remote_bus(spawn, "crash")
        return ["--transport", "can", "--can-interface", "remote", "--can-channel", url]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    spawn([*PIEZOVIZ, "router", "--listen", endpoint]).wait_for_line("router listening")
    return ["--transport", "zenoh", "--bench", "crash", "--mode", "client", "--connect", endpoint]


def test_a_board_killed_mid_run_and_restarted_on_its_state_executes_each_step_once(
    spawn: Callable[[list[str]], Proc],  # noqa: F811
    router: list[str],
    tmp_path: Path,
) -> None:
    n = curve_steps()
    state = tmp_path / "board.state"
    board = [*PIEZOVIZ, "board", *router, *PACE, "--state", str(state)]
    first = spawn(board)
    first.wait_for_line("ready")
    run = spawn([*PIEZOVIZ, "run", "--board", "external", "--board-timeout", "20", *CURVE, *router])
    wait_until(lambda: state_last_seq(state) >= n // 4, 30, "the board to get a quarter through")
    first.popen.kill()  # kill -9
    first.popen.wait(10)
    k = state_last_seq(state)
    assert 0 <= k < n - 1, "the run ended before the crash: pace the board slower"
    time.sleep(1.5)  # longer than CAN's heartbeat timeout (1 s): the planner sees the board gone
    second = spawn(board)
    second.wait_for_line("ready")
    code, out, err = run.finish(timeout=60)
    assert code == 0, err
    assert f"{n}/{n} steps acknowledged" in out
    assert "waiting up to" in err  # the planner paused while the board was gone
    diff = re.search(r"largest difference: (\S+) mm", out)
    assert diff is not None
    assert float(diff.group(1)) <= 1e-6
    _, board_out, _ = second.stop()
    [(executed, _duplicates, rejected)] = executed_counts(board_out)
    assert executed == n - 1 - k  # the rest, and nothing the first board had done
    assert rejected == 0


def test_a_planner_killed_mid_run_is_resumed_without_repeating_a_step(
    spawn: Callable[[list[str]], Proc],  # noqa: F811
    router: list[str],
    tmp_path: Path,
) -> None:
    n = curve_steps()
    state = tmp_path / "board.state"  # only to watch the board's progress
    board = spawn([*PIEZOVIZ, "board", *router, *PACE, "--state", str(state)])
    board.wait_for_line("ready")
    planner = spawn([*PIEZOVIZ, "run", "--board", "external", *CURVE, *router])
    wait_until(lambda: state_last_seq(state) >= n // 4, 30, "the board to get a quarter through")
    planner.popen.kill()
    planner.popen.wait(10)
    assert state_last_seq(state) < n - 1, "the run ended before the crash: pace the board slower"
    resumed = subprocess.run(
        [
            *PIEZOVIZ,
            "run",
            "--board",
            "external",
            "--resume",
            "--board-timeout",
            "20",
            *CURVE,
            *router,
        ],
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming run" in resumed.stderr
    match = re.search(r"(\d+)/(\d+) steps acknowledged", resumed.stdout)
    assert match is not None
    assert match.group(1) == match.group(2)
    code, board_out, board_err = board.stop()
    assert code == 0, board_err
    [(executed, _duplicates, rejected)] = executed_counts(board_out)
    assert executed == n  # one run, every step once
    assert rejected == 0
