"""Make the certificates and zenoh configs of a secure bench network (mutual TLS, access control).

Writes into DIR a CA, a certificate per role and bench (``router``,
``monitor`` for every bench, ``lab`` for the lab page, and per bench
``planner.<bench>``, ``board.<bench>``, ``monitor.<bench>``) and a zenoh config
for each, with the router's access control: a bench's planner commands only its
bench, its board reports only on its bench, a monitor only listens, the lab
hears every bench and puts only Stops; the rest is refused.  Run
it again with another ``--bench`` to add a bench: the CA and the certificates
already there are kept.  Keep ``ca.key`` off the benches.

Example:
  piezoviz certs --out lab --bench A --bench B
  piezoviz router --zenoh-config lab/router.json5
  piezoviz board --bench A --zenoh-config lab/board.A.json5
  piezoviz run --bench A --board external --zenoh-config lab/planner.A.json5
"""

from __future__ import annotations

import argparse
from pathlib import Path

from piezoviz.options.files import output_dir
from piezoviz.options.numbers import float_in


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from piezoviz.certs import DEFAULT_DAYS, DEFAULT_ROUTER_ENDPOINT

    parser.add_argument(
        "--out", required=True, metavar="DIR", type=output_dir, help="where to write"
    )
    parser.add_argument(
        "--bench",
        action="append",
        default=[],
        metavar="NAME",
        help="a bench to make a planner's and a board's certificate for (repeatable)",
    )
    parser.add_argument(
        "--router",
        default=DEFAULT_ROUTER_ENDPOINT,
        metavar="ENDPOINT",
        help=f"where the router listens and is reached (default {DEFAULT_ROUTER_ENDPOINT})",
    )
    parser.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="another host name or address the router's certificate is valid for (repeatable)",
    )
    parser.add_argument(
        "--days",
        type=float_in(0.0, 36500.0, open_low=True, what="a number of days"),
        default=DEFAULT_DAYS,
        metavar="N",
        help=f"validity of new certificates (default {DEFAULT_DAYS})",
    )


def run(args: argparse.Namespace) -> int:
    from piezoviz.certs import CertError, benches_in, write_bench_network
    from piezoviz.errors import UsageError

    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise UsageError(f"piezoviz certs: {out} is not a directory")
    if not args.bench and not (out.is_dir() and benches_in(out)):
        raise UsageError("piezoviz certs: name at least one bench: --bench NAME")
    try:
        network = write_bench_network(
            out, args.bench, endpoint=args.router, hosts=args.host, days=args.days
        )
    except CertError as exc:
        raise UsageError(f"piezoviz certs: {exc}") from None
    except OSError as exc:
        raise UsageError(f"piezoviz certs: cannot write in {out}: {exc.strerror}") from None
    for path in network.written:
        print(f"wrote {path}")
    for path in network.kept:
        print(f"kept  {path}")
    benches = ", ".join(network.benches)
    print(f"benches {benches}; the router: piezoviz router --zenoh-config {out / 'router.json5'}")
    return 0
