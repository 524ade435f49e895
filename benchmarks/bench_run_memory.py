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
with the plan is rerun's own (its file sink's index: a chunk per entity for each
block of executed steps, and of each of the plan's series per planner's block),
printed beside the file's size, and the recording's chunks by entity (the most first).

Beside each recording, rerun's file sink alone: a process that reads that recording's
chunks (``rerun.chunk.RrdReader``, streamed) and sends each again
(``rerun.send_chunks``) to a new ``rerun.FileSink``, waiting for it every
:data:`REPLAY_FLUSH` chunks as a run waits for its sink; and the same process reading
only.  Its peak RSS beside ours says how much of a long run's growth is the sink's own,
for the same chunks, and the chunk count how many it keeps an index entry for.

Of the long recording, the sink alone again, one thing changed each time: its footer not
written (``write_footer=False``), then glibc's ``malloc_trim(0)`` called every
:data:`REPLAY_FLUSH` chunks (freed heap handed back to the kernel), then one malloc arena
(``mallopt(M_ARENA_MAX, 1)``, what ``MALLOC_ARENA_MAX=1`` sets).  Each prints its
anonymous RSS (``RssAnon``) every :data:`TRACE_EVERY` chunks, before the sink is closed and
after: a step where the index's buffers double shows where the memory goes, and the
footer's peak is the kernel's peak beside the last figure before the close.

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
from collections import Counter
from pathlib import Path

PIEZOVIZ = [sys.executable, "-m", "piezoviz"]
SHORT_X_END = 411.0  # ~100 k events of sin(x) at Δs = 0.01
GOAL = 1.2
#: Chunks the sink-alone replay sends between two waits for its sink.
REPLAY_FLUSH = 8
#: Entities whose chunks are counted by name, the most first.
BY_ENTITY = 8
#: Chunks between two figures of the sink's memory in a traced replay.
TRACE_EVERY = 1000
#: The sink alone with one thing changed: name, then the replay's option.
SINK_VARIANTS = (
    ("as a run writes it", "traced"),
    ("no footer", "no-footer"),
    ("malloc_trim(0) each flush", "trim"),
    ("one malloc arena", "arena"),
)
_M_ARENA_MAX = -8


def anon_mib() -> int:
    """This process's anonymous resident memory (MiB), from the kernel."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1]) // 1024
    return -1


def replay(source: Path, out: Path | None, variant: str = "") -> None:
    """Send the chunks of ``source`` again to a file sink writing ``out`` (None: read
    them only); print how many (with a ``variant``, the sink's memory as it goes too)."""
    import ctypes

    import rerun as rr
    from rerun.chunk import RrdReader

    libc = ctypes.CDLL("libc.so.6") if variant in ("trim", "arena") else None
    if libc is not None and variant == "arena":
        libc.mallopt(_M_ARENA_MAX, 1)
    reader = RrdReader(source)
    chunks = reader.stream(store=reader.recordings()[0])
    if out is None:
        by_entity = Counter(str(chunk.entity_path) for chunk in chunks)
        print(", ".join(f"{path} {n:,}" for path, n in by_entity.most_common(BY_ENTITY)))
        print(f"chunks {sum(by_entity.values())}")
        return
    stream = rr.RecordingStream("piezoviz-bench-sink")
    footer = {"write_footer": False} if variant == "no-footer" else {}
    stream.set_sinks(rr.FileSink(str(out), **footer))
    sent = 0
    trace = []
    for chunk in chunks:
        rr.send_chunks(chunk, recording=stream)
        sent += 1
        if sent % REPLAY_FLUSH == 0:
            stream.flush()
            if libc is not None and variant == "trim":
                libc.malloc_trim(0)
        if variant and sent % TRACE_EVERY == 0:
            trace.append(f"{sent:,}: {anon_mib()}")
    stream.flush()
    if variant:
        trace.append(f"before the close: {anon_mib()}")
    stream.disconnect()
    if variant:
        trace.append(f"after: {anon_mib()}")
        print(f"anon MiB by chunks sent {', '.join(trace)}")
    print(f"chunks {sent}")


def _replayed(argv: list[str]) -> tuple[str, int]:
    """What a replay child printed, and its peak RSS (bytes)."""
    child = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert child.stdout is not None
    out = child.stdout.read()
    _, status, usage = os.wait4(child.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"`{' '.join(argv)}` failed:\n{out}")
    return out, usage.ru_maxrss * 1024


def sink_variants(rrd: Path) -> list[str]:
    """The sink alone on ``rrd``'s chunks, one thing changed at a time: a line each of its
    peak RSS and its memory as it goes."""
    lines = []
    again = rrd.with_suffix(".again.rrd")
    for name, variant in SINK_VARIANTS:
        argv = [sys.executable, __file__, "--replay", str(rrd), str(again), variant]
        out, rss = _replayed(argv)
        trace = next((line for line in out.splitlines() if line.startswith("anon")), "")
        lines.append(f"      sink alone, {name:<26} peak RSS {rss / 2**20:7.1f} MiB; {trace}")
    again.unlink(missing_ok=True)
    return lines


def sink_alone(rrd: Path) -> tuple[int, int, int, str]:
    """(chunks, peak RSS of the sink alone, peak RSS of reading alone, the chunks of the
    entities with the most) for ``rrd``'s chunks."""
    rss = []
    chunks, by_entity = 0, ""
    for target in (str(rrd.with_suffix(".again.rrd")), "-"):
        out, peak = _replayed([sys.executable, __file__, "--replay", str(rrd), target])
        chunks = int(out.split()[-1])
        by_entity = out.splitlines()[0] if target == "-" else by_entity
        rss.append(peak)
    rrd.with_suffix(".again.rrd").unlink(missing_ok=True)
    return chunks, rss[0], rss[1], by_entity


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
    parser.add_argument("--replay", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.replay:
        source, target, *variant = args.replay
        replay(Path(source), None if target == "-" else Path(target), *variant)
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
                variants = sink_variants(rrd) if extra and name == "long" else []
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
                chunks, alone[name], read, by_entity = sink
                print(
                    f"      {name:<5} rerun's file sink alone, the same {chunks:,} chunks: "
                    f"peak RSS {alone[name] / 2**20:7.1f} MiB (reading them only "
                    f"{read / 2**20:.1f} MiB)\n      {name:<5} chunks by entity: {by_entity}",
                    flush=True,
                )
            for line in variants:
                print(line, flush=True)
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
