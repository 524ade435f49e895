"""Planner throughput and memory per plan size, beside a straightforward baseline in the same run.

The baseline is what a user would write from the paper: scipy's ``brentq`` on
each step's circle–curve equation after a bracket scan, the 3 × 2 matrix of
eqs. 9–10 scanned in Python, one tuple per event.  The planner solves windows
of the chain of intersections with vectorised Newton, streams the plan in
blocks (planner.plan_blocks) and computes the rotation schedule as an array
function of the headings (planner/stepping.py, planner/rotation.py).

Each size runs in a fresh process, so its peak RSS is its own; rates are given
in wall-clock time and, for the same runs, in process (CPU) time; a run shorter
than half a second is repeated (both the planner's and the baseline's, up to 9
runs) and the median taken.  The baseline
runs up to 10⁶ events (beyond, its rate is that of 10⁶: it is linear, and a
10⁷-event run of it takes minutes); the ratio column divides by the baseline at
the same size, or at the largest one measured.

Also: the unit circle traced implicitly beside the explicit parabola at the same
Δs, the output writers (csv, jsonl, table) beside the per-event writers they
replaced, and how soon ``piezoviz plan`` prints its first row.

Run:  python benchmarks/bench_planner.py            (about three minutes)
      python benchmarks/bench_planner.py --quick    (sizes up to 10⁶)
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

from scipy.optimize import brentq

Event = tuple[str, int, str, float, float, float, float]

CURVES: dict[str, tuple[str, Callable[[float], float], float, float]] = {
    "parabola": ("x**2", lambda x: x * x, -2.0, 2.0),
    "sine": ("sin(x)", math.sin, 0.0, 1e5),
}
WRITER_RUNS = 5  # each writer's runs (the median and the range are printed)
REPEATS = 9  # at most this many runs of one measurement
REPEAT_FOR = 0.5  # s: runs are repeated until they have taken this long in all
PARABOLA_LENGTH = 9.2936  # arc length of y = x² on [−2, 2]
SINE_PER_X = 1.2160  # arc length of y = sin(x) per unit of x


def baseline(
    f: Callable[[float], float], x0: float, x_end: float, alpha: float, ds: float, c: int = 3
) -> list[Event]:
    """The paper's method, step by step, as a user would write it with scipy."""
    beta = 360.0 / c
    x, y = x0, f(x0)
    events: list[Event] = [("start", 0, "", 0.0, 0.0, x, y)]
    while True:

        def g(u: float, x: float = x, y: float = y) -> float:
            return (u - x) ** 2 + (f(u) - y) ** 2 - ds * ds

        a, ga, root = x, -ds * ds, None
        for k in range(1, 17):  # bracket scan over x_i .. x_i + Δs
            b = x + ds * k / 16
            if b > x_end:
                break
            gb = g(b)
            if ga < 0 <= gb:
                root = brentq(g, a, b, xtol=1e-14)
                break
            a, ga = b, gb
        if root is None:
            break
        xn, yn = root, f(root)
        phi = math.degrees(math.atan2(yn - y, xn - x)) % 360.0
        best = (math.inf, 0, 0)
        for j in range(c):
            gamma = alpha + beta * j
            for m, theta in enumerate(((360 + gamma - phi) % 360, (360 - gamma + phi) % 360)):
                if theta < best[0]:
                    best = (theta, j + 1, m)
        theta, j, m = best
        alpha = alpha - theta if m == 0 else alpha + theta
        events.append(("rotate", j, "cw" if m == 0 else "ccw", theta, 0.0, x, y))
        events.append(("move", j, "", 0.0, ds, xn, yn))
        x, y = xn, yn
    return events


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def one(kind: str, curve: str, ds: float, x_end: float) -> dict[str, float]:
    """One measurement in this process (run as a child: its peak RSS is the figure's)."""
    from planner import ExplicitCurve, ImplicitCurve, plan_blocks

    expr, fn, x0, _ = CURVES[curve]
    big = 10**8  # max_steps: Δs = 4e-7 on y = x² is 2.3e7 steps
    # Warm up (imports, numpy's first calls, a full window's arrays), then time one run:
    # the figures are a warm process's (a cold first plan costs some 20 ms more).
    baseline(fn, x0, x0 + 0.01, 120.0, 0.001)
    list(plan_blocks(ExplicitCurve("x**2", 0, 1), ds=1e-4))

    def run() -> int:
        if kind == "baseline":
            return len(baseline(fn, x0, x_end, 120.0, ds))
        if kind == "implicit":
            circle = ImplicitCurve(expr, start=(1.0, 0.0))
            return sum(len(b) for b in plan_blocks(circle, ds=ds, max_steps=big))
        return sum(
            len(b) for b in plan_blocks(ExplicitCurve(expr, x0, x_end), ds=ds, max_steps=big)
        )

    # A short run is repeated (up to REPEATS times, or until REPEAT_FOR seconds), the same for
    # the planner and the baseline, and its median time taken: one 10 ms run on a shared
    # machine measures the machine as much as the code.
    times: list[float] = []
    cpu: list[float] = []
    while True:
        t0, c0 = time.perf_counter(), time.process_time()
        n = run()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        if len(times) >= REPEATS or sum(times) >= REPEAT_FOR:
            break
    return {
        "events": n,
        "seconds": statistics.median(times),
        "cpu_seconds": statistics.median(cpu),
        "runs": len(times),
        "rss_mb": _maxrss_mb(),
    }


def child(kind: str, curve: str, ds: float, x_end: float) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, __file__, "--one", kind, curve, repr(ds), repr(x_end)],
        check=True,
        capture_output=True,
        text=True,
    )
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def sizes(quick: bool) -> list[tuple[str, float, float]]:
    """(curve, Δs, x_end) for about 10⁴ .. 10⁷ events, and the issue's extremes."""
    rows = []
    for events in (1e4, 1e5, 1e6) if quick else (1e4, 1e5, 1e6, 1e7):
        rows.append(("parabola", 2 * PARABOLA_LENGTH / events, 2.0))
    if not quick:
        rows.append(("parabola", 4e-7, 2.0))  # Δs = 1e-7 of the curve's extent
    for events in (1e4, 1e5, 1e6) if quick else (1e4, 1e5, 1e6, 1e7):
        rows.append(("sine", 0.01, events * 0.01 / (2 * SINE_PER_X)))
    if not quick:
        rows.append(("sine", 0.01, 1e5))
    return rows


def planner_table(quick: bool) -> None:
    print(
        f"{'path':34} {'events':>11} {'planner ev/s':>13} {'RSS MB':>7} "
        f"{'brentq ev/s':>12} {'RSS MB':>7} {'ratio':>6} {'CPU: planner':>13} "
        f"{'brentq':>9} {'ratio':>6} {'runs':>5}"
    )
    base: dict[str, tuple[float, float]] = {}
    for curve, ds, x_end in sizes(quick):
        fast = child("planner", curve, ds, x_end)
        rate = fast["events"] / fast["seconds"]
        rate_cpu = fast["events"] / fast["cpu_seconds"]
        slow_txt = f"{'(as 1e6)':>12} {'':>7}"
        runs = f"{fast['runs']:.0f}"
        if fast["events"] <= 1.5e6:
            slow = child("baseline", curve, ds, x_end)
            base[curve] = (slow["events"] / slow["seconds"], slow["events"] / slow["cpu_seconds"])
            slow_txt = f"{base[curve][0]:12,.0f} {slow['rss_mb']:7.0f}"
            runs += f"/{slow['runs']:.0f}"
        expr = CURVES[curve][0]
        label = f"y = {expr}, Δs = {ds:.3g}, x ≤ {x_end:.4g}"
        wall, cpu = base[curve]
        print(
            f"{label:34} {fast['events']:11,.0f} {rate:13,.0f} {fast['rss_mb']:7.0f} "
            f"{slow_txt} {rate / wall:5.1f}× {rate_cpu:13,.0f} {cpu:9,.0f} "
            f"{rate_cpu / cpu:5.1f}× {runs:>5}"
        )
    print(
        "goals: events/s within 2× over the sizes of each curve; ≥ 1 M events/s; ≥ 8× brentq "
        "(wall clock; CPU: the same runs in process time, what the code costs whatever the load)"
    )


def implicit_row() -> None:
    ds = 1e-4
    circle = child("implicit", "parabola", ds, 0.0)  # the curve's text is replaced below
    parabola = child("planner", "parabola", ds, 2.0)
    c_rate = circle["events"] / circle["seconds"]
    p_rate = parabola["events"] / parabola["seconds"]
    c_cpu = circle["events"] / circle["cpu_seconds"]
    p_cpu = parabola["events"] / parabola["cpu_seconds"]
    print(
        f"unit circle (implicit), Δs = 1e-4: {circle['events']:,.0f} events, {c_rate:,.0f} ev/s, "
        f"RSS {circle['rss_mb']:.0f} MB; explicit parabola at the same Δs: {p_rate:,.0f} ev/s; "
        f"ratio {c_rate / p_rate:.2f} (goal ≥ 0.5); in CPU time {c_cpu:,.0f} beside "
        f"{p_cpu:,.0f} ev/s, ratio {c_cpu / p_cpu:.2f}"
    )


def old_jsonl(p: object, out: io.StringIO) -> None:
    out.writelines(json.dumps(e._asdict()) + "\n" for e in p)  # type: ignore[attr-defined]


def old_csv(p: object, out: io.StringIO) -> None:
    writer = csv.writer(out, lineterminator="\n")
    for e in p:  # type: ignore[attr-defined]
        writer.writerow(["" if v is None else v for v in e])


def writers_table() -> None:
    from piezoviz.plantext import write_csv, write_jsonl, write_table
    from planner import ExplicitCurve, plan_blocks

    curve = ExplicitCurve("x**2", -2, 2)
    blocks = list(plan_blocks(curve, ds=2e-5))
    rows = sum(len(b) for b in blocks)

    def rates(write: Callable[..., None]) -> list[float]:
        out = []
        for _ in range(WRITER_RUNS):
            with open(os.devnull, "w") as sink:
                t0 = time.perf_counter()
                write(iter(blocks), sink)
                out.append(rows / (time.perf_counter() - t0))
        return sorted(out)

    def text(r: list[float]) -> str:
        return f"{statistics.median(r):12,.0f} {f'{r[0] / 1e6:.2f}–{r[-1] / 1e6:.2f} M':>14}"

    print(
        f"{'writer':8} {'rows':>10} {'rows/s':>12} {f'{WRITER_RUNS} runs':>14} "
        f"{'per-event writer rows/s':>24} {'ratio':>6}"
    )
    for name, new, old in (("csv", write_csv, old_csv), ("jsonl", write_jsonl, old_jsonl)):
        fast = rates(new)
        some = blocks[:3]
        n_old = sum(len(b) for b in some)
        t0 = time.perf_counter()
        for b in some:
            old(b, io.StringIO())
        slow = n_old / (time.perf_counter() - t0)
        ratio = statistics.median(fast) / slow
        print(f"{name:8} {rows:10,} {text(fast)} {slow:24,.0f} {ratio:5.1f}×")
    print(f"{'table':8} {rows:10,} {text(rates(write_table))}")
    print("goals: csv and jsonl ≥ 1 M rows/s, table ≥ 300 k rows/s")


def first_line() -> None:
    for args in (
        ["--ds", "4e-7", "--max-steps", "100000000", "--format", "csv"],
        [
            "--implicit",
            "x**2+y**2-1",
            "--start",
            "1,0",
            "--ds",
            "1e-7",
            "--max-steps",
            "100000000",
            "--format",
            "jsonl",
        ],
        ["--ds", "4e-7", "--max-steps", "100000000"],
    ):
        cmd = [sys.executable, "-m", "piezoviz", "plan", *args]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        proc.stdout.readline()  # the header (csv, table) or the start event
        proc.stdout.readline()
        dt = time.perf_counter() - t0
        proc.kill()
        proc.communicate()
        print(f"piezoviz plan {' '.join(args)}: first rows after {dt:.2f} s (goal ≤ 1 s)")


def hostile() -> None:
    """How long the refusal of an expression that Python would compute for ever takes."""
    from planner import Expression, PlanError

    for text in ("9**9**9", "(-8)**(1/3) + x", "x + 1/0"):
        t0 = time.perf_counter()
        try:
            Expression(text, ("x",))
            verdict = "NOT refused"
        except PlanError:
            verdict = "refused"
        ms = (time.perf_counter() - t0) * 1e3
        print(f"{text!r}: {verdict} after {ms:.2f} ms (goal < 10 ms)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="sizes up to 10⁶ events")
    parser.add_argument("--one", nargs=4, metavar=("KIND", "CURVE", "DS", "X_END"))
    args = parser.parse_args()
    if args.one:
        kind, curve, ds, x_end = args.one
        if kind == "implicit":
            CURVES["parabola"] = ("x**2 + y**2 - 1", CURVES["parabola"][1], 0.0, 0.0)
        print(json.dumps(one(kind, curve, float(ds), float(x_end))))
        return
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, load {os.getloadavg()[0]:.1f}"
    )
    planner_table(args.quick)
    implicit_row()
    writers_table()
    first_line()
    hostile()
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
