"""The figures of a recording, run by run, folded from its event stream.

What a reviewer wants first: each run's properties, its events, turns and
moves, the total turn, the largest and RMS deflection ε and tracking error,
acks and resends, planned against measured, and the final pose.  They are
folded batch by batch from :class:`piezoviz.viz.eventstream.EventReader`, the
very rows ``export`` writes, so a figure here is the figure of the exported
table; nothing of the steps is held.

A recording holds benches (entity prefixes), each with one run or several (a
monitored bench that ran twice): a run is one run id.  A bench's figures are
its runs' together and the recording's its benches' together, with a final
pose per bench.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from piezoviz.viz.chunks import run_name
from piezoviz.viz.eventstream import EventBatch, EventReader, Progress
from piezoviz.viz.recordcontext import RunContext
from piezoviz.viz.rrdfile import open_recording
from transports.protocol import StepKind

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
    "measured_events",
    "acked",
    "resent",
    "max_position_difference",
    "max_heading_difference_deg",
    "final_pose",
)


def _pose(values: tuple[float, float, float] | None) -> dict[str, float] | None:
    if values is None:
        return None
    x, y, a = values
    return {"x": float(x), "y": float(y), "alpha_deg": float(a)}


@dataclass
class RunSummary:
    """One run of one bench (one entity prefix and run id) of a recording.

    ``events`` are the events recorded (a live run records each as the board
    acknowledges it); ``planned_events`` the plan's, when the recording says.
    ``final_pose`` is the board's last reported pose (the plan's last recorded
    one when no board reported); ``max_position_difference`` and
    ``max_heading_difference_deg`` the largest distance between the planned and
    the measured pose over the events the board reported (None: no report).
    The tracking error is over the same events (``measured_events`` of them).
    ``planned_only``: the recording holds a plan that no board ran (no transport,
    nothing acknowledged or reported).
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
    #: Events the board reported the pose after (the tracking error's samples).
    measured_events: int = 0
    #: Moves with a planned ε (the RMS ε's samples).
    error_samples: int = 0
    acked: int = 0
    resent: int = 0
    max_position_difference: float | None = None
    max_heading_difference_deg: float | None = None
    final_pose: dict[str, float] | None = None
    planned_final_pose: dict[str, float] | None = None
    planned_events: int | None = None
    #: Steps the board executed that the recorder never heard (a monitor's gaps).
    missed: int = 0
    planned_only: bool = False

    @property
    def complete(self) -> bool | None:
        """Every planned event acknowledged (None: the plan's size is not recorded, or no
        board was to run it)."""
        if self.planned_events is None or self.planned_only:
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
            planned_only=self.planned_only,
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
        "rms_error": _rms_of(runs, "rms_error", "error_samples"),
        "max_tracking_error": _max(r.max_tracking_error for r in runs),
        "rms_tracking_error": _rms_of(runs, "rms_tracking_error", "measured_events"),
        "acked": sum(r.acked for r in runs),
        "resent": sum(r.resent for r in runs),
        "missed": sum(r.missed for r in runs),
        "max_position_difference": _max(r.max_position_difference for r in runs),
        "max_heading_difference_deg": _max(r.max_heading_difference_deg for r in runs),
        "measured_events": sum(r.measured_events for r in runs),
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


class _Fold:
    """One run's running figures, batch by batch."""

    def __init__(self) -> None:
        self.events = self.turns = self.moves = 0
        self.rotation = 0.0
        self.eps_max, self.eps_sq, self.eps_n = -math.inf, 0.0, 0
        self.track_max, self.track_sq, self.track_n = -math.inf, 0.0, 0
        self.dist_max = self.head_max = -math.inf
        self.last: tuple[float, float, float] | None = None

    def add(self, c: dict[str, Any]) -> None:
        kind = c["kind"]
        self.events += len(kind)
        rot, mv = kind == StepKind.ROTATE, kind == StepKind.MOVE
        self.turns += int(rot.sum())
        self.moves += int(mv.sum())
        self.rotation += float(np.abs(c["theta_deg"][rot]).sum())
        eps = c["error"][mv]
        eps = eps[np.isfinite(eps)]
        if len(eps):
            self.eps_max = max(self.eps_max, float(eps.max()))
            self.eps_sq += float(np.dot(eps, eps))
            self.eps_n += len(eps)
        track = c["tracking_error"]
        track = track[np.isfinite(track)]
        if len(track):
            self.track_max = max(self.track_max, float(track.max()))
            self.track_sq += float(np.dot(track, track))
            self.track_n += len(track)
        measured = c["measured"]
        hit = np.isfinite(measured[:, 0])
        if hit.any():
            dist = np.hypot(measured[hit, 0] - c["x"][hit], measured[hit, 1] - c["y"][hit])
            da = (measured[hit, 2] - c["alpha_deg"][hit] + 180.0) % 360.0 - 180.0
            self.dist_max = max(self.dist_max, float(dist.max()))
            self.head_max = max(self.head_max, float(np.abs(da).max()))
        if len(kind):
            self.last = (float(c["x"][-1]), float(c["y"][-1]), float(c["alpha_deg"][-1]))

    def summary(self, prefix: str, ctx: RunContext | None, rid: int) -> RunSummary:
        def largest(v: float) -> float | None:
            return v if v > -math.inf else None

        run = RunSummary(prefix=prefix, run=f"0x{rid:08x}")
        run.events, run.turns, run.moves = self.events, self.turns, self.moves
        run.total_rotation_deg = self.rotation
        run.max_error = largest(self.eps_max)
        run.rms_error = math.sqrt(self.eps_sq / self.eps_n) if self.eps_n else None
        run.error_samples = self.eps_n
        run.max_tracking_error = largest(self.track_max)
        run.rms_tracking_error = math.sqrt(self.track_sq / self.track_n) if self.track_n else None
        run.measured_events = self.track_n
        run.max_position_difference = largest(self.dist_max)
        run.max_heading_difference_deg = largest(self.head_max)
        run.planned_final_pose = _pose(self.last)
        run.final_pose = run.planned_final_pose
        if ctx is not None:
            run.acked, run.resent, run.missed = ctx.acked, ctx.resent, ctx.missed
            if ctx.final_pose is not None:
                run.final_pose = _pose(ctx.final_pose)  # the board's own pose wins
        return run


def summarise(reader: EventReader, progress: Progress | None = None) -> list[BenchSummary]:
    """Every bench's summary, folded from ``reader``'s events."""
    folds: dict[tuple[str, int], _Fold] = {}
    total = reader.total_rows()
    for batch in reader.batches():
        if not isinstance(batch, EventBatch):
            continue
        fold = folds.get((batch.bench, batch.run))
        if fold is None:
            fold = folds[(batch.bench, batch.run)] = _Fold()
        fold.add(batch.columns)
        if progress is not None:
            progress(len(batch), total)
    benches = reader.context.benches
    order = reader.order + sorted(p for p in benches if p not in reader.order)
    out = []
    for prefix in order:
        context = benches.get(prefix)
        props = context.properties if context is not None else {}
        bench = BenchSummary(prefix, props, rows=context.rows if context is not None else {})
        rids = [rid for p, rid in folds if p == prefix]
        rids += [r for r in (context.runs if context is not None else {}) if r not in rids]
        planned = props.get("events")
        for rid in rids:
            ctx = context.runs.get(rid) if context is not None else None
            run = folds.get((prefix, rid), _Fold()).summary(prefix, ctx, rid)
            if isinstance(planned, (int, float)) and len(rids) == 1:
                run.planned_events = int(planned)
            run.planned_only = props.get("transport") == "none" and (
                ctx is None or not ctx.reported
            )
            bench.runs.append(run)
        if bench.runs or bench.properties or bench.rows:
            out.append(bench)
    return out


def read_recording(path: str | Path, progress: Progress | None = None) -> RecordingSummary:
    """Summarise the recording at ``path``; raises :class:`UsageError` if it is not one.

    ``progress`` is told of every batch of events read (their number)."""
    with open_recording(path) as file:
        reader = EventReader(file)
        benches = summarise(reader, progress)
        return RecordingSummary(
            path=file.path,
            benches=benches,
            truncated=file.truncated,
            warning=reader.warning,
            application_id=file.entry.application_id,
            recording_id=file.entry.recording_id,
            has_blueprint=file.has_blueprint,
        )


__all__ = [
    "SUMMARY_KEYS",
    "BenchSummary",
    "RecordingSummary",
    "RunSummary",
    "read_recording",
    "run_name",
    "summarise",
]
