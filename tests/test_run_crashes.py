"""Crashes across processes: ``kill -9`` of a board or of a planner mid-run, two planners.

Over a zenoh router (both ends its clients) and over a python-can-remote bus.

* A board killed mid-run and restarted on its ``--state`` file continues where it was;
  the planner notices the board gone (zenoh liveliness at once, CAN's heartbeat timeout
  of 1 s), pauses and says so, then re-synchronises and finishes: every step executed
  exactly once over both boards.  (Without ``--state`` the new board is placed at the
  planner's last ack and repeats what the dead board executed after it: at-least-once;
  that is what the state file is for, see :mod:`piezoviz.board`.)
* A planner killed mid-run leaves the board at the step it has; ``piezoviz run
  --resume`` continues from the board's last step without repeating one.
* One controller per bench: a second planner on a busy board is refused at once,
  nothing of it executed; a killed planner's lease expires and a new run is accepted.

Each test prints its counts (``pytest -s`` shows them): sent, acknowledged, executed,
resent, lost, duplicated — lost and duplicated are asserted 0.  No test asserts a time:
every wait has a deadline, and what is timed is printed.
"""

from __future__ import annotations

import re
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from process_helpers import (
    PACE,
    SLOW,
    STARTUP_S,
    Planned,
    Proc,
    curve_steps,
    executed_counts,
    held,
    planned,
    planner_argv,
    refusals,
    release,
    router,
    spawn,
    start_board,
    state_last_seq,
    wait_until,
    wait_until_still,
)

#: One worker runs the module: its tests share a router (or bus server) of each wire.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("run_crashes")]
__all__ = ["router", "spawn"]  # fixtures


def check_counts(
    test: str, n: int, runs: list[Planned], executed: list[tuple[int, int]], *extra: str
) -> None:
    """Print and check a fault test's counts.

    ``runs``: the planners' summaries; ``executed``: the inclusive ranges of steps each
    board executed, in order.  Lost = steps of 0..n-1 that no board executed; duplicated
    = executions beyond one per step.
    """
    done = [s for lo, hi in executed for s in range(lo, hi + 1)]
    lost = len(set(range(n)) - set(done))
    duplicated = len(done) - len(set(done))
    sent = sum(r.sent for r in runs)
    resent = sum(r.resent for r in runs)
    acknowledged = sum(r.acknowledged for r in runs)
    print(
        f"\n{test}: {n} steps, sent {sent}, acknowledged {acknowledged}, executed "
        f"{len(done)}, resent {resent}, lost {lost}, duplicated {duplicated}",
        *extra,
    )
    assert all(r.sent == r.acknowledged + r.resent for r in runs), runs
    assert (lost, duplicated) == (0, 0)
    assert done == list(range(n))  # in order


def largest_difference(out: str) -> float:
    diff = re.search(r"largest difference: (\S+) mm, (\S+)°", out)
    assert diff is not None, out
    return max(float(diff.group(1)), float(diff.group(2)))


def run_to_end(argv: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, capture_output=True, text=True, timeout=90, check=False)


def test_a_board_killed_mid_run_and_restarted_on_its_state_executes_each_step_once(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
) -> None:
    n = curve_steps()
    state = tmp_path / "board.state"
    first = start_board(spawn, router, state, *PACE)
    run = spawn(planner_argv(router))
    wait_until(
        lambda: state_last_seq(state) >= n // 4, STARTUP_S, "the board to get a quarter through"
    )
    first.popen.kill()  # kill -9
    killed_at = time.monotonic()
    first.popen.wait(10)
    k = state_last_seq(state)  # the first board executed 0..k (the state records each step)
    assert 0 <= k < n - 1, "the run ended before the crash: pace the board slower"
    run.wait_for_line(r"board lost: waiting up to", timeout=10, stream="stderr")  # it pauses
    noticed = time.monotonic() - killed_at
    second = start_board(spawn, router, state, *PACE)
    run.wait_for_line(r"board on 'crash' is up", timeout=10, stream="stderr")
    code, out, err = run.finish(timeout=60)
    assert code == 0, err
    assert largest_difference(out) <= 1e-6  # the final pose is the plan's
    _, board_out, _ = second.stop()
    [(executed, duplicates, rejected)] = executed_counts(board_out)
    assert rejected == 0
    summary = planned(out)
    assert (summary.acknowledged, summary.steps) == (n, n)
    check_counts(
        "board killed", n, [summary], [(0, k), (k + 1, k + executed)],
        f"(killed after step {k}, noticed in {noticed:.2f} s, the new board re-acknowledged "
        f"{duplicates} resent steps)",
    )  # fmt: skip


def test_a_planner_killed_mid_run_is_resumed_without_repeating_a_step(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
) -> None:
    n = curve_steps()
    state = tmp_path / "board.state"  # only to watch the board's progress
    board = start_board(spawn, router, state, *PACE)
    planner = spawn(planner_argv(router, "--window", "100"))
    wait_until(
        lambda: state_last_seq(state) >= n // 4, STARTUP_S, "the board to get a quarter through"
    )
    planner.popen.kill()
    planner.popen.wait(10)
    k = wait_until_still(state)  # the board stops at the step it has
    assert k < n - 1, "the run ended before the crash: pace the board slower"
    resumed = run_to_end(planner_argv(router, "--resume"))
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming run 0x" in resumed.stderr
    assert f"after step {k}" in resumed.stderr
    summary = planned(resumed.stdout)
    assert (summary.acknowledged, summary.steps) == (n - 1 - k, n - 1 - k)
    assert largest_difference(resumed.stdout) <= 1e-6
    code, board_out, board_err = board.stop()
    assert code == 0, board_err
    [(executed, _duplicates, rejected)] = executed_counts(board_out)  # one run
    # A resume within the dead planner's lease (its last word was at most a lease ago; a
    # loaded machine starts the new planner fast or slow) is refused `held` and asked
    # again until the lease is over: those refusals are the run's only ones.
    held = refusals(board_out)[1]
    assert rejected == held, board_out
    assert not held or "is driven by another planner right now" in resumed.stderr
    check_counts(
        "planner killed, resumed", n, [summary], [(0, executed - 1)],
        f"(killed after step {k}; the resumed planner sent the {n - 1 - k} steps left, "
        f"its resume refused {held} time(s) while the dead planner's lease lasted)",
    )  # fmt: skip


# -- one controller per bench ------------------------------------------------------------------
BUSY = re.compile(
    r"^piezoviz: bench crash is busy: run (0x[0-9a-f]{8}) is in progress; wait for it or stop it$"
)


def refused_as_busy(run: subprocess.CompletedProcess[str]) -> str:
    """The run the refused planner names; it failed at once with one line, exit 1."""
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert "Traceback" not in run.stderr
    match = BUSY.match(run.stderr.strip().splitlines()[-1])
    assert match is not None, run.stderr
    assert "events acknowledged" not in run.stdout  # nothing of it was done
    # It fails at the first refusal; on a loaded machine that may come after an ack
    # timeout and a resend of its one batch, so the resends are shown, not asserted.
    print(f"\nrefused as busy after {run.stderr.count('resending')} resend(s)", end="")
    return match.group(1)


def test_two_planners_at_once_on_one_board_one_finishes_the_other_is_refused(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
) -> None:
    n = curve_steps()
    state = tmp_path / "board.state"  # only to watch the board's progress
    board = start_board(spawn, router, state, *SLOW)
    second = held(spawn, planner_argv(router))  # started before: it asks while the first runs
    first = spawn(planner_argv(router))
    wait_until(lambda: state_last_seq(state) >= 10, STARTUP_S, "the first run to start")
    release(second)
    # (had the first run ended already, it would have run)
    holder = refused_as_busy(subprocess.CompletedProcess(second.argv, *second.finish(timeout=90)))
    code, out, err = first.finish(timeout=60)
    assert code == 0, err
    summary = planned(out)
    assert summary.run == holder
    assert (summary.acknowledged, summary.steps) == (n, n)
    _, board_out, _ = board.stop()
    # one run: not one step of the refused run was executed
    [(executed, _duplicates, rejected)] = executed_counts(board_out)
    if router[1] == "zenoh":
        assert rejected == 0, board_out
    else:
        # On CAN both planners are the bench's one node and their frames can interleave on
        # the bus: a batch that met the other's frames is dropped whole by the board (its
        # BATCH_END does not match; never executed) and sent again, and the board refuses the
        # batches behind it as a gap meanwhile.  Each step of the one run once: checked below.
        print(f"\n{rejected} gap refusal(s) behind batches whose frames interleaved", end="")
    busy, _, _ = refusals(board_out)
    assert busy >= 1
    check_counts(
        "two planners", n, [summary], [(0, executed - 1)],
        f"(the second planner refused {busy} time(s), none of its steps executed)",
    )  # fmt: skip


def test_after_a_planner_is_killed_its_lease_expires_and_a_new_run_is_accepted(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    tmp_path: Path,
) -> None:
    n = curve_steps()
    lease = 4.0  # longer than a started planner takes to ask, on a loaded machine
    state = tmp_path / "board.state"
    board = start_board(spawn, router, state, *PACE, "--lease", str(lease))
    second = held(spawn, planner_argv(router))  # started before, to ask within the lease
    first = spawn(planner_argv(router, "--window", "100"))
    wait_until(
        lambda: state_last_seq(state) >= n // 4, STARTUP_S, "the board to get a quarter through"
    )
    first.popen.kill()  # kill -9: the planner says nothing more
    killed = time.monotonic()
    first.popen.wait(10)
    release(second)
    second.wait_for_line("is busy", timeout=60, stream="stderr")
    refused = time.monotonic()
    refused_as_busy(subprocess.CompletedProcess(second.argv, *second.finish(timeout=60)))
    assert refused < killed + lease, "the refusal came after the lease: not a test of it"
    k = wait_until_still(state)
    # The dead planner's last word came before the kill: its lease is over by kill + lease
    # (0.5 s for what was in transit); the refusal above came within it.
    time.sleep(max(0.0, killed + lease + 0.5 - time.monotonic()))
    accepted = run_to_end(planner_argv(router))
    assert accepted.returncode == 0, accepted.stderr
    summary = planned(accepted.stdout)
    assert (summary.acknowledged, summary.steps) == (n, n)
    assert largest_difference(accepted.stdout) <= 1e-6
    _, board_out, _ = board.stop()
    (killed, _, killed_rejected), (new, _, new_rejected) = executed_counts(board_out)
    assert killed == k + 1 < n  # the dead planner's run stopped where its steps ended
    assert (killed_rejected, new_rejected) == (0, 0)
    assert refusals(board_out)[0] >= 1
    check_counts(
        "lease expired", n, [summary], [(0, new - 1)],
        f"(the killed run stopped after step {k}; one run refused while its lease lasted)",
    )  # fmt: skip
