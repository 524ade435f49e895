"""Several benches on one zenoh router: N boards, N planners and one monitor recording all.

``python benchmarks/many_benches.py [--benches 8] [--ds 0.002] [--path sin]``

One ``piezoviz router``; per bench ``bK`` (K = 1..N) a ``piezoviz board`` and a
``piezoviz run --board external``, all clients of the router, started together; one
``piezoviz monitor --bench '*'`` records every bench to one ``.rrd``.  Bench K runs
the y = x² path with Δs = ds·(1 + K/10), so that every bench has a different number
of steps and a step that reached another bench's board would show there.

Checked and printed: every planner acknowledged all its steps; every board executed
exactly its own bench's steps in one run, the run id its own planner printed, with no
duplicates, rejects or undecodable messages (a step of another bench would be an
``unknown-run`` reject or a second run); the monitor heard all N benches, and its
recording (read back with ``piezoviz review --format json``) holds every bench's steps
and acks (a bench's batches lost on the way to the monitor print FAILED lines and exit
1; ``LINGER`` in ``transports/zenoh.py`` is what keeps them).  ``--path sin`` runs
y = sin(x) over [0, 411] at Δs = 0.01 on every bench (99,937 events each, at Δs =
``--ds``·(1 + K/10) otherwise): a monitor that cannot keep up with 8 of them lets
steps go, and must then count, per bench, every executed step it did not record
(recorded + not recorded = executed, printed and checked).  Figures: wall time until
the last planner finished, per-bench steps/s and p99 latency, the aggregate steps/s,
and the monitor's: messages let go, steps recorded and counted as not recorded.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from soak import PIEZOVIZ, Proc, processes

from piezoviz.ports import free_port
from planner import ExplicitCurve, plan

#: --path: (the command line's path options, the curve planned here, fixed Δs or None)
PATHS: dict[str, tuple[list[str], ExplicitCurve, float | None]] = {
    "parabola": (
        ["--curve", "x**2", "--x0", "-2", "--x-end", "2", "--alpha", "120"],
        ExplicitCurve("x**2", x0=-2, x_end=2),
        None,
    ),
    "sin": (
        ["--curve", "sin(x)", "--x0", "0", "--x-end", "411", "--alpha", "120"],
        ExplicitCurve("sin(x)", x0=0, x_end=411),
        0.01,
    ),
}


def review(path: Path) -> dict[str, dict[str, Any]]:
    """``piezoviz review --format json``'s runs (per bench prefix), {} if it fails."""
    done = subprocess.run(
        [*PIEZOVIZ, "review", str(path), "--format", "json"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    try:
        runs: dict[str, dict[str, Any]] = json.loads(done.stdout)["runs"]
    except (ValueError, KeyError):
        print(f"  review failed: {done.stderr.strip()[-300:]}")
        return {}
    return runs


def bench_ds(ds: float, k: int) -> float:
    return ds * (1 + k / 10)


def main() -> int:  # noqa: PLR0912, PLR0915  a benchmark: its steps in the order it measures them
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--benches", type=int, default=8)
    parser.add_argument(
        "--ds", type=float, default=0.0002, help="Δs of bench 0 (mm); 0.002 for a short run"
    )
    parser.add_argument("--timeout", type=float, default=150.0, help="for the planners (s)")
    parser.add_argument("--keep", action="store_true", help="keep the recording")
    parser.add_argument("--path", choices=sorted(PATHS), default="parabola")
    args = parser.parse_args()
    path_args, curve, fixed_ds = PATHS[args.path]
    names = [f"b{k}" for k in range(1, args.benches + 1)]
    ds = {name: fixed_ds or bench_ds(args.ds, k) for k, name in enumerate(names, start=1)}
    steps = {name: len(plan(curve, alpha_deg=120, ds=ds[name])) for name in names}
    tmp = Path(tempfile.mkdtemp(prefix="piezoviz-benches-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    client = ["--transport", "zenoh", "--mode", "client"]
    failures: list[str] = []
    with processes() as started:
        router = Proc("router", [*PIEZOVIZ, "router", "--listen", endpoint])
        started.append(router)
        router.wait_for("router listening")
        boards = {}
        for name in names:
            boards[name] = Proc(
                f"board {name}",
                [*PIEZOVIZ, "board", *client, "--connect", endpoint, "--bench", name],
            )
            started.append(boards[name])
        monitor = Proc(
            "monitor",
            [
                *PIEZOVIZ,
                "monitor",
                *client,
                "--zenoh-connect",
                endpoint,
                "--bench",
                "*",
                "--save",
                str(tmp / "benches.rrd"),
            ],
        )
        started.append(monitor)
        for proc in [*boards.values(), monitor]:
            proc.wait_for("ready|monitoring", timeout=60)
        t0 = time.monotonic()
        planners = {}
        for name in names:
            planners[name] = Proc(
                f"planner {name}",
                [
                    *PIEZOVIZ,
                    "run",
                    "--board",
                    "external",
                    *client,
                    "--connect",
                    endpoint,
                    "--bench",
                    name,
                    *path_args,
                    "--ds",
                    repr(ds[name]),
                    "--board-timeout",
                    "30",
                ],
            )
            started.append(planners[name])
        for proc in planners.values():
            try:
                proc.popen.wait(max(1.0, args.timeout - (time.monotonic() - t0)))
            except subprocess.TimeoutExpired:  # a planner that hangs: a failure, reported
                failures.append(f"{proc.name} did not finish within {args.timeout:g} s")
        wall = time.monotonic() - t0
        outs = {name: proc.stop() for name, proc in planners.items()}
        lag = monitor.wait_idle(timeout=120)  # the monitor catches up with what it heard
        board_outs = {name: proc.stop() for name, proc in boards.items()}
        monitor_out = monitor.stop()
        router.stop()
    total = 0
    print(f"{len(names)} benches on one router, {sum(steps.values()):,} steps in all")
    for name in names:
        n, out, board_out = steps[name], outs[name], board_outs[name]
        run = re.search(r"run (0x[0-9a-f]+): (\d+)/(\d+) events acknowledged", out)
        rate = re.search(r"([\d,]+) events/s.*p99 ([\d,]+) µs", out)
        runs = re.findall(
            r"run (0x[0-9a-f]+): (\d+) executed, (\d+) duplicates, (\d+) rejected", board_out
        )
        undecodable = re.search(r"(\d+) undecodable", board_out)
        ok = (
            run is not None
            and run.group(2) == run.group(3) == str(n)
            and runs == [(run.group(1), str(n), "0", "0")]
            and undecodable is not None
            and undecodable.group(1) == "0"
        )
        if not ok:
            failures.append(f"{name}: planner {out.strip()[-300:]!r}; board {board_out!r}")
        total += n if ok else 0
        figures = f"{rate.group(1)} steps/s, p99 {rate.group(2)} µs" if rate else "no summary"
        print(f"  {name}: {n:,} steps, {'ok' if ok else 'FAILED'}; board ran {len(runs)} "
              f"run(s) {runs}; {figures}")  # fmt: skip
    heard = re.search(r"heard (\d+) messages from (\d+) bench\(es\): (.*)", monitor_out)
    if heard is None or int(heard.group(2)) != len(names):
        failures.append(f"monitor: {monitor_out.strip()!r}")
    else:
        print(f"  monitor heard {int(heard.group(1)):,} messages from {heard.group(2)} benches, "
              f"busy for {lag:.1f} s after the last planner")  # fmt: skip
    let_go = re.search(r"let go ([\d,]+) message", monitor_out)
    print(f"  the monitor's transport let go {let_go.group(1) if let_go else 0} message(s)")
    recorded = review(tmp / "benches.rrd")
    for name in names:
        got = recorded.get(f"benches/{name}", {})
        events, acked, missed = (got.get(k) or 0 for k in ("events", "acked", "missed"))
        line = (f"recorded {events:,} steps and counted {missed:,} as not recorded, "
                f"{acked:,} acked, of {steps[name]:,}")  # fmt: skip
        said = re.search(rf"bench {name}: .* ([\d,]+) executed but not recorded", monitor_out)
        lines_say = int(said.group(1).replace(",", "")) if said else None
        print(f"  {name}: {line}; the monitor's line says {lines_say} not recorded")
        if events + missed != steps[name] or acked != steps[name] or lines_say != missed:
            failures.append(f"monitor's recording of {name}: {line}")
    size = (tmp / "benches.rrd").stat().st_size / 2**20
    whole = not any("recording" in f for f in failures)
    print(f"  the recording ({size:.0f} MB) has or counts every bench's steps, has its acks: "
          f"{whole}")  # fmt: skip
    if args.keep:
        print(f"  kept {tmp}")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"all benches done in {wall:.1f} s: {total / wall:,.0f} steps/s over all benches")
    for failure in failures:
        print("FAILED:", failure)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
