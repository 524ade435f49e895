"""The bench across processes: router, board and planner as separate ``piezoviz`` processes.

zenoh: ``piezoviz router``, ``piezoviz board`` and ``piezoviz run --board external`` as three
processes over tcp/127.0.0.1 (both ends clients of the router).  CAN: a python-can-remote
server carries a virtual bus between a board process and a planner process.
Every process runs with a timeout and is killed when the test ends.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable

import pytest
from plan_helpers import fig5_plan, table1_plan
from process_helpers import (
    PIEZOVIZ,
    QUARTIC,
    Proc,
    can_remote_bus,
    check_exactly_once,
    run_external,
    spawn,
)

from piezoviz.ports import free_port

pytestmark = pytest.mark.slow
__all__ = ["spawn"]  # a fixture


@pytest.mark.parametrize(
    ("curve", "n"), [([], len(table1_plan())), (QUARTIC, len(fig5_plan()))], ids=["table1", "fig5"]
)
def test_router_board_and_planner_as_three_processes(
    spawn: Callable[[list[str]], Proc], curve: list[str], n: int
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = spawn([*PIEZOVIZ, "router", "--listen", endpoint])
    router.wait_for_line("router listening")
    client = ["--transport", "zenoh", "--bench", "three", "--mode", "client", "--connect", endpoint]
    board = spawn([*PIEZOVIZ, "board", *client])
    ready = f"board three ready on zenoh: client, connecting to {endpoint}\n"
    assert board.wait_for_line("ready") == ready
    run = run_external([*curve, *client])
    code, out, _ = board.stop()
    assert code == 0
    check_exactly_once(run, out, n)


def test_board_and_planner_as_two_processes_on_one_can_bus(
    spawn: Callable[[list[str]], Proc],
) -> None:
    url = can_remote_bus(spawn, "pz")
    can = [
        "--transport",
        "can",
        "--can-interface",
        "remote",
        "--can-channel",
        url,
    ]
    board = spawn([*PIEZOVIZ, "board", *can])
    board.wait_for_line("ready on can")
    run = run_external([*QUARTIC, *can])
    code, out, _ = board.stop()
    assert code == 0
    check_exactly_once(run, out, len(fig5_plan()))


def test_run_without_a_board_fails_after_the_board_timeout() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    run = subprocess.run(
        [*PIEZOVIZ, "run", "--board", "external", "--board-timeout", "0.5", "--listen", endpoint],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert run.returncode == 1
    assert run.stderr.strip().splitlines()[-1].startswith("piezoviz: no board on bench 'bench1'")
    assert "Traceback" not in run.stderr
    assert time.monotonic() - t0 < 30


def test_bad_run_options_are_one_line_and_exit_2() -> None:
    for bad in (["--window", "0"], ["--ack-timeout", "x"], ["--board", "maybe"], ["--slip", "2"]):
        run = subprocess.run(
            [*PIEZOVIZ, "run", *bad], capture_output=True, text=True, timeout=60, check=False
        )
        assert run.returncode == 2, bad
        assert len(run.stderr.strip().splitlines()) == 1, run.stderr


def last_line_of(code: str) -> str:
    """The last line ``code`` prints, run in a fresh interpreter (which must exit 0)."""
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


def test_a_command_imports_its_own_module_and_no_other_command() -> None:
    """``certs`` pulls in cryptography: a process running ``stop`` never pays for it."""
    code = (
        "import sys, piezoviz.cli;"
        "code = piezoviz.cli.main(['stop', '--no-such-option']);"
        "print(sorted(m for m in sys.modules if m.startswith('piezoviz.commands.')"
        " or m.split('.')[0] == 'cryptography')[:3])"
    )
    assert last_line_of(code) == "['piezoviz.commands.stop']"


def test_run_and_board_do_not_import_rerun_or_the_wires_until_used() -> None:
    code = (
        "import sys, piezoviz.commands.run, piezoviz.commands.board, piezoviz.cli;"
        "piezoviz.cli.main(['run', '--transport', 'loopback']);"
        "print(sorted(m for m in ('rerun', 'zenoh', 'can') if m in sys.modules))"
    )
    assert last_line_of(code) == "[]"
