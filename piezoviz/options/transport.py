"""The transport options, defined once for every command that talks to a bench.

``--transport zenoh|can|loopback`` and ``--bench NAME``, then one group per
backend:

- zenoh: ``--zenoh-config FILE`` (zenoh's JSON5), ``--listen ENDPOINT``,
  ``--connect ENDPOINT`` (both repeatable; also spelt ``--zenoh-listen`` /
  ``--zenoh-connect``, the only spelling when another group of the same command
  already owns ``--connect``), ``--mode peer|client``;
- CAN: ``--can-interface``, ``--can-channel``, ``--can-bitrate``,
  ``--can-node``, ``--can-log FILE``, ``--can-send-timeout S`` (how long a
  frame the bus refuses is retried before the command fails).

Files are checked while parsing, so a missing or malformed file is one usage
error (exit 2), not a traceback.  Nothing here imports zenoh or python-can
until a file is checked or a transport is built.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from piezoviz.errors import UsageError
from piezoviz.options.files import checked_output
from piezoviz.options.numbers import int_in, number, seconds
from piezoviz.ports import free_port
from piezoviz.wiring import CanWire, LoopbackWire, Wire, ZenohWire, backend_options, open_wire
from transports.base import BACKENDS, RoleLike, Transport, TransportError
from transports.protocol import ANY_BENCH, bench_name_problem

DEFAULT_TRANSPORT: Final = "zenoh"
DEFAULT_BENCH: Final = "bench1"
DEFAULT_ROUTER_LISTEN: Final = "tcp/127.0.0.1:7447"
#: Where zenoh peers on one machine meet when no endpoint is given (see :func:`rendezvous`).
DEFAULT_RENDEZVOUS: Final = DEFAULT_ROUTER_LISTEN
#: The environment variable that moves the rendezvous (an endpoint, e.g. tcp/127.0.0.1:7500).
RENDEZVOUS_ENV: Final = "PIEZOVIZ_RENDEZVOUS"
#: Capture formats of python-can's ``can.Logger``, by file extension.
CAN_LOG_SUFFIXES: Final = (".log", ".asc", ".blf", ".csv", ".trc", ".txt")


def _zenoh_config(text: str) -> Path:
    """argparse type: a readable zenoh JSON5 config file."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no such zenoh config file: {text}")
    import zenoh

    from transports.base import TransportError
    from transports.tls import prepare

    try:
        prepare(zenoh.Config.from_file(str(path)), path)  # its TLS files: one line naming one
    except zenoh.ZError as exc:
        first = " ".join(str(exc).split(" at /")[0].split())
        raise argparse.ArgumentTypeError(
            f"{text} is not a valid zenoh JSON5 config: {first}"
        ) from None
    except TransportError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return path


def _can_log(text: str) -> Path:
    """argparse type: a capture file python-can can write (format by extension)."""
    path = Path(text)
    if path.suffix.lower() not in CAN_LOG_SUFFIXES:
        raise argparse.ArgumentTypeError(
            f"cannot tell the capture format of {text}: use {', '.join(CAN_LOG_SUFFIXES)}"
        )
    return checked_output(path)


#: zenoh's link protocols; those of the first set take a ``host:port`` address.
_IP_PROTOCOLS: Final = ("tcp", "udp", "tls", "quic", "ws")
_OTHER_PROTOCOLS: Final = ("unixsock-stream", "unixpipe", "serial", "vsock")
_HOST_PORT: Final = re.compile(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})")


def _endpoint(text: str) -> str:
    """argparse type: a zenoh endpoint ``proto/address``, e.g. ``tcp/127.0.0.1:7447``.

    ``tcp``/``udp``/``tls``/``quic``/``ws`` need ``host:port`` (port 0..65535; an IPv6
    host in brackets); zenoh's ``?metadata`` and ``#config`` suffixes are kept.
    """
    proto, _, address = text.partition("/")
    address = address.split("?")[0].split("#")[0]
    example = "use e.g. tcp/127.0.0.1:7447"
    if not address or proto not in (*_IP_PROTOCOLS, *_OTHER_PROTOCOLS):
        known = ", ".join((*_IP_PROTOCOLS, *_OTHER_PROTOCOLS))
        raise argparse.ArgumentTypeError(
            f"bad zenoh endpoint {text!r}: PROTOCOL/ADDRESS with a protocol of {known}; {example}"
        )
    if proto in _IP_PROTOCOLS:
        found = _HOST_PORT.fullmatch(address)
        if found is None or int(found.group(2)) > 65535:
            raise argparse.ArgumentTypeError(
                f"bad zenoh endpoint {text!r}: {proto} needs HOST:PORT (port 0..65535); {example}"
            )
    return text


def bench_name(text: str) -> str:
    """argparse type: a bench name (letters, digits, '-', '_'; '*' alone for every bench)."""
    problem = bench_name_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


#: CAN XL's fastest data phase; classic CAN stops at 1 Mbit/s, CAN FD's data phase near 8.
MAX_BITRATE: Final = 20_000_000
_bitrate = number(int, 1, MAX_BITRATE, what="a bit rate in bit/s (e.g. 500000)")


def can_node(text: str) -> int:
    """argparse type: a CAN node id, 0..63 (hex 0x.. too)."""
    from transports.canframes import MAX_NODE

    return int_in(0, MAX_NODE, base=0, what="a CAN node")(text)


def can_interface(text: str) -> str:
    """argparse type: an interface python-can has (virtual, socketcan, remote, a plugin...)."""
    from can.interfaces import BACKENDS  # its registry, entry-point plugins included

    if text not in BACKENDS:
        known = ", ".join(sorted(BACKENDS))
        raise argparse.ArgumentTypeError(f"python-can has no interface {text!r}; it has {known}")
    return text


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, router: bool = False) -> None:
    """The zenoh group (for ``piezoviz router`` without ``--mode``)."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--zenoh-config",
        metavar="FILE",
        type=_zenoh_config,
        help="zenoh JSON5 config; multicast scouting stays off unless it enables it",
    )
    meet = f"the rendezvous {DEFAULT_RENDEZVOUS} (${RENDEZVOUS_ENV})"
    defaults = {
        "listen": meet if router else f"{meet} unless taken, and a free port",
        "connect": "nothing" if router else meet,
    }
    for name, verb in (("listen", "listen on"), ("connect", "connect to")):
        default = defaults[name]
        group.add_argument(
            f"--{name}",
            dest=f"zenoh_{name}",
            metavar="ENDPOINT",
            action="append",
            type=_endpoint,
            help=f"{verb} ENDPOINT, repeatable (default: {default})",
        )
        # a second spelling, for a command whose other group owns --listen/--connect
        group.add_argument(
            f"--zenoh-{name}",
            dest=f"zenoh_{name}",
            action="append",
            type=_endpoint,
            help=argparse.SUPPRESS,
        )
    if not router:
        group.add_argument(
            "--mode",
            dest="zenoh_mode",
            choices=("peer", "client"),
            default="peer",
            help="peer (default) or client of a router (`piezoviz router`)",
        )


def add_can_arguments(parser: argparse.ArgumentParser) -> None:
    """The CAN group."""
    group = parser.add_argument_group("CAN")
    group.add_argument(
        "--can-interface",
        metavar="NAME",
        type=can_interface,
        help="python-can interface (virtual, socketcan, remote, ...); default: python-can's "
        "config (CAN_INTERFACE, ~/.canrc) or else virtual",
    )
    group.add_argument(
        "--can-channel",
        metavar="CHANNEL",
        help="channel (vcan0, ws://127.0.0.1:PORT/ for remote, ...; virtual default: piezo)",
    )
    group.add_argument("--can-bitrate", metavar="BIT/S", type=_bitrate, help="bus bit rate")
    group.add_argument(
        "--can-node",
        metavar="N",
        type=can_node,
        help="node id of the bench in the frame ids (default: derived from --bench)",
    )
    group.add_argument(
        "--can-log",
        metavar="FILE",
        type=_can_log,
        help="record the traffic (format by extension: .log candump, .asc, .blf, ...)",
    )
    group.add_argument(
        "--can-send-timeout",
        metavar="S",
        type=seconds,
        help="retry a frame the bus refuses for S s, then fail (default: 3)",
    )


def add_transport_arguments(parser: argparse.ArgumentParser) -> None:
    """``--transport``, ``--bench`` and the zenoh and CAN groups."""
    parser.add_argument(
        "--transport",
        choices=sorted(BACKENDS),
        default=DEFAULT_TRANSPORT,
        help=f"the bench's wire (default: {DEFAULT_TRANSPORT})",
    )
    parser.add_argument(
        "--bench",
        default=DEFAULT_BENCH,
        type=bench_name,
        metavar="NAME",
        help=f"bench name: the zenoh key namespace and the CAN node (default: {DEFAULT_BENCH})",
    )
    add_zenoh_arguments(parser)
    add_can_arguments(parser)


def zenoh_config_file(args: argparse.Namespace) -> Path | None:
    path: Path | None = getattr(args, "zenoh_config", None)
    return path


@dataclass(frozen=True, slots=True)
class WireSettings:
    """The bench and the wire the transport options describe, converted once.

    ``wire`` is the wire as the options give it (what a pair of endpoints in this
    process is built from: :func:`piezoviz.wiring.internal_pair`); ``resolved`` the
    same with the defaults an endpoint alone takes (a zenoh peer told no endpoint
    meets the others at the :func:`rendezvous`, ``rendezvous``, and listens on a
    loopback port of its own, chosen here so that its ready line can name it).
    """

    bench: str
    wire: Wire
    resolved: Wire
    rendezvous: str | None = None

    @property
    def transport(self) -> str:
        """The transport's registry name (``zenoh``, ``can``, ``loopback``)."""
        return backend_options(self.wire)[0]

    def open(self, role: RoleLike, bench: str | None = None, **backend: Any) -> Transport:
        """One endpoint of the resolved wire, as ``role`` on ``bench`` (default: ``--bench``),
        with the backend's keyword arguments ``backend`` besides the wire's."""
        return open_wire(self.resolved, bench or self.bench, role, **backend)

    def zenoh_config(self) -> Any:
        """The zenoh config (a ``zenoh.Config``) of the resolved wire; None off zenoh."""
        wire = self.resolved
        if not isinstance(wire, ZenohWire):
            return None
        from transports.zenoh import build_config

        return build_config(
            wire.config_file, listen=wire.listen, connect=wire.connect, mode=wire.mode
        )

    def refuse_in_process(self, command: str, why: str) -> None:
        """Refuse a wire that reaches only this process where nothing else can be in it
        (``why``): ``--transport loopback``, and python-can's ``virtual`` bus (the CAN
        default when python-can's config names no interface)."""
        _refuse_in_process(self.wire, command, why)

    def describe(self, transport: Transport) -> str:
        """Where ``transport`` (opened by :meth:`open`) listens and connects, for a ready
        line: ``peer, listening on tcp/127.0.0.1:7447 (the rendezvous, unless taken) and
        tcp/127.0.0.1:40123, connecting to tcp/127.0.0.1:7447 (the rendezvous)``."""
        wire = self.resolved
        if isinstance(wire, ZenohWire):
            import json

            config = self.zenoh_config()

            def shown(endpoints: str, note: str) -> str:
                names = [e.split("#")[0] for e in json.loads(endpoints) or ()]
                names = [f"{e} ({note})" if e == self.rendezvous else e for e in names]
                return " and ".join(names) or "nothing"

            parts = [json.loads(config.get_json("mode"))]
            if wire.config_file is not None:
                parts.append(f"config {wire.config_file}")
            if parts[0] != "client":
                listen = shown(config.get_json("listen/endpoints"), "the rendezvous, unless taken")
                parts.append(f"listening on {listen}")
            parts.append(
                f"connecting to {shown(config.get_json('connect/endpoints'), 'the rendezvous')}"
            )
            return ", ".join(parts)
        if isinstance(wire, CanWire):
            from transports.can import bus_config

            bus = bus_config(wire.interface, wire.channel, wire.bitrate)
            node = getattr(transport, "node", None)
            return f"{bus['interface']} channel {bus['channel']}, node {node}"
        return "in this process only"


def rendezvous() -> str:
    """The endpoint where zenoh peers meet when none is given: ``$PIEZOVIZ_RENDEZVOUS``,
    else tcp/127.0.0.1:7447 (zenoh's router port, so a ``piezoviz router`` there is the
    rendezvous too).

    A peer with no endpoint option, no config file, listens there when the port is free
    (the first process on the machine takes it), connects there always, and listens on a
    free loopback port of its own; zenoh's gossip (over those links, multicast scouting
    stays off) then connects every peer to every other, so any of them may exit, the
    first included: the next to start takes the port again.
    """
    text = os.environ.get(RENDEZVOUS_ENV, "").strip()
    if not text:
        return DEFAULT_RENDEZVOUS
    try:
        return _endpoint(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"piezoviz: ${RENDEZVOUS_ENV}: {exc}") from None


def wire_from_args(args: argparse.Namespace) -> WireSettings:
    """The bench and wire the transport options describe (typed: see
    :mod:`piezoviz.wiring`), their defaults resolved; options of another transport are
    refused (:func:`check_transport_options`)."""
    check_transport_options(args)
    if args.transport == "can":
        if args.can_node is None and args.bench != ANY_BENCH:
            from transports.canframes import node_of

            try:
                node_of(args.bench)
            except TransportError as exc:
                raise UsageError(f"piezoviz: {exc}") from None
        wire: Wire = CanWire(
            args.can_interface,
            args.can_channel,
            args.can_bitrate,
            args.can_log,
            args.can_node,
            getattr(args, "can_send_timeout", None),
        )
        return WireSettings(args.bench, wire, wire)
    if args.transport != "zenoh":
        return WireSettings(args.bench, LoopbackWire(), LoopbackWire())
    given = ZenohWire(
        tuple(args.zenoh_listen or ()),
        tuple(args.zenoh_connect or ()),
        args.zenoh_mode,
        zenoh_config_file(args),
    )
    if given.config_file is not None:  # the file says
        return WireSettings(args.bench, given, given)
    listen, connect, meet = list(given.listen), list(given.connect), None
    peer = given.mode == "peer"
    if not listen and not connect:
        meet = rendezvous()
        connect = [meet]
        if peer:  # the port may be taken (by the first peer): not an error
            listen = [f"{meet}#exit_on_failure=false"]
    if peer and not given.listen:
        listen.append(f"tcp/127.0.0.1:{free_port()}")
    resolved = dataclasses.replace(given, listen=tuple(listen), connect=tuple(connect))
    return WireSettings(args.bench, given, resolved, meet)


def refuse_in_process(args: argparse.Namespace, command: str, why: str) -> None:
    """:meth:`WireSettings.refuse_in_process` before the options are converted (for
    loopback and CAN, whose conversion opens and reserves nothing)."""
    if args.transport in ("loopback", "can"):
        _refuse_in_process(wire_from_args(args).wire, command, why)


def _refuse_in_process(wire: Wire, command: str, why: str) -> None:
    if isinstance(wire, LoopbackWire):
        raise UsageError(
            f"{command}: --transport loopback reaches only this process ({why}): "
            "use --transport zenoh or can"
        )
    if isinstance(wire, CanWire) and _can_interface(wire) == "virtual":
        raise UsageError(
            f"{command}: python-can's virtual CAN bus reaches only this process ({why}): "
            "across processes use --can-interface remote --can-channel ws://127.0.0.1:PORT/ "
            "(a python-can-remote server of the bus) or socketcan, or --transport zenoh"
        )


def _can_interface(wire: CanWire) -> str | None:
    """The python-can interface of ``wire`` (python-can's config filling in), or None
    when that config is unusable (the wire says why when it opens)."""
    from transports.can import bus_config

    try:
        interface: str = bus_config(wire.interface, wire.channel, wire.bitrate)["interface"]
    except TransportError:
        return None
    return interface


#: option -> the Namespace attribute it sets, by the transport it belongs to
_BACKEND_OPTIONS: Final = {
    "zenoh": {
        "--listen": "zenoh_listen",
        "--connect": "zenoh_connect",
        "--zenoh-config": "zenoh_config",
    },
    "can": {
        "--can-interface": "can_interface",
        "--can-channel": "can_channel",
        "--can-bitrate": "can_bitrate",
        "--can-node": "can_node",
        "--can-log": "can_log",
        "--can-send-timeout": "can_send_timeout",
    },
}


def check_transport_options(args: argparse.Namespace) -> None:
    """Refuse options that the chosen transport would ignore (``--connect`` on CAN, ...),
    and a listening client."""
    chosen: str = args.transport
    for backend, options in _BACKEND_OPTIONS.items():
        given = [f for f, dest in options.items() if getattr(args, dest, None) not in (None, [])]
        if backend != chosen and given:
            raise UsageError(
                f"piezoviz: {given[0]} is a {backend} option and this is --transport {chosen}"
            )
    if chosen == "zenoh" and getattr(args, "zenoh_mode", "peer") == "client" and args.zenoh_listen:
        raise UsageError(
            "piezoviz: a zenoh client (--mode client) only connects: drop --listen, "
            "or be a peer (--mode peer)"
        )


def transport_from_args(
    args: argparse.Namespace, role: RoleLike, bench: str | None = None
) -> Transport:
    """Open the transport that ``args`` describe, as ``role`` on ``bench`` (default
    ``--bench``), for a command that needs nothing else of its wire.

    A bad bench name is a usage error; a wire that cannot open is a TransportError.
    """
    return wire_from_args(args).open(role, bench)
