"""The closed loop across processes: ``piezoviz board`` and ``piezoviz run --closed-loop``.

CAN: a python-can-remote server carries a virtual bus between a slipping board
process and the closed-loop planner.  zenoh: a board process killed (-9) in the
middle of a closed-loop run stops it with one line.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest
from process_helpers import STARTUP_S, Proc, can_remote_bus

from piezoviz.board import read_state
from piezoviz.ports import free_port
from planner import ExplicitCurve, plan

pytestmark = pytest.mark.slow

PIEZOVIZ = [sys.executable, "-m", "piezoviz"]
FIG5 = ["--curve", "(x + 4)*(x + 1)*(x - 1)*(x - 3)/14 + 0.5", "--x0", "-4", "--x-end", "3"]


@pytest.fixture
def start() -> Iterator[Callable[[list[str]], Proc]]:
    """Start processes; every one is stopped at the end of the test, whatever happens."""
    with ExitStack() as stack:

        def launch(argv: list[str]) -> Proc:
            proc = Proc(argv)
            stack.callback(proc.stop)
            return proc

        yield launch


def tracking_error(out: str) -> float:
    found = re.search(r"tracking error largest (\S+) mm", out)
    assert found is not None, out
    return float(found.group(1))


def test_closed_loop_with_a_slipping_board_process_on_a_can_bus(
    start: Callable[[list[str]], Proc],
) -> None:
    url = can_remote_bus(start, "pzcl")
    can = ["--transport", "can", "--can-interface", "remote", "--can-channel", url]
    board = start([*PIEZOVIZ, "board", *can, "--slip", "0.02", "--noise", "0.01", "--seed", "3"])
    board.wait_for_line("ready on can")
    ds = 0.05
    run = subprocess.run(
        [*PIEZOVIZ, "run", "--closed-loop", "--board", "external", *can, *FIG5,
         "--alpha", "30", "--ds", str(ds)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    # The closed loop's bound (the board's bounded noise) + the planned ε + CAN's pose resolution.
    planned = plan(ExplicitCurve(FIG5[1], -4, 3), alpha_deg=30, ds=ds).max_error
    assert tracking_error(run.stdout) <= 2 * (0.02 + 0.01) * ds + planned + 2e-6
    code, out, _ = board.stop()
    assert code == 0
    assert re.search(r"\d+ executed, 0 duplicates, 0 rejected", out), out


def test_a_board_killed_mid_run_stops_the_closed_loop_with_one_line(
    start: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    state = tmp_path / "board.state"
    board = start(
        [*PIEZOVIZ, "board", "--bench", "clk", "--listen", endpoint, "--speed", "90", "10",
         "--state", str(state)]
    )  # fmt: skip
    board.wait_for_line("ready on zenoh")
    run = start(
        [*PIEZOVIZ, "run", "--closed-loop", "--board", "external", "--bench", "clk",
         "--connect", endpoint, "--curve", "x**2", "--ds", "0.01"]
    )  # fmt: skip
    # The run is under way once the board has saved (before acknowledging) step 100.
    deadline = time.monotonic() + STARTUP_S
    while (saved := read_state(state)) is None or saved.last < 100:
        assert run.popen.poll() is None, run.finish()
        assert time.monotonic() < deadline, "the closed loop did not get going"
        time.sleep(0.02)
    board.popen.send_signal(signal.SIGKILL)
    code, _, err = run.finish(60)
    lines = [line for line in err.splitlines() if line.startswith("piezoviz:")]
    assert code == 1, err
    assert len(lines) == 1, err
    assert "is lost" in lines[0]
