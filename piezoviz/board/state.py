"""The board's state file: what a board restarted on it continues from, and that it never lies.

One fixed-size record (:data:`RECORD`, little-endian)::

    magic "PZB2" | crc32 of the rest | run u64 | last seq i64 | x, y, α, bench time f64 |
    board id u64 | plan fingerprint u64 | flags u32 (bit 0: stopped)

A save writes the record to ``FILE.tmp``, fsyncs it, renames it over ``FILE``
and fsyncs the directory: a reader sees the old record or the new one, never a
torn one, also after a power cut.  A missing file is a fresh board (written by
its first save).  Anything else that is not one valid record (an empty file, a
foreign one, one cut short or too long, a flipped bit, an older format) is
refused with :class:`StateFileError`, one line; ``reset=True`` (``piezoviz
board --state-reset``) starts afresh instead, keeping nothing but the file's name.

One board at a time: a board holds an exclusive lock (``flock``) on ``FILE.lock``
for its whole life (:class:`StateLock`), and a second board on the same file is
refused at once, naming the first by the pid and host it wrote there.  The lock
is on a companion file because every save renames a new inode over ``FILE``: a
lock on ``FILE`` itself would be left on the old inode by the first save.  The
kernel releases the lock when its holder dies (``kill -9`` too), so a stale
lock file never blocks a restart.
"""

from __future__ import annotations

import fcntl
import os
import socket
import stat
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from piezoviz.writable import unwritable

__all__ = [
    "RECORD",
    "SavedState",
    "StateFile",
    "StateFileError",
    "StateFileLockedError",
    "StateLock",
    "read_state",
]

RECORD: Final = struct.Struct("<4sIQqddddQQI")
MAGIC: Final = b"PZB2"
_STOPPED: Final = 1


class StateFileError(ValueError):
    """A state file that cannot be used as it is (the reason in one line)."""


class StateFileLockedError(StateFileError):
    """Another board (alive) holds the state file."""


def lock_path(path: Path) -> Path:
    """The companion file whose lock says which board holds ``path``."""
    return path.with_name(path.name + ".lock")


class StateLock:
    """An exclusive lock on a state file, held from construction until :meth:`close`
    (or the holder's death): see the module doc.  The holder writes ``pid host`` into
    the lock file, for the refusal of the next board."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        where = lock_path(self.path)
        try:
            fd = os.open(where, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise StateFileError(
                f"cannot open the board state file {self.path} (its lock {where.name}): "
                f"{exc.strerror}"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise StateFileLockedError(
                f"the board state file {self.path} is in use by another board ({holder}): "
                "stop that board first, or give this one its own --state FILE"
            ) from None
        except OSError as exc:
            os.close(fd)
            raise StateFileError(
                f"cannot lock the board state file {self.path} (its lock {where.name}): "
                f"{exc.strerror}"
            ) from None
        self._fd = fd
        with_pid = f"{os.getpid()} {socket.gethostname()}\n".encode()
        try:  # who holds it, for the next board's refusal (the lock does not depend on it)
            os.ftruncate(fd, 0)
            os.pwrite(fd, with_pid, 0)
        except OSError:
            pass

    def close(self) -> None:
        """Release the lock (the lock file stays: removing it could let two boards lock
        two different files of one name)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _holder(fd: int) -> str:
    """Who holds the lock of ``fd``, from what it wrote there."""
    try:
        words = os.pread(fd, 256, 0).decode(errors="replace").split()
    except OSError:
        words = []
    if len(words) == 2 and words[0].isdigit():
        return f"pid {words[0]} on host {words[1]}"
    return "its pid not written yet"


@dataclass(frozen=True, slots=True)
class SavedState:
    """What a board keeps across a crash."""

    run: int
    last: int
    x: float
    y: float
    alpha: float
    time_s: float
    board_id: int
    plan: int = 0  # the run's plan fingerprint (0: not known)
    stopped: bool = False

    def pack(self) -> bytes:
        body = RECORD.pack(
            MAGIC, 0, self.run, self.last, self.x, self.y, self.alpha, self.time_s,
            self.board_id, self.plan, _STOPPED if self.stopped else 0,
        )[8:]  # fmt: skip
        return MAGIC + struct.pack("<I", zlib.crc32(body)) + body


def _check_file(path: Path) -> bytes | None:
    """The bytes of ``path``, None when it is missing and may be created; StateFileError
    when unusable."""
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        why = unwritable(path)
        if why:
            raise StateFileError(f"cannot create the board state file {path}: {why}") from None
        return None
    except OSError as exc:
        raise StateFileError(f"cannot open the board state file {path}: {exc.strerror}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise StateFileError(f"{path} is not a regular file: not a piezoviz board state file")
        return os.pread(fd, RECORD.size + 1, 0)
    except OSError as exc:
        raise StateFileError(f"cannot read the board state file {path}: {exc.strerror}") from None
    finally:
        os.close(fd)


def read_state(path: str | Path, *, reset: bool = False) -> SavedState | None:
    """The state saved in ``path``, None for a missing file (a new board).

    Raises :class:`StateFileError` for a file that cannot be opened, is not a
    regular file, or (unless ``reset``) does not hold one valid record.
    """
    path = Path(path)
    record = _check_file(path)
    if record is None or reset:
        return None
    if len(record) != RECORD.size or record[:4] != MAGIC:
        old = record[:4] == b"PZB1"
        raise StateFileError(
            f"{path} is not a piezoviz board state file"
            + (" of this version (PZB1)" if old else " (it is empty)" if not record else "")
            + "; --state-reset starts afresh"
        )
    _, crc, run, last, x, y, alpha, time_s, board_id, plan, flags = RECORD.unpack(record)
    if zlib.crc32(record[8:]) != crc:
        raise StateFileError(
            f"the board state file {path} fails its checksum (damaged): refusing to guess "
            "where the robot is; --state-reset starts afresh"
        )
    return SavedState(run, last, x, y, alpha, time_s, board_id, plan, bool(flags & _STOPPED))


class StateFile:
    """Saves a board's state to ``path`` atomically (see the module doc), holding its
    :class:`StateLock` (``lock``, taken here when not given) until :meth:`close`."""

    def __init__(self, path: str | Path, lock: StateLock | None = None) -> None:
        self.path = Path(path)
        self._lock = StateLock(self.path) if lock is None else lock
        self._tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            self._dir = os.open(self.path.parent, os.O_RDONLY | os.O_DIRECTORY)
        except OSError:
            self._lock.close()
            raise
        self.saves = 0

    def save(self, state: SavedState) -> None:
        fd = os.open(self._tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.write(fd, state.pack())
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(self._tmp, self.path)
        os.fsync(self._dir)
        self.saves += 1

    def close(self) -> None:
        if self._dir >= 0:
            os.close(self._dir)
            self._dir = -1
        self._lock.close()
