"""The virtual board's options: its sectors, pace, imperfection and drive, shared by
``piezoviz board`` and ``piezoviz run --board internal``
(:class:`~piezoviz.board.BoardConfig`)."""

from __future__ import annotations

import argparse

from piezoviz.board import DEFAULT_LEASE_S, BoardConfig, NoiseModel
from piezoviz.errors import UsageError
from piezoviz.options.numbers import ACTUATOR_COUNT, fraction, int_in, positive_float


def add_board_arguments(
    parser: argparse.ArgumentParser, *, title: str = "board", actuators: bool = True
) -> None:
    """The simulated board's options (shared with ``piezoviz run --board internal``,
    which takes the number of actuators from the plan: ``actuators=False``)."""
    group = parser.add_argument_group(title)
    if actuators:
        group.add_argument(
            "--actuators", type=ACTUATOR_COUNT, default=3, metavar="C", help="sectors (default 3)"
        )
    speed = group.add_mutually_exclusive_group()
    speed.add_argument(
        "--speed",
        nargs=2,
        type=positive_float,
        metavar=("DEG_PER_S", "MM_PER_S"),
        help="execute in real time at this angular and linear speed",
    )
    speed.add_argument(
        "--as-fast-as-possible",
        action="store_true",
        help="execute at once, bench time simulated at 90 °/s and 10 mm/s (the default)",
    )
    group.add_argument(
        "--slip",
        type=fraction,
        default=0.0,
        metavar="F",
        help="share of every θ and Δs the robot loses (default 0)",
    )
    group.add_argument(
        "--noise",
        type=fraction,
        default=0.0,
        metavar="N",
        help="error per step, below 1 (default 0): each move's direction off by at most N rad "
        "and its length by at most N relative, uniform (turns only slip); with "
        "--noise-model gaussian, the σ of a Gaussian error on θ, Δs and direction",
    )
    group.add_argument(
        "--noise-model",
        choices=tuple(NoiseModel),
        default=NoiseModel.BOUNDED.value,
        help="how --noise is drawn: bounded (the default: no move errs by more than N) or "
        "gaussian (σ = N, no largest error)",
    )
    group.add_argument(
        "--seed", type=int_in(what="an integer seed"), metavar="N", help="seed of slip/noise"
    )
    group.add_argument(
        "--amplitude", type=positive_float, default=100.0, metavar="V", help="drive amplitude (V)"
    )
    group.add_argument(
        "--frequency",
        type=positive_float,
        default=40_000.0,
        metavar="HZ",
        help="drive frequency (Hz, default 40000)",
    )


def board_config_from_args(
    args: argparse.Namespace, *, actuators: int | None = None
) -> BoardConfig:
    """The :class:`~piezoviz.board.BoardConfig` that ``args`` describe."""
    speed = args.speed
    try:
        return BoardConfig(
            actuators=actuators if actuators is not None else args.actuators,
            amplitude_v=args.amplitude,
            frequency_hz=args.frequency,
            as_fast_as_possible=speed is None,
            **(
                {}
                if speed is None
                else {"angular_speed_dps": speed[0], "linear_speed_mm_s": speed[1]}
            ),
            slip=args.slip,
            noise=args.noise,
            noise_model=NoiseModel(args.noise_model),
            seed=args.seed,
            lease_s=getattr(args, "lease", DEFAULT_LEASE_S),
        )
    except ValueError as exc:
        raise UsageError(f"piezoviz: {exc}") from None
