"""A process's own CPU priority: raised where it may be, said either way.

A process that must answer a person in time on a machine busy with other work (the lab
page, whose Stop is a lab's emergency stop, on cores shared with boards) asks the
scheduler to run it ahead of that work: :func:`raise_priority` lowers its nice value by
a step, as ``nice -n -STEP`` would have started it.  Only root or a process with
``CAP_SYS_NICE`` (or an ``RLIMIT_NICE`` that allows it) may; elsewhere the priority is
kept, never an error.  The result says what was done, for the process's start line.

On Linux a nice value belongs to a thread, and a thread or child process starts with the
nice value of the thread that made it: raise the priority first, before any other thread
starts, and start a process that must not inherit it through :meth:`Priority.lowered`.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from typing import Final

__all__ = ["NICE_STEP", "Priority", "raise_priority"]

#: How far a raise lowers the nice value (the ``nice -n -10`` the lab was measured at).
NICE_STEP: Final = 10
#: The highest priority there is (the lowest nice value).
HIGHEST: Final = -20


@dataclass(frozen=True)
class Priority:
    """A process's nice value before and after :func:`raise_priority`, and why not lower."""

    before: int
    now: int
    why_kept: str = ""  # why it was not raised ("": it was, or it was not asked to be)

    @property
    def raised(self) -> bool:
        return self.now < self.before

    @classmethod
    def kept(cls) -> Priority:
        """This process's priority, not raised."""
        now = os.getpriority(os.PRIO_PROCESS, 0) if hasattr(os, "getpriority") else 0
        return cls(now, now)

    def describe(self) -> str:
        """One phrase for a start line."""
        if self.raised:
            return f"priority raised to nice {self.now} (from {self.before})"
        if self.why_kept:
            return f"priority kept at nice {self.now} ({self.why_kept})"
        return f"at nice {self.now}"

    def lowered(self, argv: list[str]) -> list[str]:
        """``argv`` run at the priority this process had before it was raised."""
        if not self.raised or shutil.which("nice") is None:
            return argv
        return ["nice", "-n", str(self.before - self.now), *argv]


def raise_priority(step: int = NICE_STEP) -> Priority:
    """Lower this thread's nice value by ``step`` (at most to -20) where it may."""
    if not hasattr(os, "setpriority"):
        return Priority(0, 0, "this system has no nice values")
    before = os.getpriority(os.PRIO_PROCESS, 0)
    target = max(HIGHEST, before - step)
    if target >= before:
        return Priority(before, before, "it is the highest already")
    try:
        os.setpriority(os.PRIO_PROCESS, 0, target)
    except PermissionError:
        return Priority(before, before, "raising it needs root or CAP_SYS_NICE")
    return Priority(before, os.getpriority(os.PRIO_PROCESS, 0))
