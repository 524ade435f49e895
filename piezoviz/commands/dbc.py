"""Write the bench's DBC with one bench's CAN node in every frame id.

``piezo.dbc`` defines the frames at node 0, and decoding a bench's capture
with it needs a mask that ignores the node (``cantools decode --frame-id-mask
0x7C0``).  CAN tools that load a DBC without a mask (SavvyCAN, Vector, Kvaser,
a plain ``cantools decode``) need the node's own ids: ``piezoviz dbc --bench
lab7 > lab7.dbc`` writes them (the node is the one ``--bench`` gives the CAN
transport, or ``--can-node N``), and ``python -m cantools decode lab7.dbc <
lab7.log`` then decodes a capture of bench ``lab7`` as is.
"""

from __future__ import annotations

import argparse
import sys

from piezoviz.errors import UsageError
from piezoviz.options.files import output_file
from piezoviz.options.transport import bench_name, can_node


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--bench", type=bench_name, metavar="NAME", help="the bench whose CAN node to use"
    )
    which.add_argument("--can-node", type=can_node, metavar="N", help="the CAN node (0..63)")
    parser.add_argument(
        "-o",
        "--output",
        type=output_file,
        metavar="FILE",
        help="write the DBC to FILE (default: standard output)",
    )


def run(args: argparse.Namespace) -> int:
    from piezoviz.dbc import node_dbc
    from transports.base import TransportError
    from transports.canframes import node_of

    if args.bench == "*":
        raise UsageError("piezoviz dbc: --bench names one bench, not '*'")
    try:
        node = args.can_node if args.can_node is not None else node_of(args.bench)
    except TransportError as exc:
        raise UsageError(f"piezoviz dbc: {exc}") from None
    text = node_dbc(node, args.bench)
    if args.output is None:
        sys.stdout.write(text)
        return 0
    try:
        args.output.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"piezoviz dbc: cannot write {args.output}: {exc.strerror}") from None
    print(f"piezoviz dbc: node {node} written to {args.output}", file=sys.stderr)
    return 0
