"""Recordings at scale: review, export (Parquet, CSV, MCAP) and figure of 100 k to 10 M events.

Each recording is made as a user makes one, and measured too: `piezoviz run --curve
"sin(x)" --x0 0 --x-end X --ds 0.01 --save FILE.rrd` (x to 411, 4,110 and 41,100:
~100 k, 1 M and 10 M events; a loopback wire, the board internal).  Then each reading
command runs as a process of its own: `review --format json`, `export` to Parquet, CSV
and MCAP, `figure --from`; the kernel gives its peak RSS, user + system CPU time and
wall time (``wait4``), and events/s are the recording's events over each.

Baselines measured in the same run:

* the same columns (the export's schema, as many rows) written from memory: to Parquet
  with the export's settings, to CSV by pyarrow's writer (``csv from memory``) and by
  the export's (polars, ``csv-polars from memory``): what writing alone costs, and what
  the export's CSV writer saves;
* foxglove-sdk writing the same series (α of every event, θ of every turn, ε of every
  move) one ``Channel.log`` call a message, from memory: the per-message writer;
* with ``--baseline-ref REV``, the same commands of the code at REV (``git archive``),
  each right after this code's (``--baseline-upto SIZE``: at sizes up to SIZE only, for
  a REV that holds the whole recording).

With ``--footerless``, ``run --save`` is measured again with rerun's file sink told not
to write its footer (``write_footer=False``, what rerun offers for a flat sink), and
review and the Parquet export of that recording beside the one with a footer.  Each
MCAP file is read by Foxglove's TypeScript reader (``@mcap/core`` and ``@mcap/support``
in node, ``tests/mcap_helpers.py``: installed from npm once) when it can be had.

Goals: peak RSS of review and of each export at 10 M within 1.3x of 1 M, at 1 M within
1.3x of 100 k; `run --save` at 10 M within 1.2x of 100 k; Parquet and CSV at >= 1 M
events/s, MCAP at >= 250 k events/s on the 1 M recording.  A shared machine is noisy:
the load is printed, and each figure is the best of ``--repeat`` runs.

    python benchmarks/bench_recordings.py [--sizes 100k,1M,10M] [--keep DIR]
        [--repeat N] [--baseline-ref REV [--baseline-upto SIZE]] [--footerless]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SIZES = {"100k": 411.0, "1M": 4110.0, "10M": 41100.0}
#: The reading commands, after `piezoviz`: {rrd} and {out} are filled in.
COMMANDS = {
    "review": ["review", "{rrd}", "--format", "json"],
    "parquet": ["export", "{rrd}", "-o", "{out}.parquet"],
    "csv": ["export", "{rrd}", "-o", "{out}.csv"],
    "mcap": ["export", "{rrd}", "--format", "mcap", "-o", "{out}.mcap"],
    "figure": ["figure", "--from", "{rrd}", "-o", "{out}.png"],
}
MEMORY_GOAL = 1.3
SAVE_GOAL = 1.2
RATE_GOALS = {"parquet": 1e6, "csv": 1e6, "mcap": 250e3}
#: `run --save` with rerun's file sink writing no footer (a flat sink).
FOOTERLESS = (
    "import sys, rerun as rr; sink = rr.FileSink; "
    "rr.FileSink = lambda path, **kw: sink(path, write_footer=False); "
    "from piezoviz.cli import main; sys.exit(main(sys.argv[1:]))"
)


@dataclass(frozen=True)
class Measured:
    """One process: peak RSS (bytes), CPU (user + system, s), wall (s), its output."""

    rss: int
    cpu: float
    wall: float
    out: str

    def line(self, events: int | None = None) -> str:
        text = (
            f"wall {self.wall:7.2f} s  cpu {self.cpu:7.2f} s  peak RSS {self.rss / 2**20:7.1f} MiB"
        )
        if events:
            text += (
                f"  {events / self.wall:>11,.0f} events/s (wall)  {events / self.cpu:>11,.0f} (cpu)"
            )
        return text


def measure(
    argv: list[str], *, env: dict[str, str] | None = None, cwd: Path | None = None
) -> Measured:
    """Run ``argv`` to its end; what the kernel says it took."""
    t0 = time.monotonic()
    child = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=cwd
    )
    assert child.stdout is not None
    out = child.stdout.read()
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.monotonic() - t0
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise SystemExit(f"`{' '.join(argv)}` failed ({code}):\n{out[-3000:]}")
    return Measured(usage.ru_maxrss * 1024, usage.ru_utime + usage.ru_stime, wall, out)


def best(argv: list[str], repeat: int, **kw: object) -> Measured:
    """The best of ``repeat`` runs: the least CPU (the machine is shared), its RSS the least."""
    runs = [measure(argv, **kw) for _ in range(repeat)]  # type: ignore[arg-type]
    fastest = min(runs, key=lambda m: m.cpu)
    return Measured(min(m.rss for m in runs), fastest.cpu, min(m.wall for m in runs), fastest.out)


def piezoviz(*args: str) -> list[str]:
    return [sys.executable, "-m", "piezoviz", *args]


def record(rrd: Path, x_end: float, *, footerless: bool = False) -> tuple[Measured, int]:
    """`run --save` of sin(x) to ``x_end``; (its measurement, its events)."""
    args = [
        "run", "--transport", "loopback", "--curve", "sin(x)", "--x0", "0",
        "--x-end", f"{x_end:g}", "--ds", "0.01", "--max-steps", "100000000", "--save", str(rrd),
    ]  # fmt: skip
    argv = [sys.executable, "-c", FOOTERLESS, *args] if footerless else piezoviz(*args)
    measured = measure(argv, env=dict(os.environ, CI="1"))
    found = re.search(r"(\d+)/(\d+) events acknowledged", measured.out)
    return measured, int(found.group(2)) if found else 0


def events_of(rrd: Path) -> int:
    """The events a recording holds, as review counts them."""
    import json

    done = subprocess.run(
        piezoviz("review", str(rrd), "--format", "json"), capture_output=True, text=True, check=True
    )
    return int(json.loads(done.stdout)["events"])


@contextmanager
def baseline_tree(rev: str | None) -> Iterator[Path | None]:
    """The code at ``rev`` in a temporary directory (None: no such baseline)."""
    if not rev:
        yield None
        return
    with tempfile.TemporaryDirectory(prefix="bench-recordings-base-") as tmp:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", rev], capture_output=True, check=True
        )
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        yield Path(tmp)


# -- the baselines that write from memory (run as children of this script) -----------
def write_from_memory(fmt: str, n: int, out: Path) -> None:
    """pyarrow writing ``n`` rows of the export's columns to ``out``, or foxglove-sdk
    writing the series of ``n`` events a message per call."""
    import numpy as np
    import pyarrow as pa

    rng = np.random.default_rng(1)
    if fmt == "mcap":
        import json

        import foxglove

        context = foxglove.Context()
        schema = foxglove.Schema(name="piezoviz.Series", encoding="jsonschema", data=b"{}")
        values = rng.random(n).tolist()
        with foxglove.open_mcap(out, allow_overwrite=True, context=context):
            channels = [
                foxglove.Channel(
                    f"/run/{name}", message_encoding="json", schema=schema, context=context
                )
                for name in ("alpha_deg", "theta_deg", "error")
            ]
            for i, value in enumerate(values):
                channels[0].log(json.dumps({"seq": i, "value": value}).encode(), log_time=i)
                channels[1 + i % 2].log(json.dumps({"seq": i, "value": value}).encode(), log_time=i)
        return
    import pyarrow.csv as pcsv

    from piezoviz.viz.tables import EVENT_SCHEMA, parquet_writer, write_csv

    columns: list[pa.Array] = []
    for kind in EVENT_SCHEMA:
        if pa.types.is_dictionary(kind.type):
            labels = pa.array(["start", "turn", "move"])
            columns.append(
                pa.DictionaryArray.from_arrays(
                    pa.array(rng.integers(0, 3, n).astype(kind.type.index_type.to_pandas_dtype())),
                    labels,
                )
            )
        elif pa.types.is_integer(kind.type):
            columns.append(pa.array(np.arange(n, dtype=np.int64)))
        else:
            columns.append(pa.array(rng.random(n)))
    table = pa.Table.from_arrays(columns, schema=EVENT_SCHEMA)
    if fmt == "csv-polars":
        with out.open("wb") as text:
            write_csv(table.slice(0, 0), text, header=True)
            for batch in table.to_batches(max_chunksize=65_536):
                write_csv(pa.Table.from_batches([batch]), text)
        return
    writer = (
        pcsv.CSVWriter(out, EVENT_SCHEMA) if fmt == "csv" else parquet_writer(out, EVENT_SCHEMA)
    )
    for batch in table.to_batches(max_chunksize=65_536):
        writer.write_table(pa.Table.from_batches([batch]))
    writer.close()


def mcap_check(path: Path) -> str:
    """What @mcap/core says of ``path`` (or why it could not be asked)."""
    sys.path.insert(0, str(ROOT / "tests"))
    import json

    from mcap_helpers import mcap_js

    script = mcap_js()
    if isinstance(script, str):
        return f"not read by @mcap/core: {script}"
    done = subprocess.run(
        ["node", str(script), str(path)], capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        return f"@mcap/core REFUSED it: {done.stderr.strip().splitlines()[-1:]}"
    found = json.loads(done.stdout)
    return (
        f"read by @mcap/core: {found['indexed']:,} messages through the summary, "
        f"{found['streamed']['messages']:,} front to back with CRCs checked, "
        f"{found['streamed']['channelOutOfOrder']} out of order on a channel, "
        f"{found['badJson']} JSON messages that do not parse"
    )


def verdict(ratio: float, goal: float) -> str:
    return f"{ratio:.3f} (goal <= {goal}: {'met' if ratio <= goal else 'NOT met'})"


@dataclass(frozen=True)
class Options:
    """What a run of the benchmark measures, and where."""

    tmp: Path
    keep: Path | None
    repeat: int
    base: Path | None
    footerless: bool
    #: The largest size the baseline's commands run at.
    base_upto: str = "10M"
    #: (events, wall time) of each reading command, by size.
    walls: dict[str, dict[str, tuple[int, float]]] = field(default_factory=dict)


def reading(size: str, rrd: Path, events: int, o: Options, rss: dict[str, dict[str, int]]) -> None:
    """Each reading command on ``rrd`` (and at the base), its peak RSS into ``rss``."""
    out = o.tmp / f"out-{size}"
    env = dict(os.environ, CI="1")
    for name, template in COMMANDS.items():
        argv = piezoviz(*(a.format(rrd=rrd, out=out) for a in template))
        m = best(argv, o.repeat, env=env)
        rss.setdefault(name, {})[size] = m.rss
        o.walls.setdefault(name, {})[size] = (events, m.wall)
        print(f"  {name:<22} {m.line(events)}", flush=True)
        if name in RATE_GOALS and size == "1M":
            goal = RATE_GOALS[name]
            print(
                f"  {'':<22} {name}: {events / m.wall:,.0f} events/s on the wall clock, "
                f"{events / m.cpu:,.0f} per CPU second (goal >= {goal:,.0f})"
            )
        if name == "mcap":
            print(f"  {'':<22} {mcap_check(Path(f'{out}.mcap'))}", flush=True)
        if o.base is not None and list(SIZES).index(size) <= list(SIZES).index(o.base_upto):
            mb = best(argv, 1, env=dict(env, PYTHONPATH=str(o.base)), cwd=o.base)
            print(f"  {name + ' at the base':<22} {mb.line(events)}", flush=True)
    for suffix in ("parquet", "csv", "mcap", "png"):
        Path(f"{out}.{suffix}").unlink(missing_ok=True)


def from_memory(size: str, events: int, o: Options) -> None:
    """The writers' baselines: the same columns (or series) written from memory."""
    for fmt in ("parquet", "csv", "csv-polars", "mcap"):
        target = o.tmp / f"memory-{size}.{fmt}"
        argv = [sys.executable, __file__, "--write-from-memory", fmt, str(events), str(target)]
        m = best(argv, o.repeat)
        print(f"  {fmt + ' from memory':<22} {m.line(events)}", flush=True)
        target.unlink(missing_ok=True)


def footerless(size: str, events: int, o: Options, rss: dict[str, dict[str, int]]) -> None:
    """`run --save` with rerun's footerless file sink, and reading what it wrote."""
    bare = o.tmp / f"sin-{size}-footerless.rrd"
    out = o.tmp / f"out-{size}-footerless"
    saved, _ = record(bare, SIZES[size], footerless=True)
    rss.setdefault("run --save, no footer", {})[size] = saved.rss
    print(f"  {'run --save, no footer':<22} {saved.line(events)}", flush=True)
    for name in ("review", "parquet"):
        argv = piezoviz(*(a.format(rrd=bare, out=out) for a in COMMANDS[name]))
        m = best(argv, o.repeat, env=dict(os.environ, CI="1"))
        print(f"  {name + ', no footer':<22} {m.line(events)}", flush=True)
    bare.unlink(missing_ok=True)
    Path(f"{out}.parquet").unlink(missing_ok=True)


def ratios(rss: dict[str, dict[str, int]]) -> None:
    print("\npeak RSS ratios", flush=True)
    for name, by_size in rss.items():
        if name.startswith("run --save"):
            if "100k" in by_size and "10M" in by_size:
                ratio = by_size["10M"] / by_size["100k"]
                print(f"  {name}: 10M/100k {verdict(ratio, SAVE_GOAL)}")
            continue
        for small, large in (("100k", "1M"), ("1M", "10M")):
            if small in by_size and large in by_size:
                ratio = by_size[large] / by_size[small]
                print(f"  {name}: {large}/{small} {verdict(ratio, MEMORY_GOAL)}")


def rates(walls: dict[str, dict[str, tuple[int, float]]]) -> None:
    """Each writer's rate once started: the events a larger recording has more, over the
    wall time it takes more (what every export pays first, the interpreter, rerun's import
    and the recording's context, apart)."""
    print("\nevents/s beyond the smaller recording's (its start apart)", flush=True)
    for name, goal in RATE_GOALS.items():
        by_size = walls.get(name, {})
        for small, large in (("100k", "1M"), ("1M", "10M")):
            if small in by_size and large in by_size:
                (n0, t0), (n1, t1) = by_size[small], by_size[large]
                rate = (n1 - n0) / (t1 - t0) if t1 > t0 else float("inf")
                met = "met" if rate >= goal else "NOT met"
                print(f"  {name}: {large} beyond {small} {rate:,.0f} (goal >= {goal:,.0f}: {met})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100k,1M,10M", help="of 100k, 1M, 10M")
    parser.add_argument("--keep", type=Path, help="make (or reuse) the recordings here")
    parser.add_argument("--repeat", type=int, default=1, help="runs of each reading command")
    parser.add_argument("--baseline-ref", help="also run the commands of this commit (≤ 1 M)")
    parser.add_argument(
        "--baseline-upto", choices=list(SIZES), default="10M", help="the baseline's largest size"
    )
    parser.add_argument("--footerless", action="store_true", help="run --save without a footer")
    parser.add_argument("--write-from-memory", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.write_from_memory:
        fmt, n, out = args.write_from_memory
        write_from_memory(fmt, int(n), Path(out))
        return
    sizes = [s.strip() for s in args.sizes.split(",") if s.strip()]
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"load average {load} on {os.cpu_count()} cores", flush=True)
    rss: dict[str, dict[str, int]] = {}
    with (
        tempfile.TemporaryDirectory(prefix="bench-recordings-") as tmp,
        baseline_tree(args.baseline_ref) as base,
    ):
        o = Options(Path(tmp), args.keep, args.repeat, base, args.footerless, args.baseline_upto)
        where = o.keep or o.tmp
        where.mkdir(parents=True, exist_ok=True)
        for size in sizes:
            rrd = where / f"sin-{size}.rrd"
            print(f"\n[{size}]", flush=True)
            mib = ""
            if rrd.exists():
                events = events_of(rrd)
                mib = f"{rrd.stat().st_size / 2**20:,.0f} MiB"
                print(f"  recording {rrd.name}: {events:,} events (made before), {mib}")
            else:
                saved, events = record(rrd, SIZES[size])
                rss.setdefault("run --save", {})[size] = saved.rss
                mib = f"{rrd.stat().st_size / 2**20:,.0f} MiB"
                print(f"  {'run --save':<22} {saved.line(events)}  {mib}", flush=True)
            reading(size, rrd, events, o, rss)
            from_memory(size, events, o)
            if o.footerless:
                footerless(size, events, o, rss)
            if not o.keep:
                rrd.unlink(missing_ok=True)
        print(f"load average at the end {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
        ratios(rss)
        rates(o.walls)


if __name__ == "__main__":
    main()
