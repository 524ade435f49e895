"""Check that the board on a bench keeps the bench protocol (a conformance kit for boards).

Runs the checks of :mod:`piezoviz.conformance` against whatever board answers
on ``--bench`` over the transport given (zenoh or CAN, the same options as
``piezoviz run --board external``) and prints one line per check: pass or
FAIL, and what the board did.  The exit code is 0 only when every check
passes (1 otherwise).  Before it sends anything it says what it will move: a
start step that places the robot (no motion), then turns of ``--turn``
degrees and moves of ``--move`` mm, a fraction of a millimetre in all.  A
board that holds a run (another planner's) fails the checks that need the
bench (``busy``): run it on an idle bench.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Final

from piezoviz.errors import UsageError
from piezoviz.options.numbers import Number, number
from piezoviz.options.transport import WireSettings, add_transport_arguments, wire_from_args
from piezoviz.signals import on_signals
from piezoviz.wiring import ZenohWire
from transports.base import Transport
from transports.protocol import ANY_BENCH, Role

#: (option, its type, the :class:`~piezoviz.conformance.Settings` field it sets, its
#: metavar, what it is, its unit)
_SETTINGS: Final[tuple[tuple[str, Number[int] | Number[float], str, str, str, str], ...]] = (
    ("--actuators", number(int, 1, 15), "actuators", "C", "the board's actuators (sectors), c", ""),
    ("--turn", number(float, 0.0, 90.0, open_low=True), "turn_deg", "DEG", "each turn", "°"),
    ("--move", number(float, 0.0, 10.0, open_low=True), "move_mm", "MM", "each move", " mm"),
    (
        "--reply-timeout",
        number(float, 0.0, 60.0, open_low=True),
        "reply_s",
        "S",
        "longest wait for an answer of the board",
        " s",
    ),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from piezoviz.conformance import CHECKS, Settings

    add_transport_arguments(parser)
    defaults = Settings()
    kit = parser.add_argument_group("conformance")
    for option, kind, field, metavar, what, unit in _SETTINGS:
        default = getattr(defaults, field)
        kit.add_argument(
            option,
            type=kind,
            default=default,
            dest=field,
            metavar=metavar,
            help=f"{what} (default {default:g}{unit})",
        )
    kit.add_argument(
        "--tolerance",
        nargs=2,
        type=number(float, 0.0, 360.0, open_low=True),  # a turn's tolerance beyond 360° is none
        default=(defaults.tolerance_mm, defaults.tolerance_deg),
        metavar=("MM", "DEG"),
        help="how far an acknowledged pose may be from the steps' (default "
        f"{defaults.tolerance_mm:g} mm {defaults.tolerance_deg:g}°; a board that reports a "
        "measured pose needs more, but less than a move and a turn to still catch an early ack)",
    )
    kit.add_argument(
        "--max-silence",
        type=number(float, 0.0, 60.0, open_low=True, open_high=False),
        default=defaults.heartbeat_lost_s,
        metavar="S",
        help="longest silence allowed between heartbeats (default "
        f"{defaults.heartbeat_lost_s:g} s: after that a planner takes the board for lost)",
    )
    kit.add_argument(
        "--check",
        dest="only",
        action="append",
        choices=[name for name, _ in CHECKS],
        metavar="NAME",
        help="run only this check (repeatable): " + ", ".join(name for name, _ in CHECKS),
    )


@contextmanager
def _planner(wire: WireSettings) -> Iterator[tuple[Transport, Any]]:
    """The planner endpoint of ``wire``, and what puts garbage on it."""
    from piezoviz.conformance_garbage import can_garbage, zenoh_garbage

    zenoh_wire = wire.resolved
    if not isinstance(zenoh_wire, ZenohWire):
        with wire.open(Role.PLANNER) as transport:
            yield transport, can_garbage(transport)
        return
    # zenoh: our own session, shared with the transport, carries the garbage
    from transports.zenoh import LINGER, ZenohTransport, build_config, open_session

    config = build_config(
        zenoh_wire.config_file,
        listen=zenoh_wire.listen,
        connect=zenoh_wire.connect,
        mode=zenoh_wire.mode,
    )
    session = open_session(config)
    try:
        with ZenohTransport(
            wire.bench, Role.PLANNER, session=session, session_config=config
        ) as transport:
            yield transport, zenoh_garbage(session, wire.bench)
    finally:
        # closing drops what is still queued: the last release (or a Stop, after Ctrl-C)
        time.sleep(LINGER)
        session.close()  # type: ignore[no-untyped-call]


def _wait_for_a_board(transport: Transport, bench: str, wait_s: float) -> None:
    """Refuse, in one line, a bench where zenoh's liveliness says no board is up
    (a board's token is there whether or not it heartbeats): ten failed checks
    would take 20 s to say it."""
    from piezoviz.driver import BoardLink
    from piezoviz.errors import PiezovizError

    if not BoardLink(transport, bind=False).wait_for_board("conformance", timeout=wait_s):
        why = transport.why_unheard() or (
            f"is `piezoviz board --bench {bench}` running, and reachable "
            "(--connect, --listen, --zenoh-config)?"
        )
        raise PiezovizError(
            f"conformance: no board answers on bench {bench} within {wait_s:g} s: {why}"
        )


def run(args: argparse.Namespace) -> int:
    from piezoviz.conformance import CHECKS, Settings, describe_motion, run_checks

    if args.transport == "loopback":
        raise UsageError(
            "piezoviz conformance: the loopback transport has no board to check: "
            "use --transport zenoh or can"
        )
    wire = wire_from_args(args)
    wire.refuse_in_process("piezoviz conformance", "the board under test is in another")
    if wire.bench == ANY_BENCH:
        raise UsageError("piezoviz conformance: --bench names one bench, not '*'")
    settings = Settings(
        **{field: getattr(args, field) for _, _, field, *_ in _SETTINGS},
        tolerance_mm=args.tolerance[0],
        tolerance_deg=args.tolerance[1],
        heartbeat_lost_s=args.max_silence,
    )
    checks = len(set(args.only)) if args.only else len(CHECKS)
    print(describe_motion(settings, wire.bench, checks), flush=True)
    # SIGTERM as Ctrl-C: the check in progress stops the board, the command exits 130.
    with on_signals(), _planner(wire) as (transport, garbage):
        print(f"over {wire.transport}: {wire.describe(transport)}", flush=True)
        if isinstance(wire.wire, ZenohWire):  # a silent CAN board may still be there
            _wait_for_a_board(transport, wire.bench, settings.reply_s)
        outcomes = run_checks(
            transport,
            settings,
            garbage=garbage,
            only=args.only,
            on_outcome=lambda outcome: print(outcome.line(), flush=True),
        )
    failed = [o.name for o in outcomes if not o.passed]
    summary = f"{len(outcomes) - len(failed)}/{len(outcomes)} checks passed"
    print(summary + (f"; failed: {', '.join(failed)}" if failed else ""), flush=True)
    if failed:
        print(f"piezoviz conformance: the board on bench {wire.bench} failed "
              f"{', '.join(failed)}", file=sys.stderr)  # fmt: skip
    return 1 if failed else 0
