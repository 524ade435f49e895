"""How many frames rerun's web viewer draws for one live batch, in a software-rendered browser.

``python benchmarks/bench_viewer_repaints.py [--variant NAME ...] [--batches N] [--period S]``

A logger streams to rerun's web viewer (``rerun --serve-web`` on 127.0.0.1), opened in
headless Chromium (Debian's, SwiftShader, 1600 × 900) and settled; then every ``--period``
seconds it sends one batch of temporal data, a chunk per entity, the time cursor following
the ``step`` timeline.  The page's animation frames are read with their times: a frame longer
than 25 ms is one the viewer drew (an idle page ticks at 60 Hz).  Per variant: the frames
drawn for each batch until it went idle, and how long that took.  A viewer that draws several
frames per batch, each a second long in software, is busy for the whole of a live run; a
screen grab then waits for the frames already in flight.  Each variant changes one thing
against the one beside it:

* ``text``: a text view of one entity's temporal text (the baseline: the data arrives, the
  time cursor moves, no plot);
* ``series``: one time series view of one entity's scalars, its y range fitted by the viewer
  (rerun's default);
* ``series-fixed-y``: the same view with its y range set in the layout;
* ``live``: the live layout of one bench (:func:`~piezoviz.viz.blueprint.default_blueprint`,
  ``live=True``), a batch of its eight live entities' scalars.

The variants alternate, ``--repeat`` rounds of each, with the machine's load beside each.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402
from browser_helpers import viewer_page  # noqa: E402

from piezoviz.viz import blueprint, scene  # noqa: E402
from piezoviz.viz.sinks import WebServer  # noqa: E402

#: A frame longer than this (ms) is one the viewer drew.
DRAWN_MS = 25.0
LOAD_TIMEOUT_S = 120.0
ROWS = 1_000
#: Seconds between two batches: longer than a batch's frames, so that each is counted alone.
PERIOD_S = 8.0
LIVE_ENTITIES = (scene.THETA, scene.ALPHA, scene.ERROR, scene.TRACKING, scene.VOLTAGE,
                 scene.ACKS, scene.RESENDS, scene.MISSED)  # fmt: skip


def _series(fixed: bool) -> rrb.Blueprint:
    axis = rrb.ScalarAxis(range=(-1.2, 1.2)) if fixed else None
    view = rrb.TimeSeriesView(origin="/", contents=f"+ /{scene.THETA}", axis_y=axis)
    return rrb.Blueprint(view, blueprint.time_panel(), collapse_panels=False)


def _text() -> rrb.Blueprint:
    view = rrb.TextDocumentView(origin="/", contents="+ /note")
    return rrb.Blueprint(view, blueprint.time_panel(), collapse_panels=False)


def _send_scalars(entities: tuple[str, ...]) -> Callable[[rr.RecordingStream, int], None]:
    def send(stream: rr.RecordingStream, first: int) -> None:
        seq = np.arange(first, first + ROWS)
        for entity in entities:
            stream.send_columns(
                f"/{entity}",
                [rr.TimeColumn(scene.STEP_TIMELINE, sequence=seq)],
                rr.Scalars.columns(scalars=np.sin(seq / 500.0)),
            )

    return send


def _send_text(stream: rr.RecordingStream, first: int) -> None:
    stream.set_time(scene.STEP_TIMELINE, sequence=first + ROWS - 1)
    stream.log("/note", rr.TextDocument(f"step {first + ROWS - 1}"))


#: Each variant: its layout, and how it sends one batch from a step on.
VARIANTS: dict[str, tuple[Callable[[], rrb.Blueprint], Callable[[rr.RecordingStream, int], None]]]
VARIANTS = {
    "text": (_text, _send_text),
    "series": (lambda: _series(False), _send_scalars((scene.THETA,))),
    "series-fixed-y": (lambda: _series(True), _send_scalars((scene.THETA,))),
    "live": (lambda: blueprint.default_blueprint(live=True), _send_scalars(LIVE_ENTITIES)),
}


def measure(name: str, batches: int, period: float) -> list[tuple[int, float, float]]:
    """One variant: per batch, (frames drawn, seconds from the batch's sending to the end of
    its last frame, the median of its frames in ms)."""
    layout, send = VARIANTS[name]
    out = []
    with WebServer() as server:
        stream = rr.RecordingStream("piezoviz", recording_id=f"repaints-{name}")
        stream.connect_grpc(server.grpc_url)
        stream.send_blueprint(layout(), make_active=True, make_default=True)
        send(stream, 0)  # the first batch makes the views: not counted
        stream.flush()
        try:
            with viewer_page(server.url, timeout_s=LOAD_TIMEOUT_S) as page:
                page.wait_started(LOAD_TIMEOUT_S)
                page.wait_settled(LOAD_TIMEOUT_S)
                for k in range(1, batches + 1):
                    at = page.frame_stamps()[-1]
                    send(stream, k * ROWS)
                    stream.flush()
                    page.page.wait_for_timeout(period * 1000)
                    out.append(drawn(at, page.frame_stamps()))
        finally:
            stream.disconnect()
    return out


def drawn(at: float, stamps: list[float]) -> tuple[int, float, float]:
    """The frames drawn after ``at`` (ms): (how many, s from ``at`` to the last one's end,
    their median in ms)."""
    frames = [(a, b - a) for a, b in itertools.pairwise(stamps) if b - a > DRAWN_MS]
    if not frames:
        return 0, 0.0, 0.0
    end = frames[-1][0] + frames[-1][1]
    return len(frames), (end - at) / 1000, statistics.median(g for _, g in frames)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", action="append", choices=list(VARIANTS), help="some only")
    parser.add_argument("--repeat", type=int, default=1, help="rounds of every variant")
    parser.add_argument("--batches", type=int, default=4, help="batches per variant")
    parser.add_argument(
        "--period", type=float, default=PERIOD_S, help="seconds between two batches"
    )
    args = parser.parse_args()
    names = args.variant or list(VARIANTS)
    print(f"command: python benchmarks/{Path(__file__).name} {' '.join(sys.argv[1:])}".rstrip())
    print("chromium 1600x900, software rendering (SwiftShader); load at start: "
          f"{os.getloadavg()[0]:.2f}")  # fmt: skip
    header = (f"  {'variant':<15} {'frames per batch':>16} {'busy for (s)':>12} "
              f"{'frame p50':>9}  each batch's frames")  # fmt: skip
    for round_ in range(1, args.repeat + 1):
        print(f"\nround {round_}\n{header}", flush=True)
        for name in names:
            per = measure(name, args.batches, args.period)
            counts = [n for n, _, _ in per]
            busy = statistics.median(s for _, s, _ in per)
            frame = statistics.median(f for _, _, f in per)
            late = sum(1 for _, s, _ in per if s >= args.period - 0.5)
            note = f"  ({late} still drawing at the next batch)" if late else ""
            print(f"  {name:<15} {statistics.median(counts):16.0f} {busy:12.1f} "
                  f"{frame:7.0f} ms  {counts}  (load {os.getloadavg()[0]:.2f}){note}",
                  flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
