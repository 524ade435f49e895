"""A recording's events as one table: a row per event, written as it is read (Parquet, CSV).

Each row is ``bench``, ``run``, the plan's columns (:data:`planner.FIELDS`),
the planned bench time, the pose the board reported after the event, the
bench time of the ack that covered it, the tracking error there and how often
the event was sent again (empty where only the run's total is known).  A
step's kind is ``start``, ``turn`` or ``move``; a turn's direction ``cw`` or
``ccw``.  :func:`write_events` writes the rows in row groups as the reader hands
them on (pyarrow), so a recording of any length takes the same memory;
:func:`read_events` holds a (small) recording's runs as tables.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, BinaryIO, Final

import numpy as np
import pyarrow as pa

from piezoviz.viz.chunks import FloatArray, run_name
from piezoviz.viz.eventstream import EventBatch, EventReader, Progress
from piezoviz.viz.inorder import ordered_map
from piezoviz.viz.recordcontext import BenchContext
from piezoviz.viz.rrdfile import open_recording
from transports.protocol import Direction, StepKind

#: The names of a step's kind and a turn's direction in a table (the protocol's codes).
KIND_NAMES: Final = {StepKind.START: "start", StepKind.ROTATE: "turn", StepKind.MOVE: "move"}
DIRECTION_NAMES: Final = {Direction.CW: "cw", Direction.CCW: "ccw"}
_KINDS: Final = pa.array([KIND_NAMES[k] for k in sorted(KIND_NAMES)], pa.string())
_DIRECTIONS: Final = pa.array([DIRECTION_NAMES[d] for d in sorted(DIRECTION_NAMES)], pa.string())
_LABEL: Final = pa.dictionary(pa.int32(), pa.string())
#: The columns that name things: dictionary-encoded.
_LABELS: Final = ("bench", "run", "kind", "direction")
#: Rows of a Parquet row group (or a CSV write), about: batches are gathered up to it.
ROW_GROUP_ROWS: Final = 65_536

#: The columns of an exported row, after ``bench`` and ``run``: the plan's, then the bench's.
BENCH_COLUMNS: Final = (
    "planned_time_s",
    "measured_x",
    "measured_y",
    "measured_alpha_deg",
    "ack_time_s",
    "tracking_error",
    "resent",
)

EVENT_SCHEMA: Final = pa.schema(
    [
        ("bench", _LABEL),
        ("run", _LABEL),
        ("seq", pa.int64()),
        ("kind", pa.dictionary(pa.int8(), pa.string())),
        ("actuator", pa.int64()),
        ("direction", pa.dictionary(pa.int8(), pa.string())),
        ("theta_deg", pa.float64()),
        ("ds", pa.float64()),
        ("x", pa.float64()),
        ("y", pa.float64()),
        ("alpha_deg", pa.float64()),
        ("error", pa.float64()),
        *((name, pa.float64()) for name in BENCH_COLUMNS[:-1]),
        ("resent", pa.int64()),
    ]
)


def _label(text: str, n: int) -> pa.Array:
    return pa.DictionaryArray.from_arrays(pa.array(np.zeros(n, np.int32)), pa.array([text]))


def _nullable(values: FloatArray) -> pa.Array:
    """Float64 values, null where not finite: the validity bitmap packed by numpy (a mask
    handed to ``pa.array`` is converted a value at a time)."""
    valid = np.isfinite(values)
    if valid.all():
        return pa.array(values)
    if not valid.any():
        return pa.nulls(len(values), pa.float64())
    bitmap = np.packbits(valid, bitorder="little")
    data = np.ascontiguousarray(values, dtype=np.float64)
    return pa.Array.from_buffers(
        pa.float64(), len(values), [pa.py_buffer(bitmap), pa.py_buffer(data)]
    )


def event_rows(batch: EventBatch) -> pa.RecordBatch:
    """An event batch as rows of :data:`EVENT_SCHEMA`."""
    c = batch.columns
    n = len(batch)
    kind = pa.DictionaryArray.from_arrays(pa.array(c["kind"].astype(np.int8)), _KINDS)
    turned = c["direction"] != 0
    direction = pa.DictionaryArray.from_arrays(
        pa.array((c["direction"] - 1).clip(0).astype(np.int8), mask=~turned), _DIRECTIONS
    )
    measured = c["measured"]
    resent = c["resent"]
    columns = [
        _label(batch.bench, n),
        _label(f"0x{batch.run:08x}", n),
        pa.array(c["seq"]),
        kind,
        pa.array(c["actuator"]),
        direction,
        pa.array(c["theta_deg"]),
        pa.array(c["ds"]),
        pa.array(c["x"]),
        pa.array(c["y"]),
        pa.array(c["alpha_deg"]),
        pa.array(c["error"]),
        _nullable(c["planned_time_s"]),
        _nullable(measured[:, 0]),
        _nullable(measured[:, 1]),
        _nullable(measured[:, 2]),
        _nullable(c["ack_time_s"]),
        _nullable(c["tracking_error"]),
        pa.array(resent, pa.int64(), mask=resent < 0),
    ]
    return pa.RecordBatch.from_arrays(columns, schema=EVENT_SCHEMA)


def benches_metadata(benches: dict[str, BenchContext]) -> dict[str, str]:
    """Each bench's run properties (curve, c, α, Δs, D, ...) as a table's metadata."""
    props = {prefix: bench.properties for prefix, bench in benches.items() if bench.properties}
    return {"piezoviz.benches": json.dumps(props, default=str, allow_nan=False)}


@dataclass(frozen=True)
class Written:
    """What :func:`write_events` wrote: its rows, of which runs, and how the file was read."""

    rows: int
    runs: list[tuple[str, int]]
    truncated: bool
    warning: str | None


def parquet_writer(out: Path, schema: pa.Schema) -> Any:
    """Parquet with dictionaries for the labels only (a float column's would be as large as
    it) and statistics for the columns one filters on."""
    import pyarrow.parquet as pq

    return pq.ParquetWriter(
        out,
        schema,
        use_dictionary=list(_LABELS),
        write_statistics=[*_LABELS, "seq"],
        compression="snappy",
    )


def write_csv(rows: pa.Table, out: BinaryIO, *, header: bool = False) -> None:
    """Rows as CSV text to ``out``: polars' writer, strings quoted, nulls empty, each float
    in the shortest form that reads back to the same float64.

    polars, not pyarrow: its float formatting (ryu) takes a fraction of pyarrow's CPU
    time, and floats are most of an event's row (``benchmarks/bench_recordings.py``
    measures both writers); it formats on threads of its own, without the interpreter's
    lock, while the recording is read."""
    import polars as pl

    pl.DataFrame(rows).write_csv(out, include_header=header, quote_style="non_numeric")


@dataclass
class _Tally:
    """The rows handed on so far, and the runs they are of (in the order they came)."""

    rows: int = 0
    runs: list[tuple[str, int]] = field(default_factory=list)


def _row_groups(
    reader: EventReader, tally: _Tally, progress: Progress | None, size: int
) -> Iterator[pa.Table]:
    """The recording's events as tables of about ``size`` rows, as read, counted in
    ``tally``."""
    total = reader.total_rows()
    group: list[pa.RecordBatch] = []
    grouped = 0
    for batch in reader.batches():
        if not isinstance(batch, EventBatch):
            continue
        group.append(event_rows(batch))
        grouped += len(batch)
        tally.rows += len(batch)
        if (batch.bench, batch.run) not in tally.runs:
            tally.runs.append((batch.bench, batch.run))
        if progress is not None:
            progress(len(batch), total)
        if grouped >= size:
            yield pa.Table.from_batches(group)
            group, grouped = [], 0
    if group:
        yield pa.Table.from_batches(group)


def _write_behind(write: Callable[[pa.Table], object], groups: Iterator[pa.Table]) -> None:
    """``write`` each of ``groups`` on a thread of its own while the next is read."""
    for _ in ordered_map(write, groups, workers=1, ahead=2):
        pass


def write_events(
    source: str | Path, out: Path, fmt: str, progress: Progress | None = None
) -> Written:
    """Every event of the recording ``source`` to ``out`` (``parquet`` or ``csv``), in row
    groups of about :data:`ROW_GROUP_ROWS` as the batches are read.

    The recording is read on this thread while another writes what was read before
    (a Parquet writer, or :func:`write_csv`)."""
    with open_recording(source) as file:
        reader = EventReader(file)
        meta = {"piezoviz.source": str(file.path), **benches_metadata(reader.context.benches)}
        schema = EVENT_SCHEMA.with_metadata(meta)
        tally = _Tally()
        groups = _row_groups(reader, tally, progress, ROW_GROUP_ROWS)
        if fmt == "csv":
            with out.open("wb") as text:
                write_csv(schema.empty_table(), text, header=True)
                _write_behind(partial(write_csv, out=text), groups)
        else:
            writer = parquet_writer(out, schema)
            try:
                _write_behind(writer.write_table, groups)
                # Known once read: in the file's metadata, not the schema's.
                writer.add_key_value_metadata(
                    {
                        "piezoviz.truncated": json.dumps(file.truncated),
                        "piezoviz.warning": reader.warning or "",
                    }
                )
            finally:
                writer.close()
        return Written(tally.rows, tally.runs, file.truncated, reader.warning)


@dataclass
class RunEvents:
    """One run of one bench, held whole: its rows, its properties, its drawing."""

    bench: str
    run: int
    properties: dict[str, Any]
    table: pa.Table
    curve: FloatArray | None = None  # (n, 2) polyline of the target curve
    planned_path: FloatArray | None = None  # (n, 2) the plan's chords

    @property
    def name(self) -> str:
        """``<bench>/0x<run>`` as in the MCAP topics."""
        return run_name(self.bench, self.run)


@dataclass
class ExportedRecording:
    """Every run of a recording, held whole, and whether the recording was read whole."""

    path: Path
    runs: list[RunEvents]
    truncated: bool = False
    warning: str | None = None

    @property
    def events(self) -> int:
        return sum(r.table.num_rows for r in self.runs)


class _Thinned:
    """A run's rows, every ``stride``-th kept (the stride doubling as the run grows), and
    every ``stride``-th of those the board reported on: at most ``2 * most`` of each."""

    def __init__(self, most: int) -> None:
        self.most = most
        self.seen = self.measured_seen = 0
        self.stride = self.measured_stride = 1
        self.rows: list[pa.RecordBatch] = []
        self.kept = 0
        self.last: pa.RecordBatch | None = None

    def add(self, batch: EventBatch) -> None:
        n = len(batch)
        index = self.seen + np.arange(n)
        measured = np.isfinite(batch.columns["measured"][:, 0])
        rank = self.measured_seen + np.cumsum(measured) - 1
        keep = (index % self.stride == 0) | (measured & (rank % self.measured_stride == 0))
        self.seen += n
        self.measured_seen += int(measured.sum())
        rows = event_rows(batch)
        self.last = rows.slice(n - 1, 1)
        if keep.any():
            self.rows.append(rows.filter(pa.array(keep)))
            self.kept += int(keep.sum())
        while self.kept > 2 * self.most:
            self.stride *= 2
            self.measured_stride *= 2
            table = pa.Table.from_batches(self.rows)
            seq = np.asarray(table.column("seq").to_numpy(), np.int64)
            first = int(seq[0]) if len(seq) else 0
            reported = table.column("measured_x").is_valid().to_numpy(zero_copy_only=False)
            order = np.cumsum(reported) - 1
            keep = ((seq - first) % self.stride == 0) | (reported & (order % 2 == 0))
            self.rows = table.filter(pa.array(keep)).to_batches()
            self.kept = int(keep.sum())

    def table(self) -> pa.Table:
        rows = list(self.rows)
        if self.last is not None and self.stride > 1:  # the run's end, always
            rows.append(self.last)
        table = pa.Table.from_batches(rows, schema=EVENT_SCHEMA)
        if self.stride == 1:
            return table
        _, first = np.unique(
            np.asarray(table.column("seq").to_numpy(), np.int64), return_index=True
        )
        return table.take(pa.array(np.sort(first)))


def read_events(path: str | Path, *, most: int | None = None) -> ExportedRecording:
    """Every bench and run of the recording at ``path``, each run's rows one table: what
    tests and notebooks want of a small recording.  With ``most``, a run of more rows keeps
    every k-th (k a power of two), and every k-th of those the board reported on, at most
    ``2 * most`` of each, and its last: what a figure draws; :func:`write_events` streams."""
    with open_recording(path) as file:
        reader = EventReader(file)
        parts: dict[tuple[str, int], list[pa.RecordBatch]] = {}
        thinned: dict[tuple[str, int], _Thinned] = {}
        for batch in reader.batches():
            if not isinstance(batch, EventBatch):
                continue
            key = (batch.bench, batch.run)
            if most is None:
                parts.setdefault(key, []).append(event_rows(batch))
            else:
                thinned.setdefault(key, _Thinned(most)).add(batch)
                parts.setdefault(key, [])
        runs = []
        for (prefix, rid), batches in _grouped(parts, reader.order):
            context = reader.context.benches.get(prefix, BenchContext(prefix))
            runs.append(
                RunEvents(
                    prefix,
                    rid,
                    context.properties,
                    thinned[(prefix, rid)].table()
                    if most is not None
                    else pa.Table.from_batches(batches, schema=EVENT_SCHEMA),
                    context.curve,
                    context.planned_path,
                )
            )
        return ExportedRecording(file.path, runs, file.truncated, reader.warning)


def _grouped(
    parts: dict[tuple[str, int], list[pa.RecordBatch]], order: list[str]
) -> Iterator[tuple[tuple[str, int], list[pa.RecordBatch]]]:
    """The runs bench by bench in the order their steps appear, each bench's in its order."""
    for prefix in order:
        for key, batches in parts.items():
            if key[0] == prefix:
                yield key, batches


def events_table(recording: ExportedRecording) -> pa.Table:
    """The rows of every run as one table (``bench`` and ``run`` tell them apart)."""
    if not recording.runs:
        return EVENT_SCHEMA.empty_table()
    return pa.concat_tables([r.table for r in recording.runs])
