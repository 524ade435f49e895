"""Whether a file can be written at a path, asked before anything opens or runs.

A recording, an export, a figure, certificates or a board's state file that
cannot be written must be refused while the command is still parsing, in one
line: not by the writer (rerun's own error and log line, a figure computed for
nothing) once the run has begun.  The answer is the filesystem's own: a file
is created beside the target and removed again (a directory that refuses it —
read-only, ``/proc``, ``/sys`` — says why), and an existing target is opened
for writing without being truncated.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["unwritable"]


def unwritable(path: Path, *, directory: bool = False) -> str | None:
    """Why ``path`` cannot be written (created or replaced), or None if it can.

    ``directory``: ``path`` is a directory to write files into (made if missing,
    with its parents), not a file.  The reason reads after "cannot write PATH: ",
    e.g. ``it is a directory``.
    """
    if directory:
        if path.exists():
            return _cannot_create_in(path) if path.is_dir() else "it is not a directory"
        existing = next((p for p in path.parents if p.exists()), Path("."))
        if not existing.is_dir():
            return f"{existing} is not a directory"
        return _cannot_create_in(existing)
    if path.is_dir():
        return "it is a directory"
    parent = path.parent
    if not parent.exists():
        return f"no such directory: {parent}"
    if not parent.is_dir():
        return f"{parent} is not a directory"
    if path.exists():
        try:
            os.close(os.open(path, os.O_WRONLY))
        except OSError as exc:
            return exc.strerror or str(exc)
        return None
    return _cannot_create_in(parent)


def _cannot_create_in(directory: Path) -> str | None:
    """Why no file can be created in ``directory``, or None (a probe made and removed)."""
    try:
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".piezoviz-", suffix=".probe")
    except OSError as exc:
        where = Path.cwd() if str(directory) == "." else directory
        return f"no file can be created in {where} ({exc.strerror or exc})"
    os.close(fd)
    os.unlink(probe)
    return None
