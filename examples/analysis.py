"""Analyse exported runs outside rerun: Parquet into polars (or pyarrow + numpy), a plot.

Two runs of Fig. 5's quartic (y = (x+4)(x+1)(x-1)(x-3)/14 + 0.5, α = 30°,
Δs = 0.25) on an in-process bench, one on an ideal board and one on a board
that loses 3 % of every turn and move, are recorded, exported to Parquet
(what ``piezoviz export FILE.rrd --format parquet`` writes) and read back as
a table: per run its events, how many of them the board reported the pose
after, the tracking error there (the board's distance from the curve), its
largest and RMS value (the figures ``piezoviz review`` prints), and a
matplotlib plot of it along the path.

    python examples/analysis.py --out analysis.rrd --plot tracking.png
    python examples/analysis.py runs.parquet               # your own export
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import rerun as rr

from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.streaming import stream_plan
from piezoviz.viz import Recorder, default_blueprint
from piezoviz.viz.export import export
from planner import ExplicitCurve, plan
from transports.base import open_transport

QUARTIC = ExplicitCurve("1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", x0=-4.0, x_end=3.0)


def record(out: Path) -> Path:
    """Record an ideal and a slipping board's run of the quartic; return the Parquet export."""
    steps = plan(QUARTIC, alpha_deg=30.0, ds=0.25, actuators=3, direction=1)
    benches = {"ideal": 0.0, "slipping": 0.03}
    stream = rr.RecordingStream("piezoviz-analysis")
    stream.save(str(out), default_blueprint=default_blueprint(list(benches)))
    for name, slip in benches.items():
        config = BoardConfig(actuators=3, slip=slip, ack_every=1, seed=7)
        with Recorder.for_plan(stream, steps, curve=QUARTIC, prefix=name) as recorder:
            recorder.start_live(steps)
            with (
                open_transport("loopback", name, "planner", channel=name) as planner,
                open_transport("loopback", name, "board", channel=name) as wire,
                VirtualBoard(wire, config),
            ):
                stream_plan(steps, planner, observer=recorder.observe, linger=0.2)
    stream.disconnect()
    parquet, _ = export(out, "parquet", out.with_suffix(".parquet"))
    return parquet


def run_name(bench: str, run: str) -> str:
    """``<bench>/<run>``; a recording's root bench (``--save`` of one run) is ``run``."""
    return f"{bench or 'run'}/{run}"


def tracking_per_run(parquet: Path) -> dict[str, tuple[int, int, float, float]]:
    """run name -> (events, events measured, largest, RMS tracking error): every event's row
    counts; the tracking error is over the events the board reported the pose after (with
    polars if it is installed)."""
    try:
        import polars as pl
    except ImportError:
        return _with_numpy(parquet)
    frame = (
        pl.read_parquet(parquet)
        .group_by("bench", "run", maintain_order=True)
        .agg(
            pl.len().alias("events"),
            pl.col("tracking_error").is_not_null().sum().alias("measured"),
            pl.col("tracking_error").max().alias("largest"),
            (pl.col("tracking_error") ** 2).mean().sqrt().alias("rms"),
        )
    )
    return {
        run_name(row["bench"], row["run"]): (
            row["events"],
            row["measured"],
            row["largest"],
            row["rms"],
        )
        for row in frame.iter_rows(named=True)
    }


def _with_numpy(parquet: Path) -> dict[str, tuple[int, int, float, float]]:
    table = pq.read_table(parquet, columns=["bench", "run", "tracking_error"]).to_pydict()
    events: dict[str, int] = {}
    measured: dict[str, list[float]] = {}
    for bench, run, err in zip(table["bench"], table["run"], table["tracking_error"], strict=True):
        name = run_name(bench, run)
        events[name] = events.get(name, 0) + 1
        if err is not None:
            measured.setdefault(name, []).append(err)
    out = {}
    for name, n in events.items():
        v = measured.get(name, [])
        largest = float(np.max(v)) if v else math.nan
        rms = math.sqrt(float(np.mean(np.square(v)))) if v else math.nan
        out[name] = (n, len(v), largest, rms)
    return out


def plot(parquet: Path, png: Path) -> None:
    """The tracking error along each run's events (matplotlib, no display needed)."""
    from matplotlib.figure import Figure

    table = pq.read_table(parquet).to_pydict()
    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.add_subplot()
    names = list(dict.fromkeys(zip(table["bench"], table["run"], strict=True)))
    for bench, run in names:  # the measured events of each run
        rows = [
            (s, e)
            for b, r, s, e in zip(
                table["bench"], table["run"], table["seq"], table["tracking_error"], strict=True
            )
            if (b, r) == (bench, run) and e is not None
        ]
        if rows:
            ax.plot(*zip(*rows, strict=True), label=run_name(bench, run))
    ax.set_xlabel("event")
    ax.set_ylabel("tracking error (curve units)")
    ax.legend()
    fig.savefig(png)


def main(out: Path, parquet: Path | None, png: Path) -> None:
    source = parquet if parquet is not None else record(out)
    for name, (events, measured, largest, rms) in tracking_per_run(source).items():
        print(
            f"{name}: {events} events, {measured} measured, "
            f"largest tracking error {largest:.4g}, RMS {rms:.4g}"
        )
    plot(source, png)
    print(f"plotted the tracking error to {png}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "parquet", type=Path, nargs="?", help="analyse this export (FILE.parquet) instead"
    )
    parser.add_argument("--out", type=Path, default=Path("analysis.rrd"), help="recording to write")
    parser.add_argument("--plot", type=Path, default=Path("tracking.png"), help="the plot (PNG)")
    args = parser.parse_args()
    main(args.out, args.parquet, args.plot)
