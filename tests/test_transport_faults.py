"""Faults of the wire: a zenoh router restarted mid-run; CAN error frames; a CAN bus that
refuses frames.

Each test injects the fault and checks the counts: every step sent is acknowledged and
executed once (resends are re-acknowledged, never executed twice), and a wire that
cannot carry the run fails it with one clear message within a bound instead of hanging.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from plan_helpers import fig5_plan
from process_helpers import (
    CURVE,
    PACE,
    PIEZOVIZ,
    QUARTIC,
    Proc,
    curve_steps,
    executed_counts,
    spawn,  # noqa: F401 - a fixture
    state_last_seq,
    wait_for_fifth,
)
from transport_helpers import FAULTY_PRELUDE, FaultyBus, on_can, sample_steps

from piezoviz.ports import free_port
from transports.base import TransportError
from transports.can import CanTransport
from transports.canframes import FrameEncoder, node_of
from transports.messages import Ack


def run_counts(out: str) -> tuple[int, int, int, int]:
    """(acknowledged, steps, sent, resent) from a ``piezoviz run`` summary."""
    found = re.search(
        r"(\d+)/(\d+) events acknowledged, (\d+) step sends \((\d+) steps sent again", out
    )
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
    wait_for_fifth(state, n, run)
    first.popen.kill()  # kill -9 of the router: both clients lose it at once
    first.popen.wait(10)
    at_kill = state_last_seq(state)
    assert at_kill < n - 1, "the run ended before the router went: pace the board slower"
    run.wait_for_line("board lost", stream="stderr")  # the planner saw the router go ...
    spawn(router).wait_for_line("router listening")  # ... before it is back on the same port
    code, out, err = run.finish(timeout=60)
    assert code == 0, err
    acknowledged, steps, sent, resent = run_counts(out)
    assert (acknowledged, steps) == (n, n)
    assert sent == n + resent  # every transmission is a first send or a counted resend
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


# -- CAN bus faults --------------------------------------------------------------------------


def _channel(request: pytest.FixtureRequest) -> str:
    return f"faults-{request.node.name}"


def test_can_error_frames_are_counted_and_reported_not_decoded_nor_fatal(
    request: pytest.FixtureRequest, caplog: pytest.LogCaptureFixture
) -> None:
    channel = _channel(request)
    board_frames = FrameEncoder(node_of("bench1")).encode(Ack(7, 41, 1.0, 2.0, 30.0))
    error = can.Message(is_error_frame=True, arbitration_id=0, dlc=0)
    with (
        CanTransport("bench1", "planner", channel=channel) as planner,
        can.Bus(interface="virtual", channel=channel) as raw,
        caplog.at_level(logging.WARNING, logger="transports.can"),
    ):
        for _ in range(4):  # error frames before, inside and after one Ack's frames
            for arbitration_id, data in board_frames:
                raw.send(error)
                raw.send(
                    can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
                )
            raw.send(error)
            raw.send(error)
        got = [planner.recv(timeout=2.0) for _ in range(4)]
        assert got == [Ack(7, 41, 1.0, 2.0, 30.0)] * 4  # every Ack whole, none lost
        assert planner.recv(timeout=0.05) is None
        assert planner.error_frames == 4 * (len(board_frames) + 2)
        assert planner.rejected == 0
        assert planner.counts()["error_frames"] == planner.error_frames
    reports = [r.getMessage() for r in caplog.records if "error frame" in r.getMessage()]
    assert [m.split()[0] for m in reports] == ["1", "10"]  # the 1st, then every tenfold


def test_a_frame_the_bus_refuses_for_a_while_is_sent_once_when_it_takes_it(
    request: pytest.FixtureRequest,
) -> None:
    channel = _channel(request)
    bus = FaultyBus(channel, refuse_after=2, refusals=5)
    steps = sample_steps(3, 0, 4)
    with (
        CanTransport("bench1", "planner", bus=bus) as planner,
        CanTransport("bench1", "board", channel=channel) as board,
    ):
        planner.send(steps)
        assert board.recv(timeout=2.0) == on_can(steps)
        assert board.recv(timeout=0.3) is None  # nothing twice
        assert bus.refused == 5
        counts = planner.counts()
        assert (counts["refused_frames"], counts["send_retries"], counts["sent"]) == (1, 1, 1)
    bus.shutdown()


def test_a_bus_that_refuses_every_frame_fails_the_send_after_the_bound(
    request: pytest.FixtureRequest,
) -> None:
    bus = FaultyBus(_channel(request), refuse_after=0)
    with CanTransport("bench1", "planner", bus=bus, send_timeout=0.4) as planner:
        t0 = time.monotonic()
        with pytest.raises(TransportError, match=r"^CAN bus refuses frames: injected") as info:
            planner.send(sample_steps(1, 0, 2))
        waited = time.monotonic() - t0
        found = re.search(r"after (\d+) tries over ([\d.]+) s", str(info.value))
        assert found is not None, info.value
        tries, over = int(found.group(1)), float(found.group(2))
        assert tries == bus.refused
        assert 5 <= tries < 400  # back-off: more than a few tries, far fewer than a busy loop
        assert over == pytest.approx(0.4, abs=0.1)
        assert waited < 10  # bounded: never a hang
        assert planner.sent == 0
    bus.shutdown()


def test_a_virtual_bus_whose_listener_is_full_fails_the_send_instead_of_blocking(
    request: pytest.FixtureRequest,
) -> None:
    """python-can's own virtual bus blocks for ever on a full receiver without a timeout."""
    channel = _channel(request)
    with (
        can.Bus(interface="virtual", channel=channel, rx_queue_size=1),  # never reads
        CanTransport("bench1", "planner", channel=channel, send_timeout=0.3) as planner,
        pytest.raises(TransportError, match=r"CAN bus refuses frames: .* after \d+ tries"),
    ):
        planner.send(sample_steps(1, 0, 3))


def _faulty_run(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-c",
            FAULTY_PRELUDE,
            "run",
            "--transport",
            "can",
            "--can-interface",
            "faulty",
            "--can-channel",
            "faulty",
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env={**os.environ, **env},
    )


@pytest.mark.slow
def test_run_over_a_can_bus_with_error_frames_finishes_and_reports_them() -> None:
    run = _faulty_run({"PIEZOVIZ_FAULTY_ERROR_EVERY": "7"}, *QUARTIC)
    assert run.returncode == 0, run.stderr
    n = len(fig5_plan())
    acknowledged, steps, sent, resent = run_counts(run.stdout)
    assert (acknowledged, steps, sent, resent) == (n, n, n, 0)
    assert "error frame(s) on the CAN bus" in run.stderr
    assert "Traceback" not in run.stderr


@pytest.mark.slow
def test_run_over_a_can_bus_that_stops_taking_frames_fails_with_one_clear_line() -> None:
    run = _faulty_run(
        {"PIEZOVIZ_FAULTY_REFUSE_AFTER": "40"}, "--ds", "0.05", "--can-send-timeout", "0.5"
    )
    assert run.returncode == 1, run.stderr
    assert "Traceback" not in run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert re.match(
        r"piezoviz: transport error: CAN bus refuses frames: injected: transmit buffer full "
        r".* after \d+ tries over 0\.5 s",
        last,
    ), run.stderr
