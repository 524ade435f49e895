"""The rerun sink options, defined once for every command that logs.

``--save FILE.rrd`` (a recording file), ``--spawn`` (start a native viewer),
``--rerun-connect [URL]`` (a running viewer, ``rerun+http://127.0.0.1:9876/proxy``
by default; ``--connect`` is always zenoh's),
``--serve-web`` (rerun's web viewer, served by the ``rerun`` CLI bound to
127.0.0.1, never to every interface).  Several may be combined: the
recording goes to all of them.  :func:`sink_from_args` turns them into a
:class:`~piezoviz.viz.sinks.SinkSpec`; the sinks themselves are opened by
:mod:`piezoviz.viz.sinks`.
"""

from __future__ import annotations

import argparse
import socket
from pathlib import Path

from piezoviz.errors import UsageError
from piezoviz.options.files import checked_output, file_name
from piezoviz.options.numbers import port
from piezoviz.ports import LOOPBACK
from piezoviz.viz.sinks import DEFAULT_CONNECT, SinkSpec, check_display


def _rrd_path(text: str) -> Path:
    path = file_name(text)
    if path.suffix != ".rrd":
        raise argparse.ArgumentTypeError(f"a recording file must end in .rrd: {text}")
    return checked_output(path)


def _grpc_url(text: str) -> str:
    if text.isdigit():
        return f"rerun+http://{LOOPBACK}:{text}/proxy"
    if not text.startswith(("rerun://", "rerun+http://", "rerun+https://")) or not text.endswith(
        "/proxy"
    ):
        raise argparse.ArgumentTypeError(
            f"bad viewer URL {text!r}: use a port or rerun+http://HOST:PORT/proxy"
        )
    return text


def add_sink_arguments(parser: argparse.ArgumentParser, *, default_save: str | None = None) -> None:
    """Add the rerun sink options; ``default_save`` is the file used when none is given."""
    group = parser.add_argument_group("rerun sinks (where the recording goes)")
    hint = f" (default: {default_save} when no other sink is given)" if default_save else ""
    group.add_argument(
        "--save", type=_rrd_path, metavar="FILE.rrd", help=f"write a recording file{hint}"
    )
    group.add_argument("--spawn", action="store_true", help="start a native rerun viewer")
    group.add_argument(
        "--rerun-connect",
        nargs="?",
        const=DEFAULT_CONNECT,
        type=_grpc_url,
        metavar="URL",
        dest="rerun_connect",
        help=f"stream to a running viewer (default URL {DEFAULT_CONNECT}; a port also works)",
    )
    group.add_argument(
        "--serve-web",
        action="store_true",
        help="serve rerun's web viewer on 127.0.0.1 and print its address",
    )
    group.add_argument(
        "--web-port", type=port, default=0, metavar="PORT", help="web viewer port (0: free)"
    )
    group.add_argument(
        "--grpc-port",
        type=port,
        default=0,
        metavar="PORT",
        help="gRPC port of the web viewer's server (0: free)",
    )
    parser.set_defaults(_default_save=default_save)


def sink_from_args(args: argparse.Namespace, *, default_save: str | None = None) -> SinkSpec:
    """The sinks asked for on the command line (``default_save`` when none is)."""
    fallback = default_save or getattr(args, "_default_save", None)
    spec = SinkSpec(
        save=args.save,
        spawn=args.spawn,
        connect=args.rerun_connect,
        serve_web=args.serve_web,
        web_port=args.web_port,
        grpc_port=args.grpc_port,
    )
    if not spec and fallback:
        try:
            checked_output(Path(fallback))
        except argparse.ArgumentTypeError as exc:
            raise UsageError(f"piezoviz: {exc}") from None
        spec = SinkSpec(save=Path(fallback), web_port=args.web_port, grpc_port=args.grpc_port)
    if spec.spawn:
        check_display()
    if spec.serve_web:
        for flag, number in (("--web-port", spec.web_port), ("--grpc-port", spec.grpc_port)):
            _check_free(flag, number)
    return spec


def _check_free(flag: str, number: int) -> None:
    """Refuse a port given for the web viewer that something on 127.0.0.1 already holds."""
    if number == 0:
        return
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((LOOPBACK, number))
        except OSError as exc:
            raise UsageError(
                f"piezoviz: {flag} {number}: {LOOPBACK}:{number} is taken "
                f"({exc.strerror or exc}): give another port, or 0 for a free one"
            ) from None
