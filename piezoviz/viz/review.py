"""Read a piezoviz recording back (rerun's own ``.rrd`` reader) and summarise it.

What a reviewer wants first: the run's properties, its steps, turns and their
total, the largest and RMS deflection ε and tracking error, acks and resends,
and the final pose.  The numbers come from the recording's plain records
(``data/steps``, ``data/board``) and metrics, so they equal what was logged.

A recording cut short (the process was killed) has no footer and may end in
the middle of a frame: it is read as far as its last complete frame, and the
summary says it is truncated.

Several runs under one prefix (a monitored bench that ran twice) count their
steps per (run, seq), and their acks and resends per run: each prefix's figures
are the sums over its runs (each run's under ``by_run``), and the top-level
figures the sums over the prefixes.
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

SUMMARY_KEYS: Final = (
    "steps",
    "rotations",
    "moves",
    "total_rotation_deg",
    "max_error",
    "rms_error",
    "max_tracking_error",
    "rms_tracking_error",
    "acked",
    "resent",
    "final_pose",
)


@dataclass
class RunSummary:
    """The summary of one bench (one entity prefix) of a recording."""

    prefix: str
    properties: dict[str, Any] = field(default_factory=dict)
    steps: int = 0
    rotations: int = 0
    moves: int = 0
    total_rotation_deg: float = 0.0
    max_error: float | None = None
    rms_error: float | None = None
    max_tracking_error: float | None = None
    rms_tracking_error: float | None = None
    acked: int = 0
    resent: int = 0
    final_pose: dict[str, float] | None = None
    #: Rows per entity path (relative to the prefix), static rows excluded.
    rows: dict[str, int] = field(default_factory=dict)
    #: Per run id ("0x%08x"; 0 when unknown): steps, acked, resent (they add up to the above).
    by_run: dict[str, dict[str, int]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"prefix": self.prefix, "properties": self.properties}
        out.update({key: getattr(self, key) for key in SUMMARY_KEYS})
        out["rows"] = self.rows
        out["by_run"] = self.by_run
        return out


@dataclass
class RecordingSummary:
    """A whole recording: its runs, whether it is complete, and what it holds."""

    path: Path
    runs: list[RunSummary]
    truncated: bool = False
    warning: str | None = None
    application_id: str | None = None
    recording_id: str | None = None
    has_blueprint: bool = False

    def total(self) -> dict[str, Any]:
        """The runs together: counts add up, maxima are the largest, the pose is the last run's."""
        runs = self.runs
        out: dict[str, Any] = {
            "steps": sum(r.steps for r in runs),
            "rotations": sum(r.rotations for r in runs),
            "moves": sum(r.moves for r in runs),
            "total_rotation_deg": sum(r.total_rotation_deg for r in runs),
            "max_error": _max(r.max_error for r in runs),
            "rms_error": _rms_of(runs, "rms_error", "moves"),
            "max_tracking_error": _max(r.max_tracking_error for r in runs),
            "rms_tracking_error": _rms_of(runs, "rms_tracking_error", "steps"),
            "acked": sum(r.acked for r in runs),
            "resent": sum(r.resent for r in runs),
            "final_pose": runs[-1].final_pose if runs else None,
        }
        return out

    def as_dict(self) -> dict[str, Any]:
        """The JSON form: the totals at the top, each run under ``runs``."""
        out = self.total()
        out["properties"] = self.runs[0].properties if len(self.runs) == 1 else {}
        out.update(
            path=str(self.path),
            truncated=self.truncated,
            warning=self.warning,
            application_id=self.application_id,
            recording_id=self.recording_id,
            blueprint=self.has_blueprint,
            runs={r.prefix: r.as_dict() for r in self.runs},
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


def _open_reader(path: Path) -> tuple[Any, bool, str | None, Path | None]:
    """(reader, truncated, warning, temporary copy to delete)."""
    from rerun.chunk import RrdReader

    if not path.is_file():
        raise UsageError(f"piezoviz: no such recording: {path}")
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
        if rel in (scene.STEPS_RECORD, scene.BOARD_RECORD) and scene.STEP_TIMELINE in names:
            cols = {
                n: _flat(batch, n)
                for n in names
                if n not in ("rerun.controls.RowId", scene.TIME_TIMELINE, "status")
                and n != scene.STEP_TIMELINE
            }
            cols["seq"] = np.asarray(batch.column(scene.STEP_TIMELINE).to_numpy(), dtype=np.float64)
            (self.steps if rel == scene.STEPS_RECORD else self.board)[prefix].append(cols)
        elif "Scalars:scalars" in names and scene.STEP_TIMELINE in names:
            seq = np.asarray(batch.column(scene.STEP_TIMELINE).to_numpy(), dtype=np.float64)
            # Counters carry their run id (recordings before that: one run, id 0).
            run = _flat(batch, "run") if "run" in names else np.zeros(len(seq))
            self.scalars[(prefix, rel)].append((seq, _flat(batch, "Scalars:scalars"), run))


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


def _summarise(prefix: str, c: _Collector) -> RunSummary:
    run = RunSummary(prefix=prefix, properties=c.properties.get(prefix, {}))
    run.rows = dict(sorted(c.rows[prefix].items()))
    steps = _columns(c.steps[prefix])
    if steps:
        kind = steps["kind"]
        run.steps = len(kind)
        rot, mv = kind == KIND_ROTATE, kind == KIND_MOVE
        run.rotations, run.moves = int(rot.sum()), int(mv.sum())
        run.total_rotation_deg = float(np.abs(steps["theta_deg"][rot]).sum())
        eps = steps["error"][mv]
        eps = eps[np.isfinite(eps)]
        if len(eps):
            run.max_error = float(eps.max())
            run.rms_error = float(np.sqrt(np.mean(eps**2)))
        run.final_pose = {
            "x": float(steps["x"][-1]),
            "y": float(steps["y"][-1]),
            "alpha_deg": float(steps["alpha_deg"][-1]),
        }
    board = _columns(c.board[prefix])
    if board:  # the board's own pose wins over the plan's
        run.final_pose = {
            "x": float(board["x"][-1]),
            "y": float(board["y"][-1]),
            "alpha_deg": float(board["alpha_deg"][-1]),
        }
    tracking = c.scalars.get((prefix, scene.TRACKING))
    if tracking:
        values = np.concatenate([v for _, v, _ in tracking])
        if len(values):
            run.max_tracking_error = float(values.max())
            run.rms_tracking_error = float(np.sqrt(np.mean(values**2)))
    by_run: dict[int, dict[str, int]] = {}
    if steps:
        ids, counts = np.unique(steps.get("run", np.zeros(run.steps)), return_counts=True)
        for rid, count in zip(ids.astype(np.int64).tolist(), counts.tolist(), strict=True):
            by_run[rid] = {"steps": count, "acked": 0, "resent": 0}
    for rel, attr in ((scene.ACKS, "acked"), (scene.RESENDS, "resent")):
        series = [(v, r) for _, v, r in c.scalars.get((prefix, rel), []) if len(v)]
        if not series:
            continue
        values = np.concatenate([v for v, _ in series])
        runs = np.concatenate([r for _, r in series]).astype(np.int64)
        for rid in np.unique(runs).tolist():  # counters are cumulative per run: its largest
            top = int(values[runs == rid].max())
            by_run.setdefault(rid, {"steps": 0, "acked": 0, "resent": 0})[attr] = top
        setattr(run, attr, sum(r[attr] for r in by_run.values()))
    run.by_run = {f"0x{rid:08x}": figures for rid, figures in sorted(by_run.items())}
    return run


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
            {p for p, _ in collector.scalars} | set(collector.rows)
        )
        runs = [_summarise(prefix, collector) for prefix in prefixes]
        return RecordingSummary(
            path=source.path,
            runs=runs,
            truncated=source.truncated,
            warning=source.warning,
            application_id=source.entry.application_id,
            recording_id=source.entry.recording_id,
            has_blueprint=bool(source.reader.blueprints()),
        )


# -- printing ------------------------------------------------------------------------
def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={_fmt(v)}" for k, v in value.items())
    return str(value)


def _table_rows(d: dict[str, Any]) -> list[tuple[str, str]]:
    labels = {
        "steps": "steps",
        "rotations": "turns",
        "moves": "moves",
        "total_rotation_deg": "total turn (°)",
        "max_error": "largest ε",
        "rms_error": "RMS ε",
        "max_tracking_error": "largest tracking error",
        "rms_tracking_error": "RMS tracking error",
        "acked": "steps acknowledged",
        "resent": "steps resent",
        "final_pose": "final pose (x, y, α°)",
    }
    return [(label, _fmt(d.get(key))) for key, label in labels.items()]


def format_table(summary: RecordingSummary) -> str:
    """The summary as a text table."""
    lines = [f"recording {summary.path}" + ("  (TRUNCATED)" if summary.truncated else "")]
    for run in summary.runs:
        lines.append("")
        lines.append(f"[{run.prefix or 'run'}]")
        for key, value in run.properties.items():
            lines.append(f"  {key:<24} {_fmt(value)}")
        for label, value in _table_rows(run.as_dict()):
            lines.append(f"  {label:<24} {value}")
    if len(summary.runs) > 1:
        lines.append("")
        lines.append("[all runs]")
        for label, value in _table_rows(summary.total()):
            lines.append(f"  {label:<24} {value}")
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


def format_compare(a: RecordingSummary, b: RecordingSummary) -> str:
    """Two summaries side by side, with b − a."""
    da, db = a.total(), b.total()
    diff = difference(da, db)
    ra, rb, rd = _table_rows(da), _table_rows(db), _table_rows(diff)
    width = max(24, len(str(a.path)), 12)
    head = f"{'':<24} {a.path!s:<{width}} {b.path!s:<{width}} difference"
    lines = [head]
    props = sorted(
        set(a.runs[0].properties if a.runs else {}) | set(b.runs[0].properties if b.runs else {})
    )
    pa = a.runs[0].properties if a.runs else {}
    pb = b.runs[0].properties if b.runs else {}
    for key in props:
        mark = "" if pa.get(key) == pb.get(key) else "differs"
        lines.append(f"{key:<24} {_fmt(pa.get(key)):<{width}} {_fmt(pb.get(key)):<{width}} {mark}")
    for (label, va), (_, vb), (_, vd) in zip(ra, rb, rd, strict=True):
        lines.append(f"{label:<24} {va:<{width}} {vb:<{width}} {vd}")
    return "\n".join(lines)
