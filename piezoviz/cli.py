"""The ``piezoviz`` command: thin — parse arguments, build objects, call the library.

Each sub-command lives in :mod:`piezoviz.commands` as a module with
``add_arguments(parser)`` and ``run(args) -> int``; its heavy imports (rerun,
zenoh) happen inside ``run`` so that a command that does not log never pays
for rerun.  Usage and input errors print one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Final

from piezoviz import __version__
from piezoviz.errors import UsageError, report
from piezoviz.options.curve import join_leading_minus

#: command -> (module, one-line help)
COMMANDS: Final[dict[str, tuple[str, str]]] = {
    "plan": ("piezoviz.commands.plan", "plan a path and print its step events"),
    "router": ("piezoviz.commands.router", "run a zenoh router on loopback (tcp/127.0.0.1:7447)"),
    "board": ("piezoviz.commands.board", "run a virtual driver board for a bench"),
    "run": ("piezoviz.commands.run", "plan a path, stream it to a board, wait for every ack"),
    "stop": ("piezoviz.commands.stop", "stop the board of a bench at its next step boundary"),
    "demo": (
        "piezoviz.commands.demo",
        "run the paper's scenarios on a bench, record to piezo-demo.rrd",
    ),
    "review": ("piezoviz.commands.review", "summarise a recording (.rrd); compare two"),
    "monitor": ("piezoviz.commands.monitor", "record every run on one bench or all benches"),
    "lab": (
        "piezoviz.commands.lab",
        "serve a web page of every bench, with a Stop button for each",
    ),
    "certs": ("piezoviz.commands.certs", "make a CA, certificates and configs for a secure bench"),
    "dbc": ("piezoviz.commands.dbc", "write the CAN DBC with one bench's node in the frame ids"),
    "conformance": (
        "piezoviz.commands.conformance",
        "check that the board on a bench keeps the bench protocol",
    ),
    "export": ("piezoviz.commands.export", "export a recording's events: CSV, Parquet or MCAP"),
    "figure": (
        "piezoviz.commands.figure",
        "draw the paper's kind of figure (SVG, PNG) of a plan or run",
    ),
}


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so that errors stay one line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with ``only`` (a command), that command's arguments alone.

    Each command's module is imported to add its arguments, and some import much
    (cryptography, for ``certs``): a process that runs one command builds that
    one, the others being names in the list of commands.
    """
    parser = _Parser(
        prog="piezoviz",
        description="Plan, run, record and review benches of rotating mobile piezorobots.",
    )
    parser.add_argument("--version", action="version", version=f"piezoviz {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (module_name, help_text) in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=help_text)
            continue
        module = importlib.import_module(module_name)
        cmd = sub.add_parser(name, help=help_text, description=module.__doc__)
        module.add_arguments(cmd)
        cmd.set_defaults(_module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return _handled(lambda: _dispatch(argv))


def _dispatch(argv: Sequence[str] | None) -> int:
    words = join_leading_minus(sys.argv[1:] if argv is None else argv)
    parser = build_parser(words[0] if words and words[0] in COMMANDS else None)
    args = parser.parse_args(words)
    if args.command is None:
        parser.print_help()
        return 2
    reads = getattr(args._module, "recordings_read", None)
    files: list[Path] = reads(args) if reads is not None else []
    if files:  # rerun's reader may abort on a damaged file: read in a child process
        from piezoviz.childguard import run_guarded

        where = getattr(args._module, "writes_in", None)
        writes_in: list[Path] = where(args) if where is not None else []
        return run_guarded(
            lambda: _handled(lambda: args._module.run(args)), args.command, files, writes_in
        )
    code: int = args._module.run(args)
    return code


def _handled(body: Callable[[], int]) -> int:
    """``body()``'s exit code, its errors each one line on stderr."""
    try:
        return body()
    except KeyboardInterrupt:
        print("piezoviz: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`piezoviz plan | head`): not an error of ours.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:
        return report(exc)


if __name__ == "__main__":
    sys.exit(main())
