"""The planner's memory over a run: `piezoviz run` of a 10 M-event plan beside a 100 k one.

`piezoviz run` pulls its steps from the planner block by block as the window
takes them (:class:`piezoviz.plansource.PlanSource`, :class:`piezoviz.flow.Window`),
so its peak RSS should not grow with the plan.  Both runs are measured here, in
the same invocation, as whole processes (`piezoviz run`, its board internal:
the board's memory is counted too) on y = sin(x), Δs = 0.01, over x in
[0, 411] (~100 k events) and [0, 41 100] (~10 M events).  Each process's peak
RSS comes from the kernel (``wait4``'s ``ru_maxrss``).

Goal: the long run's peak RSS within 1.2x of the short one's.

The ``save`` case runs the same two plans with ``--save FILE.rrd`` (a temporary
file, removed after each run): the recording takes the plan block by block too
(:func:`piezoviz.viz.runlog.run_recording` with a ``PlanSource``), so what grows
with the plan is rerun's own (its file sink's index, ~a chunk per entity and
8,192 rows), printed beside the file's size.

Beside each recording, rerun's file sink alone: a process that reads that recording's
chunks (``rerun.chunk.RrdReader``, streamed) and sends each again
(``rerun.send_chunks``) to a new ``rerun.FileSink``, waiting for it every
:data:`REPLAY_FLUSH` chunks as a run waits for its sink; and the same process reading
only.  Its peak RSS beside ours says how much of a long run's growth is the sink's own,
for the same chunks, and the chunk count how many it keeps an index entry for.

    python benchmarks/bench_run_memory.py [--transport zenoh|loopback|can] [--scale 100]
        [--case plain|save|both]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PIEZOVIZ = [sys.executable, "-m", "piezoviz"]
SHORT_X_END = 411.0  # ~100 k events of sin(x) at Δs = 0.01
GOAL = 1.2
#: Chunks the sink-alone replay sends between two waits for its sink.
REPLAY_FLUSH = 8


def replay(source: Path, out: Path | None) -> None:
    """Send the chunks of ``source`` again to a file sink writing ``out`` (None: read
    them only); print how many."""
    import rerun as rr
    from rerun.chunk import RrdReader

    reader = RrdReader(source)
    chunks = reader.stream(store=reader.recordings()[0])
    if out is None:
        print(f"chunks {sum(1 for _ in chunks)}")
        return
    stream = rr.RecordingStream("piezoviz-bench-sink")
    stream.set_sinks(rr.FileSink(str(out)))
    sent = 0
    for chunk in chunks:
        rr.send_chunks(chunk, recording=stream)
        sent += 1
        if sent % REPLAY_FLUSH == 0:
            stream.flush()
    stream.flush()
    stream.disconnect()
    print(f"chunks {sent}")


def sink_alone(rrd: Path) -> tuple[int, int, int]:
    """(chunks, peak RSS of the sink alone, peak RSS of reading alone) for ``rrd``'s chunks."""
    rss = []
    chunks = 0
    for target in (str(rrd.with_suffix(".again.rrd")), "-"):
        argv = [sys.executable, __file__, "--replay", str(rrd), target]
        child = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        assert child.stdout is not None
        out = child.stdout.read()
        _, status, usage = os.wait4(child.pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"`{' '.join(argv)}` failed:\n{out}")
        chunks = int(out.split()[-1])
        rss.append(usage.ru_maxrss * 1024)
    rrd.with_suffix(".again.rrd").unlink(missing_ok=True)
    return chunks, rss[0], rss[1]


def run(transport: str, x_end: float, extra: list[str]) -> tuple[int, float, float, str]:
    """Peak RSS (bytes), wall time (s) and events/s of one `piezoviz run`; its summary."""
    argv = [
        *PIEZOVIZ,
        "run",
        "--transport",
        transport,
        "--curve",
        "sin(x)",
        "--x0",
        "0",
        "--x-end",
        f"{x_end:g}",
        "--ds",
        "0.01",
        "--max-steps",
        "100000000",
        *extra,
    ]
    t0 = time.monotonic()
    child = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert child.stdout is not None
    out = child.stdout.read()
    _, status, usage = os.wait4(child.pid, 0)
    took = time.monotonic() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"`{' '.join(argv)}` failed:\n{out}")
    child.returncode = os.waitstatus_to_exitcode(status)
    found = re.search(r"([\d,]+) events/s", out)
    rate = float(found.group(1).replace(",", "")) if found else float("nan")
    return usage.ru_maxrss * 1024, took, rate, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transport", default="zenoh", choices=("zenoh", "loopback", "can"))
    parser.add_argument(
        "--scale", type=float, default=100.0, help="the long run is this many times longer"
    )
    parser.add_argument(
        "--case",
        default="both",
        choices=("plain", "save", "both"),
        help="plain runs, runs with --save FILE.rrd, or both (default)",
    )
    parser.add_argument("--replay", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.replay:
        source, target = args.replay
        replay(Path(source), None if target == "-" else Path(target))
        return
    cases = ("plain", "save") if args.case == "both" else (args.case,)
    for case in cases:
        runs = {}
        alone: dict[str, int] = {}
        for name, x_end in (("short", SHORT_X_END), ("long", SHORT_X_END * args.scale)):
            with tempfile.TemporaryDirectory(prefix="bench-run-memory-") as tmp:
                rrd = Path(tmp) / "run.rrd"
                extra = ["--save", str(rrd)] if case == "save" else []
                rss, took, rate, out = run(args.transport, x_end, extra)
                size = f", {rrd.stat().st_size / 2**20:,.0f} MiB recorded" if extra else ""
                sink = sink_alone(rrd) if extra else None
            events = re.search(r"(\d+)/(\d+) events acknowledged", out)
            count = int(events.group(2)) if events else 0
            runs[name] = rss
            print(
                f"{case:<5} {name:<5} x ∈ [0, {x_end:g}]: {count:>11,} events acknowledged, "
                f"peak RSS {rss / 2**20:7.1f} MiB, {took:6.1f} s in all, {rate:,.0f} events/s "
                f"on the wire ({args.transport}, board internal){size}",
                flush=True,
            )
            if sink is not None:
                chunks, alone[name], read = sink
                print(
                    f"      {name:<5} rerun's file sink alone, the same {chunks:,} chunks: "
                    f"peak RSS {alone[name] / 2**20:7.1f} MiB (reading them only "
                    f"{read / 2**20:.1f} MiB)",
                    flush=True,
                )
        ratio = runs["long"] / runs["short"]
        verdict = "met" if ratio <= GOAL else "NOT met"
        print(f"{case}: peak RSS long/short: {ratio:.3f} (goal ≤ {GOAL}: {verdict})", flush=True)
        if alone:
            grown, sink_grown = runs["long"] - runs["short"], alone["long"] - alone["short"]
            print(
                f"{case}: grown {grown / 2**20:.1f} MiB; rerun's file sink alone, the same "
                f"chunks: grown {sink_grown / 2**20:.1f} MiB, long/short "
                f"{alone['long'] / alone['short']:.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
