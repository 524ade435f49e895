"""Soak: ~1,000,000 steps through each transport, board, planner and monitor in separate processes.

``python benchmarks/soak.py [--ds DS] [--transport zenoh can] [--no-monitor] [--window N]``

zenoh: ``piezoviz board --listen A``, ``piezoviz monitor --zenoh-listen B --zenoh-connect
A --save soak.rrd`` and ``piezoviz run --board external --connect A --connect B``: three
peers on tcp/127.0.0.1, every pair linked directly.  CAN: a python-can-remote server
carries a virtual bus between the three processes (``--can-interface remote``).  The
path is y = x² over [-2, 2] at α = 120°; Δs = 1.86e-5 mm gives 999,309 events (a turn
and a move per Δs; Δs = 9.3e-6 gives twice as many).  The board runs as fast as
possible and keeps a ``--state`` file, which this script reads to follow the run.

Printed per transport: steps, throughput, step→ack latency p50/p99, resends (from the
planner's summary), what the board executed (duplicates, rejects), what the monitor
heard, and each process's resident memory (psutil): idle before the run, when the run is
10 % through (past the warm-up of buffers and caches) and 98 % through, with the growth
between (the goal: < 10 %), beside its peak, its CPU time, its RSS at every tenth of the
run and, for a process whose warm-up outlasts the first 10 % (a monitor behind the run),
the growth from 30 %; and what the monitor said it missed (its warnings: gaps, steps let
go, steps recorded without their scene).
``--ds 1e-4`` makes a short run (~185k events); ``--window N`` (the planner's) slows the
run (e.g. 512: ~100 k steps/s here).
"""

from __future__ import annotations

import argparse
import contextlib
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import psutil

from piezoviz.ports import free_port, wait_for_port
from planner import ExplicitCurve, plan

PIEZOVIZ = [sys.executable, "-m", "piezoviz"]
CURVE = ["--curve", "x**2", "--x0", "-2", "--x-end", "2", "--alpha", "120"]


@dataclass
class Proc:
    """A child process, its output collected by a thread, its memory sampled on demand."""

    name: str
    argv: list[str]
    popen: subprocess.Popen[str] = field(init=False)
    out: list[str] = field(default_factory=list)
    err: list[str] = field(default_factory=list)
    rss: dict[str, int] = field(default_factory=dict)
    peak: int = 0
    cpu_s: float = 0.0  # user + system time so far (at the last sample)

    def __post_init__(self) -> None:
        self.popen = subprocess.Popen(
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.pumps = [
            threading.Thread(target=self._pump, args=(stream, sink), daemon=True)
            for stream, sink in ((self.popen.stdout, self.out), (self.popen.stderr, self.err))
        ]
        for pump in self.pumps:
            pump.start()
        self.ps = psutil.Process(self.popen.pid)

    @staticmethod
    def _pump(stream: object, sink: list[str]) -> None:
        for line in stream:  # type: ignore[attr-defined]
            sink.append(line)

    def wait_for(self, pattern: str, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while not any(re.search(pattern, line) for line in self.out):
            if self.popen.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{self.name} did not say {pattern!r}: {self.out} {self.err}")
            time.sleep(0.02)

    def sample(self, label: str | None = None) -> int:
        try:
            rss = int(self.ps.memory_info().rss)
            times = self.ps.cpu_times()
            self.cpu_s = times.user + times.system
        except psutil.Error:
            return 0
        self.peak = max(self.peak, rss)
        if label is not None:
            self.rss[label] = rss
        return rss

    def stop(self, timeout: float = 60.0) -> str:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(10)
        for pump in self.pumps:  # they end at the end of the output
            pump.join(10)
        return "".join(self.out)

    def wait_idle(self, timeout: float = 60.0, busy: float = 5.0) -> float:
        """Wait until the process uses under ``busy`` % of a core over 0.5 s (it has caught
        up); returns how long that took (s)."""
        t0 = time.monotonic()
        with contextlib.suppress(psutil.Error):
            self.ps.cpu_percent(None)
            while time.monotonic() - t0 < timeout:
                time.sleep(0.5)
                if self.ps.cpu_percent(None) < busy:
                    break
        return time.monotonic() - t0


@contextlib.contextmanager
def processes() -> Iterator[list[Proc]]:
    """Every process started in the block is stopped (SIGTERM, then SIGKILL) at its end."""
    started: list[Proc] = []
    try:
        yield started
    finally:
        for proc in reversed(started):
            if proc.popen.poll() is None:
                proc.popen.kill()
                proc.popen.wait(10)


def state_seq(path: Path) -> int:
    """The board's last executed step, from its ``--state`` file (-1 before any)."""
    try:
        data = path.read_bytes()
    except OSError:
        return -1
    return struct.unpack_from("<q", data, 16)[0] if len(data) >= 24 else -1


def wires(transport: str, tmp: Path, started: list[Proc]) -> tuple[list[str], list[str], list[str]]:
    """(board, monitor, planner) wire options; starts the CAN bus server when needed."""
    if transport == "zenoh":
        a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
        base = ["--transport", "zenoh", "--bench", "soak"]
        return (
            [*base, "--listen", a],
            [*base, "--zenoh-listen", b, "--zenoh-connect", a],
            [*base, "--connect", a, "--connect", b],
        )
    from transports.can import remote_server_command

    port = free_port()
    server = Proc("can-remote", remote_server_command(port, channel="soak"))
    started.append(server)
    wait_for_port(port, 20.0, server.popen, what="python-can-remote")
    can = ["--transport", "can", "--bench", "soak1", "--can-interface", "remote",
           "--can-channel", f"ws://127.0.0.1:{port}/"]  # fmt: skip
    return can, can, can


def soak(  # noqa: PLR0912, PLR0915  a benchmark: its steps in the order it measures them
    transport: str, ds: float, monitor: bool, timeout: float, window: int | None = None
) -> dict[str, object]:
    n = len(plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=ds))
    tmp = Path(tempfile.mkdtemp(prefix="piezoviz-soak-"))
    state = tmp / "board.state"
    with processes() as started:
        board_wire, monitor_wire, planner_wire = wires(transport, tmp, started)
        board = Proc("board", [*PIEZOVIZ, "board", *board_wire, "--state", str(state)])
        started.append(board)
        board.wait_for("ready")
        watched = [board]
        mon = None
        if monitor:
            mon = Proc(
                "monitor",
                [*PIEZOVIZ, "monitor", *monitor_wire, "--save", str(tmp / "soak.rrd")],
            )
            started.append(mon)
            mon.wait_for("monitoring")
            watched.append(mon)
        for proc in watched:
            proc.sample("ready")
        t0 = time.monotonic()
        run = Proc(
            "planner",
            [
                *PIEZOVIZ,
                "run",
                "--board",
                "external",
                "--board-timeout",
                "30",
                *CURVE,
                "--ds",
                repr(ds),
                *(["--window", str(window)] if window else []),
                *planner_wire,
            ],
        )
        started.append(run)
        watched.append(run)
        marks = {"start": 0.10 * n, "third": 0.30 * n, "end": 0.98 * n}
        marks.update({f"{k}0%": k / 10 * n for k in range(1, 10)})
        while run.popen.poll() is None and time.monotonic() - t0 < timeout:
            seq = state_seq(state)
            for label, at in marks.items():
                if seq >= at and label not in board.rss:
                    for proc in watched:
                        proc.sample(label)
            for proc in watched:
                proc.sample()
            time.sleep(0.05)
        wall = time.monotonic() - t0
        timed_out = run.popen.poll() is None
        if timed_out:
            run.popen.kill()
        run.stop()
        lag = mon.wait_idle() if mon is not None else 0.0  # the monitor catches up
        for proc in watched:
            proc.sample()  # its CPU time, the run done
        board_out = board.stop()
        monitor_out = mon.stop() if mon is not None else ""
    summary = "".join(run.out)
    figures: dict[str, object] = {
        "transport": transport, "events": n, "wall_s": wall, "timed_out": timed_out,
    }  # fmt: skip
    if found := re.search(
        r"(\d+)/(\d+) events acknowledged, (\d+) step sends "
        r"\((\d+) steps sent again in (\d+) go-backs?",
        summary,
    ):
        figures.update(zip(("acked", "steps", "sent", "resent", "resends"),
                           map(int, found.groups()), strict=True))  # fmt: skip
    if found := re.search(
        r"([\d.]+) s, ([\d,]+) events/s.*p50 ([\d,]+) µs p99 ([\d,]+) µs", summary
    ):
        elapsed, rate, p50, p99 = found.groups()
        figures.update(
            elapsed_s=float(elapsed),
            steps_per_s=int(rate.replace(",", "")),
            p50_us=int(p50.replace(",", "")),
            p99_us=int(p99.replace(",", "")),
        )
    if found := re.search(r"(\d+) executed, (\d+) duplicates, (\d+) rejected", board_out):
        figures.update(zip(("executed", "duplicates", "rejected"),
                           map(int, found.groups()), strict=True))  # fmt: skip
    if found := re.search(r"heard (\d+) messages", monitor_out):
        figures["monitor_messages"] = int(found.group(1))
        figures["monitor_lag_s"] = lag
    if mon is not None:
        said = [line.strip() for line in mon.err if "warning" in line]
        figures["monitor_warnings"] = said
        if found := re.search(r"([\d,]+) executed but not recorded", monitor_out):
            figures["monitor_missed"] = int(found.group(1).replace(",", ""))
    for proc in watched:
        ready, start, third, end = (proc.rss.get(k, 0) for k in ("ready", "start", "third", "end"))
        figures[f"rss_{proc.name}"] = (ready, start, end, proc.peak, third)
        figures[f"cpu_{proc.name}"] = proc.cpu_s
        figures.update({f"trace/rss_{proc.name}/{k}": v for k, v in proc.rss.items() if "%" in k})
    figures["errors"] = "".join(run.err).strip().splitlines()[-3:]
    shutil.rmtree(tmp, ignore_errors=True)
    return figures


def show(f: dict[str, object]) -> None:
    mb = 1 / 2**20
    print(f"\n== {f['transport']}: {f['events']:,} events, {f['wall_s']:.1f} s wall ==")
    if f["timed_out"]:
        print(f"  FAILED: the run did not end within {f['wall_s']:.0f} s (--timeout): its planner "
              "was killed; the figures below are of the run until then")  # fmt: skip
    if "acked" in f:
        print(f"  planner: {f['acked']:,}/{f['steps']:,} acknowledged, {f['sent']:,} sent, "
              f"{f['resent']:,} steps sent again in {f['resends']} go-backs")  # fmt: skip
    if "steps_per_s" in f:
        print(f"  throughput {f['steps_per_s']:,} steps/s over {f['elapsed_s']:.1f} s; "
              f"step→ack latency p50 {f['p50_us']:,} µs, p99 {f['p99_us']:,} µs")  # fmt: skip
    if "executed" in f:
        print(f"  board: {f['executed']:,} executed, {f['duplicates']:,} duplicates, "
              f"{f['rejected']:,} rejected")  # fmt: skip
    if "monitor_messages" in f:
        print(f"  monitor: heard {f['monitor_messages']:,} messages, busy for "
              f"{f['monitor_lag_s']:.1f} s after the run ended; "
              f"{f.get('monitor_missed', 0):,} steps executed but not recorded")  # fmt: skip
        said = f.get("monitor_warnings") or []
        assert isinstance(said, list)
        print(f"  monitor warned {len(said)} time(s)", *said[:4], sep="\n    ")
    trace = {k[6:]: v for k, v in f.items() if k.startswith("trace/") and isinstance(v, int)}
    for key, value in f.items():
        if key.startswith("rss_"):
            assert isinstance(value, tuple)
            ready, start, end, peak, third = (int(v) for v in value)
            before = f"{ready * mb:6.1f} MB idle, " if ready else ""
            if start and end:
                growth = (end / start - 1) * 100
                verdict = "flat" if growth < 10 else "GROWS"
                course = (f"{start * mb:6.1f} MB at 10 % → {end * mb:6.1f} MB at 98 % "
                          f"({growth:+.1f} %, {verdict})")  # fmt: skip
            else:
                course = "not measured at 10 % and 98 % (the run did not reach them)"
            print(f"  {key[4:]:8s} RSS {before}{course}, peak {peak * mb:.1f} MB; "
                  f"CPU {f.get('cpu_' + key[4:], 0.0):.1f} s")  # fmt: skip
            curve = [rss for k in range(1, 10) if (rss := trace.get(f"{key}/{k}0%"))]
            if curve:
                print(f"  {'':8s}     every 10 %:", " ".join(f"{r * mb:.0f}" for r in curve))
            if third and end:  # beside the goal: past a warm-up that outlasts the first 10 %
                print(f"  {'':8s}     {third * mb:6.1f} MB at 30 % → 98 %: "
                      f"{(end / third - 1) * 100:+.1f} %")  # fmt: skip
    if f.get("acked") != f.get("steps") and f.get("errors"):
        print("  planner said:", *f["errors"], sep="\n    ")  # type: ignore[misc]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ds", type=float, default=1.86e-5, help="Δs (mm); 1e-4 for a short run")
    parser.add_argument("--transport", nargs="+", default=["zenoh", "can"],
                        choices=("zenoh", "can"))  # fmt: skip
    parser.add_argument("--no-monitor", action="store_true", help="board and planner only")
    parser.add_argument("--timeout", type=float, default=400.0, help="per transport (s)")
    parser.add_argument("--window", type=int, help="the planner's --window (slows the run)")
    args = parser.parse_args()
    failed = False
    for transport in args.transport:
        figures = soak(transport, args.ds, not args.no_monitor, args.timeout, args.window)
        show(figures)
        failed |= bool(figures["timed_out"]) or figures.get("acked") != figures["events"]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
