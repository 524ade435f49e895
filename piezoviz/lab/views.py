"""The live rerun view of a bench: a ``piezoviz monitor --serve-web`` the lab starts for it.

The lab itself never imports rerun: a bench's view is a monitor of that bench
in a process of its own (started on the first ask, kept while the lab runs,
started again if it ended), whose web viewer's address the page links to.
:class:`LiveViews` starts them from a command line it is given (``argv(bench)``:
the command knows the wire's options) and ends them when it is closed.
"""

from __future__ import annotations

import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import IO, Final

from piezoviz.errors import PiezovizError

__all__ = ["VIEW_START_S", "LiveViews"]

#: The longest a monitor may take to say where its web viewer is (s): rerun's import and
#: its viewer server's start.
VIEW_START_S: Final = 60.0
#: What a monitor with ``--serve-web`` prints first: ``web viewer: URL``.
VIEWER_LINE: Final = "web viewer: "


@dataclass
class _View:
    process: subprocess.Popen[str]
    url: str
    reader: threading.Thread


class LiveViews:
    """One live view per bench, started on demand (see the module doc)."""

    def __init__(self, argv: Callable[[str], Sequence[str]], *, start_s: float = VIEW_START_S):
        self._argv = argv
        self.start_s = start_s
        self._views: dict[str, _View] = {}
        self._lock = threading.Lock()  # one start at a time: a second ask waits for the first
        self._closed = False

    def url(self, bench: str) -> str:
        """The address of ``bench``'s live view, started now if it is not running."""
        with self._lock:
            if self._closed:
                raise PiezovizError("the lab is closing: no live view is started")
            view = self._views.get(bench)
            if view is not None and view.process.poll() is None:
                return view.url
            if view is not None:
                view.reader.join(1.0)
            view = self._start(bench)
            self._views[bench] = view
            return view.url

    def _start(self, bench: str) -> _View:
        argv = list(self._argv(bench))
        process = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, bufsize=1
        )
        assert process.stdout is not None
        found: list[str] = []
        said = threading.Event()
        reader = threading.Thread(
            target=_read, args=(process.stdout, found, said), name=f"lab-view-{bench}", daemon=True
        )
        reader.start()
        deadline = time.monotonic() + self.start_s
        while not said.wait(0.1):
            if process.poll() is not None or time.monotonic() > deadline:
                _end(process)
                reader.join(1.0)
                why = (
                    f"exited with code {process.returncode}"
                    if process.returncode is not None and time.monotonic() <= deadline
                    else f"did not say where its viewer is within {self.start_s:g} s"
                )
                raise PiezovizError(f"the live view of bench {bench} (a monitor) {why}")
        return _View(process, found[0], reader)

    def running(self) -> dict[str, str]:
        """The live views running now: their addresses by bench."""
        with self._lock:
            return {b: v.url for b, v in self._views.items() if v.process.poll() is None}

    def close(self) -> None:
        """End every live view (SIGTERM: a monitor stops recording and serving)."""
        with self._lock:
            self._closed = True
            views, self._views = list(self._views.values()), {}
        for view in views:
            _end(view.process)
            view.reader.join(5.0)


def _read(stream: IO[str], found: list[str], said: threading.Event) -> None:
    """Read the monitor's output to its end (so that it never blocks on a full pipe);
    the first ``web viewer:`` line is its address."""
    for line in stream:
        if not said.is_set() and line.startswith(VIEWER_LINE):
            found.append(line[len(VIEWER_LINE) :].strip())
            said.set()
    stream.close()


def _end(process: subprocess.Popen[str]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(10.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5.0)
