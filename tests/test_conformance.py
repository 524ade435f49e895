"""``piezoviz conformance``: the virtual board passes every check, broken boards fail theirs.

The virtual board is checked over zenoh (the command, in this process, against a
board thread), over CAN in one process (the library) and over CAN across processes
(python-can-remote: ``piezoviz board`` and ``piezoviz conformance`` as two
processes).  Each broken board is a few lines over the virtual board and fails at
the check named for its fault.
"""

from __future__ import annotations

import math
import re
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import msgspec
import pytest
from can_remote_helpers import remote_server
from cli_helpers import assert_usage_error
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from process_helpers import PIEZOVIZ, STARTUP_S, Proc

from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.board.physics import motion
from piezoviz.cli import main
from piezoviz.conformance import (
    CHECKS,
    MAX_RUN_STEPS,
    Outcome,
    Settings,
    describe_motion,
    probe_poses,
    probe_steps,
    run_checks,
)
from piezoviz.conformance_garbage import can_garbage
from piezoviz.ports import free_port
from transports.can import CanTransport
from transports.messages import Ack, Message, Step, Steps, Stop, Sync
from transports.protocol import NO_RUN, Status, StepKind
from transports.zenoh import ZenohTransport

NAMES = [name for name, _ in CHECKS]
#: The checks in this process share two cores with other jobs, which stall a thread for
#: more than the 0.6 s a planner allows between heartbeats now and then: 1 s here (a board
#: that never heartbeats, or every 2 s, still fails).
LOADED = Settings(heartbeat_lost_s=1.0)
LOADED_ARGS = ["--max-silence", "1"]
_LINE = re.compile(r"^(pass|FAIL)  (\S+) +(.+)$")


# -- broken boards: each a few lines over the virtual board ---------------------------------
class AcksBeforeExecuting(VirtualBoard):
    """Acknowledges a batch as soon as it arrives, with the pose from before it."""

    def _execute(self, run: int, steps: list[Step]) -> None:
        self.transport.send(Ack(run, steps[-1].seq, *self.pose))
        super()._execute(run, steps)


class ExecutesResentStepsTwice(VirtualBoard):
    """Takes a batch that begins at or before its last step as new steps."""

    def _execute(self, run: int, steps: list[Step]) -> None:
        if steps[0].seq <= self.last_seq and steps[0].kind != StepKind.START:
            self._robot.last = steps[0].seq - 1
        super()._execute(run, steps)


class IgnoresStop(VirtualBoard):
    """Takes a Stop for nothing."""

    def handle(self, msg: Message) -> None:
        if not isinstance(msg, Stop):
            super().handle(msg)


class ForgetsItsId(VirtualBoard):
    """Draws a new board id for every heartbeat (as two boards on one bench would look)."""

    def heartbeat(self, status: Status | None = None) -> None:
        self.board_id = secrets.randbelow(0xFFFF_FFFF) + 1
        super().heartbeat(status)


class NeverHeartbeats(VirtualBoard):
    """Answers everything, but never says it is alive."""

    def heartbeat(self, status: Status | None = None) -> None:
        pass


class TakesEveryResume(VirtualBoard):
    """Takes a resume of a run even while its planner drives it (as if it took it over)."""

    def _on_sync(self, msg: Sync) -> None:
        super()._on_sync(msgspec.structs.replace(msg, take_over=True) if msg.resume else msg)


class AcksAResumeBeforeSayingStopped(VirtualBoard):
    """Takes a resume, but sends its stopped heartbeat after the resume's ack."""

    in_resume = False
    deferred = 0

    def _on_sync(self, msg: Sync) -> None:
        self.in_resume = msg.resume
        try:
            super()._on_sync(msg)
        finally:
            self.in_resume = False
        while self.deferred:
            self.deferred -= 1
            super().heartbeat(Status.STOPPED)

    def heartbeat(self, status: Status | None = None) -> None:
        if self.in_resume and status == Status.STOPPED:
            self.deferred += 1
            return
        super().heartbeat(status)


@contextmanager
def can_bench(board: type[VirtualBoard], channel: str) -> Iterator[CanTransport]:
    """A planner endpoint on an in-process CAN bus with ``board`` serving bench lab7."""
    with (
        CanTransport("lab7", "board", channel=channel) as board_end,
        board(board_end),
        CanTransport("lab7", "planner", channel=channel) as planner,
    ):
        yield planner


def failed(outcomes: list[Outcome]) -> dict[str, str]:
    return {o.name: o.seen for o in outcomes if not o.passed}


def parse_report(stdout: str) -> dict[str, tuple[bool, str]]:
    """The check lines of ``piezoviz conformance``'s output: name -> (passed, seen)."""
    checks = {}
    for line in stdout.splitlines():
        found = _LINE.match(line)
        if found is not None:
            checks[found[2]] = (found[1] == "pass", found[3])
    return checks


# -- the kit's own motion ---------------------------------------------------------------------
@settings(max_examples=examples(200), deadline=None)
@given(
    actuators=st.integers(1, 15),
    turn=st.floats(0.01, 90.0),
    move=st.floats(0.001, 10.0),
    origin=st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-720, 720)),
)
def test_the_kits_expected_poses_are_the_boards_kinematics(
    actuators: int, turn: float, move: float, origin: tuple[float, float, float]
) -> None:
    """The poses the checks expect (computed in the kit) are those the virtual board's
    physics integrates from the kit's steps; and the motion stays within what
    describe_motion announces."""
    kit = Settings(actuators=actuators, turn_deg=turn, move_mm=move, origin=origin)
    integrate = motion(actuators, 90.0, 10.0)
    steps = probe_steps(kit, 0, MAX_RUN_STEPS)
    x, y, a = origin
    for step, want in zip(steps, probe_poses(kit, MAX_RUN_STEPS), strict=True):
        if step.kind == StepKind.START:
            x, y, a = step.x, step.y, step.alpha_deg % 360.0
        else:
            x, y, a, _ = integrate([step], x, y, a, 0.0)
        assert math.hypot(x - want[0], y - want[1]) < 1e-9
        assert min((a - want[2]) % 360.0, (want[2] - a) % 360.0) < 1e-9
    reach = float(re.search(r"at most (\S+) mm", describe_motion(kit, "b"))[1])  # type: ignore[index]
    assert all(math.hypot(p[0] - origin[0], p[1] - origin[1]) <= reach * (1 + 1e-9)
               for p in probe_poses(kit, MAX_RUN_STEPS))  # fmt: skip
    assert max(s.ds for s in steps) == move
    assert max(s.theta_deg for s in steps) == turn


# -- the virtual board passes -----------------------------------------------------------------
@pytest.mark.slow
def test_the_virtual_board_passes_over_can_in_one_process() -> None:
    with can_bench(VirtualBoard, "conf-ok") as planner:
        outcomes = run_checks(planner, LOADED, garbage=can_garbage(planner))
    assert [o.name for o in outcomes] == NAMES
    assert failed(outcomes) == {}
    assert "garbage frames on node 7" in outcomes[NAMES.index("garbage-survived")].seen


@pytest.mark.slow
def test_a_paced_board_stops_within_one_step_and_passes_everything() -> None:
    paced = BoardConfig(as_fast_as_possible=False, angular_speed_dps=45.0, linear_speed_mm_s=5.0)
    with (
        CanTransport("lab7", "board", channel="conf-paced") as board_end,
        VirtualBoard(board_end, paced) as board,
        CanTransport("lab7", "planner", channel="conf-paced") as planner,
    ):
        outcomes = run_checks(planner, LOADED, garbage=can_garbage(planner))
    assert failed(outcomes) == {}
    seen = outcomes[NAMES.index("stop-within-one-step")].seen
    found = re.search(r"when step (\d+) was reported: stopped after step (\d+)", seen)
    assert found is not None, seen
    reported, halted = int(found[1]), int(found[2])
    assert 3 <= reported <= halted <= reported + 2
    assert halted < 8, seen  # the batch (3..8, ~0.4 s) was cut short
    assert board.stopped_count >= 1


@pytest.mark.slow
def test_the_virtual_board_passes_over_zenoh(capsys: pytest.CaptureFixture[str]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        ZenohTransport("conf-z", "board", listen=[endpoint]) as board_end,
        VirtualBoard(board_end) as board,
    ):
        code = main(["conformance", "--bench", "conf-z", "--connect", endpoint, *LOADED_ARGS])
    out = capsys.readouterr().out
    assert code == 0, out
    lines = out.splitlines()
    assert lines[0].startswith(f"conformance on bench conf-z: {len(NAMES)} checks")  # said first
    assert "at most 0.108 mm" in lines[0]  # 0.10746 rounded up: never understated
    report = parse_report(out)
    assert list(report) == NAMES
    assert all(passed for passed, _ in report.values()), out
    assert (
        "garbage payloads on piezo/conf-z/step, 5 on piezo/conf-z/stop"
        in report["garbage-survived"][1]
    )
    assert lines[-1] == f"{len(NAMES)}/{len(NAMES)} checks passed"
    assert board.transport.rejected >= 212  # all the garbage reached the board, was counted


@pytest.mark.slow
def test_the_virtual_board_passes_over_can_across_processes() -> None:
    with remote_server(free_port()) as url:
        wire = ["--transport", "can", "--can-interface", "remote", "--can-channel", url]
        board = Proc([*PIEZOVIZ, "board", "--bench", "lab7", *wire])
        try:
            board.wait_for_line("ready")
            kit = Proc([*PIEZOVIZ, "conformance", "--bench", "lab7", *wire, *LOADED_ARGS])
            code, out, err = kit.finish(120)
        finally:
            board.stop()
    assert code == 0, out + err
    report = parse_report(out)
    assert list(report) == NAMES
    assert all(passed for passed, _ in report.values()), out


# -- broken boards fail at their check ------------------------------------------------------
#: The checks a broken board fails besides its own because they look at its fault too: the
#: handshake of a resume is a heartbeat (it travels in order with the acks; telemetry does not).
ALSO_FAILS: dict[type[VirtualBoard], set[str]] = {NeverHeartbeats: {"resume-handshake"}}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("board", "check", "says"),
    [
        (AcksBeforeExecuting, "in-order-acks", "acknowledged before it was executed"),
        (ExecutesResentStepsTwice, "idempotent-resend", "steps 3..4 sent again"),
        (NeverHeartbeats, "heartbeat", "0 board heartbeat(s)"),
        (IgnoresStop, "stop-within-one-step", "no word of status stopped"),
        (ForgetsItsId, "one-board-id", "board ids on one bench"),
        (TakesEveryResume, "held", "two planners would drive one run"),
        (AcksAResumeBeforeSayingStopped, "resume-handshake", "before a heartbeat said stopped"),
    ],
    ids=lambda v: v.__name__ if isinstance(v, type) else None,
)
def test_a_broken_board_fails_at_its_check(
    board: type[VirtualBoard], check: str, says: str
) -> None:
    with can_bench(board, f"conf-{board.__name__}") as planner:
        outcomes = run_checks(planner, LOADED, garbage=can_garbage(planner))
    fails = failed(outcomes)
    assert check in fails, fails
    assert says in fails[check]
    # the first failure is the fault's own check; the checks that do not look at it pass
    assert next(name for name in NAMES if name in fails) == check
    assert "heartbeat" in fails or board is not NeverHeartbeats
    assert {"unknown-run-refused"} & set(fails) == set()
    if board is not AcksBeforeExecuting:  # its acks lie about the pose in every check
        assert set(fails) == {check} | ALSO_FAILS.get(board, set())


#: ``piezoviz ARGS`` with Ctrl-C as in a terminal (a background job of a non-interactive
#: shell, as the test runner may be, ignores SIGINT, and a child inherits that).
WITH_SIGINT = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from piezoviz.cli import main; sys.exit(main(sys.argv[1:]))"
)


@pytest.mark.slow
def test_ctrl_c_stops_the_board_and_exits_130() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    paced = BoardConfig(as_fast_as_possible=False, angular_speed_dps=10.0, linear_speed_mm_s=1.0)
    with (
        ZenohTransport("conf-int", "board", listen=[endpoint]) as board_end,
        VirtualBoard(board_end, paced) as board,
    ):
        argv = [sys.executable, "-c", WITH_SIGINT, "conformance", "--bench", "conf-int",
                "--connect", endpoint, "--check", "in-order-acks"]  # fmt: skip
        kit = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert kit.stdout is not None
            assert kit.stdout.readline().startswith("conformance on bench conf-int")
            deadline = time.monotonic() + STARTUP_S
            while board.run == NO_RUN:  # its first run began: the robot is moving (~1 s)
                assert time.monotonic() < deadline, "the conformance run never began"
                time.sleep(0.01)
            kit.send_signal(signal.SIGINT)
            _, err = kit.communicate(timeout=30)
        finally:
            kit.kill()
        deadline = time.monotonic() + 5
        while board.stopped_count == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert kit.returncode == 130, err
    assert "interrupted" in err
    assert "Traceback" not in err
    assert board.stopped_count == 1  # the Stop reached the board
    assert board.last_seq < 6  # it halted in the middle of the batch


def test_the_command_with_no_board_on_zenoh_says_so_in_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """No liveliness token on the bench: one line, exit 1, no motion announced as failed
    check by check (ten FAIL lines over 20 s before)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    code = main(["conformance", "--bench", "conf-none", "--listen", endpoint,
                 "--reply-timeout", "0.5"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 1
    assert "FAIL" not in captured.out
    (line,) = captured.err.strip().splitlines()
    assert line.startswith("piezoviz: conformance: no board answers on bench conf-none within")


def test_the_command_exits_1_and_names_the_failed_check(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # A board that never heartbeats, behind the command over zenoh.
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        ZenohTransport("conf-m", "board", listen=[endpoint]) as board_end,
        NeverHeartbeats(board_end),
    ):
        code = main(["conformance", "--bench", "conf-m", "--connect", endpoint,
                     "--check", "heartbeat", "--check", "gap-refused"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 1
    report = parse_report(captured.out)
    assert list(report) == ["heartbeat", "gap-refused"]
    assert report["heartbeat"][0] is False
    assert report["gap-refused"][0] is True
    assert captured.out.splitlines()[-1] == "1/2 checks passed; failed: heartbeat"
    assert captured.err.strip().splitlines() == [
        "piezoviz conformance: the board on bench conf-m failed heartbeat"
    ]


def test_a_bench_held_by_another_run_fails_and_says_why() -> None:
    with (
        can_bench(VirtualBoard, "conf-held") as planner,
        CanTransport("lab7", "planner", channel="conf-held") as other,
    ):
        other.send(Steps(42, probe_steps(Settings(), 0, 2)))  # holds the board for 2 s
        outcomes = run_checks(planner, Settings(reply_s=0.5), only=["in-order-acks"])
    assert len(outcomes) == 1
    assert not outcomes[0].passed
    assert "refused as busy at step 0: another run holds the board" in outcomes[0].seen


@pytest.mark.slow
def test_no_board_fails_every_check_without_hanging() -> None:
    with CanTransport("lab9", "planner", channel="conf-none") as planner:
        settings = Settings(reply_s=0.2, settle_s=0.05, listen_s=0.3)
        outcomes = run_checks(planner, settings, garbage=can_garbage(planner))
    assert [o.name for o in outcomes if not o.passed] == NAMES
    silence = ("no ack", "0 board heartbeat", "got nothing", "the board said nothing")
    assert all(any(words in o.seen for words in silence) for o in outcomes), outcomes
    assert "no board is heard on the bench" in outcomes[NAMES.index("in-order-acks")].seen


@pytest.mark.parametrize(
    "argv",
    [
        ["conformance", "--transport", "loopback"],
        ["conformance", "--bench", "*"],
        ["conformance", "--check", "nonsense"],
        ["conformance", "--turn", "0"],
        ["conformance", "--turn", "91"],
        ["conformance", "--move", "-1"],
        ["conformance", "--actuators", "16"],
        ["conformance", "--reply-timeout", "nan"],
        ["conformance", "--tolerance", "0.01"],
        ["conformance", "--tolerance", "0", "1"],
    ],
    ids=" ".join,
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert_usage_error(argv, capsys)
