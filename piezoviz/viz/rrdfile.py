"""Open a recording file (``.rrd``) with rerun's own reader, as far as it is whole.

A recording that was closed properly ends in a footer, a manifest of its
chunks: rerun then reads the chunks of the entities asked for and no others
(:class:`rerun.chunk.LazyStore`), so a reader of the step record never decodes
the robot's drawing.  A recording without a footer (the process was killed)
is read front to back (:meth:`rerun.chunk.RrdReader.stream`).  One cut in the
middle of a frame is not readable by rerun at all: its whole frames are copied
to a temporary file first, and read from there; whatever goes wrong is said of
the user's file, never of the copy, in one line.

A frame that does not decode in the middle of the file ends the reading there
(:attr:`RecordingFile.warning` says so): what comes before it is kept.
"""

from __future__ import annotations

import errno
import os
import re
import struct
import tempfile
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final

from piezoviz.errors import UsageError

_MAGIC: Final = b"RRF2"
_HEADER: Final = 12  # magic, version, options
_FRAME: Final = struct.Struct("<QQ")  # message kind, payload length
_KINDS: Final = (1, 2, 3)  # store info, arrow data, blueprint activation
#: A chunk's line in rerun's summary of a manifest.
_SUMMARY_LINE: Final = re.compile(
    r"^(?P<entity>\S+)\s+rows=(?P<rows>\d+)\s+static=(?P<static>True|False)"
)
#: The longest part of a reader's error shown to the user (its first line, shortened).
_ERROR_CHARS: Final = 160
#: The piece a cut-short file is copied in where the kernel cannot copy it itself (bytes).
_COPY_PIECE: Final = 1 << 22


def check_recording(path: Path) -> None:
    """Refuse a recording path that is a directory or not there, in one line."""
    if path.is_dir():
        raise UsageError(f"piezoviz: {path} is a directory, not a recording (.rrd)")
    if not path.is_file():
        raise UsageError(f"piezoviz: no such recording: {path}")


def complete_prefix(path: Path) -> int:
    """Bytes of ``path`` up to its last complete frame (the whole file if it is whole)."""
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(_HEADER)
        if len(head) < _HEADER or head[:4] != _MAGIC:
            raise UsageError(f"piezoviz: {path} is not a rerun recording (.rrd)")
        offset = _HEADER
        while offset + _FRAME.size <= size:
            f.seek(offset)
            kind, length = _FRAME.unpack(f.read(_FRAME.size))
            if kind not in _KINDS or offset + _FRAME.size + length > size:
                break
            offset += _FRAME.size + length
    return offset


def reader_error(exc: BaseException, *paths: Path) -> str:
    """One short line of a reader's error: its first line, without the file it names
    (the caller names the user's), cut to :data:`_ERROR_CHARS`."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    for path in paths:
        text = text.replace(str(path), "")
    text = re.sub(r"^Failed to read RRD file at\s*:?\s*", "", text)
    text = re.sub(r"\s+", " ", text).strip(" :")
    return text if len(text) <= _ERROR_CHARS else text[: _ERROR_CHARS - 1] + "…"


def _copy_prefix(path: Path, keep: int) -> Path:
    """The first ``keep`` bytes of ``path`` in a temporary file of ours (kernel-side copy)."""
    fd, name = tempfile.mkstemp(suffix=".rrd", prefix="piezoviz-")
    copy = Path(name)
    try:
        with os.fdopen(fd, "wb") as out, path.open("rb") as src:
            left = keep
            while left > 0:
                try:
                    done = os.copy_file_range(src.fileno(), out.fileno(), left)
                except OSError as exc:  # another file system (or kernel): copied by hand
                    if exc.errno not in (errno.EXDEV, errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
                        raise
                    done = out.write(src.read(min(left, _COPY_PIECE)))
                if done == 0:
                    break
                left -= done
    except OSError as exc:
        copy.unlink(missing_ok=True)
        raise UsageError(
            f"piezoviz: {path} is cut short, and its {keep:,} whole bytes could not be copied "
            f"to be read: {exc.strerror}"
        ) from None
    return copy


class RecordingFile:
    """An open recording: its first recording store, read entity by entity.

    ``truncated`` and ``warning`` say whether (and why) the file is read only in
    part; :meth:`chunks` may set them when a frame in the middle does not decode.
    Close it (or use :func:`open_recording`) to delete a temporary copy.
    """

    def __init__(self, path: Path) -> None:
        check_recording(path)
        if path.suffix != ".rrd":
            raise UsageError(f"piezoviz: {path} is not a rerun recording (.rrd)")
        with path.open("rb") as f:
            if f.read(4) != _MAGIC:
                raise UsageError(f"piezoviz: {path} is not a rerun recording (.rrd)")
        self.path = path
        self.truncated = False
        self.warning: str | None = None
        self._copy: Path | None = None
        self._store: Any = None
        self._chunks: list[tuple[str, int, bool]] | None = None
        self._reader = self._open()
        recordings = self._reader.recordings()
        if not recordings:
            self.close()
            raise UsageError(f"piezoviz: {path} holds no recording")
        self.entry = recordings[0]
        self.has_blueprint = bool(self._reader.blueprints())
        if self.footer:
            try:
                self._store = self._reader.store(store=self.entry)
            except (RuntimeError, ValueError):
                self._store = None  # a footer that does not read: front to back, then

    @property
    def footer(self) -> bool:
        """Whether the file ends in rerun's manifest (it was closed properly)."""
        return self._copy is None and not self.truncated

    def _open(self) -> Any:
        from rerun.chunk import RrdReader

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                reader = RrdReader(self.path)
                reader.recordings()  # scans the file: a frame cut in half fails here
            except (RuntimeError, ValueError) as exc:
                first = exc
            else:
                if any("no footer" in str(w.message) for w in caught):
                    self.truncated = True
                    self.warning = "the recording has no footer: it was cut short"
                return reader
        keep, size = complete_prefix(self.path), self.path.stat().st_size
        if keep >= size:  # whole frames, and still unreadable
            raise UsageError(
                f"piezoviz: {self.path} is not a readable rerun recording: "
                f"{reader_error(first, self.path)}"
            )
        self._copy = _copy_prefix(self.path, keep)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                reader = RrdReader(self._copy)
                reader.recordings()
            except (RuntimeError, ValueError) as exc:
                copy, self._copy = self._copy, None
                copy.unlink(missing_ok=True)
                raise UsageError(
                    f"piezoviz: {self.path} is not a readable rerun recording: "
                    f"{reader_error(exc, self.path, copy)}"
                ) from None
        self.truncated = True
        self.warning = (
            f"the recording is truncated: read {keep:,} of {size:,} bytes (the rest was cut short)"
        )
        return reader

    def _manifest(self) -> list[tuple[str, int, bool]]:
        """(entity, rows, static) of every chunk, from the manifest (no chunk is read)."""
        if self._store is None:
            return []
        if self._chunks is None:
            self._chunks = []
            for line in self._store.summary().splitlines():
                found = _SUMMARY_LINE.match(line)
                if found:
                    static = found.group("static") == "True"
                    self._chunks.append((found.group("entity"), int(found.group("rows")), static))
        return self._chunks

    def entity_paths(self) -> list[str] | None:
        """Every entity the recording holds (from the manifest; None without one)."""
        if self._store is None:
            return None
        return list(dict.fromkeys(entity for entity, _, _ in self._manifest()))

    def row_counts(self) -> dict[str, int] | None:
        """Temporal rows per entity path, from the manifest (None without one)."""
        if self._store is None:
            return None
        rows: dict[str, int] = {}
        for entity, n, static in self._manifest():
            if not static:
                rows[entity] = rows.get(entity, 0) + n
        return rows

    def chunks(
        self, wanted: Callable[[str], bool], *, on_skipped: Callable[[Any], None] | None = None
    ) -> Iterator[Any]:
        """The chunks of the entities ``wanted`` names, in the file's order; only those
        are read when the file has its manifest (else every chunk is, and ``on_skipped``
        sees those not wanted).  A frame that does not decode ends the stream (with a
        warning)."""
        if self._reader is None:
            raise ValueError("the recording is closed")
        if self._store is not None:
            names = [e for e in self.entity_paths() or [] if wanted(e)]
            if not names:
                return
            stream = self._store.stream().filter(content=names)
        else:
            stream = self._reader.stream(store=self.entry)
        it = iter(stream)
        while True:
            try:
                chunk = next(it)
            except StopIteration:
                return
            except (RuntimeError, ValueError) as exc:  # a frame that does not decode
                self.truncated = True
                if self.warning is None or "damaged" not in self.warning:
                    self.warning = (
                        "the recording ends in a damaged frame "
                        f"({reader_error(exc, self.path, *self._copies())}): "
                        "read as far as it goes"
                    )
                return
            if self._store is not None or wanted(chunk.entity_path):
                yield chunk
            elif on_skipped is not None:
                on_skipped(chunk)

    def _copies(self) -> list[Path]:
        return [self._copy] if self._copy is not None else []

    def close(self) -> None:
        self._reader = None
        self._store = None
        if self._copy is not None:
            self._copy.unlink(missing_ok=True)
            self._copy = None


@contextmanager
def open_recording(path: str | Path) -> Iterator[RecordingFile]:
    """Open the recording at ``path`` (raises :class:`UsageError` if it is not one)."""
    source = RecordingFile(Path(path))
    try:
        yield source
    finally:
        source.close()
