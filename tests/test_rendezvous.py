"""Processes on one machine find each other with no endpoint option (the default rendezvous).

Each test moves the rendezvous to a free port ($PIEZOVIZ_RENDEZVOUS) so that it
meets no other test's processes; what it checks is what the default
tcp/127.0.0.1:7447 does.  Boards of two benches share it; the process that holds
its port may die (kill -9) and the others still reach each other, and a new
process takes the port again.
"""

from __future__ import annotations

import re
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from process_helpers import PIEZOVIZ, Proc, check_exactly_once, run_external, spawn

from piezoviz.ports import free_port

__all__ = ["spawn"]  # a fixture
pytestmark = pytest.mark.slow  # processes meeting at the rendezvous

TABLE1_EVENTS = 19


@pytest.fixture
def meet(monkeypatch: pytest.MonkeyPatch) -> str:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    monkeypatch.setenv("PIEZOVIZ_RENDEZVOUS", endpoint)
    return endpoint


def _ready(board: Proc, bench: str, meet: str) -> str:
    line = board.wait_for_line("ready")
    own = r"tcp/127\.0\.0\.1:\d+"
    pattern = (
        rf"board {bench} ready on zenoh: peer, listening on {re.escape(meet)} "
        rf"\(the rendezvous, unless taken\) and ({own}), connecting to {re.escape(meet)} "
        r"\(the rendezvous\)\n"
    )
    found = re.fullmatch(pattern, line)
    assert found is not None, line
    assert found.group(1) != meet
    return found.group(1)


def _stop(bench: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*PIEZOVIZ, "stop", "--bench", bench, "--timeout", "10"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_a_board_and_a_planner_meet_with_no_endpoint_options(
    meet: str, spawn: Callable[[list[str]], Proc]
) -> None:
    board = spawn([*PIEZOVIZ, "board"])
    _ready(board, "bench1", meet)
    run = run_external([])
    stopped = _stop("bench1")
    assert stopped.returncode == 0, stopped.stderr
    assert stopped.stdout.startswith("bench bench1 stopped: board 0x")
    code, out, _ = board.stop()
    assert code == 0
    check_exactly_once(run, out, TABLE1_EVENTS)


def test_two_benches_share_the_rendezvous_and_outlive_the_process_that_held_it(
    meet: str, spawn: Callable[[list[str]], Proc]
) -> None:
    first = spawn([*PIEZOVIZ, "board", "--bench", "one"])  # takes the rendezvous's port
    _ready(first, "one", meet)
    second = spawn([*PIEZOVIZ, "board", "--bench", "two"])
    _ready(second, "two", meet)
    for bench in ("one", "two"):
        done = run_external(["--bench", bench])
        assert done.returncode == 0, done.stderr
        assert f"{TABLE1_EVENTS}/{TABLE1_EVENTS} events acknowledged" in done.stdout
    # Another board for a bench already served is refused, naming the one that serves it.
    again = subprocess.run(
        [*PIEZOVIZ, "board", "--bench", "two"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert again.returncode == 2
    assert "bench two is already served by board 0x" in again.stderr
    first.popen.kill()  # kill -9 the holder of the port
    first.finish()
    done = run_external(["--bench", "two"])  # takes the port now, or reaches `two` through it
    assert done.returncode == 0, done.stderr
    back = spawn([*PIEZOVIZ, "board", "--bench", "one"])
    _ready(back, "one", meet)
    for bench in ("one", "two"):
        done = run_external(["--bench", bench])
        assert done.returncode == 0, done.stderr
    for board in (second, back):
        code, _, _ = board.stop()
        assert code == 0


def test_a_monitor_of_every_bench_hears_both_with_no_endpoint_options(
    meet: str, spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    rrd = f"{tmp_path}/all.rrd"
    monitor = spawn([*PIEZOVIZ, "monitor", "--bench", "*", "--save", rrd])
    line = monitor.wait_for_line("monitoring bench", timeout=60)
    assert f"connecting to {meet} (the rendezvous)" in line
    boards = [spawn([*PIEZOVIZ, "board", "--bench", bench]) for bench in ("m1", "m2")]
    for board, bench in zip(boards, ("m1", "m2"), strict=True):
        _ready(board, bench, meet)
        done = run_external(["--bench", bench])
        assert done.returncode == 0, done.stderr
    code, out, err = monitor.stop(timeout=60)
    assert code == 0, err
    assert "from 2 bench(es): m1, m2" in out


def test_a_router_with_no_options_is_the_rendezvous(
    meet: str, spawn: Callable[[list[str]], Proc]
) -> None:
    router = spawn([*PIEZOVIZ, "router"])
    assert router.wait_for_line("router listening").startswith(f"router listening on {meet} ")
    board = spawn([*PIEZOVIZ, "board", "--bench", "via"])
    _ready(board, "via", meet)  # its own listen there fails (the router has it): not an error
    for mode in ("peer", "client"):
        done = run_external(["--bench", "via", "--mode", mode])
        assert done.returncode == 0, done.stderr
    code, _, _ = board.stop()
    assert code == 0


def test_conformance_finds_the_board_with_no_endpoint_options(
    meet: str, spawn: Callable[[list[str]], Proc]
) -> None:
    board = spawn([*PIEZOVIZ, "board", "--bench", "kit"])
    _ready(board, "kit", meet)
    done = subprocess.run(
        [*PIEZOVIZ, "conformance", "--bench", "kit"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    assert lines[1].startswith("over zenoh: peer, listening on ")
    assert lines[1].endswith(f"connecting to {meet} (the rendezvous)")
    assert re.fullmatch(r"\d+/\d+ checks passed", lines[-1])


def test_an_internal_run_never_reaches_a_board_at_the_rendezvous(
    meet: str, spawn: Callable[[list[str]], Proc]
) -> None:
    """`run` (its board in-process) on bench1 while a `piezoviz board` serves bench1 on the
    rendezvous: only the internal board moves; the other one hears nothing of it."""
    board = spawn([*PIEZOVIZ, "board"])
    _ready(board, "bench1", meet)
    done = subprocess.run(
        [*PIEZOVIZ, "run"], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    assert f"{TABLE1_EVENTS}/{TABLE1_EVENTS} events acknowledged" in done.stdout
    code, out, _ = board.stop()
    assert code == 0
    assert "executed" not in out  # no run reached it
    assert "bench time 0.000 s, 0 acks" in out


def test_a_monitor_says_on_its_terminal_a_board_up_whose_heartbeats_it_does_not_hear(
    meet: str, spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    """A board that holds its liveliness token and says nothing (what a monitor that zenoh
    has not linked to the board meets): the monitor warns at once, naming the bench and the
    board, and its summary says the board was never heard."""
    from transports.zenoh import ZenohTransport

    with ZenohTransport("mute", "board", listen=[meet], connect=[meet]) as board:
        board.claim_bench(0x5EED, 0.2, instance=9)  # its token, never a heartbeat
        monitor = spawn([*PIEZOVIZ, "monitor", "--bench", "mute", "--save", f"{tmp_path}/m.rrd"])
        said = monitor.wait_for_line("is up", timeout=60, stream="stderr")
        assert said.startswith("piezoviz monitor: warning: bench 'mute': board 0x00005eed is up ")
        assert "piezo/mute/board/00005eed/00000009" in said
        assert "none of its heartbeats reached this monitor" in said
        code, out, err = monitor.stop(timeout=60)
    assert code == 0, err
    assert "board 0x00005eed up but never heard" in out
