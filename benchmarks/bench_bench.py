"""The bench's speed: steps/s and step → ack latency per transport, beside the raw wire.

Measured in the same run, on this machine:

* raw zenoh: one-way put → subscriber messages/s (64-byte payloads) and a put/reply
  ping-pong's round trip, in one process (two sessions over tcp/127.0.0.1) and
  across processes (a child process subscribes or answers);
* raw CAN: python-can ``virtual`` frames/s in one process, and through a
  python-can-remote server (another process);
* the bench: :func:`piezoviz.streaming.stream_plan` to a :class:`~piezoviz.board.VirtualBoard`
  (as fast as possible) — steps/s with big batches and cumulative acks, and one
  step's command → ack latency (window 1, batch 1) — with the board in a thread
  of this process and in a ``piezoviz board`` process.

Goals: bench steps/s >= 0.5 x the raw one-way rate; single-step latency
p50 <= 1.5 x the raw ping-pong p50; on CAN, steps/s >= 0.5 x the raw virtual
frames/s.  Also the CAN bus budget: frames per step, and the steps/s a 500 kbit/s
and a 1 Mbit/s bus could carry at most (worst-case bit stuffing).

    python benchmarks/bench_bench.py [--steps 200000] [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from typing import Any

import numpy as np

from piezoviz.board import VirtualBoard
from piezoviz.flow import FlowControl
from piezoviz.ports import free_port
from piezoviz.runresult import RunResult
from piezoviz.streaming import stream_plan
from planner import ExplicitCurve, Plan, plan
from transports.base import Transport, open_transport
from transports.protocol import Direction, StepKind

PAYLOAD = b"\x5a" * 64
PIEZOVIZ = [sys.executable, "-m", "piezoviz"]
HERE = os.path.abspath(__file__)


def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def pct(samples: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(samples), q)) if len(samples) else float("nan")


# -- raw zenoh -------------------------------------------------------------------------------
def zenoh_session(listen: str | None = None, connect: str | None = None) -> Any:
    from transports.zenoh import build_config, open_session

    return open_session(
        build_config(listen=[listen] if listen else (), connect=[connect] if connect else ())
    )


def child_sub(ep: str, n: int) -> None:
    """Child role: count n messages on 'raw/ping', print the seconds from first to last."""
    import zenoh

    got = 0
    first = last = 0.0
    done = threading.Event()

    def on(sample: zenoh.Sample) -> None:
        nonlocal got, first, last
        if got == 0:
            first = time.perf_counter()
        got += 1
        last = time.perf_counter()
        if got >= n:
            done.set()

    with zenoh_session(listen=ep) as session:
        sub = session.declare_subscriber("raw/ping", on)
        print("ready", flush=True)
        done.wait(120)
        sub.undeclare()
        print(f"{got} {last - first}", flush=True)


def child_pong(ep: str, threaded: bool) -> None:
    """Child role: answer every 'raw/ping' with the same payload on 'raw/pong'.

    ``threaded``: hand each sample from zenoh's callback to a Python thread that
    replies (the shape of any board that does work: the transports' queue);
    otherwise reply from inside the callback (zenoh's own z_pong).
    """
    import zenoh

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    with zenoh_session(listen=ep) as session:
        pub = session.declare_publisher(
            "raw/pong", congestion_control=zenoh.CongestionControl.BLOCK
        )

        def on(sample: zenoh.Sample) -> None:
            if threaded:
                inbox.put(sample.payload.to_bytes())
            else:
                pub.put(sample.payload)

        sub = session.declare_subscriber("raw/ping", on)
        print("ready", flush=True)
        while not stop.is_set():
            try:
                payload = inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            pub.put(payload)
        sub.undeclare()
        pub.undeclare()


def child_echo(ep: str) -> None:
    """Child role: a board-role ZenohTransport that answers each Steps with an Ack, no board."""
    from transports.messages import Ack, Steps

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_transport("zenoh", "echo", "board", listen=[ep]) as transport:
        print("ready", flush=True)
        while not stop.is_set():
            msg = transport.recv(0.05)
            if isinstance(msg, Steps):
                transport.send(Ack(msg.run, msg.steps[-1].seq, 0.0, 0.0, 0.0))


def transport_echo_p50(n: int) -> float:
    """p50 of one-step Steps → Ack through the zenoh transport (an echo in another process)."""
    from transports.messages import Ack, Step, Steps

    ep = endpoint()
    step = Step(0, StepKind.MOVE, 1, Direction.NONE, 0.0, 0.1, 0.0, 0.0, 0.0)
    with child("echo", ep), open_transport("zenoh", "echo", "planner", connect=[ep]) as transport:
        deadline = time.monotonic() + 10
        while not transport.peer_alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        samples = []
        for i in range(n + 50):
            t0 = time.perf_counter()
            transport.send(Steps(1, [step]))
            while not isinstance(msg := transport.recv(2.0), Ack | None):
                pass
            if msg is not None and i >= 50:
                samples.append(time.perf_counter() - t0)
    return pct(samples, 50)


@contextmanager
def child(role: str, *args: str) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen(
        [sys.executable, HERE, "--child", role, *args], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if line.strip() != "ready":
            raise RuntimeError(f"child {role} did not start: {line!r}")
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def raw_zenoh_oneway(n: int, *, across: bool) -> float:
    """Messages/s from a put loop to a subscriber (64-byte payloads)."""
    import zenoh

    ep = endpoint()
    if across:
        with child("sub", ep, str(n)) as proc, zenoh_session(connect=ep) as session:
            pub = session.declare_publisher(
                "raw/ping", congestion_control=zenoh.CongestionControl.BLOCK
            )
            time.sleep(0.3)  # let the subscriber's declaration arrive
            for _ in range(n):
                pub.put(PAYLOAD)
            assert proc.stdout is not None
            got, seconds = proc.stdout.readline().split()
            pub.undeclare()
            return int(got) / float(seconds)
    count = 0
    done = threading.Event()
    t_first = t_last = 0.0

    def on(sample: zenoh.Sample) -> None:
        nonlocal count, t_first, t_last
        if count == 0:
            t_first = time.perf_counter()
        count += 1
        t_last = time.perf_counter()
        if count >= n:
            done.set()

    with zenoh_session(listen=ep) as a, zenoh_session(connect=ep) as b:
        sub = a.declare_subscriber("raw/ping", on)
        pub = b.declare_publisher("raw/ping", congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(0.3)
        for _ in range(n):
            pub.put(PAYLOAD)
        done.wait(60)
        sub.undeclare()
        pub.undeclare()
    return count / (t_last - t_first)


def raw_zenoh_pingpong(n: int, *, across: bool, threaded: bool = False) -> float:
    """p50 of the put → reply round trip (s); ``threaded``: see :func:`child_pong`."""
    import zenoh

    ep = endpoint()
    replies: queue.SimpleQueue[float] = queue.SimpleQueue()

    def measure(session: Any) -> float:
        sub = session.declare_subscriber("raw/pong", lambda s: replies.put(time.perf_counter()))
        pub = session.declare_publisher(
            "raw/ping", congestion_control=zenoh.CongestionControl.BLOCK
        )
        time.sleep(0.3)
        samples = []
        for i in range(n + 50):
            t0 = time.perf_counter()
            pub.put(PAYLOAD)
            try:
                t1 = replies.get(timeout=2)
            except queue.Empty:
                continue
            if i >= 50:  # warm-up
                samples.append(t1 - t0)
        sub.undeclare()
        pub.undeclare()
        return pct(samples, 50)

    if across:
        with child("pong", ep, str(int(threaded))), zenoh_session(connect=ep) as session:
            return measure(session)
    if threaded:
        raise ValueError("a threaded pong is measured across processes only")
    with zenoh_session(listen=ep) as a, zenoh_session(connect=ep) as b:
        pong = a.declare_publisher("raw/pong", congestion_control=zenoh.CongestionControl.BLOCK)
        echo = a.declare_subscriber("raw/ping", lambda s: pong.put(s.payload))
        try:
            return measure(b)
        finally:
            echo.undeclare()
            pong.undeclare()


# -- raw CAN -----------------------------------------------------------------------------------
def raw_can_frames(n: int, *, interface: str, channel: str) -> float:
    """Frames/s from one python-can bus to another on the same channel (8-byte frames)."""
    import can

    with (
        can.Bus(interface=interface, channel=channel) as tx,
        can.Bus(interface=interface, channel=channel) as rx,
    ):
        frame = can.Message(arbitration_id=0x100, data=PAYLOAD[:8], is_extended_id=False)
        got = 0

        def send() -> None:
            for _ in range(n):
                tx.send(frame)

        t0 = time.perf_counter()
        sender = threading.Thread(target=send)
        sender.start()
        while got < n and rx.recv(2.0) is not None:
            got += 1
        seconds = time.perf_counter() - t0
        sender.join()
    return got / seconds


@contextmanager
def can_remote_server() -> Iterator[str]:
    """A python-can-remote server of a virtual bus on a free loopback port; its URL."""
    sys.path.insert(0, os.path.join(os.path.dirname(HERE), "..", "tests"))
    from can_remote_helpers import remote_server

    with remote_server(free_port(), channel="bench") as url:
        yield url


def can_frame_bits_worst(data_bytes: int = 8) -> int:
    """Bits on the wire of a classic 11-bit-id frame with worst-case stuffing (+3 IFS)."""
    return 8 * data_bytes + 44 + (34 + 8 * data_bytes - 1) // 4 + 3


def can_frames_per_step(batch: int) -> float:
    """Frames on the bus per step: a Steps batch, its Ack (telemetry rate-limited, left out)."""
    from piezoviz.flow import plan_steps
    from transports.canframes import FrameEncoder
    from transports.messages import Ack, Steps

    encoder = FrameEncoder(1)
    steps = plan_steps(bench_plan(2 * batch + 1))[1 : batch + 1]
    frames = len(encoder.encode(Steps(1, steps))) + len(
        encoder.encode(Ack(1, batch, 0.0, 0.0, 0.0))
    )
    return frames / batch


# -- the bench -----------------------------------------------------------------------------------
_PLANS: dict[int, Plan] = {}


def bench_plan(steps: int) -> Plan:
    """About ``steps`` events: a sine wave with Δs 0.1 (about 24 events per unit of x)."""
    if steps not in _PLANS:
        full = plan(ExplicitCurve("sin(x)", x0=0, x_end=steps / 24.3 + 1), alpha_deg=0, ds=0.1)
        _PLANS[steps] = full.slice(0, min(steps, len(full)))
    return _PLANS[steps]


def stream(planner: Transport, p: Plan, window: int, batch: int) -> RunResult:
    result = stream_plan(
        p, planner, FlowControl(window=window, batch=batch, board_timeout=20, ack_timeout=2)
    )
    if not result.complete:
        raise RuntimeError("run incomplete")
    return result


Pair = Callable[[], Any]


@contextmanager
def zenoh_in_process() -> Iterator[Transport]:
    ep = endpoint()
    with (
        open_transport("zenoh", "bb", "board", listen=[ep]) as board_end,
        open_transport("zenoh", "bb", "planner", connect=[ep]) as planner,
        VirtualBoard(board_end),
    ):
        yield planner


@contextmanager
def board_process(transport_args: list[str], bench: str) -> Iterator[None]:
    proc = subprocess.Popen(
        [*PIEZOVIZ, "board", "--bench", bench, *transport_args],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if "ready" not in line:
            raise RuntimeError(f"board did not start: {line!r}")
        yield
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@contextmanager
def zenoh_across() -> Iterator[Transport]:
    ep = endpoint()
    with (
        board_process(["--transport", "zenoh", "--listen", ep], "bb"),
        open_transport("zenoh", "bb", "planner", connect=[ep]) as planner,
    ):
        yield planner


@contextmanager
def can_in_process() -> Iterator[Transport]:
    channel = f"bb{os.getpid()}"
    with (
        open_transport("can", "bb", "board", interface="virtual", channel=channel) as board_end,
        open_transport("can", "bb", "planner", interface="virtual", channel=channel) as planner,
        VirtualBoard(board_end),
    ):
        yield planner


@contextmanager
def can_across() -> Iterator[Transport]:
    with can_remote_server() as url:
        can_args = ["--transport", "can", "--can-interface", "remote", "--can-channel", url]
        with (
            board_process(can_args, "bb"),
            open_transport("can", "bb", "planner", interface="remote", channel=url) as planner,
        ):
            yield planner


#: Each figure is the best of this many runs (the machine is shared: noise only slows).
REPEAT = 3


def best(measure: Callable[[], float], *, lowest: bool = False) -> float:
    """The best of :data:`REPEAT` measurements (highest rate, or lowest latency)."""
    values = [measure() for _ in range(REPEAT)]
    return min(values) if lowest else max(values)


def board_batch_us(batch: int = 64, batches: int = 2000) -> float:
    """Wall time (µs) of one ``batch``-step Steps message through VirtualBoard.handle
    (execution, the ack and the telemetry check; the transport's send is a no-op)."""
    from piezoviz.flow import plan_steps
    from transports.loopback import LoopbackTransport
    from transports.messages import Message, Steps

    class Sink(LoopbackTransport):
        def send(self, msg: Message) -> None:
            pass

    steps = plan_steps(bench_plan(batch * batches + 1))
    messages = [Steps(1, steps[i : i + batch]) for i in range(0, len(steps), batch)]
    with Sink("batch", "board", channel="batch-bench") as sink:
        board = VirtualBoard(sink)
        t0 = time.perf_counter()
        for msg in messages:
            board.handle(msg)
        return (time.perf_counter() - t0) / len(messages) * 1e6


Measure = tuple[Callable[[], float], bool]  # (measurement, lower is better)


def interleaved(measures: dict[str, Measure]) -> dict[str, float]:
    """Each measurement REPEAT times, round by round; the best of each."""
    values: dict[str, list[float]] = {name: [] for name in measures}
    for _ in range(REPEAT):
        for name, (measure, _lowest) in measures.items():
            values[name].append(measure())
    return {name: (min if measures[name][1] else max)(values[name]) for name in measures}


def bench_rate(planner: Transport, steps: int, window: int, batch: int) -> float:
    return stream(planner, bench_plan(steps), window, batch).steps_per_s


def bench_latency(planner: Transport, steps: int, runs: list[RunResult]) -> float:
    """One step at a time (window 1, batch 1): the p50 of command → ack."""
    runs.append(stream(planner, bench_plan(steps), 1, 1))
    return runs[-1].latency_percentile_s(50)


def raw_remote_frames(n: int) -> Callable[[], float]:
    """Frames/s through a python-can-remote server started for each measurement."""

    def measure() -> float:
        with can_remote_server() as url:
            return raw_can_frames(n, interface="remote", channel=url)

    return measure


def main() -> None:  # noqa: PLR0915  a benchmark: its measurements in the order it prints them
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000, help="steps of the throughput runs")
    parser.add_argument("--quick", action="store_true", help="smaller runs (a smoke test)")
    parser.add_argument("--window", type=int, default=4096)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    parser.add_argument("--repeat", type=int, default=3, help="best of N runs (default 3)")
    args = parser.parse_args()
    global REPEAT  # noqa: PLW0603 - a script's setting
    REPEAT = max(1, args.repeat)
    if args.child:
        role, *rest = args.child
        if role == "sub":
            child_sub(rest[0], int(rest[1]))
        elif role == "echo":
            child_echo(rest[0])
        else:
            child_pong(rest[0], threaded=rest[1] == "1")
        return
    steps = 20_000 if args.quick else args.steps
    raw_n = 50_000 if args.quick else 300_000
    ping_n = 300 if args.quick else 2000
    lat_steps = 300 if args.quick else 2000
    can_steps = max(20_000, steps // 4)
    w, b = args.window, args.batch
    print(f"plan: sin(x), Δs 0.1, {len(bench_plan(steps))} steps; window {w}, batch {b}")
    batch_us = best(board_batch_us, lowest=True)
    print(f"board: a 64-step batch in {batch_us:.1f} µs (goal: well under 100 µs)\n")

    rows: list[tuple[str, str, float, float, float, float, float]] = []
    extra: dict[str, float] = {}
    setups: list[tuple[str, str, Callable[[], Any], int, int, dict[str, Measure]]] = [
        (
            "zenoh",
            "1 process",
            zenoh_in_process,
            steps,
            lat_steps,
            {
                "raw": (partial(raw_zenoh_oneway, raw_n, across=False), False),
                "ping": (partial(raw_zenoh_pingpong, ping_n, across=False), True),
            },
        ),
        (
            "zenoh",
            "2 processes",
            zenoh_across,
            steps,
            lat_steps,
            {
                "raw": (partial(raw_zenoh_oneway, raw_n, across=True), False),
                "ping": (partial(raw_zenoh_pingpong, ping_n, across=True), True),
                "threaded": (partial(raw_zenoh_pingpong, ping_n, across=True, threaded=True), True),
                "echo": (partial(transport_echo_p50, ping_n), True),
            },
        ),
        (
            "can",
            "1 process",
            can_in_process,
            can_steps,
            lat_steps,
            {
                "raw": (
                    partial(raw_can_frames, raw_n // 5, interface="virtual", channel="raw"),
                    False,
                )
            },
        ),
        (
            "can",
            "2 processes",
            can_across,
            can_steps // 2,
            lat_steps // 2,
            {"raw": (raw_remote_frames(raw_n // 20), False)},
        ),
    ]
    for name, where, make, n_steps, n_lat, raw_measures in setups:
        # Raw and bench figures alternate round by round, so that both see the same noise.
        with make() as planner:
            stream(planner, bench_plan(min(n_steps, 2000)), w, b)  # warm-up
            latency_runs: list[RunResult] = []
            got = interleaved(
                {
                    **raw_measures,
                    "steps/s": (partial(bench_rate, planner, n_steps, w, b), False),
                    "p50": (partial(bench_latency, planner, n_lat, latency_runs), True),
                }
            )
        p99 = min(r.latency_percentile_s(99) for r in latency_runs)
        ping = got.get("ping", math.nan)
        rows.append((name, where, got["raw"], ping, got["steps/s"], got["p50"], p99))
        extra.update({k: v for k, v in got.items() if k in ("threaded", "echo")})
    threaded_ping, echo = extra["threaded"], extra["echo"]

    print(
        f"{'transport':10} {'where':12} {'raw msg/s':>12} {'raw rtt p50':>12} "
        f"{'steps/s':>12} {'step→ack p50':>13} {'p99':>10}  goals"
    )
    for name, where, raw, ping, sps, p50, p99 in rows:
        goals = f"steps/s {sps / raw:.2f}x raw (goal >= 0.5)"
        if not math.isnan(ping):  # zenoh: a ping-pong was measured
            goals += f", p50 {p50 / ping:.2f}x ping-pong (goal <= 1.5)"
        if name == "zenoh" and where == "2 processes":
            goals += (
                f"; {p50 / threaded_ping:.2f}x a threaded pong ({threaded_ping * 1e6:,.0f}µs), "
                f"{p50 / echo:.2f}x the transport's own echo ({echo * 1e6:,.0f}µs)"
            )
        rtt = f"{ping * 1e6:10,.0f}µs" if not math.isnan(ping) else f"{'-':>12}"
        print(
            f"{name:10} {where:12} {raw:12,.0f} {rtt} {sps:12,.0f} "
            f"{p50 * 1e6:11,.0f}µs {p99 * 1e6:8,.0f}µs  {goals}"
        )

    print("\nCAN bus budget (classic frames, 11-bit ids, worst-case stuffing):")
    bits = can_frame_bits_worst()
    for batch in (1, b):
        fps = can_frames_per_step(batch)
        line = ", ".join(
            f"{rate // 1000} kbit/s: {rate / bits:,.0f} frames/s = {rate / bits / fps:,.0f} steps/s"
            for rate in (500_000, 1_000_000)
        )
        print(f"  batch {batch:3}: {fps:.3f} frames/step ({bits} bits/frame); {line}")
    can_rows = [r for r in rows if r[0] == "can"]
    print(
        "  the virtual board reached "
        + ", ".join(f"{r[4]:,.0f} steps/s ({r[1]})" for r in can_rows)
    )


if __name__ == "__main__":
    main()
