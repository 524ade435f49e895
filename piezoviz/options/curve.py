"""The path options, shared by every command that plans: ``plan``, ``run``, ``demo``.

``--curve`` (y = f(x)), ``--implicit`` (F(x, y) = 0) or ``--parametric``
("x(t); y(t)"), with their ranges, and the robot's α, Δs, c and D.  Without a
curve the paper's Table 1 is planned: y = x², x from −2 to 2, α = 120°, Δs = 1.
Ranges and points take constant expressions (``--t1 2*pi``, ``--end -1,0``), and
a value may begin with a minus without ``=`` (``--curve -x``): the command line
passes its arguments through :func:`join_leading_minus` first.
"""

from __future__ import annotations

import argparse
from collections.abc import Generator, Sequence
from dataclasses import dataclass
from typing import Final, TypedDict

from piezoviz.errors import UsageError
from piezoviz.options.numbers import (
    MAX_ACTUATORS,
    float_in,
    non_negative_float,
    number,
    positive_float,
    positive_int,
)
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

#: Δs: a finite step > 0 (the planner checks it against the path too)
STEP: Final = number(float, 0.0, open_low=True, what="Δs")
#: c: one actuator or more
ACTUATORS: Final = number(int, 1, MAX_ACTUATORS, what="a whole number of actuators")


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


#: The options whose one value may begin with a minus (an expression or a number).
VALUE_OPTIONS = frozenset(
    ("--curve", "--implicit", "--parametric", "--x0", "--x-end", "--t0", "--t1", "--start",
     "--end", "--alpha", "--direction")
)  # fmt: skip


def join_leading_minus(argv: Sequence[str]) -> list[str]:
    """``argv`` with ``--end -1,0`` written ``--end=-1,0`` for the options of :data:`VALUE_OPTIONS`.

    argparse reads any argument that begins with ``-`` and does not look like a
    negative number as an option, so ``--curve -x`` would fail as "expected one
    argument"; its documented spelling for such a value is ``--curve=-x``, which
    this writes for the user.  Only a value beginning with a single ``-`` that
    follows one of these options exactly is joined (abbreviations such as
    ``--cur`` still need ``=``); nothing after a bare ``--`` is touched.
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--":
            out.extend(argv[i:])
            break
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if arg in VALUE_OPTIONS and nxt.startswith("-") and not nxt.startswith("--"):
            out.append(f"{arg}={nxt}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def add_curve_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the path and robot options to ``parser``."""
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
        "--laps",
        type=positive_float,
        default=1.0,
        help="laps of a closed --implicit curve (default 1); a fraction ends that fraction of "
        "a lap's arc length past the start",
    )
    robot = parser.add_argument_group("robot")
    robot.add_argument(
        "--alpha",
        type=float_in(what="a finite α in degrees"),
        default=120.0,
        help="α: actuator 1's axis to the x axis at the start, degrees (default 120)",
    )
    robot.add_argument("--ds", type=STEP, default=1.0, help="Δs: the step (default 1)")
    robot.add_argument(
        "--actuators", type=ACTUATORS, default=3, help="c: actuators/sectors (default 3)"
    )
    robot.add_argument(
        "--direction",
        type=int,
        choices=(1, -1),
        default=1,
        help="D: 1, x increases; -1, x decreases (default 1)",
    )
    robot.add_argument(
        "--land-on-end",
        action="store_true",
        help="finish exactly on the end point with a shorter last step",
    )
    robot.add_argument(
        "--max-error",
        type=positive_float,
        default=None,
        help="shorten steps whose chord would leave the curve by more than this",
    )
    robot.add_argument(
        "--angle-tol",
        type=non_negative_float,
        default=1e-9,
        help="turns at or below this many degrees are not made (default 1e-9)",
    )
    robot.add_argument(
        "--max-steps",
        type=positive_int,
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


class RobotOptions(TypedDict):
    """The robot and path options every planner takes (:func:`planner.plan`,
    :class:`planner.closedloop.ClosedLoop`), as keyword arguments."""

    alpha_deg: float
    ds: float
    actuators: int
    direction: int
    land_on_end: bool
    angle_tol_deg: float
    max_steps: int


@dataclass(frozen=True, slots=True)
class PathSettings:
    """The path and the robot the options describe: what a plan (or a closed loop) follows.

    ``robot`` holds the keywords every planner takes; ``max_error`` only the open-loop
    plan's (None: steps of Δs).
    """

    curve: Curve
    robot: RobotOptions
    max_error: float | None = None

    def blocks(self, block: int | None = None) -> Generator[Plan, None, None]:
        """The open-loop plan, streamed in blocks of ``block`` events (see
        :func:`planner.plan_blocks`: the inputs are checked before this returns)."""
        options = {} if block is None else {"block": block}
        return plan_blocks(self.curve, **self.robot, max_error=self.max_error, **options)

    def plan(self) -> Plan:
        """The open-loop plan, whole (raises :class:`~planner.PlanError`)."""
        return Plan.concat(list(self.blocks()))


def path_from_args(args: argparse.Namespace) -> PathSettings:
    """The path, robot and ``--max-error`` the options describe."""
    robot = RobotOptions(
        alpha_deg=args.alpha,
        ds=args.ds,
        actuators=args.actuators,
        direction=args.direction,
        land_on_end=args.land_on_end,
        angle_tol_deg=args.angle_tol,
        max_steps=args.max_steps,
    )
    return PathSettings(curve_from_args(args), robot, args.max_error)
