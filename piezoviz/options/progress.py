"""A progress bar on stderr for a long read of a recording: at a terminal only.

``--no-progress`` turns it off; piped or redirected, there is none (nothing
but the command's own lines reaches a file or another program).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from piezoviz.childguard import PROGRESS_TTY_ENV

Progress = Callable[[int, "int | None"], None]


def add_progress_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar (there is one on stderr at a terminal only)",
    )


@contextmanager
def progress_bar(description: str, *, wanted: bool = True) -> Iterator[Progress]:
    """A callback told of each batch's events and of the total expected, drawing a tqdm
    bar when it is ``wanted`` (not ``--no-progress``) and stderr is a terminal."""
    at_terminal = sys.stderr.isatty() or os.environ.get(PROGRESS_TTY_ENV) == "1"
    shown = wanted and at_terminal
    if not shown:
        yield lambda _done, _total: None
        return
    from tqdm import tqdm

    with tqdm(
        unit="event",
        unit_scale=True,
        desc=description,
        file=sys.stderr,
        dynamic_ncols=True,
        leave=False,
    ) as bar:

        def advance(done: int, total: int | None) -> None:
            if total is not None and bar.total != total:
                bar.total = total
                bar.refresh()
            bar.update(done)

        yield advance
