"""An MCAP writer for many small messages at once: records built by Arrow, not per message.

The MCAP format (``mcap.dev/spec``): magic, a header, the data section (schema
and channel records, then chunks of message records, each chunk followed by
its message indexes), a summary section (schemas, channels, statistics, chunk
and metadata indexes, summary offsets), a footer, magic.  A message record is a
31-byte header (opcode, length, channel, sequence, log and publish time) and
its payload: :meth:`McapWriter.add_messages` takes thousands of them as arrays
and has Arrow join the headers to the payloads in one call, so writing costs
tens of nanoseconds a message rather than a Python call each.  Chunks are
compressed with LZ4 (frames, as the spec names ``lz4``), the fastest of the codecs
Foxglove reads, on a thread of their own while the next chunk is built; their CRCs
and the summary's are written, so a reader checks them.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, BinaryIO, Final

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc

MAGIC: Final = b"\x89MCAP0\r\n"
#: Opcodes (the spec's record types).
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
MESSAGE_INDEX, CHUNK_INDEX, STATISTICS, METADATA = 0x07, 0x08, 0x0B, 0x0C
METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0D, 0x0E, 0x0F
#: A message record's fixed part: opcode, length, channel, sequence, log and publish time.
_MESSAGE_HEAD: Final = np.dtype(
    [("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
     ("log_time", "<u8"), ("publish_time", "<u8")]
)  # fmt: skip
_INDEX_ENTRY: Final = np.dtype([("log_time", "<u8"), ("offset", "<u8")])
#: Uncompressed bytes of records a chunk holds before it is written.
CHUNK_BYTES: Final = 4 * 2**20
COMPRESSION: Final = "lz4"


def _string(text: str) -> bytes:
    data = text.encode()
    return struct.pack("<I", len(data)) + data


def _map(values: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in values.items())
    return struct.pack("<I", len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


class McapWriter:
    """Writes one MCAP file to ``stream`` (opened for binary writing, at its start)."""

    def __init__(self, stream: BinaryIO, *, profile: str = "", library: str = "piezoviz") -> None:
        import lz4.frame

        self._out = stream
        self._offset = 0
        self._compress = lz4.frame.compress
        self._schemas: dict[int, bytes] = {}
        self._channels: dict[int, bytes] = {}
        self._counts: dict[int, int] = {}
        self._chunk: list[bytes | memoryview] = []
        self._chunk_bytes = 0
        self._chunk_index: dict[int, list[npt.NDArray[Any]]] = {}
        self._chunk_times: tuple[int, int] | None = None
        self._chunk_indexes: list[bytes] = []
        # Compressing a chunk is most of what writing costs: one thread packs a chunk
        # (LZ4 and CRC let go of the interpreter) while the caller builds the next.
        self._packer = ThreadPoolExecutor(1, thread_name_prefix="piezoviz-mcap")
        self._packing: tuple[Future[tuple[int, int, bytes]], Any, tuple[int, int]] | None = None
        self._metadata_indexes: list[bytes] = []
        self._times: tuple[int, int] | None = None
        self._metadata = 0
        self._finished = False
        self._write(MAGIC)
        self._write(_record(HEADER, _string(profile) + _string(library)))

    def _write(self, data: bytes) -> None:
        self._out.write(data)
        self._offset += len(data)

    # -- schemas, channels, metadata ---------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema (ids from 1; 0 is "no schema"): written at once, and in the summary."""
        sid = len(self._schemas) + 1
        body = struct.pack("<H", sid) + _string(name) + _string(encoding)
        body += struct.pack("<I", len(data)) + data
        self._schemas[sid] = _record(SCHEMA, body)
        self._write(self._schemas[sid])
        return sid

    def add_channel(
        self, topic: str, schema_id: int, encoding: str, metadata: Mapping[str, str] | None = None
    ) -> int:
        """A channel: written at once (before any chunk holding its messages)."""
        cid = len(self._channels)
        body = struct.pack("<HH", cid, schema_id) + _string(topic) + _string(encoding)
        body += _map(metadata or {})
        self._channels[cid] = _record(CHANNEL, body)
        self._counts[cid] = 0
        self._write(self._channels[cid])
        return cid

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """A metadata record (name, string to string), indexed in the summary."""
        self._flush_chunk()
        self._write_packed()
        record = _record(METADATA, _string(name) + _map(values))
        index = struct.pack("<QQ", self._offset, len(record)) + _string(name)
        self._metadata_indexes.append(_record(METADATA_INDEX, index))
        self._write(record)
        self._metadata += 1

    # -- messages ----------------------------------------------------------------------
    def add_messages(
        self,
        channel: npt.NDArray[np.integer[Any]],
        log_time: npt.NDArray[np.integer[Any]],
        payload: pa.Array,
    ) -> None:
        """Messages ``i`` on ``channel[i]`` at ``log_time[i]`` (ns) with ``payload[i]``
        (a binary or string array), in order; their publish time is their log time."""
        n = len(payload)
        if n == 0:
            return
        data = payload.cast(pa.binary()) if payload.type != pa.binary() else payload
        lengths = np.asarray(pc.binary_length(data).to_numpy(zero_copy_only=False), np.uint64)
        head = np.empty(n, dtype=_MESSAGE_HEAD)
        head["op"] = MESSAGE
        head["length"] = lengths + (_MESSAGE_HEAD.itemsize - 9)
        head["channel"] = channel
        head["sequence"] = 0
        head["log_time"] = log_time
        head["publish_time"] = log_time
        heads = pa.FixedSizeBinaryArray.from_buffers(
            pa.binary(_MESSAGE_HEAD.itemsize), n, [None, pa.py_buffer(head.tobytes())]
        ).cast(pa.binary())
        records = pc.binary_join_element_wise(heads, data, b"")
        offsets = np.frombuffer(
            records.buffers()[1], dtype=np.int32, count=n + 1, offset=records.offset * 4
        )
        body = memoryview(records.buffers()[2])[offsets[0] : offsets[-1]]
        starts = (offsets[:-1] - offsets[0]).astype(np.uint64) + np.uint64(self._chunk_bytes)
        times = np.asarray(log_time, dtype=np.uint64)
        for cid in np.unique(channel).tolist():
            mine = channel == cid
            entries = np.empty(int(mine.sum()), dtype=_INDEX_ENTRY)
            entries["log_time"], entries["offset"] = times[mine], starts[mine]
            self._chunk_index.setdefault(int(cid), []).append(entries)
            self._counts[int(cid)] += len(entries)
        lo, hi = int(times.min()), int(times.max())
        self._chunk_times = (
            (lo, hi) if self._chunk_times is None
            else (min(lo, self._chunk_times[0]), max(hi, self._chunk_times[1]))
        )  # fmt: skip
        self._chunk.append(body)
        self._chunk_bytes += len(body)
        if self._chunk_bytes >= CHUNK_BYTES:
            self._flush_chunk()

    def _pack(self, records: bytes) -> tuple[int, int, bytes]:
        """A chunk's records: their length, CRC and LZ4 frame (on the packing thread)."""
        return len(records), zlib.crc32(records), self._compress(records)

    def _flush_chunk(self) -> None:
        """The chunk so far to the packing thread; the one before it, packed, to the file."""
        if not self._chunk or self._chunk_times is None:
            return
        job = self._packer.submit(self._pack, b"".join(self._chunk))
        self._write_packed()
        self._packing = (job, self._chunk_index, self._chunk_times)
        self._chunk, self._chunk_bytes, self._chunk_index, self._chunk_times = [], 0, {}, None

    def _write_packed(self) -> None:
        """The chunk being packed, once it is, and its message indexes, to the file."""
        if self._packing is None:
            return
        job, chunk_index, (start, end) = self._packing
        self._packing = None
        size, crc, compressed = job.result()
        body = struct.pack("<QQQI", start, end, size, crc)
        body += _string(COMPRESSION) + struct.pack("<Q", len(compressed)) + compressed
        chunk = _record(CHUNK, body)
        chunk_offset = self._offset
        self._write(chunk)
        index_offsets = []
        index_start = self._offset
        for cid, parts in sorted(chunk_index.items()):
            entries = np.concatenate(parts) if len(parts) > 1 else parts[0]
            index_offsets.append(struct.pack("<HQ", cid, self._offset))
            self._write(
                _record(MESSAGE_INDEX, struct.pack("<HI", cid, entries.nbytes) + entries.tobytes())
            )
        offsets = b"".join(index_offsets)
        index = struct.pack("<QQQQ", start, end, chunk_offset, len(chunk))
        index += struct.pack("<I", len(offsets)) + offsets
        index += struct.pack("<Q", self._offset - index_start) + _string(COMPRESSION)
        index += struct.pack("<QQ", len(compressed), size)
        self._chunk_indexes.append(_record(CHUNK_INDEX, index))
        self._times = (
            (start, end) if self._times is None
            else (min(start, self._times[0]), max(end, self._times[1]))
        )  # fmt: skip

    # -- the end -----------------------------------------------------------------------
    def finish(self) -> None:
        """The last chunk, the data end, the summary, the footer and the closing magic."""
        if self._finished:
            return
        self._finished = True
        self._flush_chunk()
        self._write_packed()
        self._packer.shutdown()
        self._write(_record(DATA_END, struct.pack("<I", 0)))
        summary_start = self._offset
        groups: list[tuple[int, list[bytes]]] = [
            (SCHEMA, list(self._schemas.values())),
            (CHANNEL, list(self._channels.values())),
            (STATISTICS, [self._statistics()]),
            (CHUNK_INDEX, self._chunk_indexes),
            (METADATA_INDEX, self._metadata_indexes),
        ]
        summary = bytearray()
        offsets = bytearray()
        for opcode, records in groups:
            if not records:
                continue
            group_start = summary_start + len(summary)
            for record in records:
                summary += record
            group = struct.pack(
                "<BQQ", opcode, group_start, summary_start + len(summary) - group_start
            )
            offsets += _record(SUMMARY_OFFSET, group)
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        head = struct.pack("<BQQQ", FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(head, zlib.crc32(bytes(summary)))
        self._write(bytes(summary))
        self._write(head + struct.pack("<I", crc))
        self._write(MAGIC)

    def _statistics(self) -> bytes:
        start, end = self._times or (0, 0)
        counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in sorted(self._counts.items()))
        body = struct.pack(
            "<QHIIIIQQ",
            sum(self._counts.values()),
            len(self._schemas),
            len(self._channels),
            0,
            self._metadata,
            len(self._chunk_indexes),
            start,
            end,
        )
        return _record(STATISTICS, body + struct.pack("<I", len(counts)) + counts)
