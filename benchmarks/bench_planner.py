"""Planner throughput: events per second, beside a straightforward baseline in the same run.

The baseline is what a user would write from the paper: scipy's ``brentq`` on
each step's circle–curve equation after a bracket scan, the 3 × 2 matrix of
eqs. 9–10 scanned in Python, one tuple per event.  The planner solves the chain
of intersections with vectorised Newton and the rotation schedule as an array
function of the headings (see planner/stepping.py and planner/rotation.py).

Run:  python benchmarks/bench_planner.py
"""

from __future__ import annotations

import functools
import math
import platform
import time
from collections.abc import Callable

from scipy.optimize import brentq

from planner import ExplicitCurve, plan

Event = tuple[str, int, str, float, float, float, float]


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


def rate(fn: Callable[[], int], seconds: float = 1.0) -> tuple[float, int]:
    """Best events/s over three rounds of about ``seconds`` each."""
    best = 0.0
    n = 0
    for _ in range(3):
        t0 = time.perf_counter()
        count = 0
        runs = 0
        while (elapsed := time.perf_counter() - t0) < seconds or runs == 0:
            n = fn()
            count += n
            runs += 1
        best = max(best, count / elapsed)
    return best, n


def _planned(curve: ExplicitCurve, alpha: float, ds: float) -> int:
    return len(plan(curve, alpha_deg=alpha, ds=ds))


def _baseline(fn: Callable[[float], float], x0: float, x1: float, alpha: float, ds: float) -> int:
    return len(baseline(fn, x0, x1, alpha, ds))


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}"
    )
    cases = [
        ("y = x², Δs = 0.001, x ∈ [−2, 2], α = 120°", "x**2", lambda x: x * x, -2.0, 2.0, 120.0),
        (
            "Fig. 5 quartic, Δs = 0.001, x ∈ [−4, 3], α = 30°",
            "1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5",
            lambda x: (x + 4) * (x + 1) * (x - 1) * (x - 3) / 14 + 0.5,
            -4.0,
            3.0,
            30.0,
        ),
    ]
    ds = 0.001
    print(f"{'path':52} {'events':>8} {'planner ev/s':>14} {'baseline ev/s':>14} {'ratio':>7}")
    for label, expr, fn, x0, x1, alpha in cases:
        curve = ExplicitCurve(expr, x0, x1)
        fast, n_fast = rate(functools.partial(_planned, curve, alpha, ds))
        slow, n_slow = rate(functools.partial(_baseline, fn, x0, x1, alpha, ds))
        assert abs(n_fast - n_slow) <= 2, (n_fast, n_slow)  # the same plan, give or take the end
        print(f"{label:52} {n_fast:8d} {fast:14,.0f} {slow:14,.0f} {fast / slow:6.1f}×")
    print("goal: ≥ 500,000 events/s and ≥ 5× the baseline")


if __name__ == "__main__":
    main()
