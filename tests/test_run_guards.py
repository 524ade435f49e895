"""The bench's guards across processes, over zenoh (a router) and CAN (python-can-remote):
Ctrl-C and SIGTERM of `piezoviz run` stop the board; `piezoviz stop`; a resume with another
plan refused, of a completed run a note and nothing sent; a second board refused; long paced
steps never resent; a killed planner's board stops within its bound.  In one process:
test_run_safety.py."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from process_helpers import (
    PIEZOVIZ,
    QUARTIC,
    SLOW,
    Proc,
    curve_steps,
    executed_counts,
    planned,
    planner_argv,
    refusals,
    router,
    spawn,
    start_board,
    state_last_seq,
    wait_for_fifth,
    wait_until,
    wait_until_still,
)

from piezoviz.board import read_state
from piezoviz.streaming import KEEPALIVE_S

#: One worker runs the module: its tests share a router (or bus server) of each wire.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("run_guards")]
__all__ = ["router", "spawn"]  # fixtures


def interruptible(argv: list[str]) -> subprocess.Popen[str]:
    """A child whose SIGINT is the default one (a background job ignores it otherwise)."""
    return subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509
    )


def run(argv: list[str], timeout: float = 90) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, check=False)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_run_stops_the_board_and_only_the_same_plan_resumes(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
    sig: signal.Signals,
) -> None:
    n = curve_steps()
    state = tmp_path / "board.state"
    board = start_board(spawn, router, state, *SLOW)
    planner = interruptible(planner_argv(router))
    wait_for_fifth(state, n, planner)
    planner.send_signal(sig)
    _, err = planner.communicate(timeout=20)
    assert planner.returncode == 130, err
    said = re.search(r"stopped the board of bench crash at step (\d+)", err)
    assert said is not None, err
    k = int(said.group(1))
    assert wait_until_still(state, quiet=1.0) == k  # nothing moved after the stop
    saved = read_state(state)
    assert saved is not None
    assert saved.stopped
    # Another plan is refused, one line naming both fingerprints, exit 2; nothing moves.
    other = run(planner_argv(router, "--resume", "--ds", "0.2"))
    assert other.returncode == 2, other.stderr
    (line,) = other.stderr.strip().splitlines()
    assert re.search(r"is of plan [0-9a-f]{16}, this plan is [0-9a-f]{16}", line), line
    assert state_last_seq(state) == k
    # A plain run of the same plan is a new run; a resume continues the stopped one.
    resumed = run(planner_argv(router, "--resume"))
    assert resumed.returncode == 0, resumed.stderr
    assert f"after step {k}" in resumed.stderr
    summary = planned(resumed.stdout)
    assert (summary.acknowledged, summary.steps) == (n - 1 - k, n - 1 - k)
    code, board_out, board_err = board.stop()
    assert code == 0, board_err
    [(executed, duplicates, rejected)] = executed_counts(board_out)
    print(f"\n{sig.name}: stopped at step {k}, resumed: {executed} executed, {duplicates} dup.")
    # Each step once, over both planners.  The run's only refusals are of the interrupted
    # planner's batches still on the way when its Stop arrived: refused `stopped`, never run.
    # (On CAN a half batch it left on the bus is dropped whole by the board's decoder.)
    assert executed == n, board_out
    assert rejected == refusals(board_out)[2], board_out


def test_a_resume_of_a_completed_run_says_so_and_sends_nothing(
    spawn: Callable[[list[str]], Proc], router: list[str], tmp_path: Path
) -> None:
    n = curve_steps()
    board = start_board(spawn, router, tmp_path / "board.state")
    first = run(planner_argv(router))
    assert first.returncode == 0, first.stderr
    again = run(planner_argv(router, "--resume"))
    assert again.returncode == 0, again.stderr
    assert f"is complete: the board has executed all {n} of its events" in again.stderr
    assert "resuming" not in again.stderr
    assert "nan" not in again.stdout, again.stdout
    assert "step→ack latency none (no step was acknowledged)" in again.stdout
    assert planned(again.stdout).sent == 0
    code, board_out, board_err = board.stop()
    assert code == 0, board_err
    [(executed, duplicates, rejected)] = executed_counts(board_out)
    assert (executed, duplicates, rejected) == (n, 0, 0)


def test_piezoviz_stop_halts_a_running_board_and_the_planner_says_so(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
) -> None:
    n = curve_steps()
    state = tmp_path / "board.state"
    # A quarter of SLOW's pace: the four fifths left outlast `piezoviz stop`'s start on a
    # loaded machine (at SLOW, a run once ended before its Stop came).
    board = start_board(spawn, router, state, "--speed", "225", "4")
    planner = spawn(planner_argv(router))
    wait_for_fifth(state, n, planner)
    stop = run([*PIEZOVIZ, "stop", *router], timeout=30)
    assert stop.returncode == 0, stop.stderr
    said = re.fullmatch(
        r"bench crash stopped: board 0x[0-9a-f]{8}, run 0x[0-9a-f]{8} at step (\d+), "
        r"pose x=\S+ y=\S+ α=\S+°\n",
        stop.stdout,
    )
    assert said is not None, stop.stdout
    k = int(said.group(1))
    code, _, err = planner.finish(timeout=30)
    assert code == 1
    assert f"was stopped at step {k}" in err
    assert wait_until_still(state, quiet=1.0) == k
    board_code, board_out, _ = board.stop()
    assert board_code == 0
    [(executed, _, _)] = executed_counts(board_out)
    assert executed == k + 1 < n


def test_a_stop_with_no_board_is_one_line_and_exit_1(router: list[str]) -> None:
    stop = run([*PIEZOVIZ, "stop", *router, "--timeout", "0.3"])
    assert stop.returncode == 1
    assert stop.stderr.strip().splitlines() == [
        "piezoviz: no board on bench 'crash' answered a Stop within 0.3 s; "
        "is `piezoviz board` running?"
    ]


def test_a_second_board_for_a_bench_refuses_to_start_naming_the_first(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
) -> None:
    first = start_board(spawn, router, tmp_path / "first.state")
    second = run([*PIEZOVIZ, "board", *router], timeout=30)
    assert second.returncode == 2
    (line,) = second.stderr.strip().splitlines()
    state = read_state(tmp_path / "first.state")
    assert state is not None
    assert f"{state.board_id:08x}" in line, line
    assert first.popen.poll() is None  # the first one serves on
    code, _, _ = first.stop()
    assert code == 0


def test_two_bench_names_on_one_can_node_second_board_says_set_can_node(
    spawn: Callable[[list[str]], Proc],
) -> None:
    from process_helpers import can_remote_bus

    url = can_remote_bus(spawn, "nodes")
    wire = ["--transport", "can", "--can-interface", "remote", "--can-channel", url]
    lab = spawn([*PIEZOVIZ, "board", *wire, "--bench", "lab1"])
    lab.wait_for_line("ready")
    rig = run([*PIEZOVIZ, "board", *wire, "--bench", "rig1"], timeout=30)
    assert rig.returncode == 2
    (line,) = rig.stderr.strip().splitlines()
    assert "CAN node 1 (bench rig1) is already served by board 0x" in line
    assert "--can-node" in line
    apart = spawn([*PIEZOVIZ, "board", *wire, "--bench", "rig1", "--can-node", "2"])
    assert (
        apart.wait_for_line("ready") == f"board rig1 ready on can: remote channel {url}, node 2\n"
    )


@pytest.mark.parametrize(
    "curve",  # each to x = -1: the parabola's first turn of ~45°, Fig. 5's first two of ~50°
    [["--curve", "x**2", "--ds", "0.01", "--x-end", "-1"], [*QUARTIC, "--x-end", "-1"]],
    ids=["parabola-ds0.01", "fig5"],
)
def test_a_fault_free_paced_run_with_long_steps_resends_nothing(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
    curve: list[str],
) -> None:
    """`piezoviz board --speed 45 5`: turns of ~1 s, longer than the 0.5 s ack timeout."""
    board = spawn([*PIEZOVIZ, "board", *router, "--speed", "45", "5"])  # the board
    board.wait_for_line("ready")
    done = run([*PIEZOVIZ, "run", "--board", "external", "--board-timeout", "20", *curve, *router])
    assert done.returncode == 0, done.stderr
    summary = planned(done.stdout)
    assert summary.acknowledged == summary.steps
    assert re.search(r", (\d+) step sends \(0 steps sent again in 0 go-backs\)", done.stdout), (
        done.stdout
    )
    code, board_out, _ = board.stop()
    assert code == 0
    [(executed, duplicates, rejected)] = executed_counts(board_out)
    print(f"\n{done.stdout.splitlines()[0]}")
    assert (executed, duplicates, rejected) == (summary.steps, 0, 0)


def test_a_killed_planners_board_stops_within_the_lease_and_a_step(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
) -> None:
    """kill -9 of the planner: the board executes for at most its lease (0.5 s here), the
    step in progress and one heartbeat slice after the planner's last word (a keep-alive
    every 0.25 s at most before the kill), then stops and executes nothing of its queue."""
    n = curve_steps()
    state = tmp_path / "board.state"
    board = start_board(spawn, router, state, *SLOW, "--lease", "0.5")
    planner = spawn(planner_argv(router))
    wait_for_fifth(state, n, planner)
    planner.popen.kill()
    killed = time.time()
    planner.popen.wait(10)
    wait_until(lambda: (s := read_state(state)) is not None and s.stopped, 10, "a stop")
    stopped_after = state.stat().st_mtime - killed  # the stop is the state's last save
    k = state_last_seq(state)
    time.sleep(0.5)
    assert state_last_seq(state) == k  # nothing more of the queue
    assert k < n - 1
    _, board_out, _ = board.stop()
    said = re.search(r"stopped at step (\d+): .*no word from its planner for (\S+) s", board_out)
    assert said is not None, board_out
    silent = float(said.group(2))
    longest_step = max(360.0 / 900.0, 0.1 / 16.0)  # the curve's steps at this pace, at most
    # After the planner's last word reached the board: the lease, the step in progress, one
    # heartbeat slice of the board's wait.  After the kill, also the keep-alive period (its
    # last word may precede the kill) and what was still in transit (a loaded machine).
    bound = 0.5 + longest_step + 0.2
    print(
        f"\nthe board stopped at step {k}, {silent:.2f} s after the planner's last word "
        f"reached it (bound {bound:.2f} s), {stopped_after:.2f} s after the kill"
    )
    assert int(said.group(1)) == k
    assert 0.5 <= silent <= bound + 0.1
    assert stopped_after <= bound + KEEPALIVE_S + 2.0


def test_sigterm_of_conformance_stops_the_board_and_exits_130() -> None:
    """SIGTERM is Ctrl-C for `piezoviz conformance` too (the one stop-on-signal helper)."""
    import sys

    from piezoviz.board import BoardConfig, VirtualBoard
    from piezoviz.ports import free_port
    from transports.protocol import NO_RUN
    from transports.zenoh import ZenohTransport

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    paced = BoardConfig(as_fast_as_possible=False, angular_speed_dps=10.0, linear_speed_mm_s=1.0)
    with (
        ZenohTransport("conf-term", "board", listen=[endpoint]) as board_end,
        VirtualBoard(board_end, paced) as board,
    ):
        argv = [sys.executable, "-m", "piezoviz", "conformance", "--bench", "conf-term",
                "--connect", endpoint, "--check", "in-order-acks"]  # fmt: skip
        kit = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert kit.stdout is not None
            assert kit.stdout.readline().startswith("conformance on bench conf-term")
            wait_until(lambda: board.run != NO_RUN, 20, "the conformance run to begin")
            kit.send_signal(signal.SIGTERM)
            _, err = kit.communicate(timeout=30)
        finally:
            kit.kill()
        wait_until(lambda: board.stopped_count > 0, 5, "the Stop to reach the board")
    assert kit.returncode == 130, err
    assert "Traceback" not in err
    assert board.stopped_count == 1
    assert board.last_seq < 6  # it halted in the middle of the batch


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_router_stops_cleanly_on_sigint_and_sigterm(sig: signal.Signals) -> None:
    from piezoviz.ports import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = interruptible([*PIEZOVIZ, "router", "--listen", endpoint])
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().startswith(f"router listening on {endpoint}")
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "router stopped" in err
    assert "Traceback" not in err
