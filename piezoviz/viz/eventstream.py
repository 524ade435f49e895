"""A recording's step events, streamed: each run's rows with what its board reported.

The one reader of a piezoviz recording, for ``review``, ``export`` and
``figure --from``.  It reads a recording in two passes over rerun's chunks
(:class:`piezoviz.viz.rrdfile.RecordingFile`):

1. what is small beside the steps (:class:`piezoviz.viz.recordcontext.RecordingContext`):
   properties, the curve, the board's reports, the counters;
2. the step record itself, chunk by chunk (:meth:`EventReader.batches`): each
   run's rows joined with what the board reported about each event, handed on as
   :class:`EventBatch` es of a few thousand rows and let go.

Memory is what the first pass holds (a few values per board report) and a
window of :data:`WINDOW_ROWS` rows per run, whatever the recording's length.
An event logged twice (a monitor's wire steps, then the same steps from the
run's plan once it is known) is one row, the last logged, when the two are
less than the window apart; a row logged again further back than that keeps
the first (:attr:`EventReader.relogged` counts those).

An event's *measured* pose is the board's report of that very step (an ack's,
the pose once the event is done, else its last telemetry of it), and its
tracking error the distance of that pose from the curve: every tool reports
the same figure over the same events.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from piezoviz.viz import scene
from piezoviz.viz.chunks import (
    FloatArray,
    IntArray,
    flat,
    logged_ns,
    run_name,
    split_prefix,
    timelines,
)
from piezoviz.viz.recordcontext import RecordingContext, RunContext
from piezoviz.viz.rrdfile import RecordingFile
from planner.events import FIELDS

#: Rows of a run held back before they are handed on: an event logged again within this
#: many rows of its first logging replaces it.
WINDOW_ROWS: Final = 32_768
#: The plan's columns of a step row, as the step record holds them (its seq is its step).
STEP_COLUMNS: Final = FIELDS[1:]


@dataclass
class EventBatch:
    """Consecutive events of one run: the plan's columns and the bench's, as numpy arrays.

    ``columns`` holds :data:`STEP_COLUMNS` and ``seq``, ``planned_time_s``,
    ``measured`` ((n, 3): x, y, α°; NaN where the board reported nothing),
    ``ack_time_s``, ``tracking_error`` and ``resent`` (−1: not known per event).
    ``logged_ns`` is when its first row was logged (wall clock).
    """

    bench: str
    run: int
    columns: dict[str, Any]
    logged_ns: int | None = None

    def __len__(self) -> int:
        return len(self.columns["seq"])

    @property
    def name(self) -> str:
        return run_name(self.bench, self.run)


@dataclass
class TextBatch:
    """Lines of a bench's event log, given to the run whose steps were last read."""

    bench: str
    run: int
    seq: IntArray
    time_s: FloatArray
    levels: Any  # pyarrow string array
    texts: Any  # pyarrow string array


class SeqSet:
    """The seqs a run has taken, as sorted half-open intervals (a run is few of them)."""

    def __init__(self) -> None:
        self.lo = np.zeros(0, np.int64)
        self.hi = np.zeros(0, np.int64)

    def contains(self, seq: IntArray) -> npt.NDArray[np.bool_]:
        if not len(self.lo):
            return np.zeros(len(seq), dtype=bool)
        i = np.searchsorted(self.hi, seq, side="right")
        inside = i < len(self.lo)
        inside[inside] = self.lo[i[inside]] <= seq[inside]
        return inside

    def add(self, seq: IntArray) -> None:
        if not len(seq):
            return
        lo, hi = int(seq.min()), int(seq.max()) + 1
        if hi - lo == len(seq) and (not len(self.lo) or self.hi[-1] <= lo):  # a stretch on
            if len(self.lo) and self.hi[-1] == lo:
                self.hi[-1] = hi
            else:
                self.lo, self.hi = np.append(self.lo, lo), np.append(self.hi, hi)
            return
        values = np.unique(seq)  # the new seqs as stretches, merged with those taken
        breaks = np.nonzero(np.diff(values) != 1)[0]
        starts = np.concatenate([self.lo, [values[0]], values[breaks + 1]]).astype(np.int64)
        ends = np.concatenate([self.hi, values[breaks] + 1, [values[-1] + 1]]).astype(np.int64)
        order = np.argsort(starts, kind="stable")
        starts, ends = starts[order], ends[order]
        reach = np.maximum.accumulate(ends)
        first = np.concatenate([[True], starts[1:] > reach[:-1]])
        self.lo = starts[first]
        self.hi = np.maximum.reduceat(ends, np.nonzero(first)[0])


class _Window:
    """A run's rows not yet handed on, and the seqs it has taken."""

    def __init__(self) -> None:
        self.seen = SeqSet()
        self.parts: list[dict[str, Any]] = []
        self.rows = 0
        self.logged_ns: int | None = None

    def take(self, cols: dict[str, Any]) -> int:
        """Take rows in log order (the last of a seq wins); returns the rows dropped for
        being logged again after they were handed on."""
        seq = cols["seq"]
        if len(seq) > 1 and not bool(np.all(np.diff(seq) > 0)):
            # The last of each seq within the chunk, in the order of those last rows.
            _, last = np.unique(seq[::-1], return_index=True)
            keep = np.sort(len(seq) - 1 - last)
            cols = {k: v[keep] for k, v in cols.items()}
            seq = cols["seq"]
        again = self.seen.contains(seq)
        dropped = 0
        if again.any():
            pending = np.concatenate([p["seq"] for p in self.parts]) if self.parts else np.zeros(0)
            held = np.isin(seq, pending)
            if held.any():  # replaced: the earlier rows go, the new ones come last
                gone = seq[held]
                self.parts = [
                    {k: v[~np.isin(p["seq"], gone)] for k, v in p.items()} for p in self.parts
                ]
                self.rows = sum(len(p["seq"]) for p in self.parts)
            late = again & ~held
            dropped = int(late.sum())
            if dropped:
                cols = {k: v[~late] for k, v in cols.items()}
                seq = cols["seq"]
        self.seen.add(seq)
        if len(seq):
            self.parts.append(cols)
            self.rows += len(seq)
        return dropped

    def due(self, *, everything: bool = False) -> dict[str, Any] | None:
        """The oldest rows beyond the window (every row, at the end), as one block."""
        out: list[dict[str, Any]] = []
        while self.parts and (everything or self.rows - len(self.parts[0]["seq"]) >= WINDOW_ROWS):
            part = self.parts.pop(0)
            self.rows -= len(part["seq"])
            out.append(part)
        if not out:
            return None
        if len(out) == 1:
            return out[0]
        return {k: np.concatenate([p[k] for p in out]) for k in out[0]}


def _find(sorted_seq: IntArray, seq: IntArray) -> IntArray:
    """``np.searchsorted(sorted_seq, seq)`` (side left), searching only the part of
    ``sorted_seq`` that the batch's seqs span: a batch is a short stretch of a run."""
    lo = int(np.searchsorted(sorted_seq, seq.min()))
    hi = int(np.searchsorted(sorted_seq, seq.max(), side="right"))
    return lo + np.searchsorted(sorted_seq[lo:hi], seq)


def _matched(sorted_seq: IntArray, seq: IntArray) -> tuple[IntArray, npt.NDArray[np.bool_]]:
    """Where each of ``seq`` is in ``sorted_seq`` (non-empty), and whether it is there."""
    i = np.minimum(_find(sorted_seq, seq), len(sorted_seq) - 1)
    return i, sorted_seq[i] == seq


def _join(ctx: RunContext | None, cols: dict[str, Any]) -> dict[str, Any]:
    """A run's step rows with the board's reports about each event."""
    seq = cols["seq"]
    n = len(seq)
    measured = np.full((n, 3), np.nan)
    tracking = np.full(n, np.nan)
    ack_time = np.full(n, np.nan)
    resent = np.full(n, -1, dtype=np.int64)
    if ctx is not None and n:
        if len(ctx.report_seq):
            i, hit = _matched(ctx.report_seq, seq)
            measured[hit] = ctx.report_pose[i[hit]]
            tracking[hit] = ctx.report_tracking[i[hit]]
        if len(ctx.ack_seq):  # cumulative acks: the first at or after each event
            i = _find(ctx.ack_seq, seq)
            found = i < len(ctx.ack_seq)
            ack_time[found] = ctx.ack_time[i[found]]
        if ctx.resend_seq is not None and ctx.resend_count is not None:
            resent[:] = 0
            if len(ctx.resend_seq):
                i, hit = _matched(ctx.resend_seq, seq)
                resent[hit] = ctx.resend_count[i[hit]]
        elif ctx.resent == 0:
            resent[:] = 0
        if ctx.epsilon_seq is not None and ctx.epsilon is not None and len(ctx.epsilon_seq):
            missing = ~np.isfinite(cols["error"])
            if missing.any():
                error = cols["error"].copy()
                want = seq[missing]
                i, hit = _matched(ctx.epsilon_seq, want)
                fill = np.full(len(want), np.nan)
                fill[hit] = ctx.epsilon[i[hit]]
                error[missing] = fill
                cols = {**cols, "error": error}
    else:
        resent[:] = 0
    return {
        **cols,
        "measured": measured,
        "ack_time_s": ack_time,
        "tracking_error": tracking,
        "resent": resent,
    }


def _step_columns(batch: Any, seq: IntArray, t: FloatArray) -> dict[str, Any]:
    cols: dict[str, Any] = {"seq": seq, "planned_time_s": t}
    for name in STEP_COLUMNS:
        values = flat(batch, name)
        cols[name] = (
            values if name not in ("kind", "actuator", "direction") else values.astype(np.int64)
        )
    return cols


@dataclass
class _Pass:
    """A second pass's state: each run's window, each bench's latest run, early lines."""

    windows: dict[tuple[str, int], _Window] = field(default_factory=dict)
    current: dict[str, int] = field(default_factory=dict)
    #: Log lines of a bench before its first steps: they go to its first run.
    early: dict[str, list[tuple[Any, IntArray, FloatArray]]] = field(
        default_factory=lambda: defaultdict(list)
    )


class EventReader:
    """A recording's events, run by run: the first pass at once, the steps as they go."""

    def __init__(self, file: RecordingFile) -> None:
        self.file = file
        self.context = RecordingContext(file)
        #: Event rows logged again after an earlier logging of them was handed on.
        self.relogged = 0
        #: Benches in the order their first steps appear (after :meth:`batches`).
        self.order: list[str] = []

    @property
    def warning(self) -> str | None:
        """Why the recording was read only in part, and events logged again too late to
        replace their first logging (after :meth:`batches`); None: neither."""
        notes = [self.file.warning] if self.file.warning else []
        if self.relogged:
            notes.append(
                f"{self.relogged:,} event row(s) logged again more than {WINDOW_ROWS:,} rows "
                "after the first: the first kept"
            )
        return "; ".join(notes) or None

    def total_rows(self) -> int | None:
        """Rows of the step records (an event logged twice counts twice), if known."""
        rows = [b.rows.get(scene.STEPS_RECORD, 0) for b in self.context.benches.values()]
        return sum(rows) if self.file.row_counts() is not None else None

    def batches(self, *, texts: bool = False) -> Iterator[EventBatch | TextBatch]:
        """Every event of every run in the order logged (each run's, a window late), in
        batches; with ``texts``, the event log's lines too, as they come."""
        state = _Pass()

        def wanted(entity: str) -> bool:
            split = split_prefix(entity)
            return split is not None and (
                split[1] == scene.STEPS_RECORD or (texts and split[1] == scene.EVENTS)
            )

        for chunk in self.file.chunks(wanted):
            if chunk.is_static:
                continue
            prefix, rel = split_prefix(chunk.entity_path) or ("", "")
            batch = chunk.to_record_batch()
            index = timelines(batch)
            if index is None:
                continue
            if rel == scene.EVENTS:
                if prefix not in state.current:  # before the bench's first steps
                    state.early[prefix].append((batch, *index))
                    continue
                yield from self._texts(prefix, state.current[prefix], batch, *index)
            else:
                yield from self._steps(state, prefix, batch, *index)
        for (prefix, rid), window in state.windows.items():
            due = window.due(everything=True)
            if due is not None:
                yield self._batch(prefix, rid, due, window.logged_ns)

    def _steps(
        self, state: _Pass, prefix: str, batch: Any, seq: IntArray, t: FloatArray
    ) -> Iterator[EventBatch | TextBatch]:
        """A chunk of a step record into its runs' windows; what is due, handed on."""
        if prefix not in self.order:
            self.order.append(prefix)
        cols = _step_columns(batch, seq, t)
        names = batch.schema.names
        run = (
            flat(batch, "run").astype(np.int64) if "run" in names else np.zeros(len(seq), np.int64)
        )
        when = logged_ns(batch)
        one = not len(run) or run.min() == run.max()  # a chunk is of one run but at a switch
        ids = run[:1] if one else np.unique(run)
        for rid in ids.tolist():
            mine = cols if one else {k: v[run == rid] for k, v in cols.items()}
            window = state.windows.setdefault((prefix, int(rid)), _Window())
            if window.logged_ns is None:
                window.logged_ns = when
            self.relogged += window.take(mine)
            state.current[prefix] = int(rid)
            for held in state.early.pop(prefix, []):
                yield from self._texts(prefix, int(rid), *held)
            due = window.due()
            if due is not None:
                yield self._batch(prefix, int(rid), due, window.logged_ns)

    def _batch(self, prefix: str, rid: int, cols: dict[str, Any], when: int | None) -> EventBatch:
        bench = self.context.benches.get(prefix)
        ctx = bench.runs.get(rid) if bench is not None else None
        return EventBatch(prefix, rid, _join(ctx, cols), when)

    @staticmethod
    def _texts(
        prefix: str, rid: int, batch: Any, seq: IntArray, t: FloatArray
    ) -> Iterator[TextBatch]:
        import pyarrow as pa
        import pyarrow.compute as pc

        names = batch.schema.names
        if "TextLog:text" not in names:
            return
        texts = pc.fill_null(pc.list_element(batch.column("TextLog:text"), 0), "")
        if "TextLog:level" in names:
            levels = pc.fill_null(pc.list_element(batch.column("TextLog:level"), 0), "INFO")
        else:
            levels = pa.array(["INFO"] * len(seq), pa.string())
        yield TextBatch(prefix, rid, seq, np.nan_to_num(t), levels, texts)


#: A callback told of each batch of event rows read, and of the rows expected (None: not
#: known): a progress bar.
Progress = Callable[[int, int | None], None]
