"""Read a piezoviz recording back (rerun's own ``.rrd`` reader) and summarise it, run by run.

What a reviewer wants first: each run's properties, its events, turns and
moves, the total turn, the largest and RMS deflection ε and tracking error,
acks and resends, planned against measured, and the final pose.  The numbers
come from the recording's plain records (``data/steps``, ``data/board``) and
metrics, so they equal what was logged.

A recording holds benches (entity prefixes), each with one run or several (a
monitored bench that ran twice): a run is one run id.  Events count per (run,
seq), acks and resends per run; a bench's figures are its runs' together and
the recording's its benches' together, with a final pose per bench.
``--compare`` pairs the runs of two recordings (:func:`align`).

A recording cut short (the process was killed) has no footer and may end in
the middle of a frame: it is read as far as its last complete frame, and the
summary says it is truncated.  :class:`RecordingSource` is that reading, for
the export too.
"""

from __future__ import annotations

import math
import os
import struct
import tempfile
import warnings
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from piezoviz.errors import UsageError
from piezoviz.viz import scene
from planner.events import KIND_MOVE, KIND_ROTATE

FloatArray = npt.NDArray[np.float64]

_MAGIC: Final = b"RRF2"
_HEADER: Final = 12  # magic, version, options
_FRAME: Final = struct.Struct("<QQ")  # message kind, payload length
_KINDS: Final = (1, 2, 3)  # store info, arrow data, blueprint activation
_ROOTS: Final = ("world", "metrics", "log", "data")

#: The figures of a run (and of a bench's or a recording's runs together), in table order.
#: Counts use one vocabulary: *events* (every row of a plan), of which *turns* and *moves*.
SUMMARY_KEYS: Final = (
    "events",
    "turns",
    "moves",
    "total_rotation_deg",
    "max_error",
    "rms_error",
    "max_tracking_error",
    "rms_tracking_error",
    "acked",
    "resent",
    "max_position_difference",
    "max_heading_difference_deg",
    "final_pose",
)


@dataclass
class RunSummary:
    """One run of one bench (one entity prefix and run id) of a recording.

    ``events`` are the events recorded (a live run records each as the board
    acknowledges it); ``planned_events`` the plan's, when the recording says.
    ``final_pose`` is the board's last reported pose (the plan's last recorded
    one when no board reported); ``max_position_difference`` and
    ``max_heading_difference_deg`` the largest distance between the planned and
    the measured pose over the events the board reported (None: no report).
    """

    prefix: str
    run: str = "0x00000000"
    events: int = 0
    turns: int = 0
    moves: int = 0
    total_rotation_deg: float = 0.0
    max_error: float | None = None
    rms_error: float | None = None
    max_tracking_error: float | None = None
    rms_tracking_error: float | None = None
    tracking_samples: int = 0
    acked: int = 0
    resent: int = 0
    max_position_difference: float | None = None
    max_heading_difference_deg: float | None = None
    final_pose: dict[str, float] | None = None
    planned_final_pose: dict[str, float] | None = None
    planned_events: int | None = None
    #: Steps the board executed that the recorder never heard (a monitor's gaps).
    missed: int = 0

    @property
    def complete(self) -> bool | None:
        """Every planned event acknowledged (None: the plan's size is not recorded)."""
        if self.planned_events is None:
            return None
        return self.acked >= self.planned_events

    @property
    def name(self) -> str:
        return f"{self.prefix or 'run'}/{self.run}"

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"prefix": self.prefix, "run": self.run}
        out.update({key: getattr(self, key) for key in SUMMARY_KEYS})
        out.update(
            planned_final_pose=self.planned_final_pose,
            planned_events=self.planned_events,
            complete=self.complete,
            missed=self.missed,
        )
        return out


def _total(runs: list[RunSummary]) -> dict[str, Any]:
    """Runs together: counts add up, maxima are the largest, RMS over all samples."""
    return {
        "events": sum(r.events for r in runs),
        "turns": sum(r.turns for r in runs),
        "moves": sum(r.moves for r in runs),
        "total_rotation_deg": sum(r.total_rotation_deg for r in runs),
        "max_error": _max(r.max_error for r in runs),
        "rms_error": _rms_of(runs, "rms_error", "moves"),
        "max_tracking_error": _max(r.max_tracking_error for r in runs),
        "rms_tracking_error": _rms_of(runs, "rms_tracking_error", "tracking_samples"),
        "acked": sum(r.acked for r in runs),
        "resent": sum(r.resent for r in runs),
        "max_position_difference": _max(r.max_position_difference for r in runs),
        "max_heading_difference_deg": _max(r.max_heading_difference_deg for r in runs),
    }


@dataclass
class BenchSummary:
    """One bench (one entity prefix) of a recording: its properties and its runs."""

    prefix: str
    properties: dict[str, Any] = field(default_factory=dict)
    runs: list[RunSummary] = field(default_factory=list)
    #: Rows per entity path (relative to the prefix), static rows excluded.
    rows: dict[str, int] = field(default_factory=dict)

    def total(self) -> dict[str, Any]:
        """The bench's runs together; its final pose is its last run's."""
        out = _total(self.runs)
        out["final_pose"] = self.runs[-1].final_pose if self.runs else None
        return out

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"prefix": self.prefix, "properties": self.properties}
        out.update(self.total())
        out["rows"] = self.rows
        out["by_run"] = {r.run: r.as_dict() for r in self.runs}
        return out


@dataclass
class RecordingSummary:
    """A whole recording: its benches and their runs, whether it is complete, what it holds."""

    path: Path
    benches: list[BenchSummary]
    truncated: bool = False
    warning: str | None = None
    application_id: str | None = None
    recording_id: str | None = None
    has_blueprint: bool = False

    @property
    def runs(self) -> list[RunSummary]:
        """Every run of every bench, bench by bench."""
        return [r for b in self.benches for r in b.runs]

    def total(self) -> dict[str, Any]:
        """Every run together.  A final pose is a bench's: ``final_poses`` has each bench's,
        ``final_pose`` only when the recording holds one bench."""
        out = _total(self.runs)
        poses = {b.prefix: b.total()["final_pose"] for b in self.benches}
        out["final_pose"] = next(iter(poses.values())) if len(poses) == 1 else None
        out["final_poses"] = poses
        return out

    def as_dict(self) -> dict[str, Any]:
        """The JSON form: the totals at the top, each bench under ``runs`` (by prefix),
        each of its runs under its ``by_run`` (by run id)."""
        out = self.total()
        out["properties"] = self.benches[0].properties if len(self.benches) == 1 else {}
        out.update(
            path=str(self.path),
            truncated=self.truncated,
            warning=self.warning,
            application_id=self.application_id,
            recording_id=self.recording_id,
            blueprint=self.has_blueprint,
            runs={b.prefix: b.as_dict() for b in self.benches},
        )
        return out


def _max(values: Any) -> float | None:
    present = [v for v in values if v is not None]
    return max(present) if present else None


def _rms_of(runs: list[RunSummary], key: str, weight: str) -> float | None:
    pairs = [(getattr(r, key), getattr(r, weight)) for r in runs if getattr(r, key) is not None]
    total = sum(w for _, w in pairs)
    if not pairs or total == 0:
        return None
    return math.sqrt(sum(v * v * w for v, w in pairs) / total)


# -- reading -----------------------------------------------------------------------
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


def check_recording(path: Path) -> None:
    """Refuse a recording path that is a directory or not there, in one line."""
    if path.is_dir():
        raise UsageError(f"piezoviz: {path} is a directory, not a recording (.rrd)")
    if not path.is_file():
        raise UsageError(f"piezoviz: no such recording: {path}")


def _open_reader(path: Path) -> tuple[Any, bool, str | None, Path | None]:
    """(reader, truncated, warning, temporary copy to delete)."""
    from rerun.chunk import RrdReader

    check_recording(path)
    with path.open("rb") as f:
        if f.read(4) != _MAGIC:
            raise UsageError(f"piezoviz: {path} is not a rerun recording (.rrd)")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = RrdReader(path)
            reader.recordings()  # scans the file: a frame cut in half fails here
            footerless = any("no footer" in str(w.message) for w in caught)
            note = "the recording has no footer: it was cut short" if footerless else None
            return reader, footerless, note, None
        except (RuntimeError, ValueError):
            pass
    # Cut in the middle of a frame: read a copy of the complete frames.
    keep = complete_prefix(path)
    size = path.stat().st_size
    fd, name = tempfile.mkstemp(suffix=".rrd", prefix="piezoviz-review-")
    with os.fdopen(fd, "wb") as out, path.open("rb") as src:
        out.write(src.read(keep))
    copy = Path(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            reader = RrdReader(copy)
            reader.recordings()
        except (RuntimeError, ValueError) as exc:
            copy.unlink(missing_ok=True)
            raise UsageError(f"piezoviz: {path} is not a readable rerun recording: {exc}") from None
    note = f"the recording is truncated: read {keep} of {size} bytes (the rest was cut short)"
    return reader, True, note, copy


def _flat(batch: Any, name: str) -> FloatArray:
    """The values of a list column as a flat float array."""
    column = batch.column(name)
    return np.asarray(column.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)


def _split_prefix(entity: str) -> tuple[str, str] | None:
    """(prefix, path relative to it): the prefix is what comes before ``world``, ``metrics``, ..."""
    parts = entity.strip("/").split("/")
    for i, part in enumerate(parts):
        if part in _ROOTS:
            return "/".join(parts[:i]), "/".join(parts[i:])
    return None


class _Collector:
    """Accumulates the columns review needs, per prefix."""

    def __init__(self) -> None:
        self.steps: dict[str, list[dict[str, FloatArray]]] = defaultdict(list)
        self.board: dict[str, list[dict[str, FloatArray]]] = defaultdict(list)
        #: (prefix, rel) -> [(seq, values, run ids)] of every scalar chunk.
        self.scalars: dict[tuple[str, str], list[tuple[FloatArray, FloatArray, FloatArray]]] = (
            defaultdict(list)
        )
        #: prefix -> [(seq, bench time s, values)] of the tracking error (it has no run id).
        self.tracking: dict[str, list[tuple[FloatArray, FloatArray, FloatArray]]] = defaultdict(
            list
        )
        self.rows: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        self.properties: dict[str, dict[str, Any]] = {}
        self.order: list[str] = []

    def take(self, chunk: Any) -> None:
        split = route_chunk(chunk, self.properties)
        if split is None:
            return
        prefix, rel = split
        if prefix not in self.order and rel == scene.STEPS_RECORD:
            self.order.append(prefix)
        if chunk.is_static:
            return
        batch = chunk.to_record_batch()
        names = set(batch.schema.names)
        self.rows[prefix][rel] += chunk.num_rows
        index = timelines(batch)
        if index is None:
            return
        seq, t = index
        if rel in (scene.STEPS_RECORD, scene.BOARD_RECORD):
            cols = record_columns(batch, seq, t)
            (self.steps if rel == scene.STEPS_RECORD else self.board)[prefix].append(cols)
        elif rel == scene.TRACKING and "Scalars:scalars" in names:
            self.tracking[prefix].append((seq, t, _flat(batch, "Scalars:scalars")))
        elif "Scalars:scalars" in names:
            # Counters carry their run id (recordings before that: one run, id 0).
            run = _flat(batch, "run") if "run" in names else np.zeros(len(seq))
            self.scalars[(prefix, rel)].append((seq, _flat(batch, "Scalars:scalars"), run))


def timelines(batch: Any) -> tuple[FloatArray, FloatArray] | None:
    """(step, bench time s) of a temporal chunk's rows (NaN times without a bench time)."""
    names = batch.schema.names
    if scene.STEP_TIMELINE not in names:
        return None
    seq = np.asarray(batch.column(scene.STEP_TIMELINE).to_numpy(), dtype=np.float64)
    if scene.TIME_TIMELINE not in names:
        return seq, np.full(len(seq), np.nan)
    return seq, seconds(batch.column(scene.TIME_TIMELINE))


def seconds(column: Any) -> FloatArray:
    """A duration timeline column as float seconds."""
    import pyarrow as pa

    ns = np.asarray(column.cast(pa.int64()).to_numpy(zero_copy_only=False), dtype=np.float64)
    return ns / 1e9


def record_columns(batch: Any, seq: FloatArray, t: FloatArray) -> dict[str, FloatArray]:
    """A record chunk (``data/...``) as flat columns, with ``seq`` and bench time ``t`` (s).

    ``seq`` is the step timeline's, unless the record carries its own (``data/resends``
    is logged at the step being executed, the step sent again in its ``seq``)."""
    skip = ("rerun.controls.RowId", scene.TIME_TIMELINE, scene.STEP_TIMELINE, "status")
    cols = {n: _flat(batch, n) for n in batch.schema.names if n not in skip}
    cols.setdefault("seq", seq)
    cols["t"] = t
    return cols


def tracking_by_run(
    board: dict[str, FloatArray], parts: list[tuple[FloatArray, FloatArray, FloatArray]]
) -> dict[int, list[tuple[int, float, float]]]:
    """The tracking error samples (seq, bench time s, value) of each run.

    The recorder logs a tracking error with each board report, on the same step and
    bench time: a sample belongs to the run of that report (to the only run, if one).
    """
    owner: dict[tuple[int, float], int] = {}
    if board:
        rows = zip(board["seq"].tolist(), board["t"].tolist(), board["run"].tolist(), strict=True)
        for s, t, r in rows:
            owner.setdefault((int(s), round(t, 9)), int(r))
    runs = set(owner.values())
    fallback = next(iter(runs)) if len(runs) == 1 else 0
    out: dict[int, list[tuple[int, float, float]]] = defaultdict(list)
    for seq, t, values in parts:
        for s, tt, v in zip(seq.tolist(), t.tolist(), values.tolist(), strict=True):
            out[owner.get((int(s), round(tt, 9)), fallback)].append((int(s), float(tt), float(v)))
    return dict(out)


def route_chunk(chunk: Any, properties: dict[str, dict[str, Any]]) -> tuple[str, str] | None:
    """(prefix, path relative to it) of a chunk of a bench; a run's properties go into
    ``properties[prefix]`` instead (None then, and for chunks of no bench)."""
    entity: str = chunk.entity_path
    if entity.startswith("/__properties"):
        if chunk.is_static and entity != "/__properties":
            batch = chunk.to_record_batch()
            values: dict[str, Any] = {}
            for name in batch.schema.names:
                if name == "rerun.controls.RowId":
                    continue
                items = batch.column(name).to_pylist()[-1]
                values[name] = items[0] if isinstance(items, list) and len(items) == 1 else items
            properties.setdefault(str(values.get("prefix", "")), {}).update(values)
        return None
    return _split_prefix(entity)


def _columns(parts: list[dict[str, FloatArray]]) -> dict[str, FloatArray]:
    """Concatenate record parts, one row per (run, seq) — the last logged wins — in log order."""
    if not parts:
        return {}
    keys = set.intersection(*(set(p) for p in parts))
    cols = {k: np.concatenate([p[k] for p in parts]) for k in keys}
    n = len(cols["seq"])
    run = cols.get("run", np.zeros(n))
    position = np.arange(n)
    order = np.lexsort((position, cols["seq"], run))
    same_next = np.zeros(n, dtype=bool)
    same_next[:-1] = (cols["seq"][order][1:] == cols["seq"][order][:-1]) & (
        run[order][1:] == run[order][:-1]
    )
    keep = np.sort(order[~same_next])
    return {k: v[keep] for k, v in cols.items()}


def rows_of_runs(cols: dict[str, FloatArray]) -> dict[int, dict[str, FloatArray]]:
    """Record columns split by their ``run`` column (0: a recording without run ids)."""
    if not cols:
        return {}
    run = cols.get("run", np.zeros(len(cols["seq"]))).astype(np.int64)
    ids = dict.fromkeys(run.tolist())  # in order of appearance
    return {int(rid): {k: v[run == rid] for k, v in cols.items()} for rid in ids}


def _pose(cols: dict[str, FloatArray], i: int = -1) -> dict[str, float]:
    return {k: float(cols[k][i]) for k in ("x", "y", "alpha_deg")}


def _run_summary(
    prefix: str,
    rid: int,
    steps: dict[str, FloatArray],
    board: dict[str, FloatArray],
    tracking: list[tuple[int, float, float]],
    counters: dict[str, int],
    planned_events: int | None,
) -> RunSummary:
    run = RunSummary(prefix=prefix, run=f"0x{rid:08x}", planned_events=planned_events)
    run.acked, run.resent = counters.get("acked", 0), counters.get("resent", 0)
    run.missed = counters.get("missed", 0)
    if steps:
        kind = steps["kind"]
        run.events = len(kind)
        rot, mv = kind == KIND_ROTATE, kind == KIND_MOVE
        run.turns, run.moves = int(rot.sum()), int(mv.sum())
        run.total_rotation_deg = float(np.abs(steps["theta_deg"][rot]).sum())
        eps = steps["error"][mv]
        eps = eps[np.isfinite(eps)]
        if len(eps):
            run.max_error = float(eps.max())
            run.rms_error = float(np.sqrt(np.mean(eps**2)))
        run.planned_final_pose = _pose(steps)
        run.final_pose = run.planned_final_pose
    if board:
        run.final_pose = _pose(board)  # the board's own pose wins over the plan's
        if steps:
            # Planned against measured at every event the board reported the pose after.
            where = {int(s): i for i, s in enumerate(steps["seq"].tolist())}
            pairs = [
                (where[int(s)], j) for j, s in enumerate(board["seq"].tolist()) if int(s) in where
            ]
            if pairs:
                i_s, i_b = (np.array(v, dtype=np.int64) for v in zip(*pairs, strict=True))
                dx = board["x"][i_b] - steps["x"][i_s]
                dy = board["y"][i_b] - steps["y"][i_s]
                da = (board["alpha_deg"][i_b] - steps["alpha_deg"][i_s] + 180.0) % 360.0 - 180.0
                run.max_position_difference = float(np.hypot(dx, dy).max())
                run.max_heading_difference_deg = float(np.abs(da).max())
    if tracking:
        values = np.array([v for _, _, v in tracking])
        run.max_tracking_error = float(values.max())
        run.rms_tracking_error = float(np.sqrt(np.mean(values**2)))
        run.tracking_samples = len(values)
    return run


def _counters(c: _Collector, prefix: str) -> dict[int, dict[str, int]]:
    """acked, resent and missed per run: cumulative counters, so each run's largest value;
    but missed, which a monitor lowers once a late announcement's plan records what it had
    counted, is the value at the run's largest step (the last logged there)."""
    out: dict[int, dict[str, int]] = defaultdict(dict)
    for rel, attr in ((scene.ACKS, "acked"), (scene.RESENDS, "resent")):
        for _, values, runs in c.scalars.get((prefix, rel), []):
            for rid, value in zip(runs.astype(np.int64).tolist(), values.tolist(), strict=True):
                out[rid][attr] = max(out[rid].get(attr, 0), int(value))
    at: dict[int, float] = {}
    for seq, values, runs in c.scalars.get((prefix, scene.MISSED), []):
        for s, rid, value in zip(
            seq.tolist(), runs.astype(np.int64).tolist(), values.tolist(), strict=True
        ):
            if s >= at.get(rid, -np.inf):
                at[rid], out[rid]["missed"] = s, int(value)
    return out


def _summarise(prefix: str, c: _Collector) -> BenchSummary:
    props = c.properties.get(prefix, {})
    bench = BenchSummary(prefix=prefix, properties=props, rows=dict(sorted(c.rows[prefix].items())))
    steps = rows_of_runs(_columns(c.steps[prefix]))
    board_cols = _columns(c.board[prefix])
    board = rows_of_runs(board_cols)
    tracking = tracking_by_run(board_cols, c.tracking.get(prefix, []))
    counters = _counters(c, prefix)
    planned = props.get("events")
    ids = list(dict.fromkeys([*steps, *board, *counters]))
    for rid in ids:
        run = _run_summary(
            prefix,
            rid,
            steps.get(rid, {}),
            board.get(rid, {}),
            tracking.get(rid, []),
            counters.get(rid, {}),
            int(planned) if isinstance(planned, (int, float)) and len(ids) == 1 else None,
        )
        if run.max_error is None:
            _epsilon_of_series(run, rid, c.scalars.get((prefix, scene.ERROR), []))
        bench.runs.append(run)
    return bench


def _epsilon_of_series(
    run: RunSummary, rid: int, parts: list[tuple[FloatArray, FloatArray, FloatArray]]
) -> None:
    """ε from the ``metrics/error`` series when the step record has none: a closed-loop
    run's steps are recorded from the wire, which carries no ε; its ε is logged after."""
    eps = [values[(runs == rid) & np.isfinite(values)] for _, values, runs in parts]
    found = np.concatenate(eps) if eps else np.zeros(0)
    if len(found):
        run.max_error = float(found.max())
        run.rms_error = float(np.sqrt(np.mean(found**2)))


class RecordingSource:
    """An open recording: its chunks in log order, read as far as they go.

    ``truncated`` and ``warning`` say whether (and why) the file was read only
    in part; :meth:`chunks` may set them when a frame in the middle does not
    decode.  Close it (or use :func:`open_recording`) to delete a temporary copy.
    """

    def __init__(self, path: Path) -> None:
        if path.suffix != ".rrd":
            raise UsageError(f"piezoviz: {path} is not a rerun recording (.rrd)")
        self.path = path
        self.reader, self.truncated, self.warning, self._copy = _open_reader(path)
        recordings = self.reader.recordings()
        if not recordings:
            self.close()
            raise UsageError(f"piezoviz: {path} holds no recording")
        self.entry = recordings[0]

    def chunks(self) -> Iterator[Any]:
        """Every chunk of the recording, in log order (stops at a damaged frame)."""
        stream = iter(self.reader.stream(store=self.entry))
        while True:
            try:
                chunk = next(stream)
            except StopIteration:
                return
            except (RuntimeError, ValueError) as exc:  # a frame that does not decode
                self.truncated = True
                self.warning = (
                    f"the recording ends in a damaged frame ({exc}): read as far as it goes"
                )
                return
            yield chunk

    def close(self) -> None:
        self.reader = None
        if self._copy is not None:
            self._copy.unlink(missing_ok=True)
            self._copy = None


@contextmanager
def open_recording(path: str | Path) -> Iterator[RecordingSource]:
    """Open the recording at ``path`` (raises :class:`UsageError` if it is not one)."""
    source = RecordingSource(Path(path))
    try:
        yield source
    finally:
        source.close()


def read_recording(path: str | Path) -> RecordingSummary:
    """Summarise the recording at ``path``; raises :class:`UsageError` if it is not one."""
    with open_recording(path) as source:
        collector = _Collector()
        for chunk in source.chunks():
            collector.take(chunk)
        prefixes = collector.order or sorted(
            {p for p, _ in collector.scalars} | set(collector.rows) | set(collector.properties)
        )
        benches = [_summarise(prefix, collector) for prefix in prefixes]
        return RecordingSummary(
            path=source.path,
            benches=benches,
            truncated=source.truncated,
            warning=source.warning,
            application_id=source.entry.application_id,
            recording_id=source.entry.recording_id,
            has_blueprint=bool(source.reader.blueprints()),
        )


# -- printing ------------------------------------------------------------------------
_LABELS: Final = {
    "events": "events",
    "turns": "turns",
    "moves": "moves",
    "total_rotation_deg": "total turn (°)",
    "max_error": "largest ε",
    "rms_error": "RMS ε",
    "max_tracking_error": "largest tracking error",
    "rms_tracking_error": "RMS tracking error",
    "acked": "events acknowledged",
    "resent": "events resent",
    "max_position_difference": "largest planned–measured distance",
    "max_heading_difference_deg": "largest planned–measured heading (°)",
    "final_pose": "final pose (x, y, α°)",
}
_WIDTH: Final = 36


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return ", ".join(_fmt(v) for v in value.values())
    return str(value)


def _grid(head: list[str], rows: list[list[str]], indent: str = "  ") -> list[str]:
    """Rows of cells, the first column labels, the others as wide as their widest cell."""
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    widths[0] = max(widths[0], _WIDTH)
    return [
        indent + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
        for r in [head, *rows]
    ]


def _figure_rows(columns: list[dict[str, Any]]) -> list[list[str]]:
    return [[label, *(_fmt(col.get(key)) for col in columns)] for key, label in _LABELS.items()]


def format_table(summary: RecordingSummary) -> str:
    """The summary as text: a table per bench (a column per run, and their total), then
    the recording's total."""
    lines = [f"recording {summary.path}" + ("  (TRUNCATED)" if summary.truncated else "")]
    if not summary.runs:
        described = [b for b in summary.benches if b.properties]
        for bench in described:  # a run announced, cut short before its first step
            lines.append("")
            lines.append(f"[{bench.prefix or 'run'}]")
            lines.extend(
                f"  {key:<{_WIDTH}}  {_fmt(value)}" for key, value in bench.properties.items()
            )
            lines.append(
                "  no step of it was sent or executed: the recording ends before the run began"
            )
        if not described:
            lines.append("no runs")
        return "\n".join(lines)
    for bench in summary.benches:
        lines.append("")
        lines.append(f"[{bench.prefix or 'run'}]")
        for key, value in bench.properties.items():
            lines.append(f"  {key:<{_WIDTH}}  {_fmt(value)}")
        columns = [r.as_dict() for r in bench.runs]
        head = ["run", *(r.run for r in bench.runs)]
        if len(bench.runs) > 1:
            columns.append(bench.total())
            head.append("total")
        rows = _figure_rows(columns)
        for r in bench.runs:
            if r.complete is False:
                rows.append(
                    [f"INCOMPLETE {r.run}", f"{r.acked} of {r.planned_events} events acknowledged"]
                    + [""] * (len(head) - 2)
                )
            if r.missed:
                done = "complete, " if r.complete else ""
                rows.append(
                    [
                        f"GAP {r.run}",
                        f"{done}{r.missed:,} executed events not recorded (see the log)",
                    ]
                    + [""] * (len(head) - 2)
                )
        lines.extend(_grid(head, rows))
    if len(summary.benches) > 1:
        total = summary.total()
        lines.append("")
        lines.append(f"[all benches: {len(summary.benches)} benches, {len(summary.runs)} runs]")
        rows = [r for r in _figure_rows([total]) if r[0] != _LABELS["final_pose"]]
        rows += [[f"final pose of {p or 'run'}", _fmt(v)] for p, v in total["final_poses"].items()]
        lines.extend(_grid(["", "total"], rows))
    return "\n".join(lines)


def difference(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """b − a for the numeric summary keys (poses component-wise); None where either is missing."""
    out: dict[str, Any] = {}
    for key in SUMMARY_KEYS:
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out[key] = {k: vb[k] - va[k] for k in va if k in vb}
        elif isinstance(va, (int, float)) and isinstance(vb, (int, float)):
            out[key] = vb - va
        else:
            out[key] = None
    return out


#: Properties that say where or how a run was recorded, not which plan it ran.
_NOT_THE_PLAN: Final = frozenset({"transport", "piezoviz_version", "prefix", "events"})


def plan_key(properties: dict[str, Any]) -> tuple[Any, ...] | None:
    """What identifies a run's plan: its fingerprint if recorded, else the plan's inputs."""
    for name in ("fingerprint", "plan_fingerprint"):
        if properties.get(name):
            return (name, properties[name])
    inputs = tuple(sorted((k, str(v)) for k, v in properties.items() if k not in _NOT_THE_PLAN))
    return inputs or None


@dataclass(frozen=True)
class Pair:
    """A run of the first recording and its counterpart in the second (None: none)."""

    first: RunSummary | None
    second: RunSummary | None
    first_properties: dict[str, Any]
    second_properties: dict[str, Any]
    matched_by: str  # "name", "plan" or "" (unmatched)


def align(a: RecordingSummary, b: RecordingSummary) -> list[Pair]:
    """Pair the runs of ``a`` and ``b``: the same bench and rank among its runs first
    (by name), then the same plan (fingerprint, else the plan's inputs); the rest alone."""
    props_a = {r.name: bench.properties for bench in a.benches for r in bench.runs}
    props_b = {r.name: bench.properties for bench in b.benches for r in bench.runs}

    def ranked(s: RecordingSummary) -> dict[tuple[str, int], RunSummary]:
        return {(bench.prefix, i): r for bench in s.benches for i, r in enumerate(bench.runs)}

    ra, rb = ranked(a), ranked(b)
    pairs: list[Pair] = []
    left = list(ra.values())
    right = list(rb.values())
    for key, run in ra.items():
        other = rb.get(key)
        if other is not None:
            pairs.append(Pair(run, other, props_a[run.name], props_b[other.name], "name"))
            left.remove(run)
            right.remove(other)
    for run in list(left):
        wanted = plan_key(props_a[run.name])
        other = next(
            (o for o in right if wanted is not None and plan_key(props_b[o.name]) == wanted), None
        )
        if other is not None:
            pairs.append(Pair(run, other, props_a[run.name], props_b[other.name], "plan"))
            left.remove(run)
            right.remove(other)
    pairs += [Pair(r, None, props_a[r.name], {}, "") for r in left]
    pairs += [Pair(None, r, {}, props_b[r.name], "") for r in right]
    return pairs


def compare_dict(a: RecordingSummary, b: RecordingSummary) -> dict[str, Any]:
    """The JSON form of a comparison: both summaries, their totals' difference and each pair."""
    return {
        "first": a.as_dict(),
        "second": b.as_dict(),
        "difference": difference(a.total(), b.total()),
        "pairs": [
            {
                "first": p.first.name if p.first else None,
                "second": p.second.name if p.second else None,
                "matched_by": p.matched_by or None,
                "difference": difference(p.first.as_dict(), p.second.as_dict())
                if p.first and p.second
                else None,
            }
            for p in align(a, b)
        ],
    }


def format_compare(a: RecordingSummary, b: RecordingSummary) -> str:
    """Two recordings run by run: each pair's properties and figures side by side, with
    the difference (second − first), then the totals."""
    lines = [f"first  {a.path}" + ("  (TRUNCATED)" if a.truncated else "")]
    lines.append(f"second {b.path}" + ("  (TRUNCATED)" if b.truncated else ""))
    pairs = align(a, b)
    if not pairs:
        lines.append("no runs in either recording")
        return "\n".join(lines)
    for p in pairs:
        lines.append("")
        na = p.first.name if p.first else "—"
        nb = p.second.name if p.second else "—"
        how = f"matched by {p.matched_by}" if p.matched_by else "no counterpart"
        lines.append(f"[{na}  vs  {nb}]  ({how})")
        rows = []
        for key in sorted(set(p.first_properties) | set(p.second_properties)):
            va, vb = p.first_properties.get(key), p.second_properties.get(key)
            same = va == vb or p.first is None or p.second is None
            rows.append([key, _fmt(va), _fmt(vb), "" if same else "differs"])
        da = p.first.as_dict() if p.first else {}
        db = p.second.as_dict() if p.second else {}
        diff = difference(da, db)
        rows += [
            [label, _fmt(da.get(key)), _fmt(db.get(key)), _fmt(diff.get(key))]
            for key, label in _LABELS.items()
        ]
        lines.extend(_grid(["", "first", "second", "difference"], rows))
    ta, tb = a.total(), b.total()
    diff = difference(ta, tb)
    lines.append("")
    lines.append(f"[all runs: {len(a.runs)} vs {len(b.runs)}]")
    rows = [
        [label, _fmt(ta.get(key)), _fmt(tb.get(key)), _fmt(diff.get(key))]
        for key, label in _LABELS.items()
        if key != "final_pose"
    ]
    lines.extend(_grid(["", "first", "second", "difference"], rows))
    return "\n".join(lines)
