"""A command that reads recordings, run in a child process: rerun's reader aborting is one line.

rerun's reader is Rust built to abort on a panic: on some damaged recordings (an Arrow
buffer's offset past its end, say) it ends the whole process with a Rust backtrace, and no
Python handler runs.  :func:`run_guarded` forks: the child runs the command; the parent
passes the child's stderr through as it comes and forwards Ctrl-C, SIGTERM and SIGHUP to
it.  If the child aborts with a panic, the parent says so in one line naming the user's
recordings, removes the half-written outputs the child left (named with its pid, see
:func:`partial_prefix`), and the command exits 2.  The child is in a process group of its
own (the parent forwards each signal once), ends with a SIGTERM if the parent dies, and makes
its temporary files in a directory the parent removes when it ends.

Called in-process (a test calling the command line, its output captured) or in a process
with threads (where fork is not safe), the command runs in this process, unguarded.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Final

__all__ = ["PARTIAL_SUFFIX", "PROGRESS_TTY_ENV", "partial_prefix", "run_guarded"]

#: Set to ``1`` in the child when the parent's stderr is a terminal: the child's stderr is a
#: pipe, and a progress bar is still wanted.
PROGRESS_TTY_ENV: Final = "PIEZOVIZ_STDERR_IS_TTY"
#: What a Rust panic's first line says.
_PANIC: Final = b"panicked at"
_FORWARDED: Final = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_PR_SET_PDEATHSIG: Final = 1


#: How a half-written output's name ends.
PARTIAL_SUFFIX: Final = ".partial"


def partial_prefix(out: Path) -> str:
    """The name's start of a half-written ``out`` (its writer's pid in it, so that the
    guarding parent can remove what an aborted child left); it ends :data:`PARTIAL_SUFFIX`."""
    return f".{out.name}.{os.getpid()}."


def run_guarded(
    body: Callable[[], int], command: str, files: Sequence[Path], writes_in: Sequence[Path] = ()
) -> int:
    """``body()``'s exit code, run in a child process (see the module doc). ``files``: the
    recordings it reads (named if it aborts); ``writes_in``: the directories besides theirs
    and the working one where it may leave half-written outputs."""
    in_process = sys.stdout is not sys.__stdout__ or sys.stderr is not sys.__stderr__
    if in_process or threading.active_count() > 1 or not hasattr(os, "fork"):
        return body()
    sys.stdout.flush()
    sys.stderr.flush()
    read_end, write_end = os.pipe()
    tty = sys.stderr.isatty()
    scratch = tempfile.mkdtemp(prefix="piezoviz-")  # the child's temporary files, removed after
    pid = os.fork()
    if pid == 0:  # the child: the command, its stderr to the parent
        code = 1
        try:
            os.setpgid(0, 0)
            with contextlib.suppress(OSError, AttributeError):
                libc = ctypes.CDLL(None, use_errno=True)
                libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
            os.close(read_end)
            os.dup2(write_end, 2)
            os.close(write_end)
            os.environ[PROGRESS_TTY_ENV] = "1" if tty else "0"
            os.environ["TMPDIR"] = tempfile.tempdir = scratch
            code = body()
        finally:
            with contextlib.suppress(Exception):
                sys.stdout.flush()
                sys.stderr.flush()
            os._exit(code)
    os.close(write_end)
    previous = {sig: signal.signal(sig, lambda s, _f: _forward(pid, s)) for sig in _FORWARDED}
    try:
        panic = _pass_through(read_end)
        _, status = os.waitpid(pid, 0)
    finally:
        os.close(read_end)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        shutil.rmtree(scratch, ignore_errors=True)
    if os.WIFEXITED(status):
        return os.WEXITSTATUS(status)
    died = os.WTERMSIG(status)
    _remove_partials(pid, [*writes_in, *(f.parent for f in files), Path.cwd()])
    names = " or ".join(str(f) for f in files) or "the recording"
    if panic is not None:
        print(
            f"piezoviz {command}: cannot read {names}: it is damaged (rerun's reader failed: "
            f"{panic[:200]})",
            file=sys.stderr,
        )
        return 2
    print(
        f"piezoviz {command}: the process reading {names} was killed "
        f"({signal.Signals(died).name}); nothing was written",
        file=sys.stderr,
    )
    return 128 + died


def _forward(pid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, sig)


def _pass_through(fd: int) -> str | None:
    """Copy the child's stderr to ours until it ends; from a Rust panic on, keep it back.
    Returns the panic's message (None: no panic)."""
    out = sys.stderr.buffer
    pending = b""
    held: bytes | None = None
    while True:
        try:
            data = os.read(fd, 65536)
        except InterruptedError:
            continue
        if held is not None:
            held += data
        else:
            pending += data
            at = pending.find(_PANIC)
            if at >= 0:
                start = pending.rfind(b"\n", 0, at) + 1
                out.write(pending[:start])
                held, pending = pending[start:], b""
            else:
                cut = max(pending.rfind(b"\n"), pending.rfind(b"\r")) + 1
                if not data:
                    cut = len(pending)
                out.write(pending[:cut])
                pending = pending[cut:]
            out.flush()
        if not data:
            break
    if held is None:
        return None
    lines = held.decode(errors="replace").splitlines()
    return lines[1].strip() if len(lines) > 1 else lines[0].strip()


def _remove_partials(pid: int, directories: Sequence[Path]) -> None:
    """Remove the half-written outputs of child ``pid`` (see :func:`partial_prefix`)."""
    for directory in {d.resolve() for d in directories if d.is_dir()}:
        for left in directory.glob(f".*.{pid}.*{PARTIAL_SUFFIX}"):
            with contextlib.suppress(OSError):
                left.unlink()
