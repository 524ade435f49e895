"""A viewer's live batches are a chunk budget: a few batches a second whatever the step rate,
each one chunk per entity, with every step in them; a viewer alone gets the robot at a
display's rate, a file every step."""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import rerun as rr
from rerun.chunk import RrdReader

from piezoviz.viz import read_recording, scene
from piezoviz.viz.planlog import BLOCK_ROWS
from piezoviz.viz.recorder import (
    ALONE_ENTITIES,
    LIVE_INTERVAL,
    SCENE_RATE,
    Recorder,
    live_interval,
    live_scene_rate,
)
from planner import ExplicitCurve, plan
from planner.events import Plan
from transports.messages import Ack, Step, Steps, Telemetry
from transports.protocol import Direction, Status, StepKind

RUN = 0x5EED
#: How long the test feeds acks (s).
FEED_S = 1.5


def test_a_viewer_gets_a_few_batches_a_second_and_every_step(tmp_path: Path) -> None:
    """Acks of a fast run arrive for 1.5 s (one every ~0.5 ms, thousands of steps): a viewer's
    recorder sends them in batches of its period — one chunk per entity each, a few a second,
    not one per ack or per 10 ms — and the recording holds every step."""
    planned = plan(ExplicitCurve("sin(x)", x0=0, x_end=60), alpha_deg=120, ds=0.01)
    path = tmp_path / "live.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    interval = live_interval(viewer=True)
    assert interval == LIVE_INTERVAL
    with Recorder.for_plan(stream, planned, interval=interval) as recorder:
        recorder.start_live(planned)
        start = time.monotonic()
        seq = 0
        while (elapsed := time.monotonic() - start) < FEED_S and seq < len(planned) - 8:
            target = min(int(len(planned) * elapsed / (2 * FEED_S)), len(planned) - 1)
            while seq < target:
                seq += 8
                recorder.observe(Ack(RUN, seq, float(planned.x[seq]), float(planned.y[seq]), 0.0))
            time.sleep(0.0005)
        fed = seq
    stream.disconnect()
    chunks = Counter(ch.entity_path for ch in RrdReader(path).stream() if not ch.is_static)
    # One chunk per entity per batch (and one more at close): at most 5 batches a second
    # (~100 chunks a second of ~20 entities), whatever the rate of the acks.
    batches = FEED_S * 5
    assert chunks["/metrics/acks"] <= batches + 3, chunks["/metrics/acks"]
    assert chunks["/data/steps"] <= batches + 3, chunks["/data/steps"]
    assert fed > 1_000  # a fast run: many acks a batch
    run = read_recording(path).runs[0]
    # Every step executed is recorded, each once (a live run records a step as it is acked).
    assert (run.events, run.acked) == (fed + 1, fed + 1)


def _fed_in_batches(path: Path, *, viewer: bool, file: bool) -> tuple[Plan, list[int]]:
    """A fast run's acks and telemetry (an ack every step, a telemetry every 8), given to a
    live recorder in three batches of 400 steps; returns the plan and each batch's last step."""
    planned = plan(ExplicitCurve("sin(x)", x0=0, x_end=12), alpha_deg=120, ds=0.01)
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    lasts = []
    rate = live_scene_rate(viewer, file=file)
    with Recorder.for_plan(stream, planned, interval=LIVE_INTERVAL, scene_rate=rate) as recorder:
        recorder.start_live(planned)
        for lo in range(0, 1200, 400):
            for seq in range(lo, lo + 400):
                x, y, a = (
                    float(planned.x[seq]),
                    float(planned.y[seq]),
                    float(planned.alpha_deg[seq]),
                )
                recorder.observe(Ack(RUN, seq, x, y, a))
                if seq % 8 == 0:
                    recorder.observe(
                        Telemetry(RUN, seq, 0.01 * seq, x, y, a, 1, [1.0, 0, 0], Status.MOVING)
                    )
            recorder.flush_live()
            lasts.append(lo + 399)
    stream.disconnect()
    return planned, lasts


def _rows(path: Path, entity: str) -> list[Any]:
    """The record batches of ``entity``'s temporal chunks, in the file's order."""
    return [
        ch.to_record_batch()
        for ch in RrdReader(path).stream()
        if ch.entity_path == entity and not ch.is_static
    ]


def _levels(path: Path) -> Counter[str]:
    """The event log's lines by level."""
    return Counter(
        level[0]
        for batch in _rows(path, "/log/events")
        for level in batch.column("TextLog:level").to_pylist()
    )


def test_a_viewer_alone_gets_the_robot_at_a_displays_rate_and_every_step_of_the_series(
    tmp_path: Path,
) -> None:
    """A viewer that no file records gets the robot's pose and arrows at most at a display's
    rate — the last pose of each batch, where the board said it is — every step of the
    series, the event log's notes; not the records nor a line per step (no view draws them)."""
    path = tmp_path / "live.rrd"
    planned, lasts = _fed_in_batches(path, viewer=True, file=False)
    most = math.ceil(SCENE_RATE * LIVE_INTERVAL)
    robot = [b for b in _rows(path, "/world/robot") if b.num_rows]
    assert len(robot) >= len(lasts)
    assert all(b.num_rows <= most for b in robot), [b.num_rows for b in robot]
    for batch, last in zip(robot, lasts, strict=False):
        steps = batch.column(scene.STEP_TIMELINE).to_pylist()
        assert steps[-1] == last  # the robot where the board said it is now
        xyz = batch.column("Transform3D:translation").to_pylist()[-1][0]
        assert xyz[:2] == pytest.approx([planned.x[last], planned.y[last]], abs=1e-5)
    alpha = sum(b.num_rows for b in _rows(path, "/metrics/alpha_deg"))
    assert alpha == lasts[-1] + 1  # every step of the series
    assert not _rows(path, "/world/board/pose")  # the path's own points, drawn once
    for record in ("/data/steps", "/data/board", "/data/resends"):
        assert not _rows(path, record), record
    assert _levels(path) == {"INFO": 1}  # the run's start; no DEBUG line per step


def _by_step(batches: list[Any], *columns: str) -> dict[int, list[Any]]:
    """Each row's ``columns`` by its step (the last logged of a step)."""
    return {
        step: values
        for b in batches
        for step, *values in zip(
            b.column(scene.STEP_TIMELINE).to_pylist(),
            *(b.column(c).to_pylist() for c in columns),
            strict=True,
        )
    }


def test_a_viewer_alone_gets_each_pose_with_its_arrows_and_the_path_with_its_error(
    tmp_path: Path,
) -> None:
    """What a viewer alone gets of rows that coincide is one entity: the robot's pose with its
    arrows (those a file has at that step), the measured path with the tracking error (the
    file's at that report), the planned points with ε — one chunk a batch each, where a file
    has two."""
    alone, file = tmp_path / "alone.rrd", tmp_path / "file.rrd"
    _fed_in_batches(alone, viewer=True, file=False)
    _, lasts = _fed_in_batches(file, viewer=False, file=True)
    for merged in ("/world/robot/axes", "/metrics/tracking_error", "/metrics/error"):
        assert not _rows(alone, merged), merged
    # A batch's chunks: one per entity of those the batch period is set from.
    per_batch = Counter(
        ch.entity_path
        for ch in RrdReader(alone).stream()
        if not ch.is_static and scene.STEP_TIMELINE in ch.to_record_batch().schema.names
    )
    del per_batch["/log/events"]  # the run's start: a note
    assert len(per_batch) == ALONE_ENTITIES, per_batch
    arrows = ("Arrows2D:vectors", "Arrows2D:colors")
    robot = _by_step(_rows(alone, "/world/robot"), *arrows)
    axes = _by_step(_rows(file, "/world/robot/axes"), *arrows)
    assert lasts[-1] in robot
    assert len(robot) > 2 * len(lasts)
    for step, drawn in robot.items():
        assert drawn == axes[step], step
    path = _rows(alone, "/world/board/path")
    assert len(path) == len(lasts)
    error = _by_step(path, "Scalars:scalars")
    assert error == _by_step(_rows(file, "/metrics/tracking_error"), "Scalars:scalars")
    assert _by_step(path, "Points2D:positions") == _by_step(
        _rows(file, "/world/board/path"), "Points2D:positions"
    )
    planned = _rows(alone, "/world/plan/points")
    moves = [b for b in planned if "Scalars:scalars" in b.schema.names]
    epsilon = _by_step(moves, "Scalars:scalars")
    assert epsilon == _by_step(_rows(file, "/metrics/error"), "Scalars:scalars")
    assert _by_step(planned, "Points2D:positions") == _by_step(
        _rows(file, "/world/plan/points"), "Points2D:positions"
    )


def test_a_file_gets_the_robot_at_every_step_a_viewer_or_not(tmp_path: Path) -> None:
    """A file records every step of the scene too: with a viewer beside it, or alone."""
    assert live_scene_rate(viewer=True, file=True) is None
    assert live_scene_rate(viewer=False, file=True) is None
    path = tmp_path / "both.rrd"
    _, lasts = _fed_in_batches(path, viewer=True, file=True)
    axes = _rows(path, "/world/robot/axes")
    assert sum(b.num_rows for b in axes) == lasts[-1] + 1
    assert _levels(path)["DEBUG"] == lasts[-1]  # a line per step but the start's
    run = read_recording(path).runs[0]
    assert (run.events, run.acked) == (lasts[-1] + 1, lasts[-1] + 1)


def test_a_batch_of_more_acks_than_are_drawn_still_draws_the_last(tmp_path: Path) -> None:
    """A batch of 400 acks draws at most 256 of them, evenly spaced back from the last: the
    robot and the measured path end where the board last said it is."""
    path = tmp_path / "file.rrd"
    planned, lasts = _fed_in_batches(path, viewer=False, file=True)
    for entity, column in (
        ("/world/robot", "Transform3D:translation"),
        ("/world/board/path", "Points2D:positions"),
    ):
        for batch, last in zip(_rows(path, entity), lasts, strict=False):
            assert batch.num_rows <= 256 + 400 // 8, entity
            assert batch.column(scene.STEP_TIMELINE).to_pylist()[-1] == last, entity
            xy = batch.column(column).to_pylist()[-1][0]
            assert xy[:2] == pytest.approx([planned.x[last], planned.y[last]], abs=1e-5)


def _late_steps(path: Path, *, viewer_alone: bool) -> None:
    """A monitor's recorder (no plan) hears steps 10-19 and their ack; then steps 0-9 late
    (after their ack), steps 20-29 and their ack, and a telemetry of step 19."""

    def steps(seqs: range) -> Steps:
        return Steps(
            RUN,
            [
                Step(s, StepKind(1 + s % 2), 1 + s % 3, Direction.CW, 3.0, 0.01, 0.01 * s, 0, 120)
                for s in seqs
            ],
        )

    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    rate = live_scene_rate(viewer=True, file=not viewer_alone)
    with Recorder(stream, interval=60.0, scene_rate=rate) as recorder:
        recorder.start_live(None)
        recorder.observe(steps(range(10, 20)))
        recorder.observe(Ack(RUN, 19, 0.19, 0.0, 120.0))
        recorder.flush_live()
        recorder.observe(steps(range(10)))
        recorder.observe(steps(range(20, 30)))
        recorder.observe(Ack(RUN, 29, 0.29, 0.0, 120.0))
        recorder.observe(Telemetry(RUN, 19, 0.5, 0.19, 0.0, 120.0, 2, [0.0] * 3, Status.MOVING))
        recorder.flush_live()
    stream.disconnect()


def test_a_viewer_alone_draws_a_report_with_its_own_steps_arrows_when_the_step_came_late(
    tmp_path: Path,
) -> None:
    """Steps heard after their ack are logged after later ones: a report is drawn with the
    arrows of its own step (those a file has at it), not those of a step logged near it."""
    alone, file = tmp_path / "alone.rrd", tmp_path / "file.rrd"
    _late_steps(alone, viewer_alone=True)
    _late_steps(file, viewer_alone=False)
    arrows = ("Arrows2D:vectors", "Arrows2D:colors")
    robot = _by_step(_rows(alone, "/world/robot"), *arrows)
    axes = _by_step(_rows(file, "/world/robot/axes"), *arrows)
    assert set(axes) == set(range(30))
    assert axes[9] != axes[19]  # moves of A1 and A2: each its own axis lit
    assert set(robot) == {19, 29}
    for step, drawn in robot.items():
        assert drawn == axes[step], step


def test_a_viewer_alone_gets_a_batch_of_many_steps_as_one_chunk_per_entity(
    tmp_path: Path,
) -> None:
    """At ~10,000 events/s a batch holds more steps than a plan's block: a viewer alone still
    gets one chunk per entity a batch (its budget is in chunks), with every step in it."""
    planned = plan(ExplicitCurve("sin(x)", x0=0, x_end=250), alpha_deg=120, ds=0.01)
    top = 3 * BLOCK_ROWS
    assert len(planned) > top
    path = tmp_path / "fast.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    scene_rate = live_scene_rate(viewer=True, file=False)
    with Recorder.for_plan(stream, planned, interval=3600.0, scene_rate=scene_rate) as recorder:
        recorder.start_live(planned)
        recorder.observe(Ack(RUN, top, float(planned.x[top]), float(planned.y[top]), 0.0))
        recorder.flush_live()
    stream.disconnect()
    for entity in ("/metrics/alpha_deg", "/metrics/theta_deg", "/world/plan/points"):
        batched = [  # the planned points also have the start's, logged before the run
            b for b in _rows(path, entity) if max(b.column(scene.STEP_TIMELINE).to_pylist()) > 0
        ]
        assert len(batched) == 1, entity
    assert sum(b.num_rows for b in _rows(path, "/metrics/alpha_deg")) == top + 1


def _started_plan(tmp_path: Path, *, viewer_alone: bool) -> tuple[Plan, Path]:
    """y = sin(x) by Δs = 0.01 over [0, 200] (48,623 events), its live recorder started (a
    viewer alone's, or beside a file) and closed: the plan, and the file of what it sent."""
    planned = plan(ExplicitCurve("sin(x)", x0=0, x_end=200), alpha_deg=120, ds=0.01)
    path = tmp_path / "plan.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    rate = live_scene_rate(True, file=not viewer_alone)
    with Recorder.for_plan(stream, planned, interval=LIVE_INTERVAL, scene_rate=rate) as recorder:
        recorder.start_live(planned)
    stream.disconnect()
    return planned, path


@pytest.mark.parametrize("viewer_alone", [True, False])
def test_a_viewer_alone_gets_a_preview_of_the_plan_a_file_every_step(
    tmp_path: Path, viewer_alone: bool
) -> None:
    """The plan's own series (``plan/``) go as a run starts: a viewer alone gets a preview,
    one chunk of at most PLAN_PREVIEW_ROWS rows each, the first and last planned step among
    them (its executed steps are every one in ``metrics/``); a file gets every planned step."""
    from piezoviz.viz.recorder import PLAN_PREVIEW_ROWS

    planned, path = _started_plan(tmp_path, viewer_alone=viewer_alone)
    assert len(planned) > 2 * BLOCK_ROWS
    steps: dict[str, list[int]] = {}
    chunks: Counter[str] = Counter()
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.startswith("/plan/") and not chunk.is_static:
            chunks[chunk.entity_path] += 1
            column = chunk.to_record_batch().column(scene.PLAN_TIMELINE)
            steps.setdefault(chunk.entity_path, []).extend(column.to_pylist())
    alpha = sorted(steps[f"/{scene.PLAN_ALPHA}"])
    if viewer_alone:
        assert len(alpha) <= PLAN_PREVIEW_ROWS
        assert (alpha[0], alpha[-1]) == (0, len(planned) - 1)
        for rel in (scene.PLAN_ALPHA, scene.PLAN_THETA, scene.PLAN_ERROR):
            assert chunks[f"/{rel}"] == 1, chunks
            assert 0 < len(steps[f"/{rel}"]) <= PLAN_PREVIEW_ROWS
    else:
        assert alpha == list(range(len(planned)))


@pytest.mark.parametrize("viewer_alone", [True, False])
def test_a_viewer_alone_gets_the_planned_path_at_a_screens_resolution_a_file_every_chord(
    tmp_path: Path, viewer_alone: bool
) -> None:
    """The plan's path (one static strip): a viewer alone gets at most VIEWER_PATH_POINTS of
    its points, evenly picked, the first and the last among them, each one of the plan's; a
    file gets every planned point."""
    import numpy as np

    from piezoviz.viz.planlog import VIEWER_PATH_POINTS

    planned, path = _started_plan(tmp_path, viewer_alone=viewer_alone)
    x, y = planned.points()
    assert len(x) > 2 * VIEWER_PATH_POINTS
    strips = [
        chunk.to_record_batch().column("LineStrips2D:strips").to_pylist()
        for chunk in RrdReader(path).stream()
        if chunk.entity_path == f"/{scene.PLAN_PATH}"
    ]
    assert [len(rows) for rows in strips] == [1], "one static row, sent once"
    assert len(strips[0][0]) == 1, "one strip"
    drawn = np.asarray(strips[0][0][0])
    planned_xy = np.column_stack([x, y]).astype(np.float32)
    if viewer_alone:
        assert len(drawn) <= VIEWER_PATH_POINTS
        assert (drawn[0] == planned_xy[0]).all()
        assert (drawn[-1] == planned_xy[-1]).all()
        picked = np.searchsorted(x.astype(np.float32), drawn[:, 0])  # x grows along sin(x)
        assert (np.diff(picked) > 0).all()
        np.testing.assert_array_equal(planned_xy[picked], drawn)
        assert np.diff(picked).max() <= -(-len(x) // VIEWER_PATH_POINTS) + 1  # evenly
    else:
        np.testing.assert_array_equal(drawn, planned_xy)


def test_a_runs_file_alone_gets_its_steps_in_few_large_chunks_every_step_kept(
    tmp_path: Path,
) -> None:
    """rerun's file sink keeps an index entry per chunk: a run recorded to a file alone
    (``run --save``) sends each entity of N executed steps in at most ceil(N / BLOCK_ROWS)
    chunks, and each of the plan's own series in ceil(N / FILE_SERIES_ROWS), every step in
    them."""
    from piezoviz.plansource import PlanSource
    from piezoviz.viz.recorder import FILE_SERIES_ROWS, MAX_LAG
    from piezoviz.viz.runlog import RecordingSettings, run_recording
    from piezoviz.viz.sinks import SinkSpec
    from planner import plan_blocks

    curve = ExplicitCurve("sin(x)", x0=0, x_end=260)
    source = PlanSource.scan(lambda: plan_blocks(curve, alpha_deg=120, ds=0.01))
    n = source.events
    assert 2 * BLOCK_ROWS < n <= MAX_LAG  # blocks of it, and none left without a scene
    path = tmp_path / "run.rrd"
    with run_recording(RecordingSettings(SinkSpec(save=path), curve=curve), source) as rec:
        assert rec is not None
        x, y, alpha = source.final_pose
        rec.observe(Ack(RUN, n - 1, x, y, alpha))  # all executed, heard in one batch
    chunks: Counter[str] = Counter()
    rows: Counter[str] = Counter()
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            chunks[chunk.entity_path] += 1
            rows[chunk.entity_path] += chunk.num_rows
    executed = (scene.STEPS_RECORD, scene.ALPHA, scene.THETA, scene.AXES, scene.EVENTS)
    series = (scene.PLAN_ALPHA, scene.PLAN_THETA, scene.PLAN_ERROR)
    for rels, size in ((executed, BLOCK_ROWS), (series, FILE_SERIES_ROWS)):
        for rel in rels:
            entity = f"/{rel}"
            notes = 2 if rel == scene.EVENTS else 0  # the run's own lines, a chunk a batch
            assert chunks[entity] <= math.ceil(n / size) + notes, (entity, chunks[entity])
    for rel in (scene.STEPS_RECORD, scene.ALPHA, scene.AXES, scene.PLAN_ALPHA):
        assert rows[f"/{rel}"] >= n, rel  # every step (α: and the start's, before the run)
    assert read_recording(path).runs[0].events == n
