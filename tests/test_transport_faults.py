"""Faults of the wire: a zenoh router restarted mid-run; CAN error frames; a CAN bus that
refuses frames.

Each test injects the fault and checks the counts: every step sent is acknowledged and
executed once (resends are re-acknowledged, never executed twice), and a wire that
cannot carry the run fails it with one clear message within a bound instead of hanging.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from test_run_crashes import CURVE, PACE, curve_steps, executed_counts, state_last_seq, wait_until
from test_run_processes import PIEZOVIZ, Proc, spawn  # noqa: F401 - a fixture
from transport_helpers import free_port


def run_counts(out: str) -> tuple[int, int, int, int]:
    """(acknowledged, steps, sent, resent) from a ``piezoviz run`` summary."""
    found = re.search(r"(\d+)/(\d+) steps acknowledged, (\d+) sent \((\d+) resent", out)
    assert found is not None, out
    acknowledged, steps, sent, resent = (int(g) for g in found.groups())
    return acknowledged, steps, sent, resent


# -- router restart ------------------------------------------------------------------------


@pytest.mark.slow
def test_a_router_killed_mid_run_and_restarted_on_its_port_loses_no_step(
    spawn: Callable[[list[str]], Proc],  # noqa: F811
    tmp_path: Path,
) -> None:
    n = curve_steps()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = [*PIEZOVIZ, "router", "--listen", endpoint]
    client = ["--transport", "zenoh", "--bench", "rr", "--mode", "client", "--connect", endpoint]
    first = spawn(router)
    first.wait_for_line("router listening")
    state = tmp_path / "board.state"  # only to watch the board's progress
    board = spawn([*PIEZOVIZ, "board", *client, *PACE, "--state", str(state)])
    board.wait_for_line("ready")
    run = spawn(
        [
            *PIEZOVIZ,
            "run",
            "--board",
            "external",
            "--board-timeout",
            "20",
            *CURVE,
            *client,
            "--window",
            "16",
            "--batch",
            "8",
        ]
    )
    wait_until(lambda: state_last_seq(state) >= n // 5, 30, "the board to get a fifth through")
    first.popen.kill()  # kill -9 of the router: both clients lose it at once
    first.popen.wait(10)
    at_kill = state_last_seq(state)
    assert at_kill < n - 1, "the run ended before the router went: pace the board slower"
    time.sleep(0.3)
    spawn(router).wait_for_line("router listening")  # the same port again
    code, out, err = run.finish(timeout=60)
    assert code == 0, err
    acknowledged, steps, sent, resent = run_counts(out)
    assert (acknowledged, steps) == (n, n)
    assert sent == n + resent  # every transmission is a first send or a counted resend
    assert "board lost" in err  # the planner saw the router go (the board's token went with it)
    diff = re.search(r"largest difference: (\S+) mm", out)
    assert diff is not None
    assert float(diff.group(1)) <= 1e-6
    board_code, board_out, board_err = board.stop()
    assert board_code == 0, board_err
    [(executed, duplicates, rejected)] = executed_counts(board_out)
    assert executed == n  # lost = 0, and no step executed twice
    assert rejected == 0
    assert duplicates <= resent  # a resent step is re-acknowledged, not executed


def test_zenoh_sessions_reconnect_promptly_unless_the_config_file_says_how(
    tmp_path: Path,
) -> None:
    import json

    from transports.zenoh import RECONNECT_RETRY, build_config

    for mode in ("client", "peer"):
        assert json.loads(build_config(mode=mode).get_json("connect/retry")) == RECONNECT_RETRY
    own = tmp_path / "own.json5"
    own.write_text("{connect: {retry: {period_init_ms: 2000, period_max_ms: 8000}}}")
    retry = json.loads(build_config(own, mode="client").get_json("connect/retry"))
    assert (retry["period_init_ms"], retry["period_max_ms"]) == (2000, 8000)
