"""What one frame of rerun's web viewer costs, part by part, in a software-rendered browser.

``python benchmarks/bench_viewer_frame.py [--variant NAME ...] [--repeat N] [--seconds S]``

A finished run's recording (y = sin(x) by Δs = 0.01 over [0, 60], 14,603 events, on the
virtual board) is streamed to rerun's web viewer (``rerun --serve-web`` on 127.0.0.1) with
one layout at a time, and the viewer is opened in headless Chromium (Debian's, SwiftShader,
1600 × 900), its time cursor at the run's last step.  Once it has settled, the pointer moves
over the page for ``--seconds`` (egui repaints on every move, and nothing arrives): the
time between two animation frames is what drawing the page once costs.  Each variant
changes one thing against the one it is measured beside:

* ``nothing``: the viewer with no recording at all (its own panels, no view of ours);
* ``empty-view``: the recording, and a layout of one view that shows nothing;
* ``event-log``: the live layout's event log alone;
* ``series``: the live layout's time series and event log (no plane);
* ``plane``: the live layout's plane alone;
* ``live``: the live layout (the plane, the time series, the event log);
* ``live-500``, ``live-100``: the live layout drawing the last 500 and 100 steps instead of
  :data:`~piezoviz.viz.blueprint.LIVE_WINDOW_STEPS`;
* ``collapsed``: the live layout with rerun's side and time panels collapsed.

The variants alternate, ``--repeat`` rounds of each; every figure is printed with the
machine's load, and the ratio to ``nothing`` measured in the same round (the baseline: what
the viewer costs before any of our data).  After each variant, the browser's CPU while it
drew, by part (the software rasteriser's threads, the page's thread, the rest).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402
from bench_live_view import percentile  # noqa: E402
from browser_helpers import ViewerPage, viewer_page  # noqa: E402

from piezoviz.viz import blueprint  # noqa: E402
from piezoviz.viz.sinks import WebServer  # noqa: E402

RUN = ("--curve", "sin(x)", "--x0", "0", "--x-end", "60", "--ds", "0.01")
SECONDS = 8.0
LOAD_TIMEOUT_S = 120.0


def _alone(part: rrb.Container | rrb.View) -> rrb.Blueprint:
    """``part`` alone, with the product's time panel."""
    return rrb.Blueprint(part, blueprint.time_panel(), collapse_panels=False)


def _live(window: int | None = None, *, collapsed: bool = False) -> rrb.Blueprint:
    kept = blueprint.LIVE_WINDOW_STEPS
    if window is not None:
        blueprint.LIVE_WINDOW_STEPS = window  # type: ignore[misc]  # read as the layout is made
    try:
        layout = blueprint.bench_layout("", live=True)
    finally:
        blueprint.LIVE_WINDOW_STEPS = kept  # type: ignore[misc]
    return rrb.Blueprint(layout, blueprint.time_panel(), collapse_panels=collapsed)


def _part(index: int) -> rrb.Blueprint:
    """One part of the live layout alone: 0 the plane, 1 the time series and event log."""
    layout = blueprint.bench_layout("", live=True)
    return _alone(list(layout.contents)[index])


def _event_log() -> rrb.Blueprint:
    return _alone(rrb.TextLogView(origin="/log"))


def _empty_view() -> rrb.Blueprint:
    return _alone(rrb.TextLogView(origin="/nothing"))


#: Each variant's layout (None: no recording at all).
VARIANTS: dict[str, Callable[[], rrb.Blueprint] | None] = {
    "nothing": None,
    "empty-view": _empty_view,
    "event-log": _event_log,
    "series": lambda: _part(1),
    "plane": lambda: _part(0),
    "live": _live,
    "live-500": lambda: _live(500),
    "live-100": lambda: _live(100),
    "collapsed": lambda: _live(collapsed=True),
}


def recording(work: Path) -> Path:
    """The run's recording, made by ``piezoviz run --save`` on the virtual board."""
    path = work / "sine.rrd"
    subprocess.run(
        [sys.executable, "-m", "piezoviz", "run", *RUN, "--save", str(path)],
        check=True,
        capture_output=True,
        env=dict(os.environ, CI="1"),
        cwd=ROOT,
    )
    return path


def frames(page: ViewerPage, seconds: float) -> tuple[list[float], dict[str, float]]:
    """The frame gaps (ms) while drawing only, and the browser's CPU meanwhile by part."""
    before = page.cpu_by_part()
    gaps = page.drawing_frames(seconds)
    after = page.cpu_by_part()
    return gaps, {k: after[k] - before[k] for k in after}


def measure(name: str, file: Path, seconds: float) -> tuple[float, float, dict[str, float]]:
    """One variant: (median frame, 95th percentile, the browser's CPU by part)."""
    make = VARIANTS[name]
    with WebServer() as server:
        stream = rr.RecordingStream("piezoviz", recording_id=f"frame-{name}")
        if make is not None:
            stream.connect_grpc(server.grpc_url)
            stream.log_file_from_path(file)
            stream.send_blueprint(make(), make_active=True, make_default=True)
            stream.flush()
        try:
            with viewer_page(server.url, timeout_s=LOAD_TIMEOUT_S) as page:
                page.wait_started(LOAD_TIMEOUT_S)
                page.wait_settled(LOAD_TIMEOUT_S)
                page.drawing_frames(2.0)  # the first moves: the views' hover state
                gaps, cpu = frames(page, seconds)
        finally:
            if make is not None:
                stream.disconnect()
    return statistics.median(gaps), percentile(gaps, 0.95), cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", action="append", choices=list(VARIANTS), help="some only")
    parser.add_argument("--repeat", type=int, default=2, help="rounds of every variant")
    parser.add_argument("--seconds", type=float, default=SECONDS, help="drawing per variant")
    args = parser.parse_args()
    names = args.variant or list(VARIANTS)
    if "nothing" not in names:
        names.insert(0, "nothing")
    print(f"command: python benchmarks/{Path(__file__).name} {' '.join(sys.argv[1:])}".rstrip())
    print("chromium 1600x900, software rendering (SwiftShader); load at start: "
          f"{os.getloadavg()[0]:.2f}")  # fmt: skip
    header = f"  {'variant':<11} {'frame p50':>9} {'p95':>6} {'× nothing':>9}  CPU while drawing"
    with tempfile.TemporaryDirectory(prefix="piezoviz-frame-") as tmp:
        file = recording(Path(tmp))
        for round_ in range(1, args.repeat + 1):
            print(f"\nround {round_}\n{header}", flush=True)
            base: float | None = None
            for name in names:
                p50, p95, cpu = measure(name, file, args.seconds)
                base = p50 if name == "nothing" else base
                ratio = f"{p50 / base:.2f}" if base else "-"
                total = sum(cpu.values()) or 1.0
                parts = ", ".join(f"{k} {v / total:.0%}" for k, v in cpu.items())
                print(f"  {name:<11} {p50:7.0f} ms {p95:6.0f} {ratio:>9}  {total:.1f} s: {parts}"
                      f"  (load {os.getloadavg()[0]:.2f})", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
