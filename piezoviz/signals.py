"""Stop on a signal: SIGTERM (or others) handled like Ctrl-C while a command runs.

:func:`on_signals` installs a handler for the signals given while its block
runs and restores the previous ones after it: by default the signal raises
:class:`KeyboardInterrupt` (so a run stops its board as on Ctrl-C), or it calls
the function given (e.g. to set a flag a loop checks).  Signals reach the main
thread only: in any other thread it changes nothing.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["on_signals"]


@contextmanager
def on_signals(
    handler: Callable[[int], None] | None = None,
    signals: Iterable[signal.Signals] = (signal.SIGTERM,),
) -> Iterator[None]:
    """While inside, each of ``signals`` calls ``handler(signum)`` (None: raises
    KeyboardInterrupt, as Ctrl-C does)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handle(signum: int, frame: FrameType | None) -> None:
        if handler is None:
            raise KeyboardInterrupt
        handler(signum)

    previous = {sig: signal.signal(sig, handle) for sig in signals}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
