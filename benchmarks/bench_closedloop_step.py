"""The closed loop's planning cost per step, beside the same search and turn on numpy arrays.

Each step of a closed-loop run (:meth:`planner.closedloop.ClosedLoop.next_step`)
finds the path point nearest the measured centre, marches to the circle's
intersection and turns by the smallest angle, for one point at a time.  The
loop does the nearest-point search and the turn in plain floats
(``_nearest_one``, :func:`planner.rotation.turn`) and evaluates p(t) once for
each t a step asks again (``_remembering``); the baseline, measured in the same
run, is the same loop with the vectorised search (``_nearest``) and
:func:`planner.rotation.schedule` on arrays of one, each p(t) evaluated anew.

For each path, a robot that lands each step within ``--noise`` · Δs of its
target (uniform, seeded) is followed to the end, by both, alternately
``--repeats`` times; the best process (CPU) time per step of each is printed, and
whether the two planned the same steps bit for bit (they must).  No wire, no
board: the planning alone.

    python benchmarks/bench_closedloop_step.py [--repeats 3] [--noise 0.05] [--seed 3]
"""

from __future__ import annotations

import argparse
import os
import random
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from unittest import mock

import numpy as np

from planner import ExplicitCurve, ImplicitCurve, closedloop
from planner.closedloop import ClosedLoop, Step
from planner.rotation import Turn, schedule
from planner.stepping import Path

FIG5 = "(x + 4)*(x + 1)*(x - 1)*(x - 3)/14 + 0.5"
PATHS: dict[str, Callable[[], ClosedLoop]] = {
    "Fig. 5, α 30°, Δs 0.01": lambda: ClosedLoop(
        ExplicitCurve(FIG5, -4, 3), alpha_deg=30.0, ds=0.01
    ),
    "y = x², α 120°, Δs 0.002": lambda: ClosedLoop(
        ExplicitCurve("x**2", -2, 2), alpha_deg=120.0, ds=0.002
    ),
    "unit circle (implicit), Δs 0.01": lambda: ClosedLoop(
        ImplicitCurve("x**2 + y**2 - 1", (1.0, 0.0)), alpha_deg=0.0, ds=0.01
    ),
}


def nearest_on_arrays(
    path: Path, x: float, y: float, lo: float, hi: float, n: int
) -> tuple[float, float]:
    """The baseline search: the vectorised one, on arrays of one point."""
    t, d = closedloop._nearest(
        path, np.array([x]), np.array([y]), np.array([lo]), np.array([hi]), n
    )
    return float(t[0]), float(d[0])


def turn_on_arrays(phi_deg: float, alpha0_deg: float, c: int, tol_deg: float = 0.0) -> Turn:
    """The baseline turn: the vectorised schedule of one move."""
    return schedule(np.array([phi_deg]), alpha0_deg, c, tol_deg).row(0)


@contextmanager
def on_arrays() -> Iterator[None]:
    with (
        mock.patch.object(closedloop, "_nearest_one", nearest_on_arrays),
        mock.patch.object(closedloop, "turn", turn_on_arrays),
        mock.patch.object(closedloop, "_remembering", lambda path: path),
    ):
        yield


def follow(make: Callable[[], ClosedLoop], noise: float, seed: int) -> tuple[list[Step], float]:
    """Every step of a run whose robot lands within noise·Δs of each target; CPU s a step."""
    loop = make()
    rng = random.Random(seed)
    amp = noise * loop.ds
    x, y, alpha = loop.start_pose
    steps: list[Step] = []
    started = time.process_time()
    while (step := loop.next_step(x, y, alpha)) is not None:
        steps.append(step)
        x, y = step.x + rng.uniform(-amp, amp), step.y + rng.uniform(-amp, amp)
        alpha = step.alpha_deg + rng.uniform(-1.0, 1.0)
    return steps, (time.process_time() - started) / max(len(steps), 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--noise", type=float, default=0.05, help="of Δs (uniform, each axis)")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    print()
    print("| path | steps | arrays of one (µs/step) | floats (µs/step) | ratio | same steps |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, make in PATHS.items():
        base: list[float] = []
        fast: list[float] = []
        same = True
        for _ in range(args.repeats):
            with on_arrays():
                ref, cost = follow(make, args.noise, args.seed)
            base.append(cost)
            got, cost = follow(make, args.noise, args.seed)
            fast.append(cost)
            same &= repr(got) == repr(ref)
        b, f = min(base), min(fast)
        print(
            f"| {name} | {len(ref):,} | {b * 1e6:,.0f} | {f * 1e6:,.0f} | {b / f:.2f}× "
            f"| {'yes' if same else 'NO'} |"
        )
    print()
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
