"""Export a recording's step events where its users already work: CSV, Parquet, MCAP.

:func:`read_events` reads a piezoviz ``.rrd`` back (as far as it goes, when it
was cut short) into one table per bench and run: one row per step event with
the plan's columns (:data:`planner.FIELDS`), the planned bench time, the pose
the board measured after the event, the bench time of the ack that covered
it, the board's distance from the curve there (tracking error) and how often
the event was sent again.  :func:`write_table` writes the rows of
every run as one CSV or Parquet file (pyarrow); :func:`write_mcap` writes an
MCAP file with Foxglove's own schemas (foxglove-sdk), one channel set per bench
and run::

    /<bench>/<run>/scene            foxglove.SceneUpdate: curve, planned chords,
                                    the robot at each measured pose, the measured path
    /<bench>/<run>/theta_deg        θ of each turn (°, + ccw / − cw)   {seq, value}
    /<bench>/<run>/alpha_deg        α after each event (°)              {seq, value}
    /<bench>/<run>/error            planned ε of each move (units)      {seq, value}
    /<bench>/<run>/tracking_error   the board's distance from the curve {seq, value}
    /<bench>/<run>/log              foxglove.Log: the recording's event log

on log times that are the bench time (s since the start of the run, as ns).
Counts use one vocabulary: *events* (rows), of which *turns* and *moves*.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import pyarrow as pa

from piezoviz.errors import UsageError
from piezoviz.viz import scene
from piezoviz.viz.review import (
    FloatArray,
    _columns,
    _flat,
    check_recording,
    open_recording,
    record_columns,
    route_chunk,
    rows_of_runs,
    timelines,
    tracking_by_run,
)
from piezoviz.writable import unwritable
from planner.events import DIRECTIONS, FIELDS, KINDS

FORMATS: Final = ("csv", "parquet", "mcap")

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

#: rerun's text log levels as Foxglove's ``LogLevel`` names.
_LEVELS: Final = {
    "TRACE": "Debug",
    "DEBUG": "Debug",
    "INFO": "Info",
    "WARN": "Warning",
    "ERROR": "Error",
    "CRITICAL": "Fatal",
}


@dataclass
class RunEvents:
    """One run of one bench: its rows, its properties and what else the recording held."""

    bench: str
    run: int
    properties: dict[str, Any]
    table: pa.Table
    #: (seq, bench time s, level, text) of the event log, in log order.
    texts: list[tuple[int, float, str, str]] = field(default_factory=list)
    #: (seq, bench time s, value) of the tracking error series.
    tracking: list[tuple[int, float, float]] = field(default_factory=list)
    curve: FloatArray | None = None  # (n, 2) polyline of the target curve
    planned_path: FloatArray | None = None  # (n, 2) the plan's chords

    @property
    def name(self) -> str:
        """``<bench>/<run>`` as in the MCAP topics."""
        return f"{self.bench or 'run'}/0x{self.run:08x}"


@dataclass
class ExportedRecording:
    """Every run of a recording, and whether the recording was read whole."""

    path: Path
    runs: list[RunEvents]
    truncated: bool = False
    warning: str | None = None

    @property
    def events(self) -> int:
        return sum(r.table.num_rows for r in self.runs)


# -- reading ------------------------------------------------------------------------
class _Gatherer:
    """What the export needs of every chunk, per prefix, in log order."""

    def __init__(self) -> None:
        self.records: dict[tuple[str, str], list[dict[str, FloatArray]]] = defaultdict(list)
        self.scalars: dict[tuple[str, str], list[tuple[FloatArray, FloatArray, FloatArray]]] = (
            defaultdict(list)
        )
        #: prefix -> [(seq, bench time s, values)] of the tracking error.
        self.tracking: dict[str, list[tuple[FloatArray, FloatArray, FloatArray]]] = defaultdict(
            list
        )
        self.texts: dict[tuple[str, int], list[tuple[int, float, str, str]]] = defaultdict(list)
        self.strips: dict[tuple[str, str], FloatArray] = {}
        self.properties: dict[str, dict[str, Any]] = {}
        self.order: list[str] = []
        self._current_run: dict[str, int] = {}

    def take(self, chunk: Any) -> None:
        split = route_chunk(chunk, self.properties)
        if split is None:
            return
        prefix, rel = split
        batch = chunk.to_record_batch()
        if chunk.is_static:
            if (
                rel in (scene.CURVE, scene.PLAN_PATH)
                and "LineStrips2D:strips" in batch.schema.names
            ):
                strips = batch.column("LineStrips2D:strips").to_pylist()[-1]
                if strips:
                    self.strips[(prefix, rel)] = np.asarray(strips[0], dtype=np.float64)
            return
        names = set(batch.schema.names)
        index = timelines(batch)
        if index is None:
            return
        seq, t = index
        if rel in (scene.STEPS_RECORD, scene.BOARD_RECORD, scene.RESENDS_RECORD):
            if prefix not in self.order and rel == scene.STEPS_RECORD:
                self.order.append(prefix)
            cols = record_columns(batch, seq, t)
            if rel == scene.STEPS_RECORD and len(cols.get("run", ())):
                self._current_run[prefix] = int(cols["run"][-1])
            self.records[(prefix, rel)].append(cols)
        elif rel == scene.TRACKING and "Scalars:scalars" in names:
            self.tracking[prefix].append((seq, t, _flat(batch, "Scalars:scalars")))
        elif "Scalars:scalars" in names:
            run = _flat(batch, "run") if "run" in names else np.zeros(len(seq))
            self.scalars[(prefix, rel)].append((seq, _flat(batch, "Scalars:scalars"), run))
        elif rel == scene.EVENTS and "TextLog:text" in names:
            texts = batch.column("TextLog:text").to_pylist()
            levels = (
                batch.column("TextLog:level").to_pylist()
                if "TextLog:level" in names
                else [None] * len(texts)
            )
            owner = self._current_run.get(prefix, 0)
            times = np.nan_to_num(t)
            for s, tt, lv, tx in zip(seq.tolist(), times.tolist(), levels, texts, strict=True):
                self.texts[(prefix, owner)].append(
                    (int(s), float(tt), (lv or ["INFO"])[0], (tx or [""])[0])
                )


def _first_at_or_after(
    keys: FloatArray, values: FloatArray, wanted: FloatArray
) -> tuple[FloatArray, np.ndarray[Any, np.dtype[np.bool_]]]:
    """For each of ``wanted``: the value of the smallest key ≥ it (cumulative acks), and found."""
    if not len(keys):
        return np.full(len(wanted), np.nan), np.zeros(len(wanted), dtype=bool)
    order = np.argsort(keys, kind="stable")
    k, v = keys[order], values[order]
    # Of several reports of one seq, the first (the earliest ack that covered it).
    first = np.concatenate([[True], k[1:] != k[:-1]])
    k, v = k[first], v[first]
    i = np.searchsorted(k, wanted, side="left")
    found = i < len(k)
    out = np.full(len(wanted), np.nan)
    out[found] = v[i[found]]
    return out, found


def _run_table(
    steps: dict[str, FloatArray],
    board: dict[str, FloatArray],
    resends: dict[str, FloatArray] | None,
    tracking: list[tuple[int, float, float]],
    *,
    bench: str,
    run: int,
    resent_total: int,
) -> pa.Table:
    """The rows of one run: plan columns and what the board did about each event."""
    seq = steps["seq"]
    n = len(seq)
    measured = np.full((n, 3), np.nan)
    ack_time = np.full(n, np.nan)
    if board:
        is_ack = board.get("telemetry", np.zeros(len(board["seq"]))) == 0
        # The measured pose after an event: the board's report of that very seq, an ack's
        # first (the pose once the event is done), else its last telemetry of it.
        for rows in (~is_ack, is_ack):  # the later assignment wins
            bseq = board["seq"][rows]
            if not len(bseq):
                continue
            where = {int(s): i for i, s in enumerate(bseq.tolist())}
            index = np.array([where.get(int(s), -1) for s in seq.tolist()], dtype=np.int64)
            hit = index >= 0
            for col, name in enumerate(("x", "y", "alpha_deg")):
                measured[hit, col] = board[name][rows][index[hit]]
        ack_time, _ = _first_at_or_after(board["seq"][is_ack], board["time_s"][is_ack], seq)
    if resends is not None and len(resends.get("seq", ())):
        ids, counts = np.unique(resends["seq"], return_counts=True)
        lookup = dict(zip(ids.astype(np.int64).tolist(), counts.tolist(), strict=True))
        resent: pa.Array = pa.array([lookup.get(int(s), 0) for s in seq.tolist()], pa.int64())
    elif resent_total == 0:
        resent = pa.array(np.zeros(n, dtype=np.int64))
    else:  # resends counted for the run as a whole (the planner's counter): not per event
        resent = pa.nulls(n, pa.int64())
    # The board's distance from the curve where it reported the pose after the event.
    by_seq = {s: v for s, _, v in tracking}
    track = np.array([by_seq.get(int(s), np.nan) for s in seq.tolist()], dtype=np.float64)
    kind = steps["kind"].astype(np.int64)
    direction = steps["direction"].astype(np.int64)

    def nullable(values: FloatArray) -> pa.Array:
        return pa.array(values, pa.float64(), mask=~np.isfinite(values))

    return pa.table(
        {
            "bench": pa.array([bench] * n, pa.string()),
            "run": pa.array([f"0x{run:08x}"] * n, pa.string()),
            "seq": pa.array(seq.astype(np.int64)),
            "kind": pa.array([KINDS[k] for k in kind.tolist()], pa.string()),
            "actuator": pa.array(steps["actuator"].astype(np.int64)),
            "direction": pa.array([DIRECTIONS[d] for d in direction.tolist()], pa.string()),
            "theta_deg": pa.array(steps["theta_deg"]),
            "ds": pa.array(steps["ds"]),
            "x": pa.array(steps["x"]),
            "y": pa.array(steps["y"]),
            "alpha_deg": pa.array(steps["alpha_deg"]),
            "error": pa.array(steps["error"]),
            "planned_time_s": nullable(steps["t"]),
            "measured_x": nullable(measured[:, 0]),
            "measured_y": nullable(measured[:, 1]),
            "measured_alpha_deg": nullable(measured[:, 2]),
            "ack_time_s": nullable(ack_time),
            "tracking_error": nullable(track),
            "resent": resent,
        }
    )


def read_events(path: str | Path) -> ExportedRecording:
    """Every bench and run of the recording at ``path``, one row per step event."""
    with open_recording(path) as source:
        g = _Gatherer()
        for chunk in source.chunks():
            g.take(chunk)
        runs: list[RunEvents] = []
        for prefix in g.order:
            steps = rows_of_runs(_columns(g.records[(prefix, scene.STEPS_RECORD)]))
            board = rows_of_runs(_columns_all(g.records.get((prefix, scene.BOARD_RECORD), [])))
            resends = rows_of_runs(_columns_all(g.records.get((prefix, scene.RESENDS_RECORD), [])))
            totals = _counter_totals(g.scalars.get((prefix, scene.RESENDS), []))
            tracking = tracking_by_run(
                _columns_all(g.records.get((prefix, scene.BOARD_RECORD), [])),
                g.tracking.get(prefix, []),
            )
            epsilon = g.scalars.get((prefix, scene.ERROR), [])
            for rid, cols in steps.items():
                table = _run_table(
                    _with_epsilon(cols, epsilon, rid),
                    board.get(rid, {}),
                    resends.get(rid) if resends else None,
                    tracking.get(rid, []),
                    bench=prefix,
                    run=rid,
                    resent_total=totals.get(rid, 0),
                )
                runs.append(
                    RunEvents(
                        bench=prefix,
                        run=rid,
                        properties=g.properties.get(prefix, {}),
                        table=table,
                        texts=g.texts.get((prefix, rid), []),
                        tracking=tracking.get(rid, []),
                        curve=g.strips.get((prefix, scene.CURVE)),
                        planned_path=g.strips.get((prefix, scene.PLAN_PATH)),
                    )
                )
        return ExportedRecording(
            path=source.path, runs=runs, truncated=source.truncated, warning=source.warning
        )


def _with_epsilon(
    steps: dict[str, FloatArray],
    series: list[tuple[FloatArray, FloatArray, FloatArray]],
    rid: int,
) -> dict[str, FloatArray]:
    """``steps`` with the ε of the ``metrics/error`` series of run ``rid`` where the step
    record has none (a closed-loop run's steps come from the wire, which carries no ε;
    its ε is logged after the run)."""
    missing = ~np.isfinite(steps["error"])
    if not missing.any() or not series:
        return steps
    by_seq: dict[int, float] = {}
    for seq, values, run in series:
        keep = (run == rid) & np.isfinite(values)
        by_seq.update(zip(seq[keep].astype(np.int64).tolist(), values[keep].tolist(), strict=True))
    if not by_seq:
        return steps
    error = steps["error"].copy()
    seqs = steps["seq"].astype(np.int64).tolist()
    error[missing] = [by_seq.get(seqs[i], np.nan) for i in np.nonzero(missing)[0].tolist()]
    return {**steps, "error": error}


def _columns_all(parts: list[dict[str, FloatArray]]) -> dict[str, FloatArray]:
    """Record parts concatenated in log order, every row kept (reports, resends)."""
    if not parts:
        return {}
    keys = set.intersection(*(set(p) for p in parts))
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def _counter_totals(series: list[tuple[FloatArray, FloatArray, FloatArray]]) -> dict[int, int]:
    """A cumulative counter's final value per run."""
    out: dict[int, int] = {}
    for _, values, run in series:
        for rid, value in zip(run.astype(np.int64).tolist(), values.tolist(), strict=True):
            out[rid] = max(out.get(rid, 0), int(value))
    return out


def events_table(recording: ExportedRecording) -> pa.Table:
    """The rows of every run as one table (``bench`` and ``run`` tell them apart)."""
    if not recording.runs:
        return _empty_table()
    return pa.concat_tables([r.table for r in recording.runs])


def _empty_table() -> pa.Table:
    empty: dict[str, pa.Array] = {
        "bench": pa.array([], pa.string()),
        "run": pa.array([], pa.string()),
        "seq": pa.array([], pa.int64()),
        "kind": pa.array([], pa.string()),
        "actuator": pa.array([], pa.int64()),
        "direction": pa.array([], pa.string()),
    }
    for name in (*FIELDS[4:], *BENCH_COLUMNS[:-1]):
        empty[name] = pa.array([], pa.float64())
    empty["resent"] = pa.array([], pa.int64())
    return pa.table(empty)


# -- writing --------------------------------------------------------------------------
def _atomic(out: Path, write: Callable[[Path], None]) -> None:
    """Write through a temporary file beside ``out``: a failure leaves no half file.

    An output that cannot be written (a read-only directory, a full disk) is one
    :class:`UsageError` naming it, not a traceback.
    """
    try:
        fd, name = tempfile.mkstemp(
            dir=out.parent if str(out.parent) else ".", prefix=f".{out.name}."
        )
    except OSError as exc:
        raise UsageError(f"piezoviz export: cannot write {out}: {exc.strerror}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o666 & ~umask)  # as an ordinary new file (mkstemp made it owner-only)
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UsageError(f"piezoviz export: cannot write {out}: {exc.strerror}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_table(recording: ExportedRecording, out: Path, fmt: str) -> int:
    """Write the rows of every run to ``out`` as ``csv`` or ``parquet``; returns the rows."""
    table = events_table(recording)
    meta = {
        "piezoviz.source": str(recording.path),
        "piezoviz.truncated": json.dumps(recording.truncated),
        "piezoviz.runs": json.dumps(
            {r.name: r.properties for r in recording.runs}, default=str, allow_nan=False
        ),
    }
    table = table.replace_schema_metadata(meta)
    if fmt == "parquet":
        import pyarrow.parquet as pq

        _atomic(out, lambda p: pq.write_table(table, p))
    elif fmt == "csv":
        import pyarrow.csv as pcsv

        _atomic(out, lambda p: pcsv.write_csv(table, p))
    else:
        raise UsageError(f"piezoviz export: not a table format: {fmt}")
    return int(table.num_rows)


def write_mcap(recording: ExportedRecording, out: Path) -> dict[str, int]:
    """Write every run to ``out`` as MCAP with Foxglove's schemas; returns messages per topic."""
    counts: dict[str, int] = {}

    def write(tmp: Path) -> None:
        import foxglove

        context = foxglove.Context()
        with foxglove.open_mcap(tmp, allow_overwrite=True, context=context) as writer:
            for run in recording.runs:
                writer.write_metadata(
                    run.name,
                    {
                        k: v if isinstance(v, str) else json.dumps(v)
                        for k, v in run.properties.items()
                    },
                )
                counts.update(_mcap_run(run, context))

    _atomic(out, write)
    return counts


_SERIES_SCHEMA: Final = {
    "type": "object",
    "properties": {
        "seq": {"type": "integer", "description": "the plan's event number"},
        "value": {"type": "number"},
    },
}


def _mcap_run(run: RunEvents, context: Any) -> dict[str, int]:  # noqa: PLR0915  one statement per Foxglove channel and message of a run
    import foxglove
    from foxglove.channels import LogChannel, SceneUpdateChannel

    m = _messages()
    base = f"/{run.name}"
    counts: dict[str, int] = defaultdict(int)
    t = run.table.to_pydict()
    times = [0.0 if v is None or not math.isfinite(v) else v for v in t["planned_time_s"]]
    scene_ch = SceneUpdateChannel(f"{base}/scene", context=context)
    schema = foxglove.Schema(
        name="piezoviz.Series", encoding="jsonschema", data=json.dumps(_SERIES_SCHEMA).encode()
    )
    series = {
        name: foxglove.Channel(
            f"{base}/{name}", message_encoding="json", schema=schema, context=context
        )
        for name in ("theta_deg", "alpha_deg", "error", "tracking_error")
    }
    log_ch = LogChannel(f"{base}/log", context=context)

    def ns(seconds: float) -> int:
        return max(0, round(seconds * 1e9))

    def emit_series(name: str, seq: int, value: float, at: float) -> None:
        series[name].log({"seq": seq, "value": value}, log_time=ns(at))
        counts[f"{base}/{name}"] += 1

    def emit_scene(entities: list[Any], at: float) -> None:
        scene_ch.log(m.SceneUpdate(entities=entities), log_time=ns(at))
        counts[f"{base}/scene"] += 1

    ds = float(run.properties.get("ds", 1.0) or 1.0)
    radius = 0.4 * ds
    statics = []
    for name, points, color in (
        ("curve", run.curve, scene.CURVE_COLOR),
        ("plan", run.planned_path, scene.PLAN_COLOR),
    ):
        if points is not None and len(points):
            statics.append(_line_entity(m, name, points, color, 0.02 * radius))
    if statics:
        emit_scene(statics, times[0] if times else 0.0)
    c = int(run.properties.get("c", 3) or 3)
    previous: tuple[float, float] | None = None
    for i, seq in enumerate(t["seq"]):
        at = times[i]
        kind = t["kind"][i]
        if kind == "rotate":
            signed = t["theta_deg"][i] * (-1.0 if t["direction"][i] == "cw" else 1.0)
            emit_series("theta_deg", seq, signed, at)
        emit_series("alpha_deg", seq, t["alpha_deg"][i], at)
        if kind == "move" and t["error"][i] is not None and math.isfinite(t["error"][i]):
            emit_series("error", seq, t["error"][i], at)
        mx, my, ma = t["measured_x"][i], t["measured_y"][i], t["measured_alpha_deg"][i]
        if mx is None or my is None or ma is None:
            continue
        ack = t["ack_time_s"][i]
        at = ack if ack is not None and ack >= at else at
        entities = [_robot_entity(m, mx, my, ma, c, radius, kind, t["actuator"][i])]
        if previous is not None:
            segment = np.array([previous, (mx, my)])
            entities.append(
                _line_entity(m, f"measured/{seq}", segment, scene.BOARD_COLOR, 0.03 * radius)
            )
        previous = (mx, my)
        emit_scene(entities, at)
    for seq, at, value in run.tracking:
        emit_series("tracking_error", seq, value, at)
    for _seq, at, level, text in run.texts:
        log_ch.log(
            m.Log(
                timestamp=m.Timestamp.from_epoch_secs(at),
                level=getattr(m.LogLevel, _LEVELS.get(level, "Info")),
                message=text,
                name=run.name,
            ),
            log_time=ns(at),
        )
        counts[f"{base}/log"] += 1
    scene_ch.close()
    log_ch.close()
    for channel in series.values():
        channel.close()
    return dict(counts)


def _messages() -> Any:
    import foxglove.messages as m

    return m


def _color(m: Any, rgba: tuple[int, int, int, int], alpha: float | None = None) -> Any:
    r, g, b, a = rgba
    return m.Color(r=r / 255, g=g / 255, b=b / 255, a=a / 255 if alpha is None else alpha)


def _line_entity(
    m: Any, name: str, points: FloatArray, color: tuple[int, int, int, int], thickness: float
) -> Any:
    finite = points[np.all(np.isfinite(points), axis=1)]
    return m.SceneEntity(
        frame_id="bench",
        id=name,
        lines=[
            m.LinePrimitive(
                type=m.LinePrimitiveLineType.LineStrip,
                thickness=thickness,
                points=[m.Point3(x=float(x), y=float(y), z=0.0) for x, y in finite],
                color=_color(m, color),
            )
        ],
    )


def _z_turn(m: Any, degrees: float) -> Any:
    """The quaternion of a turn by ``degrees`` about z (ccw positive)."""
    half = math.radians(degrees) / 2
    return m.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def _robot_entity(
    m: Any, x: float, y: float, alpha_deg: float, c: int, radius: float, kind: str, actuator: int
) -> Any:
    """The ring at (x, y), each actuator's axis an arrow turned by α; the driven one lit
    (on a turn, all of them: every sector drives the travelling wave)."""
    centre = m.Vector3(x=x, y=y, z=0.0)
    ring = [
        m.Point3(x=x + radius * math.cos(a), y=y + radius * math.sin(a), z=0.0)
        for a in np.linspace(0.0, 2 * math.pi, 49).tolist()
    ]
    arrows = []
    for j in range(1, c + 1):
        lit = kind == "rotate" or (kind == "move" and j == actuator)
        arrows.append(
            m.ArrowPrimitive(
                pose=m.Pose(
                    position=centre, orientation=_z_turn(m, alpha_deg + 360.0 / c * (j - 1))
                ),
                shaft_length=0.75 * radius,
                shaft_diameter=0.05 * radius,
                head_length=0.25 * radius,
                head_diameter=0.12 * radius,
                color=_color(m, scene.actuator_color(j), None if lit else 0.25),
            )
        )
    return m.SceneEntity(
        frame_id="bench",
        id="robot",
        lines=[
            m.LinePrimitive(
                type=m.LinePrimitiveLineType.LineStrip,
                thickness=0.04 * radius,
                points=ring,
                color=_color(m, scene.RING_COLOR),
            )
        ],
        arrows=arrows,
    )


def default_output(path: Path, fmt: str) -> Path:
    """``FILE.rrd`` → ``FILE.<fmt>`` beside it."""
    return path.with_suffix("." + fmt)


def export(
    path: str | Path, fmt: str, out: str | Path | None = None
) -> tuple[Path, ExportedRecording]:
    """Export the recording at ``path`` as ``fmt`` to ``out`` (default beside it)."""
    path = Path(path)
    if fmt not in FORMATS:
        raise UsageError(
            f"piezoviz export: unknown format {fmt!r}: use one of {', '.join(FORMATS)}"
        )
    check_recording(path)  # first: `export .` has no name to put the format's suffix on
    target = Path(out) if out is not None else default_output(path, fmt)
    if target.exists() and target.resolve() == path.resolve():
        raise UsageError(f"piezoviz export: the output {target} is the recording itself")
    why = unwritable(target)
    if why:
        raise UsageError(f"piezoviz export: cannot write {target}: {why}")
    recording = read_events(path)
    if fmt == "mcap":
        write_mcap(recording, target)
    else:
        write_table(recording, target, fmt)
    return target, recording
