"""The cost of a secure bench network: the same bench through a plain and a secure zenoh router.

Measured in the same run, round by round (best of ``--repeat``): a ``piezoviz
router`` on ``tcp/127.0.0.1`` and one on ``tls/127.0.0.1`` with mutual TLS and
access control (``piezoviz certs``' configs), each with a ``piezoviz board``
process and this process's planner as clients, and the secure router once more
with ``--log-denials`` (zenoh's access-control trace on):

* steps/s of :func:`piezoviz.streaming.stream_plan` with big batches (window, batch);
* one step's command → ack latency, p50 and p99 (window 1, batch 1);
* the time to open a planner's session (TCP vs TLS handshake and certificate checks).

``python benchmarks/bench_secure.py [--steps 50000] [--quick]``
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import ExitStack
from functools import partial
from pathlib import Path
from typing import Any

from bench_bench import bench_plan, board_process, stream

from piezoviz.certs import board_name, planner_name, write_bench_network
from piezoviz.ports import free_port
from piezoviz.runresult import RunResult
from transports.base import Transport, open_transport

BENCH = "bs"


class Setup:
    """A router, a board process and how to open a planner, for one kind of network."""

    def __init__(self, name: str, net: Path | None, *, log_denials: bool = False) -> None:
        self.name = name
        scheme = "tcp" if net is None else "tls"
        self.endpoint = f"{scheme}/127.0.0.1:{free_port()}"
        self.router = ["--listen", self.endpoint]
        if net is not None:
            self.router += ["--zenoh-config", str(net / "router.json5")]
            if log_denials:
                self.router.append("--log-denials")
        self.options: dict[str, Any] = {"mode": "client", "connect": [self.endpoint]}
        self.board = ["--mode", "client", "--connect", self.endpoint]
        if net is not None:
            self.options["config_file"] = net / f"{planner_name(BENCH)}.json5"
            self.board += ["--zenoh-config", str(net / f"{board_name(BENCH)}.json5")]

    def planner(self) -> Transport:
        return open_transport("zenoh", BENCH, "planner", **self.options)


def start(stack: ExitStack, setup: Setup) -> Transport:
    proc = subprocess.Popen(
        [sys.executable, "-m", "piezoviz", "router", *setup.router],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,  # its "router stopped" would land among the figures
        text=True,
    )
    stack.callback(proc.wait, 10)
    stack.callback(proc.terminate)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if "router listening" not in line:
        raise RuntimeError(f"{setup.name} router did not start: {line!r}")
    stack.enter_context(board_process(["--transport", "zenoh", *setup.board], BENCH))
    return stack.enter_context(setup.planner())


def open_ms(setup: Setup) -> float:
    """Wall time (ms) to open and close a planner's session with the router."""
    t0 = time.perf_counter()
    transport = setup.planner()
    opened = time.perf_counter() - t0
    transport.close()
    return opened * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000, help="steps of the throughput runs")
    parser.add_argument("--latency-steps", type=int, default=2000, help="steps, one at a time")
    parser.add_argument("--quick", action="store_true", help="smaller runs (a smoke test)")
    parser.add_argument("--window", type=int, default=4096)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeat", type=int, default=3, help="best of N rounds (default 3)")
    args = parser.parse_args()
    steps = 5_000 if args.quick else args.steps
    lat_steps = 200 if args.quick else args.latency_steps
    w, b = args.window, args.batch
    with tempfile.TemporaryDirectory() as tmp, ExitStack() as stack:
        net = Path(tmp)
        write_bench_network(net, [BENCH])
        setups = [
            Setup("plain tcp", None),
            Setup("mTLS + ACL", net),
            Setup("mTLS + ACL, --log-denials", net, log_denials=True),
        ]
        planners = [start(stack, s) for s in setups]
        print(f"plan: sin(x), Δs 0.1, {len(bench_plan(steps))} steps; window {w}, batch {b}")
        for planner in planners:
            stream(planner, bench_plan(2000), w, b)  # warm-up
        rates: dict[str, list[float]] = {s.name: [] for s in setups}
        lat: dict[str, list[RunResult]] = {s.name: [] for s in setups}
        opens: dict[str, list[float]] = {s.name: [] for s in setups}
        measure: list[tuple[str, Callable[[], None]]] = []
        for s, planner in zip(setups, planners, strict=True):
            measure += [
                (s.name, partial(_rate, rates[s.name], planner, steps, w, b)),
                (s.name, partial(_latency, lat[s.name], planner, lat_steps)),
                (s.name, partial(_open, opens[s.name], s)),
            ]
        for _ in range(max(1, args.repeat)):  # round by round: every setup sees the same noise
            for _name, fn in measure:
                fn()
    base = setups[0].name
    base_rate = max(rates[base])
    base_p50 = min(r.latency_percentile_s(50) for r in lat[base])
    print(
        f"\n{'router':28} {'steps/s':>10} {'step→ack p50':>13} {'p99':>9} {'open':>8}  vs plain tcp"
    )
    for s in setups:
        rate = max(rates[s.name])
        p50 = min(r.latency_percentile_s(50) for r in lat[s.name])
        p99 = min(r.latency_percentile_s(99) for r in lat[s.name])
        opened = min(opens[s.name])
        print(
            f"{s.name:28} {rate:10,.0f} {p50 * 1e6:11,.0f}µs {p99 * 1e6:7,.0f}µs "
            f"{opened:6.1f}ms  steps/s {rate / base_rate:.2f}x, p50 {p50 / base_p50:.2f}x"
        )


def _rate(out: list[float], planner: Transport, steps: int, w: int, b: int) -> None:
    out.append(stream(planner, bench_plan(steps), w, b).steps_per_s)


def _latency(out: list[RunResult], planner: Transport, steps: int) -> None:
    out.append(stream(planner, bench_plan(steps), 1, 1))


def _open(out: list[float], setup: Setup) -> None:
    out.append(open_ms(setup))


if __name__ == "__main__":
    main()
