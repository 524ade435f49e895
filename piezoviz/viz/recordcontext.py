"""The first pass over a recording: everything but its steps, per bench and run.

Each bench's properties, its curve and planned path, the board's reports (acks
and telemetry, a few per batch of steps) with the tracking error logged with
each, the counters (acks, resends, steps not heard), the steps seen sent again
and a closed loop's ε: small beside the steps, read once, and indexed by seq so
that :mod:`piezoviz.viz.eventstream` joins each step to them as it streams.

Of one seq's board reports, the *measured* pose is an ack's (the pose once the
event is done), else its last telemetry's; its tracking error is the one logged
with that report.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from piezoviz.viz import scene
from piezoviz.viz.chunks import (
    PROPERTIES,
    ROW_ID,
    SCALARS,
    FloatArray,
    IntArray,
    flat,
    split_prefix,
    timelines,
)
from piezoviz.viz.rrdfile import RecordingFile

#: What the first pass reads, relative to a bench's prefix.
CONTEXT_ENTITIES: Final = (
    scene.BOARD_RECORD,
    scene.TRACKING,
    scene.ACKS,
    scene.RESENDS,
    scene.MISSED,
    scene.RESENDS_RECORD,
    scene.ERROR,
    scene.CURVE,
    scene.PLAN_PATH,
)


def _static_values(batch: Any) -> dict[str, Any]:
    """A static chunk's components, each one value (or a list of several)."""
    values: dict[str, Any] = {}
    for name in batch.schema.names:
        if name == ROW_ID:
            continue
        items = batch.column(name).to_pylist()[-1]
        values[name] = items[0] if isinstance(items, list) and len(items) == 1 else items
    return values


# -- the first pass ----------------------------------------------------------------
@dataclass
class RunContext:
    """What the recording says of one run besides its steps, ready to join by seq."""

    bench: str
    run: int
    #: The chosen board report of each seq reported (sorted): pose and tracking error.
    report_seq: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    report_pose: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    report_tracking: FloatArray = field(default_factory=lambda: np.zeros(0))
    #: Each seq acknowledged (sorted) and the bench time (s) of its first ack.
    ack_seq: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    ack_time: FloatArray = field(default_factory=lambda: np.zeros(0))
    #: Steps seen sent again, per seq (None: the recording does not say per event).
    resend_seq: IntArray | None = None
    resend_count: IntArray | None = None
    #: A closed loop's ε by seq (the wire carries none: logged after the run).
    epsilon_seq: IntArray | None = None
    epsilon: FloatArray | None = None
    acked: int = 0
    resent: int = 0
    missed: int = 0
    #: The board's last reported pose (x, y, α°), None if it reported none.
    final_pose: tuple[float, float, float] | None = None

    @property
    def reported(self) -> bool:
        """Whether a board acknowledged or reported anything of this run."""
        return bool(len(self.report_seq)) or self.acked > 0


@dataclass
class BenchContext:
    """One bench (entity prefix): its properties, drawing and runs' contexts."""

    prefix: str
    properties: dict[str, Any] = field(default_factory=dict)
    curve: FloatArray | None = None  # (n, 2) polyline of the target curve
    planned_path: FloatArray | None = None  # (n, 2) the plan's chords
    runs: dict[int, RunContext] = field(default_factory=dict)
    #: Rows per entity path (relative to the prefix), static rows excluded.
    rows: dict[str, int] = field(default_factory=dict)

    def run(self, rid: int) -> RunContext:
        if rid not in self.runs:
            self.runs[rid] = RunContext(self.prefix, rid)
        return self.runs[rid]


class _Gathered:
    """The first pass's columns, per bench, before they are indexed by seq."""

    def __init__(self) -> None:
        self.board: dict[str, list[dict[str, FloatArray]]] = defaultdict(list)
        self.tracking: dict[str, list[tuple[IntArray, FloatArray, FloatArray]]] = defaultdict(list)
        self.resends: dict[str, list[tuple[IntArray, IntArray]]] = defaultdict(list)
        self.epsilon: dict[str, list[tuple[IntArray, FloatArray, IntArray]]] = defaultdict(list)
        self.counters: dict[tuple[str, int], dict[str, int]] = defaultdict(dict)
        #: (prefix, run) -> (step, value) of the steps not recorded at the largest step.
        self.missed_at: dict[tuple[str, int], tuple[int, int]] = {}


#: Cumulative counters: a run's is its largest value.
_COUNTERS: Final = {scene.ACKS: "acked", scene.RESENDS: "resent"}


class RecordingContext:
    """Pass 1: everything but the steps, per bench (:class:`BenchContext`)."""

    def __init__(self, file: RecordingFile) -> None:
        self.benches: dict[str, BenchContext] = {}
        #: When the recording began (ns since the epoch), as rerun recorded it.
        self.start_ns: int | None = None
        gathered = _Gathered()
        counted: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))

        def wanted(entity: str) -> bool:
            if entity == PROPERTIES or entity.startswith(PROPERTIES + "/"):
                return True
            split = split_prefix(entity)
            return split is not None and split[1] in CONTEXT_ENTITIES

        def count(chunk: Any) -> None:  # a chunk the pass skips, front to back
            split = split_prefix(chunk.entity_path)
            if split is not None and not chunk.is_static:
                counted[split[0]][split[1]] += chunk.num_rows

        for chunk in file.chunks(wanted, on_skipped=count):
            self._take(chunk, gathered, counted)
        manifest = file.row_counts()
        if manifest is not None:  # every entity's rows, not only those read
            counted = defaultdict(lambda: defaultdict(int))
            for entity, n in manifest.items():
                split = split_prefix(entity)
                if split is not None:
                    counted[split[0]][split[1]] += n
        for prefix, per_entity in counted.items():
            self.bench(prefix).rows = dict(sorted(per_entity.items()))
        self._index(gathered)

    def bench(self, prefix: str) -> BenchContext:
        if prefix not in self.benches:
            self.benches[prefix] = BenchContext(prefix)
        return self.benches[prefix]

    def _take(self, chunk: Any, g: _Gathered, counted: dict[str, dict[str, int]]) -> None:
        entity: str = chunk.entity_path
        if entity == PROPERTIES:
            values = _static_values(chunk.to_record_batch())
            started = values.get("RecordingInfo:start_time")
            if isinstance(started, int) and self.start_ns is None:
                self.start_ns = started
            return
        if entity.startswith(PROPERTIES + "/"):
            if chunk.is_static:
                values = _static_values(chunk.to_record_batch())
                self.bench(str(values.get("prefix", ""))).properties.update(values)
            return
        split = split_prefix(entity)
        if split is None:
            return
        prefix, rel = split
        batch = chunk.to_record_batch()
        if chunk.is_static:
            self._take_static(prefix, rel, batch)
            return
        counted[prefix][rel] += chunk.num_rows
        index = timelines(batch)
        if index is not None:
            _gather(g, prefix, rel, batch, *index)

    def _take_static(self, prefix: str, rel: str, batch: Any) -> None:
        """The curve and the planned path (line strips, drawn once)."""
        if (
            rel not in (scene.CURVE, scene.PLAN_PATH)
            or "LineStrips2D:strips" not in batch.schema.names
        ):
            return
        strips = batch.column("LineStrips2D:strips")[-1].values  # the last row's strips
        if strips is not None and len(strips):
            # The first strip's (x, y) points, straight from Arrow (a plan's has one a move).
            flat = strips[0].values.values.to_numpy(zero_copy_only=False)
            points = np.asarray(flat, dtype=np.float64).reshape(-1, 2)
            if rel == scene.CURVE:
                self.bench(prefix).curve = points
            else:
                self.bench(prefix).planned_path = points

    def _index(self, g: _Gathered) -> None:
        for (prefix, rid), counts in g.counters.items():
            ctx = self.bench(prefix).run(rid)
            ctx.acked, ctx.resent = counts.get("acked", 0), counts.get("resent", 0)
        for (prefix, rid), (_, missed) in g.missed_at.items():
            self.bench(prefix).run(rid).missed = missed
        for prefix, parts in g.board.items():
            board = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            board["tracking"] = _pair_tracking(board, g.tracking.get(prefix, []))
            run = board["run"].astype(np.int64)
            for rid in dict.fromkeys(run.tolist()):
                mine = {k: v[run == rid] for k, v in board.items()}
                _index_reports(self.bench(prefix).run(int(rid)), mine)
        for prefix, resends in g.resends.items():
            _index_resends(self.bench(prefix), resends)
        for prefix, epsilon in g.epsilon.items():
            _index_epsilon(self.bench(prefix), epsilon)


def _gather(g: _Gathered, prefix: str, rel: str, batch: Any, seq: IntArray, t: FloatArray) -> None:
    """A temporal chunk of the first pass, into ``g`` by what it is."""
    names = set(batch.schema.names)
    run = flat(batch, "run").astype(np.int64) if "run" in names else np.zeros(len(seq), np.int64)
    if rel == scene.BOARD_RECORD:
        cols = {n: flat(batch, n) for n in ("seq", "time_s", "x", "y", "alpha_deg")}
        cols["telemetry"] = flat(batch, "telemetry") if "telemetry" in names else np.zeros(len(seq))
        cols["run"], cols["t"] = run.astype(np.float64), t
        g.board[prefix].append(cols)
    elif rel == scene.TRACKING and SCALARS in names:
        g.tracking[prefix].append((seq, t, flat(batch, SCALARS)))
    elif rel == scene.RESENDS_RECORD:
        g.resends[prefix].append((run, flat(batch, "seq").astype(np.int64)))
    elif rel == scene.ERROR and "run" in names and SCALARS in names:
        g.epsilon[prefix].append((seq, flat(batch, SCALARS), run))
    elif rel == scene.MISSED and SCALARS in names:
        _gather_missed(g, prefix, seq, flat(batch, SCALARS), run)
    elif rel in _COUNTERS and SCALARS in names:
        values = flat(batch, SCALARS)
        key = _COUNTERS[rel]
        for rid in np.unique(run).tolist():
            mine = values[(run == rid) & np.isfinite(values)]
            if len(mine):
                slot = g.counters[(prefix, int(rid))]
                slot[key] = max(slot.get(key, 0), int(mine.max()))


def _gather_missed(
    g: _Gathered, prefix: str, seq: IntArray, values: FloatArray, run: IntArray
) -> None:
    """Steps executed and not recorded: a run's is the value at its largest step (the last
    logged there), since a monitor lowers it once a late announcement's plan records them."""
    for s, rid, value in zip(seq.tolist(), run.tolist(), values.tolist(), strict=True):
        key = (prefix, int(rid))
        if math.isfinite(value) and s >= g.missed_at.get(key, (-(2**63), 0))[0]:
            g.missed_at[key] = (int(s), int(value))


def _index_resends(bench: BenchContext, parts: list[tuple[IntArray, IntArray]]) -> None:
    """Each run's steps seen sent again, counted per seq; a bench that records them says
    so of every run (zero where none)."""
    runs = np.concatenate([r for r, _ in parts])
    seqs = np.concatenate([s for _, s in parts])
    for rid in np.unique(runs).tolist():
        ids, counts = np.unique(seqs[runs == rid], return_counts=True)
        ctx = bench.run(int(rid))
        ctx.resend_seq, ctx.resend_count = ids, counts.astype(np.int64)
    for ctx in bench.runs.values():
        if ctx.resend_seq is None:
            ctx.resend_seq = ctx.resend_count = np.zeros(0, np.int64)


def _index_epsilon(bench: BenchContext, parts: list[tuple[IntArray, FloatArray, IntArray]]) -> None:
    """A closed loop's ε per run by seq (of a seq logged twice, the last)."""
    seq = np.concatenate([s for s, _, _ in parts])
    values = np.concatenate([v for _, v, _ in parts])
    runs = np.concatenate([r for _, _, r in parts])
    for rid in np.unique(runs).tolist():
        keep = (runs == rid) & np.isfinite(values)
        s, v = seq[keep], values[keep]
        ids, first = np.unique(s[::-1], return_index=True)  # reversed: the last wins
        ctx = bench.run(int(rid))
        ctx.epsilon_seq, ctx.epsilon = ids, v[::-1][first]


def _pair_tracking(
    board: dict[str, FloatArray], parts: list[tuple[IntArray, FloatArray, FloatArray]]
) -> FloatArray:
    """The tracking error logged with each board report (NaN: none).  The recorder logs
    one with each report, on the same step and bench time, in the same order."""
    n = len(board["seq"])
    out = np.full(n, np.nan)
    if not parts:
        return out
    seq = np.concatenate([s for s, _, _ in parts])
    t = np.concatenate([tt for _, tt, _ in parts])
    values = np.concatenate([v for _, _, v in parts])
    bseq = board["seq"].astype(np.int64)
    if len(seq) == n and np.array_equal(seq, bseq) and np.allclose(t, board["t"], equal_nan=True):
        return values
    pending: dict[tuple[int, float], list[float]] = defaultdict(list)
    for s, tt, v in zip(seq.tolist(), t.tolist(), values.tolist(), strict=True):
        pending[(int(s), round(tt, 9))].append(v)
    for i, (s, tt) in enumerate(zip(bseq.tolist(), board["t"].tolist(), strict=True)):
        found = pending.get((int(s), round(tt, 9)))
        if found:
            out[i] = found.pop(0)
    return out


def _index_reports(ctx: RunContext, board: dict[str, FloatArray]) -> None:
    """A run's board reports indexed by seq: the chosen report of each, the first ack."""
    n = len(board["seq"])
    if n == 0:
        return
    seq = board["seq"].astype(np.int64)
    is_ack = board["telemetry"] == 0
    position = np.arange(n)
    # Of one seq's reports: its first ack, else its last telemetry.
    preference = np.where(is_ack, position, n + (n - position))
    order = np.lexsort((preference, seq))
    first = np.concatenate([[True], seq[order][1:] != seq[order][:-1]])
    chosen = order[first]
    ctx.report_seq = seq[chosen]
    ctx.report_pose = np.column_stack(
        [board["x"][chosen], board["y"][chosen], board["alpha_deg"][chosen]]
    )
    ctx.report_tracking = board["tracking"][chosen]
    acks = np.nonzero(is_ack)[0]
    if len(acks):
        order = acks[np.argsort(seq[acks], kind="stable")]
        first = np.concatenate([[True], seq[order][1:] != seq[order][:-1]])
        ctx.ack_seq, ctx.ack_time = seq[order][first], board["time_s"][order][first]
    ctx.final_pose = (float(board["x"][-1]), float(board["y"][-1]), float(board["alpha_deg"][-1]))


# -- the second pass ---------------------------------------------------------------
