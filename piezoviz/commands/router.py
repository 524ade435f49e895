"""Run a zenoh router (zenoh-python in router mode) for benches of several processes or machines.

It listens on the default rendezvous (``tcp/127.0.0.1:7447``, or
``$PIEZOVIZ_RENDEZVOUS``) unless told otherwise, so that boards and planners
started with no endpoint find it, with multicast scouting off; it prints one
line (``router listening on ENDPOINT ...``) when it is ready and runs until
SIGINT or SIGTERM.  A ``--zenoh-config`` that names its
listeners (``examples/secure/router.json5``: mutual TLS and access control)
is listened on as it says; ``--log-denials`` prints what its access control
refuses.  Any ``zenohd`` can take its place:
point the bench's ``--mode client --connect ENDPOINT`` (or a peer's
``--connect``) at it.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

from piezoviz.options.transport import add_zenoh_arguments, rendezvous, zenoh_config_file
from piezoviz.signals import on_signals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_zenoh_arguments(parser, router=True)
    parser.add_argument(
        "--log-denials",
        action="store_true",
        help="print one line per message its access control refuses (who, what, key); "
        "costs throughput",
    )


def _file_listens(path: Path | None) -> bool:
    """Whether a config file names its own listeners (then they are the router's default)."""
    if path is None:
        return False
    import zenoh

    return bool(
        zenoh.Config.from_file(str(path)).get_json("listen/endpoints")
        != zenoh.Config().get_json("listen/endpoints")
    )


def run(args: argparse.Namespace) -> int:
    if args.log_denials:  # before zenoh opens anything: its logger is set up once
        from piezoviz.denials import DenialLog

        DenialLog(lambda denial: print(denial, flush=True)).start()
    from transports.zenoh import build_config, open_session

    path = zenoh_config_file(args)
    listen = args.zenoh_listen or ([] if _file_listens(path) else [rendezvous()])
    config = build_config(path, listen=listen, connect=args.zenoh_connect or (), mode="router")
    listen = json.loads(config.get_json("listen/endpoints"))
    # A plain flag, not an Event: Event.set() in a signal handler can deadlock on
    # the lock the interrupted Event.wait() holds.
    stopping = [False]

    def _stop(signum: int) -> None:
        stopping[0] = True

    with on_signals(_stop, (signal.SIGINT, signal.SIGTERM)):
        session = open_session(config)
        try:
            where = ", ".join(listen)
            print(f"router listening on {where} (zid {session.info.zid()})", flush=True)
            while not stopping[0]:
                time.sleep(0.1)
        finally:
            session.close()  # type: ignore[no-untyped-call]
    print("router stopped", file=sys.stderr)
    return 0
