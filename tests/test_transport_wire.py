"""The transports on real wires: garbage on the wire, CAN captures, python-can-remote,
SocketCAN, the zenoh router, process exit, and the shared command-line options."""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import zenoh
from can_remote_helpers import remote_server
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from process_helpers import Proc
from transport_helpers import close_enough, on_can, sample_steps

from piezoviz.cli import main
from piezoviz.options.transport import add_transport_arguments, transport_from_args
from piezoviz.ports import free_port
from transports import TransportError
from transports.can import CanTransport, af_can_available
from transports.canframes import FRAME_ID_MASK, FrameDecoder
from transports.codec import MessageCodec
from transports.messages import Ack, Heartbeat, Message, Reject, Steps, Sync, Telemetry
from transports.protocol import RejectCode, Role, Status
from transports.zenoh import ZenohTransport, newest_of

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


@pytest.fixture(autouse=True)
def _nothing_left_open() -> Iterator[None]:
    """After each test: no zenoh transport open, no test CAN channel with a bus on it."""
    from can.interfaces import virtual

    from transports.zenoh import _OPEN

    yield
    assert not list(_OPEN), "a zenoh transport was left open"
    left = [c for c in virtual.channels if str(c).startswith("piezo-test-")]
    assert not left, f"CAN buses left open on {left}"


def _wait_line(proc: subprocess.Popen[str], needle: str, timeout: float = 15.0) -> str:
    """The first line of ``proc``'s stdout containing ``needle`` (a reader thread, a timeout)."""
    found: list[str] = []
    done = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            if needle in line:
                found.append(line)
                break
        done.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    if not done.wait(timeout):
        proc.kill()
    reader.join(timeout=5)
    assert found, f"{proc.args!r} never printed {needle!r}"
    return found[0]


@pytest.fixture
def router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "piezoviz", "router", "--listen", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        line = _wait_line(proc, "router listening on")
        assert endpoint in line
        yield endpoint
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            assert proc.wait(timeout=10) == 0
        finally:
            proc.kill()
            proc.communicate(timeout=5)


# -- zenoh -----------------------------------------------------------------------
def test_zenoh_garbage_is_counted_and_the_board_keeps_working() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ZenohTransport("bench3", "board", listen=[endpoint]) as board:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("connect/endpoints", f'["{endpoint}"]')
        config.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        with zenoh.open(config) as session:
            codec = MessageCodec()
            key = "piezo/bench3/step"
            deadline = time.monotonic() + 10
            while board.recv(timeout=0.05) is None:  # wait for the route
                assert time.monotonic() < deadline
                session.put(key, codec.encode(Sync(0, -1, 0.0, 0.0, 0.0)))
            while board.recv(timeout=0.1) is not None:
                pass
            rejected = board.rejected
            garbage = [b"", b"\x00", b"\x93\xa5steps", b"not msgpack at all", b"\xc1" * 64]
            for payload in garbage:
                session.put(key, payload)
            session.put(key, codec.encode(Ack(1, 1, 0.0, 0.0, 0.0)))  # right payload, wrong key
            steps = sample_steps(4, 0, 8)
            session.put(key, codec.encode(steps))
            assert board.recv(timeout=5) == steps
            assert board.rejected - rejected == len(garbage) + 1


CODEC = MessageCodec()


def _report(key: str, msg: Message) -> tuple[str, bytes]:
    return (f"piezo/{key}/{'telemetry' if isinstance(msg, Telemetry) else 'ack'}",
            CODEC.encode(msg))  # fmt: skip


def _tel(seq: int) -> Telemetry:
    return Telemetry(1, seq, 0.0, float(seq), 0.0, 0.0, 1, [0.0, 0.0, 0.0], Status.MOVING)


reports = st.lists(
    st.tuples(
        st.sampled_from(["a", "b"]),
        st.integers(0, 3),
        st.integers(0, 1000),
    ),
    max_size=40,
)


@given(reports)
def test_a_newest_only_monitor_keeps_each_keys_newest_ack_and_telemetry_and_the_rest(
    drawn: list[tuple[str, int, int]],
) -> None:
    def report(k: int, n: int) -> Message:
        if k == 0:
            return Ack(1, n, 0.0, 0.0, 0.0)
        if k == 1:
            return _tel(n)
        if k == 2:
            return Heartbeat(Role.BOARD, Status.MOVING, 1, n)
        return Reject(1, n, RejectCode.GAP, "x")

    items = [_report(bench, report(k, n)) for bench, k, n in drawn]
    said = [(key, type(CODEC.decode(payload))) for key, payload in items]
    expected = [
        item
        for k, item in enumerate(items)
        if said[k][1] not in (Ack, Telemetry) or said[k] not in said[k + 1 :]
    ]
    assert newest_of(items) == expected


def test_a_newest_only_monitor_hears_every_benchs_last_ack_and_every_heartbeat() -> None:
    """Of a burst of acks, the monitor may let the older go, never the newest, nor the
    last heartbeat; what it passes on keeps its order."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        ZenohTransport("*", Role.MONITOR, listen=[endpoint], newest_only=True) as ear,
        ZenohTransport("na", Role.BOARD, connect=[endpoint]) as board,
    ):
        deadline = time.monotonic() + 10
        while ear.recv(timeout=0.05) is None:  # the route
            assert time.monotonic() < deadline
            board.send(Heartbeat(Role.BOARD, Status.IDLE, 1, -1))
        while ear.recv(timeout=0.2) is not None:
            pass
        for n in range(2000):
            board.send(Ack(1, n, 0.0, 0.0, 0.0))
            if n % 100 == 99:
                board.send(Heartbeat(Role.BOARD, Status.MOVING, 1, n))
        heard: list[Message] = []
        while not any(isinstance(m, Ack) and m.seq == 1999 for m in heard):
            got = ear.recv(timeout=10)
            assert got is not None, "the newest ack never came"
            heard.append(got)
        while (late := ear.recv(timeout=0.5)) is not None:
            heard.append(late)
        acks = [m.seq for m in heard if isinstance(m, Ack)]
        assert acks == sorted(acks)
        beats = [m.seq for m in heard if isinstance(m, Heartbeat) and m.status == Status.MOVING]
        assert beats == sorted(beats)
        assert beats[-1] == 1999


def test_a_sibling_that_only_sends_watches_no_board() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        ZenohTransport("*", Role.MONITOR, listen=[endpoint]) as ear,
        ear.sibling("na", Role.PLANNER, listens=False) as sender,
        ear.sibling("na", Role.PLANNER) as planner,
    ):
        assert (sender.peer_alive(), sender.boards_up(), sender.serving_boards()) == (
            None, None, None)  # fmt: skip
        assert planner.peer_alive() is False
        with pytest.raises(TransportError, match="only a monitor"):
            ZenohTransport("na", Role.PLANNER, listen=[endpoint], newest_only=True)


def test_two_threads_asking_for_one_streams_publisher_declare_it_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A lab readies a bench's Stop on one thread while another sends it: one publisher."""
    from transports.messages import Stop

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ZenohTransport("bench4", "planner", listen=[endpoint]) as planner:
        declare = planner._session.declare_publisher
        declared: list[object] = []
        other: list[threading.Thread] = []

        def slow_declare(*args: Any, **kwargs: Any) -> Any:
            if not other:  # the first declaration: the second thread asks while it runs
                other.append(threading.Thread(target=planner.ready_to_send, args=(Stop,)))
                other[0].start()
                other[0].join(0.5)  # it waits for this declaration (or, unlocked, declares)
            publisher = declare(*args, **kwargs)
            declared.append(publisher)
            return publisher

        monkeypatch.setattr(planner, "_session", _Declaring(planner._session, slow_declare))
        planner.ready_to_send(Stop)
        other[0].join(10)
        assert len(declared) == 1
        assert planner._publisher(Stop) is declared[0]


class _Declaring:
    """A zenoh session whose ``declare_publisher`` is another function."""

    def __init__(self, session: zenoh.Session, declare: Any) -> None:
        self._session, self.declare_publisher = session, declare

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)


def test_zenoh_close_keeps_the_session_linger_seconds_after_the_last_put() -> None:
    """A session closed right after its last put can lose it for a slow subscriber behind
    a router (see transports.zenoh): close waits ``linger`` s after the last put."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(TransportError, match="linger must be >= 0"):
        ZenohTransport("bench1", "planner", connect=[endpoint], linger=-1.0)
    with ZenohTransport("bench1", "board", listen=[endpoint]) as board:
        planner = ZenohTransport("bench1", "planner", connect=[endpoint], linger=0.3)
        try:
            planner.send(sample_steps(1, 0, 4))
        finally:
            start = time.monotonic()
            planner.close()
            waited = time.monotonic() - start
        assert waited >= 0.25  # a lower bound: the wait is a sleep, load only lengthens it
        assert board.sent == 0


_BURST = """
import sys
from transport_helpers import sample_steps
from transports.zenoh import ZenohTransport
planners = [ZenohTransport(f"b{k}", "planner", mode="client", connect=[sys.argv[1]])
            for k in range(4)]
for planner in planners:  # wait for the monitor's subscription to reach this session
    while planner.sent < 1:
        planner.send(sample_steps(0, 0, 1))
print("ready", flush=True)
sys.stdin.readline()
for i in range(int(sys.argv[2])):
    for planner in planners:
        planner.send(sample_steps(1, 64 * i, 64))
for planner in planners:
    planner.close()  # at once, as a planner does after its last ack
print("closed", flush=True)
"""


@pytest.mark.slow
def test_a_busy_monitor_behind_the_router_gets_a_burst_put_just_before_close(
    router: str,
) -> None:
    batches = 300
    with ZenohTransport("*", "monitor", mode="client", connect=[router]) as monitor:
        proc = subprocess.Popen(
            [sys.executable, "-c", _BURST, router, str(batches)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env={**ENV, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'tests'}"},
        )
        try:
            assert _wait_line(proc, "ready")
            assert proc.stdin is not None
            proc.stdin.write("go\n")
            proc.stdin.flush()
            got: dict[str, int] = {}
            deadline = time.monotonic() + 30
            while sum(got.values()) < 4 * batches and time.monotonic() < deadline:
                heard = monitor.recv_from(timeout=0.5)
                if heard is not None and isinstance(heard[1], Steps) and heard[1].run == 1:
                    got[heard[0]] = got.get(heard[0], 0) + 1
                    busy = time.perf_counter() + 0.0005  # a monitor busy logging, GIL held
                    while time.perf_counter() < busy:
                        pass
            assert proc.wait(30) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    assert got == {f"b{k}": batches for k in range(4)}


def test_zenoh_client_without_router_is_a_clear_error() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(TransportError, match=f"no zenoh router at {endpoint}.*piezoviz router"):
        ZenohTransport("bench1", "planner", mode="client", connect=[endpoint])


@pytest.mark.slow
def test_router_carries_a_bench_between_clients(router: str) -> None:
    with (
        ZenohTransport("bench1", "board", mode="client", connect=[router]) as board,
        ZenohTransport("bench1", "planner", mode="client", connect=[router]) as planner,
    ):
        deadline = time.monotonic() + 10
        while not planner.peer_alive():
            assert time.monotonic() < deadline, "the board's token never reached the planner"
            time.sleep(0.02)
        steps = sample_steps(2, 0, 32)
        deadline = time.monotonic() + 10
        got = None
        while got is None:  # the subscription may still be on its way to the router
            assert time.monotonic() < deadline
            planner.send(steps)
            got = board.recv(timeout=0.2)
        assert got == steps
        board.send(Ack(2, 31, 1.0, 2.0, 3.0))
        assert planner.recv(timeout=5) == Ack(2, 31, 1.0, 2.0, 3.0)


OPEN_AND_EXIT = """
import sys
from transports.zenoh import ZenohTransport
from transports.protocol import RejectCode, Role, Status
board = ZenohTransport("bench1", "board", listen=[sys.argv[1]])
planner = ZenohTransport("bench1", "planner", connect=[sys.argv[1]])
print("open")
"""


@pytest.mark.slow
def test_a_process_that_leaves_zenoh_open_still_exits() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = Proc([sys.executable, "-c", OPEN_AND_EXIT, endpoint])
    try:
        proc.wait_for_line("^open$")  # the sessions are open; the interpreter exits next
        code, out, err = proc.finish(timeout=30)  # a hang at exit is killed: code -9
    finally:
        proc.stop()
    assert code == 0, err
    assert out.strip() == "open"


def test_multicast_scouting_stays_off_even_with_a_config_file(tmp_path: Path) -> None:
    from transports.zenoh import build_config

    plain = tmp_path / "plain.json5"
    plain.write_text("{ // a comment\n  mode: 'peer' }\n")
    assert build_config(plain).get_json("scouting/multicast/enabled") == "false"
    assert build_config(plain).get_json("listen/endpoints") == '["tcp/127.0.0.1:0"]'
    opt_in = tmp_path / "multicast.json5"
    opt_in.write_text("{ scouting: { multicast: { enabled: true } } }")
    assert build_config(opt_in).get_json("scouting/multicast/enabled") == "true"
    assert build_config().get_json("scouting/multicast/enabled") == "false"
    client = build_config(mode="client")
    assert client.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'


# -- CAN -------------------------------------------------------------------------
@pytest.fixture
def channel() -> str:
    return f"piezo-test-{uuid.uuid4().hex[:8]}"


@settings(
    max_examples=examples(30),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    st.lists(
        st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans()),
        min_size=1,
        max_size=20,
    )
)
def test_can_garbage_frames_reach_the_board_counted(
    channel: str, frames: list[tuple[int, bytes, bool]]
) -> None:
    with (
        CanTransport("bench5", "board", channel=channel) as board,
        CanTransport("bench5", "planner", channel=channel) as planner,
        can.Bus(interface="virtual", channel=channel) as raw,
    ):
        for arbitration_id, data, extended in frames:
            raw.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended))
        steps = sample_steps(4, 0, 8)
        planner.send(steps)
        expected = on_can(steps)
        deadline = time.monotonic() + 5
        while not close_enough(board.recv(timeout=0.5), expected):  # the board keeps working
            assert time.monotonic() < deadline, "the steps never arrived after the garbage"


def test_can_unknown_ids_are_counted_by_the_transport(channel: str) -> None:
    with (
        CanTransport("bench5", "board", channel=channel) as board,
        can.Bus(interface="virtual", channel=channel) as raw,
    ):
        for arbitration_id in (0x385, 0x405, 0x3C5):  # node 5, functions the DBC lacks
            raw.send(
                can.Message(arbitration_id=arbitration_id, data=bytes(8), is_extended_id=False)
            )
        raw.send(can.Message(arbitration_id=0x105, data=bytes(3), is_extended_id=False))  # short
        assert board.recv(timeout=0.3) is None
        assert board.rejected == 4


def test_can_refuses_out_of_range_before_sending(channel: str) -> None:
    with (
        CanTransport("bench5", "planner", channel=channel) as planner,
        CanTransport("bench5", "board", channel=channel) as board,
    ):
        with pytest.raises(TransportError, match=r"PLAN_POSE\.x"):
            planner.send(Sync(1, -1, 1e4, 0.0, 0.0))
        assert board.recv(timeout=0.2) is None  # not even the SYNC frame went out
        assert planner.sent == 0


SUFFIXES = [".log", ".asc", ".blf"]


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_can_capture_reads_back_into_the_messages_sent(
    tmp_path: Path, channel: str, suffix: str
) -> None:
    capture = tmp_path / f"run{suffix}"
    channel += "-12345678"  # digits that make no channel number of a .blf/.asc capture
    planner_msgs: list[Message] = [Sync(7, -1, -2.0, 4.0, 120.0)]
    planner_msgs += [sample_steps(7, first, 16) for first in range(0, 64, 16)]
    board_msgs: list[Message] = [
        Ack(7, 63, 1.5, -2.25, 120.0),
        Telemetry(7, 63, 0.5, 1.5, -2.25, 120.0, 2, [0.0, 100.0, 0.0], Status.MOVING),
        Reject(7, 64, RejectCode.GAP, "ignored on CAN"),
        Heartbeat(Role.BOARD, Status.IDLE, 7, 63),
    ]
    with (
        CanTransport("bench2", "planner", channel=channel, log=capture) as planner,
        CanTransport("bench2", "board", channel=channel) as board,
    ):
        for msg in planner_msgs:
            planner.send(msg)
        for _ in planner_msgs:
            assert board.recv(timeout=2) is not None
        for msg in board_msgs:
            board.send(msg)
        for _ in board_msgs:
            assert planner.recv(timeout=2) is not None
    decoder = FrameDecoder(2)
    decoded: list[Message] = []
    with can.LogReader(str(capture)) as reader:
        for frame in reader:
            decoded += [m for _, m in decoder.feed(frame.arbitration_id, frame.data)]
    assert decoder.rejected == 0
    expected = [on_can(m) for m in planner_msgs + board_msgs]
    assert len(decoded) == len(expected)
    for got, want in zip(decoded, expected, strict=True):
        assert close_enough(got, want), (got, want)


@pytest.mark.slow
def test_cantools_decodes_a_candump_capture(tmp_path: Path, channel: str) -> None:
    capture = tmp_path / "run.log"
    with (
        CanTransport("bench2", "planner", channel=channel, log=capture) as planner,
        CanTransport("bench2", "board", channel=channel) as board,
    ):
        planner.send(sample_steps(1, 0, 3))
        assert board.recv(timeout=2) is not None
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "cantools",
            "decode",
            "--frame-id-mask",
            hex(FRAME_ID_MASK),
            str(ROOT / "transports" / "piezo.dbc"),
        ],
        input=capture.read_text(),
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    for name in ("BATCH(", "STEP(", "PLAN_POSE(", "value: 44.9626", "value: 1.0"):
        assert name in done.stdout


@pytest.mark.slow
def test_can_across_a_python_can_remote_server() -> None:
    with remote_server(free_port()) as url:
        board = CanTransport("bench1", "board", interface="remote", channel=url)
        with board, CanTransport("bench1", "planner", interface="remote", channel=url) as planner:
            board.send(Heartbeat(Role.BOARD, Status.IDLE, 0, -1))
            assert planner.recv(timeout=5) == Heartbeat(Role.BOARD, Status.IDLE, 0, -1)
            assert planner.peer_alive()
            steps = sample_steps(3, 0, 64)
            planner.send(steps)
            got = board.recv(timeout=5)
            assert got is not None
            assert close_enough(got, on_can(steps))


@pytest.mark.skipif(not af_can_available(), reason="no AF_CAN in this kernel")
def test_can_over_socketcan_vcan0() -> None:  # pragma: no cover - needs a vcan0
    with (
        CanTransport("bench1", "board", interface="socketcan", channel="vcan0") as board,
        CanTransport("bench1", "planner", interface="socketcan", channel="vcan0") as planner,
    ):
        steps = sample_steps(3, 0, 16)
        planner.send(steps)
        got = board.recv(timeout=5)
        assert got is not None
        assert close_enough(got, on_can(steps))


def test_socketcan_without_af_can_is_a_clear_error() -> None:
    if af_can_available():
        pytest.skip("this kernel has AF_CAN")
    with pytest.raises(TransportError, match="no AF_CAN in this kernel"):
        CanTransport("bench1", "board", interface="socketcan", channel="vcan0")


def test_can_interface_from_python_can_config(
    monkeypatch: pytest.MonkeyPatch, channel: str
) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", channel)
    with (
        CanTransport("bench1", "board", interface=None) as board,
        CanTransport("bench1", "planner", channel=channel) as planner,
    ):
        planner.send(Sync(1, -1, 0.0, 0.0, 0.0))
        assert board.recv(timeout=2) == Sync(1, -1, 0.0, 0.0, 0.0)


# -- options ---------------------------------------------------------------------
def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_transport_arguments(parser)
    return parser.parse_args(argv)


def test_options_build_each_transport(channel: str) -> None:
    args = _parse(["--transport", "can", "--bench", "bench9", "--can-channel", channel])
    with transport_from_args(args, "board") as board:
        assert isinstance(board, CanTransport)
        assert (board.bench, board.node) == ("bench9", 9)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = _parse(["--listen", endpoint])
    with transport_from_args(args, "planner") as planner:
        assert isinstance(planner, ZenohTransport)
        assert planner.bench == "bench1"


def test_zenoh_owns_listen_and_connect_whatever_else_the_command_has() -> None:
    from piezoviz.options.sinks import add_sink_arguments

    for sinks_first in (False, True):
        parser = argparse.ArgumentParser()
        if sinks_first:
            add_sink_arguments(parser)
        add_transport_arguments(parser)
        if not sinks_first:
            add_sink_arguments(parser)
        args = parser.parse_args(
            ["--connect", "tcp/127.0.0.1:1", "--listen", "tcp/127.0.0.1:2", "--rerun-connect"]
        )
        assert args.zenoh_connect == ["tcp/127.0.0.1:1"]
        assert args.zenoh_listen == ["tcp/127.0.0.1:2"]
        assert args.rerun_connect is not None
        # the spellings of earlier versions still work, hidden from --help
        old = parser.parse_args(["--zenoh-connect", "tcp/127.0.0.1:3"])
        assert old.zenoh_connect == ["tcp/127.0.0.1:3"]
        assert "--zenoh-connect" not in parser.format_help()


@pytest.mark.parametrize(
    ("content", "message"),
    [(None, "no such zenoh config file"), ("{ mode: ", "not a valid zenoh JSON5 config")],
)
def test_bad_zenoh_config_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str | None, message: str
) -> None:
    path = tmp_path / "zenoh.json5"
    if content is not None:
        path.write_text(content)
    assert main(["router", "--zenoh-config", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert len(err.strip().splitlines()) == 1


def test_bad_can_log_suffix_is_a_usage_error() -> None:
    with pytest.raises(SystemExit):
        _parse(["--can-log", "capture.pcap"])


def test_nan_pose_is_refused_on_can(channel: str) -> None:
    with (
        CanTransport("bench1", "planner", channel=channel) as planner,
        pytest.raises(TransportError, match="outside"),
    ):
        planner.send(Ack(1, 1, math.nan, 0.0, 0.0))
