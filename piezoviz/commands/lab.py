"""Serve a web page of every bench on the network, with a Stop button for each.

Listens as a monitor of every bench (``--bench '*'``, the default) or of one,
and serves on 127.0.0.1 a page that lists each bench heard: its board, its
status (idle, running, stopped, fault, gone), the run's fingerprint and curve,
its progress, events/s, the last measured pose and the tracking error, pushed
to the page as they change.  Each bench's Stop (and Stop all) sends the Stop of
``piezoviz stop`` to that bench alone and shows the board's answer; each bench
links to its live rerun view (a ``piezoviz monitor --serve-web`` started on the
first click).  Prints the page's address, then runs until Ctrl-C or SIGTERM.

The page binds loopback unless ``--bind`` says otherwise, and refuses any other
address unless the network is the secure one (``--zenoh-config lab.json5`` of
``piezoviz certs``: the ``lab`` certificate hears every bench and may put only
a Stop) and the page asks for a password (``--password-file``) or a client
certificate (``--client-ca``), over TLS (``--web-cert``, ``--web-key``).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from piezoviz.driver import STOP_TIMEOUT_S
from piezoviz.options.files import file_name
from piezoviz.options.numbers import MAX_PORT, int_in, positive_seconds
from piezoviz.options.transport import (
    WireSettings,
    add_zenoh_arguments,
    bench_name,
    wire_from_args,
)
from piezoviz.ports import LOOPBACK
from piezoviz.priority import NICE_STEP, Priority, raise_priority
from piezoviz.wiring import ZenohWire
from transports.protocol import ANY_BENCH, Role, Stream


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bench",
        default=ANY_BENCH,
        type=bench_name,
        metavar="NAME",
        help="the bench to show and stop ('*', the default: every bench heard)",
    )
    add_zenoh_arguments(parser)
    parser.set_defaults(transport="zenoh")
    page = parser.add_argument_group("page")
    page.add_argument(
        "--bind",
        default=LOOPBACK,
        metavar="HOST",
        help=f"the address the page listens on (default {LOOPBACK}; another only on the "
        "secure network, with a password or a client certificate, over TLS)",
    )
    page.add_argument(
        "--port",
        type=int_in(0, MAX_PORT, what="a TCP port"),
        default=0,
        metavar="N",
        help="the page's port (default 0: a free one, printed)",
    )
    page.add_argument(
        "--password-file", type=file_name, metavar="FILE", help="ask for the password in FILE"
    )
    page.add_argument("--web-cert", type=file_name, metavar="FILE", help="serve https with it")
    page.add_argument("--web-key", type=file_name, metavar="FILE", help="the key of --web-cert")
    page.add_argument(
        "--client-ca",
        type=file_name,
        metavar="FILE",
        help="ask every visitor for a certificate signed by this CA (needs --web-cert)",
    )
    page.add_argument(
        "--stop-timeout",
        type=positive_seconds,
        default=STOP_TIMEOUT_S,
        metavar="S",
        help=f"how long a Stop waits for its board's answer (default {STOP_TIMEOUT_S:g} s)",
    )
    page.add_argument(
        "--no-views", action="store_true", help="no links to live rerun views on the page"
    )
    page.add_argument(
        "--keep-priority",
        action="store_true",
        help="do not raise the lab's own CPU priority (by default it is raised by "
        f"{NICE_STEP} where the lab may: root or CAP_SYS_NICE)",
    )
    page.add_argument(
        "--verbose",
        action="store_true",
        help="log each Stop's way on stderr (asked, sent, answered), with the time",
    )
    page.add_argument(
        "--duration", type=positive_seconds, metavar="S", help="stop after S s (default: never)"
    )


@dataclass(frozen=True)
class LabSettings:
    """The command's options, converted once."""

    wire: WireSettings
    bind: str
    port: int
    password_file: Path | None
    web_cert: Path | None
    web_key: Path | None
    client_ca: Path | None
    stop_timeout: float
    views: bool
    raise_priority: bool
    verbose: bool
    duration: float | None

    @property
    def bench(self) -> str:
        """The bench shown (``'*'``: every bench heard)."""
        return self.wire.bench

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> LabSettings:
        return cls(
            wire_from_args(args),
            args.bind,
            args.port,
            args.password_file,
            args.web_cert,
            args.web_key,
            args.client_ca,
            args.stop_timeout,
            not args.no_views,
            not args.keep_priority,
            args.verbose,
            args.duration,
        )


def _view_argv(wire: ZenohWire) -> list[str]:
    """``piezoviz monitor --serve-web`` of one bench on the lab's own wire (bench last)."""
    argv: list[str] = []
    if wire.config_file is not None:
        argv += ["--zenoh-config", str(wire.config_file)]
    argv += ["--mode", wire.mode]
    # A peer reaches the lab's own listeners; a client, the lab's router.
    ends = [] if wire.mode == "client" else list(wire.listen)
    ends = [e for e in ends if "#" not in e] + list(wire.connect)
    for endpoint in dict.fromkeys(ends):
        argv += ["--connect", endpoint]
    return [sys.executable, "-m", "piezoviz", "monitor", *argv, "--serve-web", "--bench"]


def run(args: argparse.Namespace) -> int:
    settings = LabSettings.from_args(args)
    # First, so that every thread of the lab (zenoh's too) starts at the raised priority.
    priority = raise_priority() if settings.raise_priority else Priority.kept()
    if settings.verbose:
        logging.basicConfig(
            level=logging.DEBUG,
            format="%(created).6f %(name)s: %(message)s",
            stream=sys.stderr,
        )
    from piezoviz.errors import PiezovizError
    from piezoviz.lab.access import PageAccess, read_password
    from piezoviz.lab.listen import Lab
    from piezoviz.lab.views import LiveViews
    from piezoviz.lab.web import LabPage
    from piezoviz.signals import on_signals
    from transports.tls import mutual_tls_only

    wire = settings.wire.resolved
    assert isinstance(wire, ZenohWire)  # the lab's only transport
    config = settings.wire.zenoh_config()
    secure = mutual_tls_only(config) and json.loads(config.get_json("mode")) == "client"
    access = PageAccess(
        host=settings.bind,
        port=settings.port,
        password=None if settings.password_file is None else read_password(settings.password_file),
        certificate=settings.web_cert,
        key=settings.web_key,
        client_ca=settings.client_ca,
    )
    access.check(secure_network=secure)
    access.ssl_context()  # its files: refused before the wire opens
    stopping = threading.Event()
    with (
        on_signals(lambda signum: stopping.set()),
        # the boards' reports and the runs' announcements; never the steps (the bulk); of
        # acks and telemetry, the newest (a page shows each board's state, at any rate)
        settings.wire.open(
            Role.MONITOR, hears=(Stream.ACK, Stream.TELEMETRY, Stream.RUN), newest_only=True
        ) as transport,
    ):
        argv = _view_argv(wire)
        # a live view runs at the priority the lab was given, not the one it took
        views = LiveViews(lambda b: priority.lowered([*argv, b])) if settings.views else None
        try:
            with (
                Lab(transport, stop_timeout=settings.stop_timeout) as lab,
                LabPage(lab, access, views=views) as page,
            ):
                print(f"lab page: {page.url}", flush=True)
                where = settings.wire.describe(transport)
                print(
                    f"hearing bench {settings.bench!r} on zenoh ({where}); "
                    f"{priority.describe()}; Ctrl-C to stop",
                    flush=True,
                )
                end = None if settings.duration is None else time.monotonic() + settings.duration
                try:
                    while not stopping.wait(0.2):
                        if lab.failure is not None:
                            raise PiezovizError(lab.failure)
                        if end is not None and time.monotonic() >= end:
                            break
                except KeyboardInterrupt:
                    pass
                benches = lab.table.benches()
        finally:
            if views is not None:
                views.close()
    print(f"heard {len(benches)} bench(es): {', '.join(benches) or 'none'}", flush=True)
    return 0
