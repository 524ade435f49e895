"""Live monitoring of a bench over zenoh, from Python.

A board and a planner talk over zenoh peers on 127.0.0.1 (multicast scouting
off); a :class:`piezoviz.viz.monitor.Monitor`, a third peer, listens to the
bench passively and records everything it hears under ``benches/<bench>/``.
This is what ``piezoviz monitor --bench NAME --save FILE.rrd`` does as a
separate process; give ``--serve-web`` there to watch it in a browser.

    python examples/live_monitoring.py --out monitor.rrd
"""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

import rerun as rr

from piezoviz.board import VirtualBoard
from piezoviz.ports import free_port
from piezoviz.streaming import stream_plan
from piezoviz.viz.monitor import Monitor
from piezoviz.viz.summary import read_recording
from piezoviz.viz.summary_text import format_table
from planner import ExplicitCurve, plan
from transports.base import open_transport


def main(out: Path, bench: str = "lab1") -> None:
    steps = plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=0.1)
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # the board listens here; the others connect

    stream = rr.RecordingStream("piezoviz")
    stream.save(str(out))
    with (
        open_transport("zenoh", bench, "board", listen=[endpoint]) as board_wire,
        open_transport("zenoh", bench, "monitor", connect=[endpoint]) as monitor_wire,
        open_transport("zenoh", bench, "planner", connect=[endpoint]) as planner,
    ):
        monitor = Monitor(stream, monitor_wire, on_blueprint=stream.send_blueprint)
        done = threading.Event()
        listener = threading.Thread(target=monitor.run, kwargs={"should_stop": done.is_set})
        listener.start()
        try:
            with VirtualBoard(board_wire):
                time.sleep(0.5)  # let the monitor's subscriptions reach the board
                result = stream_plan(steps, planner)
            time.sleep(0.5)  # the last acks and telemetry on their way to the monitor
        finally:
            done.set()
            listener.join(timeout=10)
            monitor.close()
    stream.disconnect()
    print(f"planner: {result.acknowledged}/{len(steps)} events acknowledged")
    print(format_table(read_recording(out)))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("monitor.rrd"), help="recording to write")
    parser.add_argument("--bench", default="lab1", help="bench name")
    args = parser.parse_args()
    main(args.out, args.bench)
