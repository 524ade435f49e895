"""The processes a measurement starts, scheduled ahead of the rest of a shared machine.

A measurement of the live view measures the viewer (its ingestion, its frames), not what
else the machine runs: :func:`priority` gives every process started in its block — boards,
monitors, rerun's server, the browser — and every thread of theirs a high priority
(nice), and does the same for the session each runs in.  Linux schedules sessions
against each other (autogroup, on by default) before it weighs the processes inside one:
a process in a session of its own (rerun's server, Chromium, a child started with
``start_new_session``) is one share among all the machine's sessions, whatever its nice,
unless its session's own nice (``/proc/<pid>/autogroup``) is raised too.  Raising a
priority takes root (or ``CAP_SYS_NICE``): without it the block runs as it is and
:attr:`Priority.refused` says why.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import psutil

#: The nice a measurement's processes get (-20 is the highest, 0 the default).
HIGH: int = -15
#: Seconds between two looks for new processes and threads.
_EVERY_S = 0.25


@dataclass
class Priority:
    """What :func:`priority` raised: processes, threads and sessions, and any refusal."""

    nice: int
    processes: set[int] = field(default_factory=set)
    sessions: set[int] = field(default_factory=set)
    threads: int = 0
    refused: str = ""

    def describe(self) -> str:
        """One line for a report: the priority, and how many processes and sessions it held."""
        if self.refused:
            return f"priority not raised ({self.refused})"
        return (
            f"nice {self.nice} for {len(self.processes)} processes ({self.threads} threads) "
            f"in {len(self.sessions)} sessions"
        )


def _raise_process(pid: int, held: Priority) -> None:
    """Every thread of ``pid`` at ``held.nice`` (nice is per thread on Linux), and its
    session's autogroup unless it is ours (which the caller leaves as it is)."""
    for task in Path(f"/proc/{pid}/task").iterdir():
        tid = int(task.name)
        with contextlib.suppress(ProcessLookupError):
            if os.getpriority(os.PRIO_PROCESS, tid) != held.nice:
                os.setpriority(os.PRIO_PROCESS, tid, held.nice)
                held.threads += 1
    held.processes.add(pid)
    session = os.getsid(pid)
    if session not in held.sessions and session != os.getsid(0):
        _raise_session(pid, held)
        held.sessions.add(session)


def _raise_session(pid: int | str, held: Priority) -> None:
    """The autogroup of ``pid``'s session at ``held.nice``; nothing where the kernel
    schedules without autogroups (no such file)."""
    with contextlib.suppress(FileNotFoundError):
        Path(f"/proc/{pid}/autogroup").write_text(f"{held.nice}\n")


def _probe() -> None:
    """PermissionError unless this process may raise a priority (this thread's, raised by
    one and set back)."""
    now = os.getpriority(os.PRIO_PROCESS, 0)
    if now > -20:
        os.setpriority(os.PRIO_PROCESS, 0, now - 1)
        os.setpriority(os.PRIO_PROCESS, 0, now)


@contextlib.contextmanager
def priority(nice: int = HIGH, *, include_self: bool = False) -> Iterator[Priority]:
    """Every descendant of this process started in the block (and ``include_self``: this
    process and its session too) at ``nice``, its threads and its session included; the
    processes keep it after the block (they are the block's, ended by it)."""
    held = Priority(nice)
    me = psutil.Process()
    stop = threading.Event()

    def sweep() -> None:
        procs = [*([me] if include_self else []), *me.children(recursive=True)]
        for proc in procs:
            with contextlib.suppress(psutil.Error, FileNotFoundError, ProcessLookupError):
                _raise_process(proc.pid, held)
        if include_self and os.getsid(0) not in held.sessions:
            _raise_session("self", held)
            held.sessions.add(os.getsid(0))

    def keep() -> None:
        while not stop.wait(_EVERY_S):
            try:
                sweep()
            except PermissionError as exc:
                held.refused = f"{exc.strerror}: raising a priority takes root or CAP_SYS_NICE"
                return

    try:
        _probe()
        sweep()
    except PermissionError as exc:
        held.refused = f"{exc.strerror}: raising a priority takes root or CAP_SYS_NICE"
        yield held
        return
    thread = threading.Thread(target=keep, name="priority", daemon=True)
    thread.start()
    try:
        yield held
    finally:
        stop.set()
        thread.join()
