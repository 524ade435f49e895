"""A function over a stream of items on worker threads, its results in the items' order.

An export reads a recording on the main thread while workers encode and write what
was read before: pyarrow and numpy let go of the interpreter in their long calls,
so reading and writing share the machine's cores.  Few items are in flight at once
(:func:`ordered_map`'s ``ahead``), so memory stays what a few of them take, however
long the stream.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def ordered_map(
    fn: Callable[[T], R], items: Iterable[T], *, workers: int, ahead: int
) -> Iterator[R]:
    """``fn`` of each item, run on ``workers`` threads, yielded in the items' order.

    At most ``ahead`` items are handed to the threads and not yet yielded; the next
    item is taken from ``items`` (on the caller's thread) only then.  An error of
    ``fn`` is raised where its result would be yielded; if the caller stops early
    (an error, Ctrl-C), what was not started is cancelled and what runs is waited for.
    """
    with ThreadPoolExecutor(workers, thread_name_prefix="piezoviz-inorder") as pool:
        pending: deque[Future[R]] = deque()
        try:
            for item in items:
                pending.append(pool.submit(fn, item))
                while len(pending) >= max(ahead, 1):
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for future in pending:
                future.cancel()
