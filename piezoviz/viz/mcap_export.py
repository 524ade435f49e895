"""A recording as an MCAP file for Foxglove: one channel set per bench and run, on the wall clock.

::

    /<bench>/<run>/alpha_deg        α after each event (°)               {seq, value}
    /<bench>/<run>/theta_deg        θ of each turn (°, + ccw / − cw)    {seq, value}
    /<bench>/<run>/error            planned ε of each move (units)       {seq, value}
    /<bench>/<run>/tracking_error   the board's distance from the curve  {seq, value}
    /<bench>/<run>/log              foxglove.Log: the recording's event log
    /<bench>/<run>/scene            foxglove.SceneUpdate: the curve, the planned chords,
                                    the robot's body (frame ``<bench>/<run>/robot``), the
                                    measured path as it grows
    /<bench>/<run>/pose             foxglove.FrameTransform: the robot in ``bench``

Every series value is a message of its own; the robot's pose is drawn at a
display's rate (:data:`DISPLAY_HZ` per second of the run), the measured path in
full.  Log and publish times are wall-clock: when the run's first event was
logged, plus the bench time since it.  Events the recording logged on one
bench time (a batch) are spread after the previous one at the board's nominal
speeds, so that every event has a time of its own, in order.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from piezoviz import __version__
from piezoviz.pace import step_durations_s
from piezoviz.viz import scene
from piezoviz.viz.chunks import FloatArray, IntArray, run_name
from piezoviz.viz.eventstream import EventBatch, EventReader, Progress, TextBatch
from piezoviz.viz.mcapwriter import McapWriter
from piezoviz.viz.recordcontext import BenchContext
from piezoviz.viz.rrdfile import open_recording
from piezoviz.viz.tables import Written
from transports.protocol import Direction, StepKind

#: Poses of the robot drawn per second of a run's clock.
DISPLAY_HZ: Final = 30.0
#: Seconds of a run's clock between two pieces of the measured path.
PATH_EVERY_S: Final = 1.0
#: The smallest step between two events' times (s): each has a time of its own.
TICK_S: Final = 1e-6
SERIES: Final = ("alpha_deg", "theta_deg", "error", "tracking_error")
_SERIES_SCHEMA: Final = {
    "title": "piezoviz.Series",
    "type": "object",
    "properties": {
        "seq": {"type": "integer", "description": "the plan's event number"},
        "value": {"type": "number"},
    },
}
_TIME: Final = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_LOG_SCHEMA: Final = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer"},
    },
}
_VECTOR: Final = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_TRANSFORM_SCHEMA: Final = {
    "title": "foxglove.FrameTransform",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VECTOR,
        "rotation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}},
    },
}
#: rerun's text log levels as Foxglove's ``LogLevel`` values.
_LEVELS: Final = {"TRACE": 1, "DEBUG": 1, "INFO": 2, "WARN": 3, "ERROR": 4, "CRITICAL": 5}
#: How many events' times a run remembers to place late log lines (a window's worth).
_TIMES_KEPT: Final = 65_536


def _join(*parts: Any) -> pa.Array:
    return pc.binary_join_element_wise(*parts, "")


def _text(values: Any) -> pa.Array:
    array = values if isinstance(values, (pa.Array, pa.ChunkedArray)) else pa.array(values)
    return pc.cast(array, pa.string())


def _json_string(texts: pa.Array) -> pa.Array:
    """Strings as the inside of JSON string literals (escaped; other control characters
    become spaces).  Most lines need nothing: they are looked at once."""
    if not pc.any(pc.match_substring_regex(texts, r'[\\"\x00-\x1f]')).as_py():
        return texts
    out = texts
    for raw, escaped in (("\\", "\\\\"), ('"', '\\"'), ("\n", "\\n"), ("\r", "\\r"), ("\t", "\\t")):
        out = pc.replace_substring(out, raw, escaped)
    return pc.replace_substring_regex(out, r"[\x00-\x1f]", " ")


def _stamp(ns: IntArray) -> tuple[pa.Array, pa.Array]:
    return _text(ns // 1_000_000_000), _text(ns % 1_000_000_000)


def _series(seq: IntArray, values: FloatArray) -> pa.Array:
    return _join('{"seq":', _text(seq), ',"value":', _text(values), "}")


@dataclass
class _Messages:
    """Messages of one batch, merged by time before they are written."""

    channel: list[IntArray] = field(default_factory=list)
    time: list[IntArray] = field(default_factory=list)
    payload: list[pa.Array] = field(default_factory=list)

    def add(self, channel: int, time: IntArray, payload: pa.Array) -> None:
        if len(time):
            self.channel.append(np.full(len(time), channel, dtype=np.uint16))
            self.time.append(np.asarray(time, dtype=np.int64))
            self.payload.append(payload.cast(pa.binary()))

    def write(self, writer: McapWriter) -> None:
        if not self.time:
            return
        time = np.concatenate(self.time)
        order = np.argsort(time, kind="stable")
        payload = pa.concat_arrays(self.payload).take(pa.array(order))
        writer.add_messages(np.concatenate(self.channel)[order], time[order], payload)


class _Run:
    """One run's channels, clock and what is still to draw."""

    def __init__(self, out: _Writer, bench: str, rid: int, start_ns: int) -> None:
        self.bench = bench
        self.name = run_name(bench, rid)
        self.frame = f"{self.name}/robot"
        base = f"/{self.name}"
        w = out.writer
        self.series = {n: w.add_channel(f"{base}/{n}", out.series_schema, "json") for n in SERIES}
        self.log = w.add_channel(f"{base}/log", out.log_schema, "json")
        self.scene = w.add_channel(f"{base}/scene", out.scene_schema, "protobuf")
        self.pose = w.add_channel(f"{base}/pose", out.transform_schema, "json")
        self.start_ns = start_ns
        self.origin: float | None = None  # the bench time of the run's first event (s)
        self.carry = -math.inf  # τ − cumulative duration, carried over batches
        self.elapsed = 0.0  # cumulative nominal duration so far (s)
        self.last_ns = start_ns
        self.drawn_bin = -1  # the last display slot drawn
        self.path: list[FloatArray] = []  # measured points not yet sent
        self.path_ns = start_ns
        self.pieces = 0
        self.seen_seq = np.zeros(0, np.int64)  # recent events' seqs and times (log lines)
        self.seen_ns = np.zeros(0, np.int64)
        self.last_seq = -1
        self.last_log_ns = start_ns  # the log's latest time: a late line is not before it
        self.texts: list[tuple[IntArray, Any, Any]] = []  # lines of events not yet timed

    def clock(self, c: dict[str, Any]) -> IntArray:
        """Each event's wall-clock time (ns): the later of its bench time and the previous
        event's plus its nominal duration (at least :data:`TICK_S`)."""
        t = c["planned_time_s"]
        if self.origin is None:
            finite = t[np.isfinite(t)]
            self.origin = float(finite[0]) if len(finite) else 0.0
        nominal = step_durations_s(c["kind"].astype(np.int8), c["theta_deg"], c["ds"])
        step = np.maximum(nominal, TICK_S)
        cumulative = self.elapsed + np.cumsum(step)
        recorded = np.where(np.isfinite(t), t - self.origin, -math.inf)
        if self.carry == -math.inf and len(recorded):  # the first event is at the start
            recorded[0] = max(recorded[0], 0.0) if np.isfinite(recorded[0]) else 0.0
        tau = cumulative + np.maximum.accumulate(np.maximum(recorded - cumulative, self.carry))
        self.carry = float(tau[-1] - cumulative[-1])
        self.elapsed = float(cumulative[-1])
        ns: IntArray = np.maximum(
            self.start_ns + np.round(tau * 1e9).astype(np.int64), self.last_ns
        )
        self.last_ns = int(ns[-1])
        return ns


class _Writer:
    """The MCAP file of one recording: its schemas, and each run as it comes."""

    def __init__(self, writer: McapWriter, reader: EventReader, start_ns: int) -> None:
        import foxglove.messages as fm

        self.writer, self.reader, self.start_ns = writer, reader, start_ns
        self.fm = fm
        encode = json.dumps
        self.series_schema = writer.add_schema(
            "piezoviz.Series", "jsonschema", encode(_SERIES_SCHEMA).encode()
        )
        self.log_schema = writer.add_schema(
            "foxglove.Log", "jsonschema", encode(_LOG_SCHEMA).encode()
        )
        self.transform_schema = writer.add_schema(
            "foxglove.FrameTransform", "jsonschema", encode(_TRANSFORM_SCHEMA).encode()
        )
        scene_schema = fm.SceneUpdate.get_schema()
        self.scene_schema = writer.add_schema(
            scene_schema.name, scene_schema.encoding, bytes(scene_schema.data)
        )
        self.runs: dict[tuple[str, int], _Run] = {}
        #: Log lines of runs whose first event has not come yet.
        self.early: dict[tuple[str, int], list[tuple[IntArray, Any, Any]]] = {}
        self.rows = 0

    def bench(self, prefix: str) -> BenchContext:
        return self.reader.context.benches.get(prefix) or BenchContext(prefix)

    def run(self, bench: str, rid: int, logged: int | None) -> _Run:
        key = (bench, rid)
        if key not in self.runs:
            run = self.runs[key] = _Run(self, bench, rid, logged or self.start_ns)
            self._statics(run, self.bench(bench))
            run.texts = self.early.pop(key, [])
        return self.runs[key]

    # -- events ----------------------------------------------------------------------
    def events(self, batch: EventBatch) -> None:
        run = self.run(batch.bench, batch.run, batch.logged_ns)
        c = batch.columns
        ns = run.clock(c)
        out = _Messages()
        kind, seq = c["kind"], c["seq"]
        out.add(run.series["alpha_deg"], ns, _series(seq, c["alpha_deg"]))
        turn = kind == StepKind.ROTATE
        signed = np.where(c["direction"] == Direction.CW, -c["theta_deg"], c["theta_deg"])
        out.add(run.series["theta_deg"], ns[turn], _series(seq[turn], signed[turn]))
        move = (kind == StepKind.MOVE) & np.isfinite(c["error"])
        out.add(run.series["error"], ns[move], _series(seq[move], c["error"][move]))
        tracked = np.isfinite(c["tracking_error"])
        out.add(
            run.series["tracking_error"],
            ns[tracked],
            _series(seq[tracked], c["tracking_error"][tracked]),
        )
        self._poses(run, out, c, ns)
        run.seen_seq = np.concatenate([run.seen_seq, seq])[-_TIMES_KEPT:]
        run.seen_ns = np.concatenate([run.seen_ns, ns])[-_TIMES_KEPT:]
        run.last_seq = max(run.last_seq, int(seq.max()))
        self._timed_texts(run, out)
        out.write(self.writer)
        self.rows += len(batch)

    def _poses(self, run: _Run, out: _Messages, c: dict[str, Any], ns: IntArray) -> None:
        """The robot's pose at a display's rate, and the measured path as it grows."""
        measured = c["measured"]
        have = np.isfinite(measured[:, 0])
        pose = measured[have] if have.any() else np.column_stack([c["x"], c["y"], c["alpha_deg"]])
        when = ns[have] if have.any() else ns
        if have.any():
            run.path.append(pose[:, :2])
        slot = (when - run.start_ns) // int(1e9 / DISPLAY_HZ)
        last_of_slot = np.concatenate([slot[1:] != slot[:-1], [True]]) & (slot > run.drawn_bin)
        if last_of_slot.any():
            run.drawn_bin = int(slot[last_of_slot][-1])
            out.add(
                run.pose,
                when[last_of_slot],
                self._transforms(run, pose[last_of_slot], when[last_of_slot]),
            )
        if run.path and (when[-1] - run.path_ns) >= PATH_EVERY_S * 1e9:
            self._path(run, out, int(when[-1]))

    def _transforms(self, run: _Run, pose: FloatArray, ns: IntArray) -> pa.Array:
        half = np.radians(pose[:, 2]) / 2
        sec, nsec = _stamp(ns)
        return _join(
            '{"timestamp":{"sec":', sec, ',"nsec":', nsec,
            '},"parent_frame_id":"bench","child_frame_id":', json.dumps(run.frame),
            ',"translation":{"x":', _text(pose[:, 0]), ',"y":', _text(pose[:, 1]),
            ',"z":0},"rotation":{"x":0,"y":0,"z":', _text(np.sin(half)),
            ',"w":', _text(np.cos(half)), "}}",
        )  # fmt: skip

    def _path(self, run: _Run, out: _Messages, at: int) -> None:
        points = np.concatenate(run.path)
        run.path = [points[-1:]]  # the next piece starts where this one ends
        run.path_ns = at
        if len(points) < 2:
            return
        fm = self.fm
        line = _line(fm, points, scene.BOARD_COLOR, 0.012 * self._radius(run))
        entity = fm.SceneEntity(frame_id="bench", id=f"measured/{run.pieces}", lines=[line])
        run.pieces += 1
        out.add(run.scene, np.array([at]), pa.array([fm.SceneUpdate(entities=[entity]).encode()]))

    def _radius(self, run: _Run) -> float:
        return 0.4 * float(self.bench(run.bench).properties.get("ds", 1.0) or 1.0)

    # -- the log -----------------------------------------------------------------------
    def texts(self, batch: TextBatch) -> None:
        key = (batch.bench, batch.run)
        if key not in self.runs:  # lines before the run's first event: held until it comes
            self.early.setdefault(key, []).append((batch.seq, batch.levels, batch.texts))
            return
        run = self.runs[key]
        run.texts.append((batch.seq, batch.levels, batch.texts))
        out = _Messages()
        self._timed_texts(run, out)
        out.write(self.writer)

    def _timed_texts(self, run: _Run, out: _Messages, *, end: bool = False) -> None:
        """The log lines of events already timed, at their event's time (a line of an
        event timed long ago, at the run's latest time)."""
        if not run.texts:
            return
        seq = np.concatenate([s for s, _, _ in run.texts])
        levels = pa.concat_arrays([lv for _, lv, _ in run.texts])
        texts = pa.concat_arrays([t for _, _, t in run.texts])
        ready = np.ones(len(seq), dtype=bool) if end else seq <= run.last_seq
        if not ready.any():
            return
        when = np.full(len(seq), run.last_ns, dtype=np.int64)
        if len(run.seen_seq):
            keys, times = run.seen_seq, run.seen_ns
            if not bool(np.all(keys[1:] >= keys[:-1])):  # a run's seqs come in order, mostly
                order = np.argsort(keys, kind="stable")
                keys, times = keys[order], times[order]
            i = np.minimum(np.searchsorted(keys, seq), len(keys) - 1)
            hit = keys[i] == seq
            when[hit] = times[i[hit]]
        pick = pa.array(np.nonzero(ready)[0])
        known = pc.index_in(levels.take(pick), value_set=pa.array(list(_LEVELS)))
        level = pc.cast(pc.fill_null(known, list(_LEVELS).index("INFO")), pa.int64())
        codes = np.array(list(_LEVELS.values()))[np.asarray(level.to_numpy(zero_copy_only=False))]
        ns = np.maximum.accumulate(np.maximum(when[ready], run.last_log_ns))
        run.last_log_ns = int(ns[-1])
        sec, nsec = _stamp(ns)
        payload = _join(
            '{"timestamp":{"sec":', sec, ',"nsec":', nsec, '},"level":', _text(codes),
            ',"message":"', _json_string(texts.take(pick)), '","name":', json.dumps(run.name), "}",
        )  # fmt: skip
        out.add(run.log, ns, payload)
        rest = pa.array(np.nonzero(~ready)[0])
        run.texts = [(seq[~ready], levels.take(rest), texts.take(rest))] if (~ready).any() else []

    # -- what is drawn once ------------------------------------------------------------
    def _statics(self, run: _Run, bench: BenchContext) -> None:
        fm = self.fm
        radius = 0.4 * float(bench.properties.get("ds", 1.0) or 1.0)
        c = int(bench.properties.get("c", 3) or 3)
        entities = [
            fm.SceneEntity(
                frame_id="bench",
                id=name,
                lines=[_line(fm, points, color, 0.02 * radius)],
            )
            for name, points, color in (
                ("curve", bench.curve, scene.CURVE_COLOR),
                ("plan", bench.planned_path, scene.PLAN_COLOR),
            )
            if points is not None and len(points)
        ]
        entities.append(_robot(fm, run.frame, c, radius))
        out = _Messages()
        out.add(
            run.scene,
            np.array([run.start_ns]),
            pa.array([fm.SceneUpdate(entities=entities).encode()]),
        )
        out.write(self.writer)

    def finish(self) -> None:
        for (bench, _), run in self.runs.items():
            out = _Messages()
            if run.path:
                self._path(run, out, run.last_ns)
            self._timed_texts(run, out, end=True)
            out.write(self.writer)
            props = self.bench(bench).properties
            self.writer.add_metadata(
                run.name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in props.items()}
            )


def _color(fm: Any, rgba: tuple[int, int, int, int], alpha: float | None = None) -> Any:
    r, g, b, a = rgba
    return fm.Color(r=r / 255, g=g / 255, b=b / 255, a=a / 255 if alpha is None else alpha)


def _line(fm: Any, points: FloatArray, color: tuple[int, int, int, int], thickness: float) -> Any:
    finite = points[np.all(np.isfinite(points), axis=1)]
    point = fm.Point3
    return fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineStrip,
        thickness=thickness,
        points=[
            point(x=x, y=y, z=0.0)
            for x, y in zip(finite[:, 0].tolist(), finite[:, 1].tolist(), strict=True)
        ],
        color=_color(fm, color),
    )


def _robot(fm: Any, frame: str, c: int, radius: float) -> Any:
    """The ring, and each actuator's axis as an arrow, in the robot's own frame (its pose
    is the ``pose`` channel's transform)."""
    ring = [
        fm.Point3(x=radius * math.cos(a), y=radius * math.sin(a), z=0.0)
        for a in np.linspace(0.0, 2 * math.pi, 49).tolist()
    ]
    arrows = []
    for j in range(1, c + 1):
        half = math.radians(360.0 / c * (j - 1)) / 2
        arrows.append(
            fm.ArrowPrimitive(
                pose=fm.Pose(
                    position=fm.Vector3(x=0.0, y=0.0, z=0.0),
                    orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
                ),
                shaft_length=0.75 * radius,
                shaft_diameter=0.05 * radius,
                head_length=0.25 * radius,
                head_diameter=0.12 * radius,
                color=_color(fm, scene.actuator_color(j)),
            )
        )
    line = fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineStrip,
        thickness=0.04 * radius,
        points=ring,
        color=_color(fm, scene.RING_COLOR),
    )
    return fm.SceneEntity(frame_id=frame, id="robot", lines=[line], arrows=arrows)


def write_mcap(source: str | Path, out: Path, progress: Progress | None = None) -> Written:
    """Every run of the recording ``source`` to ``out`` as MCAP with Foxglove's schemas."""
    with open_recording(source) as file, out.open("wb") as stream:
        reader = EventReader(file)
        writer = McapWriter(stream, library=f"piezoviz {__version__}")
        mcap = _Writer(writer, reader, reader.context.start_ns or 0)
        total = reader.total_rows()
        for item in reader.batches(texts=True):
            if isinstance(item, EventBatch):
                mcap.events(item)
                if progress is not None:
                    progress(len(item), total)
            else:
                mcap.texts(item)
        mcap.finish()
        writer.finish()
        return Written(mcap.rows, list(mcap.runs), file.truncated, reader.warning)
