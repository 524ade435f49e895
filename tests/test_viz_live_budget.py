"""A viewer's live batches are a chunk budget: a few batches a second whatever the step rate,
each one chunk per entity, with every step in them."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import rerun as rr
from rerun.chunk import RrdReader

from piezoviz.viz import read_recording
from piezoviz.viz.recorder import LIVE_INTERVAL, Recorder, live_interval
from planner import ExplicitCurve, plan
from transports.messages import Ack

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
