"""The path options, shared by every command that plans: ``plan``, ``run``, ``demo``.

``--curve`` (y = f(x)), ``--implicit`` (F(x, y) = 0) or ``--parametric``
("x(t); y(t)"), with their ranges, and the robot's α, Δs, c and D.  Without a
curve the paper's Table 1 is planned: y = x², x from −2 to 2, α = 120°, Δs = 1.
Ranges and points take constant expressions (``--t1 2*pi``, ``--end -1,0``), and
a value may begin with a minus without ``=`` (``--curve -x``).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Generator

from piezoviz.errors import UsageError
from piezoviz.options.numbers import positive_float
from planner import (
    Curve,
    ExplicitCurve,
    Expression,
    ImplicitCurve,
    ParametricCurve,
    Plan,
    PlanError,
    plan_blocks,
)


def constant(text: str) -> float:
    """A number or a constant expression (``2*pi``, ``-1/3``) as a float (argparse type)."""
    try:
        value = Expression(text, ()).constant()
    except PlanError as exc:
        raise argparse.ArgumentTypeError(
            f"expected a number or a constant expression such as 2*pi, got {text!r}: {exc}"
        ) from None
    return value


def _split_top_level(text: str) -> list[str]:
    """``text`` split at the commas outside parentheses (``atan2(1, 2), 0`` is two parts)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += (ch == "(") - (ch == ")")
        if ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def point(text: str) -> tuple[float, float]:
    """``X,Y`` as a point; each a number or a constant expression (argparse type)."""
    parts = _split_top_level(text)
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(
            f"expected X,Y (two numbers or constant expressions), got {text!r}"
        )
    return constant(parts[0]), constant(parts[1])


def accept_leading_minus(parser: argparse.ArgumentParser) -> None:
    """Let option values begin with ``-`` without ``=`` (``--end -1,0``, ``--curve -x``).

    argparse takes any argument that starts with ``-`` for an option unless it
    looks like a negative number (``-1``, ``-.5``); this widens "looks like a
    value" to anything that starts with a single ``-`` and is not one of the
    parser's own option strings (those are recognised first).  argparse keeps
    the pattern as ``_negative_number_matcher`` (3.11 to 3.13): no public hook
    exists for this.
    """
    parser._negative_number_matcher = re.compile(r"^-(?!-).+")


def add_curve_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the path and robot options to ``parser``."""
    accept_leading_minus(parser)
    path = parser.add_argument_group("path (one of --curve, --implicit, --parametric)")
    shape = path.add_mutually_exclusive_group()
    shape.add_argument("--curve", metavar="EXPR", help="y = f(x), e.g. 'x**2' (the default)")
    shape.add_argument("--implicit", metavar="EXPR", help="F(x, y) = 0, e.g. 'x**2 + y**2 - 1'")
    shape.add_argument("--parametric", metavar="'X; Y'", help="x(t); y(t), e.g. 'cos(t); sin(t)'")
    path.add_argument("--x0", type=constant, default=-2.0, help="start x of --curve (default -2)")
    path.add_argument("--x-end", type=constant, default=2.0, help="end x of --curve (default 2)")
    path.add_argument(
        "--t0", type=constant, default=0.0, help="start t of --parametric (default 0)"
    )
    path.add_argument("--t1", type=constant, default=1.0, help="end t of --parametric (default 1)")
    path.add_argument(
        "--start",
        type=point,
        metavar="X,Y",
        help="start point of --implicit, on the curve to within one step Δs",
    )
    path.add_argument(
        "--end",
        type=point,
        metavar="X,Y",
        help="end point of --implicit, on the curve to within Δs (default: one lap of a "
        "closed curve)",
    )
    path.add_argument(
        "--orientation",
        choices=("ccw", "cw"),
        help="travel sense on --implicit (default: chosen by --direction)",
    )
    path.add_argument(
        "--laps", type=positive_float, default=1.0, help="laps of a closed --implicit curve"
    )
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
    """Plan what the options describe, whole (raises :class:`~planner.PlanError`)."""
    return Plan.concat(list(plan_blocks_from_args(args)))


def plan_blocks_from_args(
    args: argparse.Namespace, block: int | None = None
) -> Generator[Plan, None, None]:
    """The plan the options describe, streamed in blocks of ``block`` events.

    The inputs are checked before this returns (:class:`~planner.PlanError`);
    see :func:`planner.plan_blocks`.
    """
    options = {} if block is None else {"block": block}
    return plan_blocks(
        curve_from_args(args),
        alpha_deg=args.alpha,
        ds=args.ds,
        actuators=args.actuators,
        direction=args.direction,
        land_on_end=args.land_on_end,
        max_error=args.max_error,
        angle_tol_deg=args.angle_tol,
        max_steps=args.max_steps,
        **options,
    )
