"""The wire a run goes over, as typed settings, and the in-process (planner, board) pair.

A :data:`Wire` says which transport and how it opens (:class:`ZenohWire`,
:class:`CanWire`, :class:`LoopbackWire`); :func:`open_wire` opens one end of it
as a role on a bench, and :func:`internal_pair` both ends in this process, for a
board embedded in the command (``piezoviz run``, the demo, the closed loop).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from piezoviz.errors import UsageError
from piezoviz.ports import free_port
from transports.base import EndpointError, RoleLike, Transport, open_transport
from transports.protocol import Role

__all__ = [
    "CanWire",
    "LoopbackWire",
    "Wire",
    "ZenohWire",
    "backend_options",
    "internal_pair",
    "open_wire",
]


@dataclass(frozen=True, slots=True)
class ZenohWire:
    """zenoh: endpoints to listen on and connect to, the session mode, a config file."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    mode: Literal["peer", "client"] = "peer"
    config_file: Path | None = None


@dataclass(frozen=True, slots=True)
class CanWire:
    """A CAN bus through python-can (None: python-can's own configuration decides)."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    log: Path | None = None  # a capture of every frame (.log/.asc/.blf)
    node: int | None = None  # the bench's node in the frame ids (None: from the bench name)
    send_timeout: float | None = None


@dataclass(frozen=True, slots=True)
class LoopbackWire:
    """In this process only (tests, examples)."""


Wire = ZenohWire | CanWire | LoopbackWire


def backend_options(wire: Wire) -> tuple[str, dict[str, Any]]:
    """The transport backend's registry name and keyword arguments for ``wire``."""
    if isinstance(wire, ZenohWire):
        return "zenoh", {
            "config_file": wire.config_file,
            "listen": wire.listen,
            "connect": wire.connect,
            "mode": wire.mode,
        }
    if isinstance(wire, CanWire):
        options: dict[str, Any] = {
            "interface": wire.interface,
            "channel": wire.channel,
            "bitrate": wire.bitrate,
            "log": wire.log,
        }
        if wire.node is not None:
            options["node"] = wire.node
        if wire.send_timeout is not None:
            options["send_timeout"] = wire.send_timeout
        return "can", options
    return "loopback", {}


def open_wire(wire: Wire, bench: str, role: RoleLike, **backend: Any) -> Transport:
    """Open ``wire`` as ``role`` on ``bench``, with the backend's keyword arguments
    ``backend`` besides the wire's (an endpoint it cannot use: a
    :class:`~piezoviz.errors.UsageError`; a wire that cannot open: a TransportError)."""
    name, options = backend_options(wire)
    try:
        return open_transport(name, bench, role, **options, **backend)
    except EndpointError as exc:
        raise UsageError(f"piezoviz: {exc}") from None


@contextmanager
def internal_pair(wire: Wire, bench: str) -> Iterator[tuple[Transport, Transport]]:
    """A (planner, board) pair of transports on ``wire``, both in this process.

    zenoh peers: the board listens on a free tcp/127.0.0.1 port and the planner
    connects to it (zenoh clients both use the router given).  CAN: both on the
    same bus (the board does not write the capture).
    """
    board_wire: Wire = wire
    planner_wire: Wire = wire
    if isinstance(wire, ZenohWire) and wire.mode == "peer":
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        board_wire = replace(wire, listen=(endpoint,), connect=())
        planner_wire = replace(wire, connect=(*wire.connect, endpoint))
    elif isinstance(wire, CanWire):
        board_wire = replace(wire, log=None)
    with ExitStack() as stack:
        board = stack.enter_context(open_wire(board_wire, bench, Role.BOARD))
        planner = stack.enter_context(open_wire(planner_wire, bench, Role.PLANNER))
        yield planner, board
