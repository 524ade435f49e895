"""One back-to-back test class, run against every transport (python-can's back2back manner).

A wire opens endpoints of one bench (planner, board, monitor) that see each
other: loopback in-process, zenoh as peers on ``tcp/127.0.0.1:<free port>``,
CAN on a private python-can ``virtual`` channel.  After each test the fixture
checks that nothing was left open (sessions, buses).
"""

from __future__ import annotations

import itertools
import time
import uuid
from collections.abc import Iterator
from typing import Any

import pytest
from can.interfaces import virtual
from transport_helpers import close_enough, on_can, sample_steps

from piezoviz.ports import free_port
from transports import Transport, TransportError, open_transport
from transports.base import RoleLike
from transports.messages import Ack, Heartbeat, Message, Reject, Sync, Telemetry
from transports.protocol import RejectCode, Role, Status

BOARD_MESSAGES: list[Message] = [
    Ack(7, 63, 1.5, -2.25, 120.0),
    Telemetry(7, 63, 0.5, 1.5, -2.25, 120.0, -1, [100.0, 100.0, 100.0], Status.ROTATING),
    Reject(7, 64, RejectCode.GAP, "expected 64"),
    Heartbeat(Role.BOARD, Status.IDLE, 7, 63),
]


class Wire:
    """Opens endpoints of one transport that see each other, and closes them all."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.opened: list[Transport] = []
        self.channel = f"piezo-test-{uuid.uuid4().hex[:8]}"
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"

    def options(self) -> dict[str, Any]:
        if self.name == "zenoh":
            first = not any(t.name == "zenoh" for t in self.opened)
            return {"listen": [self.endpoint]} if first else {"connect": [self.endpoint]}
        if self.name == "can":
            return {"channel": self.channel, "heartbeat_timeout": 0.3}
        return {"channel": self.channel}

    def open(self, bench: str, role: RoleLike) -> Transport:
        transport = open_transport(self.name, bench, role, **self.options())
        self.opened.append(transport)
        return transport

    def expect(self, msg: Message) -> Message:
        """``msg`` as the receiver should see it on this wire."""
        return on_can(msg) if self.name == "can" else msg

    def settle(self, sender: Transport, probe: Message, *receivers: Transport) -> None:
        """Send ``probe`` until every receiver hears it (zenoh peers discover each other)."""
        waiting = list(receivers)
        deadline = time.monotonic() + 10.0
        while waiting:
            assert time.monotonic() < deadline, f"{waiting} never heard {sender}"
            sender.send(probe)
            waiting = [r for r in waiting if r.recv(timeout=0.05) is None]
        time.sleep(0.05)
        for r in receivers:  # drop the extra probes
            while r.recv(timeout=0.02) is not None:
                pass

    def close(self) -> None:
        for transport in self.opened:
            transport.close()


@pytest.fixture(params=["loopback", "zenoh", "can"])
def wire(request: pytest.FixtureRequest) -> Iterator[Wire]:
    w = Wire(request.param)
    yield w
    w.close()
    assert all(t.closed for t in w.opened)
    if w.name == "zenoh":
        from transports.zenoh import _OPEN

        assert not list(_OPEN), "a zenoh session was left open"
    if w.name == "can":
        assert w.channel not in virtual.channels, "a CAN bus was left open"


def _trio(wire: Wire, bench: str = "bench3") -> tuple[Transport, Transport, Transport]:
    board = wire.open(bench, "board")
    planner = wire.open(bench, "planner")
    monitor = wire.open("*", "monitor")
    wire.settle(planner, Sync(0, -1, 0.0, 0.0, 0.0), board, monitor)
    wire.settle(board, Heartbeat(Role.BOARD, Status.IDLE, 0, -1), planner, monitor)
    return planner, board, monitor


def _recv_all(t: Transport, n: int, timeout: float = 5.0) -> list[Message]:
    got: list[Message] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        msg = t.recv(timeout=0.1)
        if msg is not None:
            got.append(msg)
    return got


class TestBackToBack:
    def test_steps_and_sync_reach_the_board_in_order(self, wire: Wire) -> None:
        planner, board, monitor = _trio(wire)
        sent: list[Message] = [Sync(7, -1, -2.0, 4.0, 120.0)]
        sent += [sample_steps(7, first, 64) for first in range(0, 640, 64)]
        for msg in sent:
            planner.send(msg)
        for endpoint in (board, monitor):
            got = _recv_all(endpoint, len(sent))
            assert len(got) == len(sent)
            for g, s in zip(got, sent, strict=True):
                assert close_enough(g, wire.expect(s)), (g, s)

    def test_board_messages_reach_planner_and_monitor(self, wire: Wire) -> None:
        planner, board, monitor = _trio(wire)
        for msg in BOARD_MESSAGES:
            board.send(msg)
        for endpoint in (planner, monitor):
            got = _recv_all(endpoint, len(BOARD_MESSAGES))
            # Order holds per stream: zenoh carries telemetry on a key of its own.
            for stream in (Telemetry, Ack | Reject | Heartbeat):
                mine = [m for m in got if isinstance(m, stream)]
                sent = [m for m in BOARD_MESSAGES if isinstance(m, stream)]
                assert len(mine) == len(sent)
                for g, s in zip(mine, sent, strict=True):
                    assert close_enough(g, wire.expect(s)), (g, s)
        assert board.recv(timeout=0.1) is None  # a board does not hear boards

    def test_monitor_of_every_bench_tells_the_bench(self, wire: Wire) -> None:
        monitor = wire.open("*", "monitor")
        board = wire.open("bench5", "board")
        probe = Heartbeat(Role.BOARD, Status.IDLE, 0, -1)
        wire.settle(board, probe, monitor)
        board.send(Ack(1, 2, 0.0, 0.0, 0.0))
        got = monitor.recv_from(timeout=5.0)
        assert got == ("bench5", Ack(1, 2, 0.0, 0.0, 0.0))

    def test_benches_are_isolated(self, wire: Wire) -> None:
        board_a = wire.open("bench3", "board")
        board_b = wire.open("bench4", "board")
        planner_a = wire.open("bench3", "planner")
        wire.settle(planner_a, Sync(0, -1, 0.0, 0.0, 0.0), board_a)
        steps = sample_steps(9, 0, 16)
        planner_a.send(steps)
        got = board_a.recv(timeout=5.0)
        assert got is not None
        assert close_enough(got, wire.expect(steps))
        assert board_b.recv(timeout=0.3) is None

    def test_peer_alive_follows_the_board(self, wire: Wire) -> None:
        planner = wire.open("bench3", "planner")
        assert not planner.peer_alive()
        board = wire.open("bench3", "board")
        deadline = time.monotonic() + 10.0
        while not planner.peer_alive():
            assert time.monotonic() < deadline, "the board never came up"
            board.send(Heartbeat(Role.BOARD, Status.IDLE, 0, -1))  # CAN's liveliness
            time.sleep(0.02)
        board.close()
        deadline = time.monotonic() + 10.0
        while planner.peer_alive():
            assert time.monotonic() < deadline, "the board never went down"
            time.sleep(0.02)

    def test_close_is_idempotent_and_final(self, wire: Wire) -> None:
        planner = wire.open("bench3", "planner")
        planner.close()
        planner.close()
        assert planner.closed
        with pytest.raises(TransportError):
            planner.recv(timeout=0.0)
        with pytest.raises(TransportError):
            planner.send(Sync(1, -1, 0.0, 0.0, 0.0))

    def test_counters(self, wire: Wire) -> None:
        planner, board, _ = _trio(wire)
        sent0, received0 = planner.sent, board.received
        for msg in itertools.islice((sample_steps(1, f, 8) for f in range(0, 80, 8)), 10):
            planner.send(msg)
        assert len(_recv_all(board, 10)) == 10
        assert planner.sent - sent0 == 10
        assert board.received - received0 == 10
        assert board.rejected == 0
