"""Closed loop against open loop on the same seeded board: tracking error and steps/s.

For each path (the paper's Fig. 5 quartic, α = 30°, Δs = 0.01, x ∈ [−4, 3]; and
y = x², α = 120°, Δs = 0.001, x ∈ [−2, 2]) and board (slip 0.02 with noise 0.01
and 0.05, seed 3 unless ``--seed``; the bounded noise model, the board's default,
and the Gaussian one), in the same run:

* open loop: :func:`piezoviz.streaming.stream_plan` of the plan to a board that
  acknowledges every step (``ack_every=1``, so that every measured centre is
  seen); its tracking error is the distance of those centres from the path;
* closed loop: :func:`piezoviz.closedloop.run_closed_loop` with look-ahead 0
  (and ``--look-ahead`` values besides), tracking error likewise.

Goal: closed-loop largest tracking error ≤ 2·(slip + noise)·Δs + the
planned largest ε, and at least 50× below open loop on the same seed — a law of
the bounded model (no move errs by more than noise); the Gaussian model has no
largest error, so its p99 is printed beside the largest.  Then the
steps/s of both modes over zenoh (two sessions over tcp/127.0.0.1) and CAN
(python-can ``virtual``), the board in a thread of this process.  The open
loop's steps/s is the bench's own (default window and batch: one ack a batch).

    python benchmarks/bench_closedloop.py [--seed 3] [--look-ahead 1 4] [--quick]
        [--noise-model bounded gaussian] [--no-speed | --no-tracking]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager

import numpy as np

from piezoviz.board import BoardConfig, NoiseModel, VirtualBoard
from piezoviz.closedloop import ClosedLoopResult, run_closed_loop
from piezoviz.ports import free_port
from piezoviz.streaming import stream_plan
from planner import ExplicitCurve
from planner.closedloop import ClosedLoop
from transports.base import Transport, open_transport
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Message

FIG5 = "(x + 4)*(x + 1)*(x - 1)*(x - 3)/14 + 0.5"
PATHS: dict[str, tuple[Callable[[], ExplicitCurve], float, float]] = {
    "Fig. 5, Δs = 0.01": (lambda: ExplicitCurve(FIG5, -4, 3), 30.0, 0.01),
    "y = x², Δs = 0.001": (lambda: ExplicitCurve("x**2", -2, 2), 120.0, 0.001),
}
_names = itertools.count()


@contextmanager
def bench(kind: str) -> Iterator[tuple[Transport, Transport]]:
    """(planner, board) endpoints of a fresh bench over ``kind``."""
    name = f"bcl{next(_names)}"
    with ExitStack() as stack:
        if kind == "zenoh":
            ep = f"tcp/127.0.0.1:{free_port()}"
            board = stack.enter_context(open_transport(kind, name, "board", listen=[ep]))
            planner = stack.enter_context(open_transport(kind, name, "planner", connect=[ep]))
        elif kind == "can":
            ch = f"pz-{name}"
            board = stack.enter_context(
                open_transport(kind, name, "board", interface="virtual", channel=ch)
            )
            planner = stack.enter_context(
                open_transport(kind, name, "planner", interface="virtual", channel=ch)
            )
        else:
            board = stack.enter_context(LoopbackTransport(name, "board", channel=name))
            planner = stack.enter_context(LoopbackTransport(name, "planner", channel=name))
        yield planner, board


def make_loop(path: str) -> ClosedLoop:
    curve, alpha, ds = PATHS[path]
    return ClosedLoop(curve(), alpha_deg=alpha, ds=ds)


def open_loop_error(path: str, config: BoardConfig) -> float:
    """The largest distance from the path of the centres an open-loop run's board reports."""
    loop = make_loop(path)
    acks: list[Ack] = []

    def keep(msg: Message) -> None:
        if isinstance(msg, Ack):
            acks.append(msg)

    every = dataclasses.replace(config, ack_every=1)
    with bench("loopback") as (planner, board), VirtualBoard(board, every):
        stream_plan(loop.planned, planner, observer=keep)
    return float(loop.distance([a.x for a in acks], [a.y for a in acks]).max())


def closed_loop(
    path: str, config: BoardConfig, kind: str = "loopback", look_ahead: int = 0
) -> ClosedLoopResult:
    loop = make_loop(path)
    with bench(kind) as (planner, board), VirtualBoard(board, config):
        return run_closed_loop(loop, planner, look_ahead=look_ahead)


def open_steps_per_s(path: str, kind: str) -> float:
    loop = make_loop(path)
    with bench(kind) as (planner, board), VirtualBoard(board, BoardConfig()):
        return stream_plan(loop.planned, planner).steps_per_s


def tracking_row(path: str, config: BoardConfig, look_ahead: list[int]) -> str:
    """One row of the tracking table: closed loop (look-ahead 0 and ``look_ahead``) and
    open loop on boards of ``config``."""
    ds = PATHS[path][2]
    result = closed_loop(path, config)
    err = result.max_tracking_error
    amplitude = (config.slip + config.noise) * ds
    bound = 2 * amplitude + result.planned_max_error
    opened = open_loop_error(path, config)
    ahead = [closed_loop(path, config, look_ahead=n).max_tracking_error for n in look_ahead]
    p99 = float(np.nanpercentile(result.tracking_error, 99))
    ratio = opened / err

    def met(ok: bool) -> str:
        return "met" if ok else "NOT met"

    return (
        f"| {path} | {config.noise_model} | {config.slip:g}, {config.noise:g} "
        f"| {result.planned_max_error:.3g} | {bound:.3g} "
        f"| {err:.3g} ({met(err <= bound)}; {err / amplitude:.2f}·(slip+noise)·Δs) "
        f"| {p99:.3g} ({met(p99 <= bound)}) | {opened:.3g} | {ratio:,.0f}× ({met(ratio >= 50)}) | "
        + " | ".join(f"{a:.3g}" for a in ahead)
        + " |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--look-ahead", type=int, nargs="*", default=[1, 4])
    parser.add_argument("--quick", action="store_true", help="Fig. 5 only")
    parser.add_argument(
        "--noise-model", nargs="*", choices=tuple(NoiseModel), default=list(NoiseModel)
    )
    only = parser.add_mutually_exclusive_group()
    only.add_argument("--no-speed", action="store_true", help="the tracking error only")
    only.add_argument("--no-tracking", action="store_true", help="steps/s only")
    args = parser.parse_args()
    paths = list(PATHS)[:1] if args.quick else list(PATHS)

    if not args.no_tracking:
        tracking_table(paths, args)
    if not args.no_speed:
        speed_table(paths, args.look_ahead)


def tracking_table(paths: list[str], args: argparse.Namespace) -> None:
    print(f"## tracking error (mm), same seeded board (seed {args.seed}), loopback")
    print()
    print(
        "| path | noise model | slip, noise | planned ε | goal ≤ 2(slip+noise)Δs + ε "
        "| closed loop, largest | closed loop, p99 | open loop, largest "
        "| open / closed (goal ≥ 50) | "
        + " | ".join(f"look-ahead {n}" for n in args.look_ahead)
        + " |"
    )
    print("|" + " --- |" * (9 + len(args.look_ahead)))
    for path, model in itertools.product(paths, map(NoiseModel, args.noise_model)):
        for slip, noise in ((0.02, 0.01), (0.02, 0.05)):
            config = BoardConfig(slip=slip, noise=noise, noise_model=model, seed=args.seed)
            print(tracking_row(path, config, args.look_ahead))
    print()


def speed_table(paths: list[str], look_ahead: list[int]) -> None:
    print("## steps/s (ideal board, as fast as possible, board in a thread)")
    print()
    print(
        "| path | wire | open loop | closed loop | "
        + " | ".join(f"look-ahead {n}" for n in look_ahead)
        + " | closed / open |"
    )
    print("|" + " --- |" * (5 + len(look_ahead)))
    for path in paths:
        for kind in ("zenoh", "can"):
            opened = open_steps_per_s(path, kind)
            closed = closed_loop(path, BoardConfig(), kind).steps_per_s
            ahead = [
                closed_loop(path, BoardConfig(), kind, look_ahead=n).steps_per_s for n in look_ahead
            ]
            print(
                f"| {path} | {kind} | {opened:,.0f} | {closed:,.0f} | "
                + " | ".join(f"{a:,.0f}" for a in ahead)
                + f" | {closed / opened:.4f} |"
            )


if __name__ == "__main__":
    main()
