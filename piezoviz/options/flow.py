"""The flow control options of a run: ``--window``, ``--batch``, ``--ack-timeout``,
``--resend-limit`` and ``--board-timeout`` (:class:`~piezoviz.flow.FlowControl`)."""

from __future__ import annotations

import argparse
from typing import Final

from piezoviz.flow import FlowControl
from piezoviz.options.numbers import Number, number, positive_seconds

#: The options' defaults: the library's.
_DEFAULTS: Final = FlowControl()
#: (option, its type, its metavar, what it does): each sets the field of its name.
_OPTIONS: Final[tuple[tuple[str, Number[int] | Number[float], str, str], ...]] = (
    ("--window", number(int, 1), "N", "most steps unacknowledged"),
    ("--batch", number(int, 1), "N", "steps per message"),
    ("--ack-timeout", positive_seconds, "S", "resend after S s without an ack"),
    ("--resend-limit", number(int, 0), "N", "give up after N resends in a row"),
    ("--board-timeout", positive_seconds, "S", "give up when no board is heard for S s"),
)


def _field(option: str) -> str:
    return option.removeprefix("--").replace("-", "_")


def add_flow_arguments(parser: argparse.ArgumentParser) -> None:
    """The flow control group."""
    flow = parser.add_argument_group("flow control")
    for option, kind, metavar, what in _OPTIONS:
        default = getattr(_DEFAULTS, _field(option))
        flow.add_argument(
            option,
            type=kind,
            default=default,
            metavar=metavar,
            help=f"{what} (default {default:g})",
        )


def flow_from_args(args: argparse.Namespace) -> FlowControl:
    """The flow control the options ask for."""
    return FlowControl(**{_field(option): getattr(args, _field(option)) for option, *_ in _OPTIONS})
