"""How fast the bench's wires are, beside the raw transports measured in the same run.

Run: ``python benchmarks/bench_transports.py`` (about 20 s on 2 cores; ``--only can`` or
``--only zenoh`` for one wire's part).

- zenoh-python raw: one-way put/subscribe rate and ping-pong round trip (p50,
  p99) with 64-byte payloads, in one process (two peer sessions) and across two
  processes;
- python-can ``virtual`` raw: frames/s sent and received in one process;
  cantools encode/decode µs per STEP frame;
- through the bench's transports: step → ack round trip of a single step
  (p50, p99), and steps/s one way in batches of 64 steps with a cumulative ack
  per batch, for zenoh (one process and two) and CAN (virtual in one process;
  two processes over python-can-remote, beside its raw frame rate);
- the CAN bus budget: frames per step, and the most steps/s a 500 kbit/s and a
  1 Mbit/s bus could carry with worst-case bit stuffing.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import can
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the python-can-remote server of the tests

from can_remote_helpers import remote_server  # noqa: E402

from piezoviz.ports import free_port  # noqa: E402
from transports.base import Transport  # noqa: E402
from transports.can import CanTransport  # noqa: E402
from transports.canframes import FrameEncoder, load_database  # noqa: E402
from transports.messages import Ack, Step, Steps  # noqa: E402
from transports.protocol import Direction, StepKind  # noqa: E402
from transports.zenoh import ZenohTransport  # noqa: E402

PAYLOAD = bytes(64)
BATCH = 64
NAN = math.nan


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def zconfig(*, listen: str | None = None, connect: str | None = None) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", f'["{listen or "tcp/127.0.0.1:0"}"]')
    if connect:
        config.insert_json5("connect/endpoints", f'["{connect}"]')
    return config


def percentiles(samples: list[float]) -> tuple[float, float]:
    """p50 and p99 in µs."""
    q = statistics.quantiles(samples, n=100)
    return statistics.median(samples) * 1e6, q[98] * 1e6


def report(
    name: str, value: float, unit: str, baseline: float | None = None, of: str = "the raw"
) -> None:
    ratio = f"   ({value / baseline:.2f}× {of})" if baseline else ""
    print(f"  {name:<58} {value:>12,.1f} {unit}{ratio}")


# -- raw zenoh -------------------------------------------------------------------
def zenoh_echo(endpoint: str, announce: bool = False) -> None:
    """Child process: echo ``ping`` to ``pong``; answer the one-way end marker on ``pong``."""
    with zenoh.open(zconfig(connect=endpoint)) as session:
        pong = session.declare_publisher(
            "bench/pong", congestion_control=zenoh.CongestionControl.BLOCK
        )
        stop = threading.Event()

        def on_ping(sample: zenoh.Sample) -> None:
            pong.put(sample.payload)

        def on_oneway(sample: zenoh.Sample) -> None:
            data = sample.payload.to_bytes()
            if data[:1] == b"\xff":
                pong.put(data)

        def on_stop(sample: zenoh.Sample) -> None:
            stop.set()

        subs = [
            session.declare_subscriber("bench/ping", on_ping),
            session.declare_subscriber("bench/oneway", on_oneway),
            session.declare_subscriber("bench/stop", on_stop),
        ]
        if announce:
            print("ready", flush=True)
        stop.wait(120)
        for sub in subs:
            sub.undeclare()  # type: ignore[no-untyped-call]


@contextmanager
def zenoh_peer_pair(cross_process: bool) -> Iterator[tuple[zenoh.Session, Any]]:
    """A session, and the echo on the other side (a child process or a second session)."""
    endpoint = free_endpoint()
    with zenoh.open(zconfig(listen=endpoint)) as session:
        if cross_process:
            child = subprocess.Popen(
                [sys.executable, __file__, "--child", "zenoh-echo", endpoint],
                stdout=subprocess.PIPE,
                text=True,
            )
            assert child.stdout is not None
            child.stdout.readline()
            try:
                yield session, child
            finally:
                session.put("bench/stop", b"")
                child.wait(timeout=10)
        else:
            th = threading.Thread(target=zenoh_echo, args=(endpoint,), daemon=True)
            th.start()
            time.sleep(0.3)
            try:
                yield session, th
            finally:
                session.put("bench/stop", b"")
                th.join(timeout=10)


def raw_zenoh(cross_process: bool, n_oneway: int, n_ping: int) -> tuple[float, float, float]:
    """One-way messages/s, ping-pong p50 and p99 (µs)."""
    got: list[float] = []
    arrived = threading.Semaphore(0)
    with zenoh_peer_pair(cross_process) as (session, _):

        def on_pong(sample: zenoh.Sample) -> None:
            got.append(time.perf_counter())
            arrived.release()

        sub = session.declare_subscriber("bench/pong", on_pong)
        ping = session.declare_publisher(
            "bench/ping", congestion_control=zenoh.CongestionControl.BLOCK
        )
        oneway = session.declare_publisher(
            "bench/oneway", congestion_control=zenoh.CongestionControl.BLOCK
        )
        # wait for the route both ways
        while not arrived.acquire(timeout=0.05):
            ping.put(PAYLOAD)
        time.sleep(0.2)
        while arrived.acquire(timeout=0.05):
            pass
        rtts = []
        for _ in range(n_ping):
            t0 = time.perf_counter()
            ping.put(PAYLOAD)
            arrived.acquire(timeout=5)
            rtts.append(got[-1] - t0)
        t0 = time.perf_counter()
        for _ in range(n_oneway):
            oneway.put(PAYLOAD)
        oneway.put(b"\xff" + PAYLOAD[1:])
        arrived.acquire(timeout=30)
        rate = n_oneway / (got[-1] - t0)
        sub.undeclare()  # type: ignore[no-untyped-call]
        ping.undeclare()  # type: ignore[no-untyped-call]
        oneway.undeclare()  # type: ignore[no-untyped-call]
    p50, p99 = percentiles(rtts)
    return rate, p50, p99


# -- raw CAN ---------------------------------------------------------------------
def raw_can(n: int) -> float:
    """python-can virtual frames/s (send, then receive, in one process)."""
    channel = f"bench-{uuid.uuid4().hex[:6]}"
    with (
        can.Bus(interface="virtual", channel=channel) as tx,
        can.Bus(interface="virtual", channel=channel) as rx,
    ):
        frame = can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False)
        t0 = time.perf_counter()
        for _ in range(n // BATCH):
            for _ in range(BATCH):
                tx.send(frame)
            for _ in range(BATCH):
                rx.recv(1)
        return (n // BATCH * BATCH) / (time.perf_counter() - t0)


def raw_can_remote(url: str, n: int) -> float:
    """Frames/s between two python-can-remote clients (through the server process)."""
    with (
        can.Bus(interface="remote", channel=url) as tx,
        can.Bus(interface="remote", channel=url) as rx,
    ):
        frame = can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False)
        t0 = time.perf_counter()
        for _ in range(n // BATCH):
            for _ in range(BATCH):
                tx.send(frame)
            for _ in range(BATCH):
                if rx.recv(5) is None:
                    raise RuntimeError("python-can-remote lost a frame")
        return (n // BATCH * BATCH) / (time.perf_counter() - t0)


def can_transport_one_thread(n_batches: int) -> float:
    """Steps/s through CanTransport sent and received in one thread, as :func:`raw_can` does."""
    channel = f"bench-{uuid.uuid4().hex[:6]}"
    with (
        CanTransport("bench1", "planner", channel=channel) as planner,
        CanTransport("bench1", "board", channel=channel) as board,
    ):
        t0 = time.perf_counter()
        for i in range(n_batches):
            planner.send(steps(i * BATCH, BATCH))
            if board.recv(timeout=5) is None:
                raise RuntimeError("a batch was lost")
        return n_batches * BATCH / (time.perf_counter() - t0)


def cantools_cost(n: int) -> tuple[float, float]:
    """µs to encode and to decode one STEP frame (cantools, strict=False)."""
    step = load_database().get_message_by_name("STEP")
    data = {"seq": 5, "kind": 2, "direction": 0, "actuator": 3, "value": 1.0}
    t0 = time.perf_counter()
    for _ in range(n):
        payload = step.encode(data, strict=False)
    t1 = time.perf_counter()
    for _ in range(n):
        step.decode(payload, decode_choices=False, scaling=False)
    t2 = time.perf_counter()
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6


# -- through the transports ------------------------------------------------------
def echo_board(board: Transport, stop: threading.Event) -> None:
    """Acknowledge every Steps message cumulatively (what a board's wire sees)."""
    while not stop.is_set():
        msg = board.recv(timeout=0.1)
        if isinstance(msg, Steps) and msg.steps:
            board.send(Ack(msg.run, msg.steps[-1].seq, 0.0, 0.0, 0.0))


def board_child(kind: str, arg: str) -> None:
    """Child process: an echo board."""
    stop = threading.Event()
    transport: Transport
    if kind == "zenoh":
        transport = ZenohTransport("bench1", "board", connect=[arg])
    else:
        transport = CanTransport("bench1", "board", interface="remote", channel=arg)
    with transport:
        print("ready", flush=True)
        echo_board(transport, stop)


def steps(first: int, count: int) -> Steps:
    return Steps(
        1,
        [
            Step(s, StepKind.MOVE, 1, Direction.NONE, 0.0, 1.0, NAN, NAN, NAN)
            for s in range(first, first + count)
        ],
    )


def wait_ack(planner: Transport, seq: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = planner.recv(timeout=0.5)
        if isinstance(msg, Ack) and msg.seq >= seq:
            return
    raise RuntimeError(f"no ack of {seq}")


def through(
    planner: Transport, n_ping: int, n_batches: int, window: int = 4
) -> tuple[float, float, float]:
    """Step → ack p50/p99 (µs), and steps/s in batches of 64 with a window of batches."""
    # warm up the route
    deadline = time.monotonic() + 10
    while True:
        planner.send(steps(0, 1))
        msg = planner.recv(timeout=0.1)
        if isinstance(msg, Ack):
            break
        if time.monotonic() > deadline:
            raise RuntimeError("the board never answered")
    while planner.recv(timeout=0.2) is not None:
        pass
    rtts = []
    for i in range(n_ping):
        t0 = time.perf_counter()
        planner.send(steps(i, 1))
        wait_ack(planner, i)
        rtts.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    acked = -1
    sent = 0
    first = n_ping
    while sent < n_batches:
        while sent < n_batches and sent - (acked + 1) < window:
            planner.send(steps(first + sent * BATCH, BATCH))
            sent += 1
        msg = planner.recv(timeout=5)
        if isinstance(msg, Ack):
            acked = (msg.seq - first + 1) // BATCH - 1
    wait_ack(planner, first + n_batches * BATCH - 1)
    rate = n_batches * BATCH / (time.perf_counter() - t0)
    p50, p99 = percentiles(rtts)
    return p50, p99, rate


def through_in_process(
    make: Callable[[str], Transport], n_ping: int, n_batches: int
) -> tuple[float, float, float]:
    board = make("board")
    planner = make("planner")
    stop = threading.Event()
    th = threading.Thread(target=echo_board, args=(board, stop))
    th.start()
    try:
        return through(planner, n_ping, n_batches)
    finally:
        stop.set()
        th.join()
        planner.close()
        board.close()


def through_child_board(
    planner: Transport, kind: str, arg: str, n_ping: int, n_batches: int
) -> tuple[float, float, float]:
    """:func:`through`, with the echo board in a child process (``--child KIND ARG``)."""
    with planner:
        child = subprocess.Popen(
            [sys.executable, __file__, "--child", kind, arg], stdout=subprocess.PIPE, text=True
        )
        try:
            assert child.stdout is not None
            child.stdout.readline()
            return through(planner, n_ping, n_batches)
        finally:
            child.terminate()
            child.wait(timeout=10)


def through_zenoh_processes(n_ping: int, n_batches: int) -> tuple[float, float, float]:
    endpoint = free_endpoint()
    planner = ZenohTransport("bench1", "planner", listen=[endpoint])
    return through_child_board(planner, "zenoh-board", endpoint, n_ping, n_batches)


def through_can_processes(url: str, n_ping: int, n_batches: int) -> tuple[float, float, float]:
    planner = CanTransport("bench1", "planner", interface="remote", channel=url)
    return through_child_board(planner, "can-board", url, n_ping, n_batches)


def can_budget(frames_per_step: float) -> tuple[float, float]:
    """Most steps/s on a 500 kbit/s and a 1 Mbit/s classic bus (11-bit ids, 8 data bytes).

    Worst-case bit stuffing: 8n + 44 + ⌊(34 + 8n − 1)/4⌋ bits per frame, plus 3
    bits of interframe space: 135 bits for n = 8.
    """
    bits = 8 * 8 + 44 + (34 + 8 * 8 - 1) // 4 + 3
    return 500_000 / bits / frames_per_step, 1_000_000 / bits / frames_per_step


def best(runs: list[tuple[float, float, float]], rate_at: int) -> tuple[float, float, float]:
    """Per figure, the best of several runs: the highest rate, the lowest latencies."""
    return tuple(  # type: ignore[return-value]
        max(r[i] for r in runs) if i == rate_at else min(r[i] for r in runs) for i in range(3)
    )


def main(only: str | None = None) -> None:
    if only in (None, "zenoh"):
        zenoh_part()
    if only in (None, "can"):
        can_part()


def zenoh_part() -> None:
    reps = 3
    print(f"zenoh: raw and through the transport interleaved, best of {reps}; 64-byte payloads")
    print(f"(transport: steps in batches of {BATCH}, a cumulative ack per batch)")
    raw1s, raw2s, z1s, z2s = [], [], [], []
    for _ in range(reps):
        raw1s.append(raw_zenoh(False, 50_000, 1000))
        endpoint = free_endpoint()
        opened: list[str] = []

        def make_zenoh(
            role: str, endpoint: str = endpoint, opened: list[str] = opened
        ) -> Transport:
            options: dict[str, Any] = {"connect": [endpoint]} if opened else {"listen": [endpoint]}
            opened.append(role)
            return ZenohTransport("bench1", role, **options)  # type: ignore[arg-type]

        z1s.append(through_in_process(make_zenoh, 500, 600))
        raw2s.append(raw_zenoh(True, 50_000, 1000))
        z2s.append(through_zenoh_processes(500, 600))
    raw1, raw2 = best(raw1s, 0), best(raw2s, 0)
    z1, z2 = best(z1s, 2), best(z2s, 2)
    report("raw, one process: one-way", raw1[0], "msg/s")
    report("raw, one process: ping-pong p50", raw1[1], "µs")
    report("raw, one process: ping-pong p99", raw1[2], "µs")
    report("raw, two processes: one-way", raw2[0], "msg/s")
    report("raw, two processes: ping-pong p50", raw2[1], "µs")
    report("raw, two processes: ping-pong p99", raw2[2], "µs")
    report("transport, one process: step → ack p50", z1[0], "µs", raw1[1])
    report("transport, one process: step → ack p99", z1[1], "µs", raw1[2])
    report("transport, one process: steps/s", z1[2], "steps/s", raw1[0])
    report("transport, two processes: step → ack p50", z2[0], "µs", raw2[1])
    report("transport, two processes: step → ack p99", z2[1], "µs", raw2[2])
    report("transport, two processes: steps/s", z2[2], "steps/s", raw2[0])


def frames_per_step() -> float:
    """The frames a step costs on the bus, counted from the encoder: a batch of
    :data:`BATCH` steps and its cumulative ack."""
    steps = [Step(seq, StepKind.MOVE, 1, Direction.NONE, 0.0, 1.0, NAN, NAN, NAN)
             for seq in range(1, BATCH + 1)]  # fmt: skip
    encoder = FrameEncoder(1)
    frames = len(encoder.encode(Steps(1, steps))) + len(encoder.encode(Ack(1, BATCH, 0, 0, 0)))
    return frames / BATCH


def can_part() -> None:
    reps = 3
    print(f"python-can virtual and cantools (best of {reps}, raw and transport interleaved)")
    raws, one_thread = [], []
    for _ in range(reps):
        raws.append(raw_can(50_000))
        one_thread.append(can_transport_one_thread(800))
    raw_frames = max(raws)
    report("virtual bus: frames sent and received", raw_frames, "frames/s")
    enc, dec = cantools_cost(20_000)
    report("cantools STEP encode", enc, "µs")
    report("cantools STEP decode", dec, "µs")

    print(f"CAN transport over python-can virtual (one process, batches of {BATCH})")
    channel = f"bench-{uuid.uuid4().hex[:6]}"

    def make_can(role: str) -> Transport:
        return CanTransport("bench1", role, channel=channel)  # type: ignore[arg-type]

    report("one thread: Steps sent and received", max(one_thread), "steps/s", raw_frames)
    c1 = through_in_process(make_can, 500, 500)
    report("board thread: step → ack p50", c1[0], "µs")
    report("board thread: step → ack p99", c1[1], "µs")
    report("board thread: steps/s, acked per batch", c1[2], "steps/s", raw_frames)

    print("CAN across two processes (python-can-remote on loopback, a virtual bus)")
    with remote_server(free_port()) as url:
        raw_remote = raw_can_remote(url, 10_000)
        report("raw: frames sent and received", raw_remote, "frames/s")
        c2 = through_can_processes(url, 300, 100)
    report("step → ack p50", c2[0], "µs")
    report("step → ack p99", c2[1], "µs")
    report("steps/s", c2[2], "steps/s", raw_remote)

    per_step = frames_per_step()
    b500, b1000 = can_budget(per_step)
    print("CAN bus budget (worst-case bit stuffing, 135 bits per 8-byte frame)")
    report(f"frames per step (batch's frames and ack shared by {BATCH})", per_step, "frames")
    report("500 kbit/s bus: most steps/s", b500, "steps/s")
    report("1 Mbit/s bus: most steps/s", b1000, "steps/s")
    report("what the virtual board reached", c1[2], "steps/s", b1000, "a 1 Mbit/s bus")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--child", nargs=2, metavar=("KIND", "ARG"), help=argparse.SUPPRESS)
    parser.add_argument("--only", choices=["zenoh", "can"], help="measure one wire only")
    args = parser.parse_args()
    if args.child is None:
        main(args.only)
    elif args.child[0] == "zenoh-echo":
        zenoh_echo(args.child[1], announce=True)
    elif args.child[0] == "zenoh-board":
        board_child("zenoh", args.child[1])
    elif args.child[0] == "can-board":
        board_child("can", args.child[1])
