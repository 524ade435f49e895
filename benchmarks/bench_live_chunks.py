"""What a live view is sent: entities, chunks and rows a second, at ~40 and ~1,000 events/s.

``python benchmarks/bench_live_chunks.py [--rate 40 --rate 1000] [--seconds 30]
[--baseline REV]``

rerun's viewer pays per chunk (ingestion, index, queries) and per row (what its views draw):
this counts both, for what a viewer watching a run is sent.  A :class:`Recorder` with the
live settings of a viewer that no file records (its batch period, its live scene, and only
what its views draw) is fed what a paced board sends — an ack and a telemetry every 20 ms, the steps
executed at ``--rate`` events/s — for ``--seconds`` s of the wall clock, its batches on its own
thread as in a live run, to a file sink; the file is then read back with rerun's own reader
(:class:`rerun.chunk.RrdReader`), and its chunks counted per entity.  No browser: the figures
are counts, not timings (a busy machine moves them little).

What it prints, per rate: the temporal chunks and rows a second of the run (those a run
sends once — the plan's own series, the static scene — apart), and per entity.
``--baseline REV`` counts the same on the code of git revision ``REV`` (a temporary
worktree), in the same run, and prints both with their ratio.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

from bench_live_view import (  # noqa: E402
    CASES,
    PACE_1K,
    SINE,
    BoardSteps,
    Case,
    Proc,
    checkout,
    listening,
    processes,
    start_runs,
)

#: The Fig. 5 quartic, as the browser benchmark's ~40 events/s case plans it.
QUARTIC = "1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5"
#: The board's ack and telemetry period (s of bench time): the virtual board's defaults.
REPORT_S = 0.02


def _plan(rate: float, seconds: float) -> Any:
    """A plan of at least ``rate × seconds`` events: the quartic by Δs = 0.015 for a slow
    run, y = sin(x) by Δs = 0.01 for a fast one (the browser benchmark's paths)."""
    from planner import ExplicitCurve, plan

    if rate <= 100:
        return plan(ExplicitCurve(QUARTIC, x0=-4.0, x_end=3.0), alpha_deg=30.0, ds=0.015)
    x_end = max(10.0, rate * seconds * 0.01 * 0.8)
    return plan(ExplicitCurve("sin(x)", x0=0.0, x_end=x_end), ds=0.01)


def measure(rate: float, seconds: float, path: Path) -> dict[str, Any]:
    """Feed a live recorder ``seconds`` of a board at ``rate`` events/s; count what it sent."""
    import rerun as rr

    from piezoviz.viz import recorder as rec
    from transports.messages import Ack, Telemetry
    from transports.protocol import Status

    plan = _plan(rate, seconds)
    stream = rr.RecordingStream("piezoviz-bench-chunks")
    stream.set_sinks(rr.FileSink(str(path)))
    live: dict[str, Any] = {}
    params = inspect.signature(rec.Recorder.__init__).parameters
    if "scene_rate" in params:  # the live scene of a viewer that no file records
        live["scene_rate"] = rec.live_scene_rate(viewer=True, file=False)
    alone = {"file": False} if "file" in inspect.signature(rec.live_interval).parameters else {}
    interval = rec.live_interval(viewer=True, **alone)  # a viewer alone's batch period
    recorder = rec.Recorder.for_plan(stream, plan, interval=interval, **live)
    recorder.start_live(plan)  # its batches on its own thread, as a live run's
    run, n = 0x1234, len(plan)
    steps = min(n, int(rate * seconds))
    began = time.monotonic()
    for k in itertools.count():
        t = k * REPORT_S  # the board's reports, paced on the wall clock
        time.sleep(max(0.0, began + t - time.monotonic()))
        seq = min(int(t * rate), steps - 1)
        x, y, alpha = float(plan.x[seq]), float(plan.y[seq]), float(plan.alpha_deg[seq])
        recorder.observe(Ack(run, seq, x, y, alpha))
        sector = int(plan.actuator[seq])
        volts = [100.0 if j + 1 == sector else 0.0 for j in range(plan.actuators)]
        recorder.observe(Telemetry(run, seq, t, x, y, alpha, sector, volts, Status.MOVING))
        if seq >= steps - 1:
            break
    span = time.monotonic() - began
    recorder.close()
    stream.flush()
    stream.disconnect()
    return {"interval": interval, "span": span, "steps": steps, **_count(path)}


def _count(path: Path) -> dict[str, Any]:
    """Chunks and rows per entity of the recording at ``path``: temporal on ``step`` (what the
    live batches send), and the rest (static, or the plan's series on ``plan_step`` only)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    entry = reader.recordings()[0]
    chunks: dict[str, int] = defaultdict(int)
    rows: dict[str, int] = defaultdict(int)
    once = 0
    for chunk in reader.stream(store=entry):
        batch = chunk.to_record_batch()
        if chunk.is_static or "step" not in batch.schema.names:
            once += 1
            continue
        chunks[chunk.entity_path] += 1
        rows[chunk.entity_path] += batch.num_rows
    return {"chunks": dict(chunks), "rows": dict(rows), "once": once}


def _run_on(code: Path, rate: float, seconds: float) -> dict[str, Any]:
    """:func:`measure` in a process of its own on the code in ``code``."""
    with tempfile.TemporaryDirectory(prefix="piezoviz-chunks-") as tmp:
        env = dict(os.environ, CI="1", PYTHONPATH=str(code))
        argv = [sys.executable, __file__, "--worker", str(rate), str(seconds), tmp]
        out = subprocess.run(argv, env=env, cwd=code, capture_output=True, text=True, check=False)
        if out.returncode:
            raise RuntimeError(f"the count on {code} failed: {out.stderr[-800:]}")
        result: dict[str, Any] = json.loads(out.stdout.splitlines()[-1])
        return result


def _per_s(result: dict[str, Any]) -> tuple[float, float, float]:
    """(chunks a batch, chunks a second, rows a second)."""
    span = result["span"]
    entities = sum(result["chunks"].values()) * result["interval"] / span
    chunks = sum(result["chunks"].values()) / span
    rows = sum(result["rows"].values()) / span
    return entities, chunks, rows


def report(rate: float, results: list[tuple[str, dict[str, Any]]]) -> None:
    print(f"\n~{rate:,.0f} events/s:")
    for label, r in results:
        entities, chunks, rows = _per_s(r)
        print(
            f"  [{label}] {r['steps']:,} steps in {r['span']:.1f} s, a batch every "
            f"{r['interval']:g} s: "
            f"{len(r['chunks'])} entities, {entities:.1f} chunks a batch, {chunks:.1f} chunks/s, "
            f"{rows:,.0f} rows/s ({r['once']} chunks sent once: the static scene, the plan)"
        )
    if len(results) == 2:
        (_, new), (base_label, old) = results
        _, c_new, r_new = _per_s(new)
        _, c_old, r_old = _per_s(old)
        print(
            f"  this / {base_label}: chunks/s × {c_new / c_old:.2f}, rows/s × {r_new / r_old:.2f}"
        )
    span = {label: r["span"] for label, r in results}
    names = sorted({e for _, r in results for e in r["chunks"]})
    head = "".join(f"{label + ' chunks/s':>18}{'rows/s':>10}" for label, _ in results)
    print(f"  {'entity':<28}{head}")
    for name in names:
        cells = "".join(
            f"{r['chunks'].get(name, 0) / span[label]:>18.1f}"
            f"{r['rows'].get(name, 0) / span[label]:>10,.0f}"
            for label, r in results
        )
        print(f"  {name:<28}{cells}")


def monitor_feed(benches: int, code: Path, budget_s: float) -> dict[str, Any]:
    """What ``piezoviz monitor --bench '*' --serve-web`` of ``benches`` benches at ~1,250
    events/s each (the browser benchmark's ``monitor-Nx1k``) gives its viewer each second,
    counted at its streams (``viewer_feed.py``; no browser)."""
    from piezoviz.ports import free_port, wait_for_port

    case = next((c for c in CASES if c.benches == benches), None) or Case(
        f"monitor-{benches}x1k", "monitor", SINE, PACE_1K, benches=benches
    )
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    names = [f"feed-{benches}-{k}" for k in range(benches)]
    steps = BoardSteps()
    with tempfile.TemporaryDirectory(prefix="piezoviz-feed-") as tmp, processes(code) as start:
        out = Path(tmp) / "feed.json"
        start("router", "router", "--listen", endpoint)
        wait_for_port(port, 30)
        feed = Path(__file__).with_name("viewer_feed.py")
        client = ["--mode", "client", "--connect", endpoint]
        env = dict(os.environ, CI="1", PYTHONPATH=str(code), PYTHONUNBUFFERED="1")
        argv = [sys.executable, str(feed), str(out), "monitor", "--bench", "*", *client]
        monitor = Proc("monitor", [*argv, "--serve-web"], env, code)
        try:
            monitor.wait_for("monitoring bench", 60)
            with listening(endpoint, steps):
                runs = start_runs(case, start, endpoint, names, monitor)
                deadline = time.monotonic() + budget_s
                while time.monotonic() < deadline and any(p.popen.poll() is None for p in runs):
                    time.sleep(0.2)
                time.sleep(3.0)  # the last batches
        finally:
            monitor.stop()
        result: dict[str, Any] = json.loads(out.read_text()) if out.exists() else {}
    result["boards"] = steps.per_board()
    return result


def report_feed(benches: int, label: str, feed: dict[str, Any]) -> None:
    """What the viewer was sent, second by second: calls and kB by kind."""
    kinds = ("columns", "log", "static", "blueprint", "property")
    print(f"\nmonitor of '*', {benches} benches [{label}]: {feed.get('boards', '')}")
    print(f"  {'s':>4}" + "".join(f"{k + ' n/kB':>20}" for k in kinds))
    totals = {k: [0, 0] for k in kinds}
    for second, cells in feed.get("seconds", {}).items():
        line = f"  {second:>4}"
        for k in kinds:
            n, b = cells.get(k, [0, 0])
            totals[k][0] += n
            totals[k][1] += b
            line += f"{f'{n}/{b / 1000:,.0f}' if n else '-':>20}"
        print(line)
    span = max(1, len(feed.get("seconds", {})))
    print(f"  {'all':>4}" + "".join(f"{f'{n}/{b / 1000:,.0f}':>20}" for n, b in totals.values()))
    print(f"  per second over {span} s: "
          + ", ".join(f"{k} {n / span:.1f} ({b / span / 1000:,.0f} kB)"
                      for k, (n, b) in totals.items()))  # fmt: skip
    top = sorted(feed.get("entities", {}).items(), key=lambda kv: -kv[1][1])[:12]
    print("  largest by bytes: " + "; ".join(f"{e} {n}x {b / 1000:,.0f} kB" for e, (n, b) in top))


def main() -> int:
    if len(sys.argv) == 5 and sys.argv[1] == "--worker":
        rate, seconds, tmp = float(sys.argv[2]), float(sys.argv[3]), Path(sys.argv[4])
        print(json.dumps(measure(rate, seconds, tmp / "live.rrd")))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, action="append", help="events/s (40, 1000)")
    parser.add_argument("--seconds", type=float, default=30.0, help="of the run (default 30)")
    parser.add_argument("--baseline", metavar="REV", help="also count on REV's code")
    parser.add_argument(
        "--benches",
        type=int,
        action="append",
        help="instead: what a monitor of '*' of N benches at ~1,250 events/s each sends its "
        "viewer, second by second (real boards and runs behind a router)",
    )
    parser.add_argument("--budget", type=float, default=120.0, help="s per --benches count")
    parser.add_argument("--keep", type=Path, help="--benches: keep each count's JSON here")
    args = parser.parse_args()
    codes = [("this", ROOT)]
    with contextlib.ExitStack() as stack:
        if args.baseline:
            codes.append((args.baseline, stack.enter_context(checkout(args.baseline))))
        if args.benches:
            for benches in args.benches:
                for label, code in codes:
                    feed = monitor_feed(benches, code, args.budget)
                    if args.keep is not None:
                        args.keep.mkdir(parents=True, exist_ok=True)
                        name = f"feed-{benches}-{label.replace('/', '_')}.json"
                        (args.keep / name).write_text(json.dumps(feed))
                    report_feed(benches, label, feed)
            return 0
        for rate in args.rate or [40.0, 1000.0]:
            report(rate, [(label, _run_on(code, rate, args.seconds)) for label, code in codes])
    return 0


if __name__ == "__main__":
    sys.exit(main())
