"""The path options, shared by every command that plans: ``plan``, ``run``, ``demo``.

``--curve`` (y = f(x)), ``--implicit`` (F(x, y) = 0) or ``--parametric``
("x(t); y(t)"), with their ranges, and the robot's α, Δs, c and D.  Without a
curve the paper's Table 1 is planned: y = x², x from −2 to 2, α = 120°, Δs = 1.
"""

from __future__ import annotations

import argparse

from piezoviz.errors import UsageError
from planner import Curve, ExplicitCurve, ImplicitCurve, ParametricCurve, Plan, plan


def _point(text: str) -> tuple[float, float]:
    """``X,Y`` as a point (argparse type)."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y (two numbers), got {text!r}") from None
    return x, y


def add_curve_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the path and robot options to ``parser``."""
    path = parser.add_argument_group("path (one of --curve, --implicit, --parametric)")
    shape = path.add_mutually_exclusive_group()
    shape.add_argument("--curve", metavar="EXPR", help="y = f(x), e.g. 'x**2' (the default)")
    shape.add_argument("--implicit", metavar="EXPR", help="F(x, y) = 0, e.g. 'x**2 + y**2 - 1'")
    shape.add_argument("--parametric", metavar="'X; Y'", help="x(t); y(t), e.g. 'cos(t); sin(t)'")
    path.add_argument("--x0", type=float, default=-2.0, help="start x of --curve (default -2)")
    path.add_argument("--x-end", type=float, default=2.0, help="end x of --curve (default 2)")
    path.add_argument("--t0", type=float, default=0.0, help="start t of --parametric (default 0)")
    path.add_argument("--t1", type=float, default=1.0, help="end t of --parametric (default 1)")
    path.add_argument("--start", type=_point, metavar="X,Y", help="start point of --implicit")
    path.add_argument(
        "--end",
        type=_point,
        metavar="X,Y",
        help="end point of --implicit (default: one lap of a closed curve)",
    )
    path.add_argument(
        "--orientation",
        choices=("ccw", "cw"),
        help="travel sense on --implicit (default: chosen by --direction)",
    )
    path.add_argument("--laps", type=float, default=1.0, help="laps of a closed --implicit curve")
    robot = parser.add_argument_group("robot")
    robot.add_argument(
        "--alpha",
        type=float,
        default=120.0,
        help="α: actuator 1's axis to the x axis at the start, degrees (default 120)",
    )
    robot.add_argument("--ds", type=float, default=1.0, help="Δs: the step (default 1)")
    robot.add_argument("--actuators", type=int, default=3, help="c: actuators/sectors (default 3)")
    robot.add_argument(
        "--direction", type=int, default=1, help="D: 1, x increases; -1, x decreases (default 1)"
    )
    robot.add_argument(
        "--land-on-end",
        action="store_true",
        help="finish exactly on the end point with a shorter last step",
    )
    robot.add_argument(
        "--max-error",
        type=float,
        default=None,
        help="shorten steps whose chord would leave the curve by more than this",
    )
    robot.add_argument(
        "--angle-tol",
        type=float,
        default=1e-9,
        help="turns at or below this many degrees are not made (default 1e-9)",
    )
    robot.add_argument(
        "--max-steps",
        type=int,
        default=20_000_000,
        help="refuse paths needing more steps than this (default 2e7)",
    )


def curve_from_args(args: argparse.Namespace) -> Curve:
    """The curve the options describe."""
    if args.implicit is not None:
        if args.start is None:
            raise UsageError(
                "piezoviz: --implicit needs --start X,Y (a point on or near the curve)"
            )
        return ImplicitCurve(
            args.implicit,
            start=args.start,
            end=args.end,
            orientation=args.orientation,
            laps=args.laps,
        )
    if args.parametric is not None:
        parts = args.parametric.split(";")
        if len(parts) != 2:
            raise UsageError(
                f"piezoviz: --parametric takes 'X(t); Y(t)' (two expressions separated by ';'), "
                f"got {args.parametric!r}"
            )
        return ParametricCurve(parts[0], parts[1], args.t0, args.t1)
    return ExplicitCurve(args.curve if args.curve is not None else "x**2", args.x0, args.x_end)


def plan_from_args(args: argparse.Namespace) -> Plan:
    """Plan what the options describe (raises :class:`~planner.PlanError`)."""
    return plan(
        curve_from_args(args),
        alpha_deg=args.alpha,
        ds=args.ds,
        actuators=args.actuators,
        direction=args.direction,
        land_on_end=args.land_on_end,
        max_error=args.max_error,
        angle_tol_deg=args.angle_tol,
        max_steps=args.max_steps,
    )
