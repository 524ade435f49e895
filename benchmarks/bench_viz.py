"""How fast the rerun view logs, recorded and live, and whether its memory stays flat.

Figures, each beside a baseline measured in the same run:

* **recorded**: a 1,000,000-event plan (Fig. 4's parabola at Δs = 0.001,
  repeated) logged with :meth:`Recorder.log_plan` — the full scene: step
  record, θ, α, ε, planned points, text, robot pose, axes and active sector —
  to an .rrd file, in steps/s; beside rerun's own ``send_columns`` of the same
  columns, computed beforehand (so only rerun's cost is timed), and beside
  per-row ``rr.log`` of the same scene for a few thousand steps;
* **memory**: the process's RSS after every 100,000 steps of the recorded run;
* **monitor memory**: a :class:`Monitor` fed a planner's and a board's traffic
  (64-step ``Steps``, one ``Ack`` each, 50 Hz telemetry) for ``--monitor-steps``
  steps at ``--monitor-rate`` steps/s (100,000 by default), RSS at 10 % and at the end, with
  the file-only batch period (what ``monitor --save`` uses) beside the viewer's
  10 ms (rerun's file sink keeps an index entry per chunk written);
* **live**: acks (one per step, the worst case) and 50 Hz telemetry fed to
  :meth:`Recorder.observe` at a paced 20,000 steps/s, then as fast as possible:
  steps/s and the latency from an ack to its batch having been handed to
  rerun (``send_columns`` returned; the oldest ack of each batch, so the worst).

* **viewer**: the same live feed at 100, 1,000 and 20,000 steps/s through a
  ``rerun --serve-web`` server (what ``piezoviz monitor --serve-web`` starts): the
  latency from each ack to its arrival at a client of that server that receives
  what a web viewer receives (``rerun URL --save``, read as it grows every 2 ms).
  It stops short of the browser's own decoding and drawing: what the screen shows is
  ``bench_live_view.py``'s to measure.
* **layout**: 8 and 32 benches heard at once by a ``'*'`` :class:`Monitor`: the time its
  receive thread spends on their first messages (a recorder each, and the viewer layout
  of every bench, which the monitor makes on a thread of its own), beside the same
  monitor without a layout to send.

Goals: recorded ≥ 200,000 full-scene steps/s; live ≥ 20,000 steps/s, each ack handed to
rerun within its batch period (``LIVE_INTERVAL``, the pace a viewer ingests) and 100 ms; every
ack received by a viewer of the server, within that period and 200 ms; memory flat.

    python benchmarks/bench_viz.py [--steps 1000000] [--live-steps 100000]
        [--monitor-steps 1000000] [--only recorded live monitor viewer layout]
"""

from __future__ import annotations

import argparse
import itertools
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import rerun as rr

from piezoviz.pace import step_durations_s
from piezoviz.viz import Recorder, scene
from piezoviz.viz.columns import any_columns, levels, step_texts
from piezoviz.viz.monitor import Monitor
from piezoviz.viz.planlog import BLOCK_ROWS
from piezoviz.viz.recorder import FILE_INTERVAL, LIVE_INTERVAL
from planner import ExplicitCurve, Plan, plan
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Message, Step, Steps, Telemetry
from transports.protocol import Direction, Status, StepKind

os.environ.setdefault("CI", "1")
CURVE = ExplicitCurve("x**2", x0=-2, x_end=2)
MB = 1024 * 1024


def long_plan(n: int) -> Plan:
    """``n`` events: Fig. 4's parabola at Δs = 0.001, repeated (each repeat starts over)."""
    base = plan(CURVE, alpha_deg=120, ds=0.001)
    reps = -(-n // len(base))

    def tile(a: np.ndarray) -> np.ndarray:
        return np.tile(a, reps)[:n]

    return Plan(
        tile(base.kind), tile(base.actuator), tile(base.direction), tile(base.theta_deg),
        tile(base.ds), tile(base.x), tile(base.y), tile(base.alpha_deg), tile(base.error),
        actuators=3, meta=base.meta,
    )  # fmt: skip


def rss() -> float:
    return float(psutil.Process().memory_info().rss) / MB


def stream_to(path: Path) -> rr.RecordingStream:
    stream = rr.RecordingStream("piezoviz-bench")
    stream.save(str(path))
    return stream


def bench_recorded(p: Plan, path: Path, part: int = 100_000) -> tuple[float, list[float]]:
    stream = stream_to(path)
    recorder = Recorder.for_plan(stream, p, curve=CURVE)
    memory = [rss()]
    start = time.perf_counter()
    for first in range(0, len(p), part):
        recorder.log_plan(p.slice(first, first + part), first_seq=first)
        memory.append(rss())
    recorder.close()
    stream.flush()
    elapsed = time.perf_counter() - start
    stream.disconnect()
    return len(p) / elapsed, memory


def _prepare(p: Plan, first: int) -> dict[str, Any]:
    """The numpy (and Arrow text) columns of the full scene for events of ``p``."""
    n, c = len(p), p.actuators
    rot, mv, pts = p.kind == StepKind.ROTATE, p.kind == StepKind.MOVE, p.kind != StepKind.ROTATE
    sector = np.where(rot, -1, np.where(mv, p.actuator, 0))
    shape = scene.RobotShape(actuators=c, radius=0.4)
    origins, vectors, colors = scene.active_arrows(p.kind, sector, p.direction, shape)
    seq = np.arange(first, first + n, dtype=np.int64)
    return {
        "n": n,
        "c": c,
        "seq": seq,
        "times": np.cumsum(step_durations_s(p.kind, p.theta_deg, p.ds)),
        "rot": rot,
        "mv": mv,
        "pts": pts,
        "plan": p,
        "origins": origins,
        "vectors": vectors,
        "colors": colors,
        "axes": scene.axis_colors(p.kind, sector, c),
        "texts": step_texts(seq, p),  # Arrow strings: the fastest input rerun takes
        "levels": levels(p.kind),
        "translation": np.column_stack([p.x, p.y, np.zeros(n)]).astype(np.float32),
        "quats": scene.z_quaternions(p.alpha_deg),
        "theta": scene.signed_theta(p.theta_deg, p.direction)[rot],
        "xy": np.column_stack([p.x[pts], p.y[pts]]),
    }


def _send(stream: rr.RecordingStream, b: dict[str, Any]) -> None:
    """rerun's own send_columns of prepared columns (its conversions included)."""
    p: Plan = b["plan"]

    def idx(mask: np.ndarray | None = None) -> list[rr.TimeColumn]:
        s, t = (b["seq"], b["times"]) if mask is None else (b["seq"][mask], b["times"][mask])
        return [rr.TimeColumn("step", sequence=s), rr.TimeColumn("bench_time", duration=t)]

    send = stream.send_columns
    send(
        "data/steps",
        idx(),
        any_columns(  # AnyValues from Arrow arrays, the fast path
            kind=p.kind.astype(np.int64), actuator=p.actuator,
            direction=p.direction.astype(np.int64), theta_deg=p.theta_deg, ds=p.ds, x=p.x, y=p.y,
            alpha_deg=p.alpha_deg, error=p.error,
        ),
    )  # fmt: skip
    send("metrics/theta_deg", idx(b["rot"]), rr.Scalars.columns(scalars=b["theta"]))
    send("metrics/error", idx(b["mv"]), rr.Scalars.columns(scalars=p.error[b["mv"]]))
    send("metrics/alpha_deg", idx(), rr.Scalars.columns(scalars=p.alpha_deg))
    send("world/plan/points", idx(b["pts"]), rr.Points2D.columns(positions=b["xy"]))
    send("log/events", idx(), rr.TextLog.columns(text=b["texts"], level=b["levels"]))
    send(
        "world/robot",
        idx(),
        rr.Transform3D.columns(translation=b["translation"], quaternion=b["quats"]),
    )
    send(
        "world/robot/axes",
        idx(),
        rr.Arrows2D.columns(colors=b["axes"]).partition(np.full(b["n"], b["c"])),
    )
    send(
        "world/robot/active",
        idx(),
        rr.Arrows2D.columns(origins=b["origins"], vectors=b["vectors"], colors=b["colors"]),
    )


def bench_baseline(p: Plan, path: Path, block: int | None) -> float:
    """rerun's send_columns of the same columns, computed before the clock starts.

    ``block``: rows per call (None: one call per entity for the whole plan).
    """
    size = block or len(p)
    blocks = [_prepare(p.slice(a, a + size), a) for a in range(0, len(p), size)]
    stream = stream_to(path)
    start = time.perf_counter()
    for b in blocks:
        _send(stream, b)
    stream.flush()
    elapsed = time.perf_counter() - start
    stream.disconnect()
    return len(p) / elapsed


def bench_per_row(p: Plan, path: Path) -> float:
    """The same scene with one rr.log per entity per step (the naive way)."""
    stream = stream_to(path)
    start = time.perf_counter()
    for e in p:
        stream.set_time("step", sequence=e.seq)
        stream.log("data/steps", rr.AnyValues(theta_deg=e.theta_deg, x=e.x, y=e.y))
        stream.log("metrics/alpha_deg", rr.Scalars(e.alpha_deg))
        if e.kind == "rotate":
            stream.log("metrics/theta_deg", rr.Scalars(e.theta_deg))
        else:
            stream.log("metrics/error", rr.Scalars(e.error))
            stream.log("world/plan/points", rr.Points2D([[e.x, e.y]]))
        stream.log("log/events", rr.TextLog(f"#{e.seq} {e.kind}"))
        stream.log(
            "world/robot",
            rr.Transform3D(
                translation=[e.x, e.y, 0.0],
                rotation_axis_angle=rr.RotationAxisAngle(axis=[0, 0, 1], degrees=e.alpha_deg),
            ),
        )
        stream.log("world/robot/axes", rr.Arrows2D(vectors=np.ones((3, 2)), colors=np.ones((3, 4))))
        stream.log("world/robot/active", rr.Arrows2D(vectors=[[1.0, 0.0]]))
    stream.flush()
    elapsed = time.perf_counter() - start
    stream.disconnect()
    return len(p) / elapsed


class TimedRecorder(Recorder):
    """A recorder that notes how long the oldest ack of each batch waited."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.pending_since: float | None = None
        self.latencies: list[float] = []
        self._times_lock = threading.Lock()

    def observe(self, msg: Message) -> None:
        if isinstance(msg, Ack):
            with self._times_lock:
                if self.pending_since is None:
                    self.pending_since = time.perf_counter()
        super().observe(msg)

    def _flush_live(self) -> None:  # what the batching thread calls each period
        with self._times_lock:
            since, self.pending_since = self.pending_since, None
        super()._flush_live()
        if since is not None:
            self.latencies.append(time.perf_counter() - since)


def bench_live(
    p: Plan, path: Path, rate: float | None, interval: float = LIVE_INTERVAL
) -> tuple[float, np.ndarray]:
    """Feed acks (one per step) and 50 Hz telemetry at ``rate`` steps/s (None: flat out)."""
    stream = stream_to(path)
    base = Recorder.for_plan(stream, p, curve=CURVE)
    recorder = TimedRecorder(
        stream, actuators=3, curve_xy=CURVE.sample(10_000), ds=0.001, interval=interval
    )
    del base
    recorder.start_live(p)
    xs, ys, alphas = p.x.tolist(), p.y.tolist(), p.alpha_deg.tolist()
    start = time.perf_counter()
    next_tel = start
    for i in range(len(p)):
        if rate is not None and i % 64 == 0:  # pace in small bursts, like a board's batches
            wait = start + i / rate - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        recorder.observe(Ack(1, i, xs[i], ys[i], alphas[i]))
        now = time.perf_counter()
        if now >= next_tel:
            next_tel = now + 0.02
            recorder.observe(
                Telemetry(
                    1, i, now - start, xs[i], ys[i], alphas[i], 1, [100.0, 0, 0], Status.MOVING
                )
            )
    recorder.close()
    elapsed = time.perf_counter() - start
    stream.flush()
    stream.disconnect()
    return len(p) / elapsed, np.array(recorder.latencies) * 1e3


class ViewerTap:
    """What a web viewer receives, as it arrives: ``rerun URL --save FILE`` (a client of the
    same rerun server as the browser; bound to 127.0.0.1), its file read as it grows.

    :meth:`arrivals` returns, per ``metrics/acks`` value seen (seq + 1), when it arrived
    (``time.perf_counter``): frames are read every ``poll`` s, so that is the resolution.
    """

    def __init__(self, grpc_url: str, path: Path, poll: float = 0.002) -> None:
        import subprocess

        from piezoviz.ports import free_port
        from piezoviz.viz.sinks import rerun_cli

        self.path, self.poll = path, poll
        self._proc = subprocess.Popen(
            [rerun_cli(), grpc_url, "--save", str(path), "--bind", "127.0.0.1",
             "--port", str(free_port())],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        self._seen: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        import struct
        import warnings

        from rerun.chunk import RrdReader

        frame = struct.Struct("<QQ")
        head, offset, tmp = b"", 12, self.path.with_suffix(".part.rrd")
        pending = b""  # bytes read past the last complete frame
        while not self._stop.wait(self.poll):
            if not self.path.exists():
                continue
            with self.path.open("rb") as f:
                if not head:
                    head = f.read(12)
                    if len(head) < 12:
                        head = b""
                        continue
                f.seek(offset + len(pending))
                data = pending + f.read()
            now = time.perf_counter()
            new, at = [], 0
            while at + frame.size <= len(data):
                kind, length = frame.unpack_from(data, at)
                end = at + frame.size + length
                if end > len(data):
                    break
                if kind == 1:  # store info: every part needs it
                    head += data[at:end]
                else:
                    new.append(data[at:end])
                at = end
            offset, pending = offset + at, data[at:]
            if not new:
                continue
            tmp.write_bytes(head + b"".join(new))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for chunk in RrdReader(tmp).stream():
                    if chunk.entity_path.endswith("metrics/acks") and not chunk.is_static:
                        batch = chunk.to_record_batch()
                        values = batch.column("Scalars:scalars").flatten().to_numpy()
                        for v in values.astype(np.int64).tolist():
                            self._seen.setdefault(v, now)

    def arrivals(self) -> dict[int, float]:
        return dict(self._seen)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._proc.terminate()
        self._proc.wait(timeout=10)


def bench_viewer(p: Plan, d: Path, rate: float, seconds: float) -> tuple[np.ndarray, int, int]:
    """Acks fed to a live recorder at ``rate`` steps/s (one per step) for ``seconds``,
    streamed through a ``rerun --serve-web`` server as ``piezoviz monitor --serve-web``
    does: latency from each ack to its arrival at a viewer-side client of that server (ms).

    Returns (latencies, acks fed, acks that arrived).
    """
    from piezoviz.viz.sinks import WebServer

    n = min(len(p), int(rate * seconds))
    fed = np.full(n, np.nan)
    xs, ys, alphas = p.x.tolist(), p.y.tolist(), p.alpha_deg.tolist()
    with WebServer() as server:
        tap = ViewerTap(server.grpc_url, d / f"tap{rate:.0f}.rrd")
        stream = rr.RecordingStream("piezoviz-bench")
        stream.set_sinks(rr.GrpcSink(server.grpc_url))
        recorder = Recorder.for_plan(stream, p.slice(0, n), curve=CURVE)
        recorder.start_live(p.slice(0, n))
        time.sleep(1.0)  # the tap connects and gets the static scene first
        start = time.perf_counter()
        next_tel = start
        burst = max(1, int(rate // 1000))  # a board's acks come in small bursts
        for i in range(n):
            if i % burst == 0:
                wait = start + i / rate - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            fed[i] = time.perf_counter()
            recorder.observe(Ack(1, i, xs[i], ys[i], alphas[i]))
            if fed[i] >= next_tel:
                next_tel = fed[i] + 0.02
                recorder.observe(
                    Telemetry(1, i, fed[i] - start, xs[i], ys[i], alphas[i], 1, [100.0, 0, 0],
                              Status.MOVING)
                )  # fmt: skip
        recorder.close()
        deadline = time.perf_counter() + 10.0
        while len(tap.arrivals()) < n and time.perf_counter() < deadline:
            time.sleep(0.05)
        seen = tap.arrivals()
        tap.close()
        stream.disconnect()
    lat = np.array([seen[v] - fed[v - 1] for v in seen if 1 <= v <= n]) * 1e3
    return lat, n, len(seen)


def bench_monitor(
    n: int, path: Path, interval: float, rate: float = 10_000.0
) -> tuple[float, float, float, int]:
    """A monitor fed ``n`` steps of wire traffic at ``rate`` steps/s, recording to a file.

    Returns (RSS at 10 %, RSS at the end, the largest sample between, in MB; chunks written).
    """
    stream = rr.RecordingStream(
        "piezoviz-bench", batcher_config=rr.ChunkBatcherConfig(flush_tick=0.02)
    )
    stream.set_sinks(rr.FileSink(str(path)))
    run, size = 0x50A4, 64
    at_10 = peak = 0.0
    with LoopbackTransport("soak", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=interval)
        start = time.perf_counter()
        next_tel = start
        for first in range(0, n, size):
            wait = start + first / rate - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            steps = [
                Step(
                    s, StepKind(1 + s % 2), 1 + s % 3, Direction.CW, 3.0, 1e-5, 1e-5 * s, 0.0, 120.0
                )
                for s in range(first, min(first + size, n))
            ]
            last = steps[-1].seq
            monitor.handle("soak", Steps(run, steps))
            monitor.handle("soak", Ack(run, last, 1e-5 * last, 0.0, 120.0))
            now = time.perf_counter()
            if now >= next_tel:
                next_tel = now + 0.02
                monitor.handle(
                    "soak",
                    Telemetry(run, last, now - start, 1e-5 * last, 0.0, 120.0, 1, [100.0, 0, 0],
                              Status.MOVING),
                )  # fmt: skip
            monitor.tick()
            if first % (16 * size) == 0:
                peak = max(peak, rss())
                if not at_10 and first >= n // 10:
                    at_10 = rss()
        end = rss()
        monitor.close()
    stream.flush()
    stream.disconnect()
    from rerun.chunk import RrdReader

    chunks = sum(1 for _ in RrdReader(path).stream())
    return at_10, end, max(peak, end), chunks


def bench_layout(benches: int, path: Path, *, layout: bool) -> tuple[float, float]:
    """(s in all, worst s) the receive thread of a '*' monitor spends on the first messages
    of ``benches`` benches, sending each new layout to the stream or none."""
    from transports.messages import Heartbeat
    from transports.protocol import Role, Status

    stream = stream_to(path)
    with LoopbackTransport("*", "monitor") as transport:
        on_blueprint = stream.send_blueprint if layout else None
        monitor = Monitor(stream, transport, interval=3600.0, on_blueprint=on_blueprint)
        worst, t0 = 0.0, time.perf_counter()
        for b in range(benches):
            t = time.perf_counter()
            monitor.handle(f"b{b}", Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=b))
            worst = max(worst, time.perf_counter() - t)
        took = time.perf_counter() - t0
        monitor.close()
    stream.disconnect()
    return took, worst


def main(
    steps: int,
    live_steps: int,
    monitor_steps: int,
    monitor_rate: float,
    only: set[str],
    viewer_seconds: float = 5.0,
) -> None:
    p = long_plan(steps) if "recorded" in only else long_plan(1)
    live = long_plan(live_steps)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        if "monitor" in only:
            for label, interval in (("file only", FILE_INTERVAL), ("viewer", LIVE_INTERVAL)):
                a, b, top, chunks = bench_monitor(
                    monitor_steps, d / "monitor.rrd", interval, monitor_rate
                )
                print(
                    f"monitor   {label:<9} {interval * 1e3:4.0f} ms batches, {monitor_steps:,} "
                    f"steps at {monitor_rate:,.0f}/s: RSS {a:.0f} MB at 10 % → {b:.0f} MB at the "
                    f"end ({(b / a - 1) * 100:+.1f} %), peak {top:.0f} MB; {chunks:,} chunks"
                )
        if "layout" in only:
            for benches in (8, 32):
                took, worst = bench_layout(benches, d / "layout.rrd", layout=True)
                base, base_worst = bench_layout(benches, d / "none.rrd", layout=False)
                print(
                    f"layout    {benches} benches heard at once: the receive thread "
                    f"{took * 1e3:,.0f} ms (worst message {worst * 1e3:.0f} ms); without a "
                    f"layout {base * 1e3:,.0f} ms ({base_worst * 1e3:.0f} ms): "
                    f"{took / base:.2f}x"
                )
        if "recorded" in only:
            print(f"plan: {len(p):,} events ({p.rotations:,} turns, {p.moves:,} moves)")
            rate, memory = bench_recorded(p, d / "recorded.rrd")
            baseline = bench_baseline(p, d / "baseline.rrd", None)
            blocked = bench_baseline(p, d / "blocked.rrd", BLOCK_ROWS)
            naive = bench_per_row(long_plan(3000), d / "rows.rrd")
            size = (d / "recorded.rrd").stat().st_size / MB
            print(
                f"recorded  Recorder.log_plan      {rate:>12,.0f} steps/s   (file {size:,.0f} MB)"
            )
            print(
                f"baseline  rerun send_columns     {baseline:>12,.0f} steps/s   "
                "(same columns, precomputed)"
            )
            print(
                f"baseline  rerun send_columns     {blocked:>12,.0f} steps/s   "
                f"(same, in {BLOCK_ROWS:,}-row blocks like the recorder)"
            )
            print(f"baseline  rerun rr.log per row   {naive:>12,.0f} steps/s   (3,000 steps)")
            growth = [b - a for a, b in itertools.pairwise(memory)]
            print(
                "memory    RSS per 100k steps (MB): "
                + " ".join(f"{m:.0f}" for m in memory)
                + f"   (largest step {max(growth):+.0f} MB, last five {sum(growth[-5:]):+.0f} MB)"
            )
        if "viewer" in only:
            for rate in (100.0, 1_000.0, 20_000.0):
                lat, n, arrived = bench_viewer(live, d, rate, viewer_seconds)
                print(
                    f"viewer    {rate:>8,.0f} steps/s, an ack a step: ack → received by a viewer "
                    f"of the rerun server, ms: p50 {np.percentile(lat, 50):.1f} "
                    f"p99 {np.percentile(lat, 99):.1f} max {lat.max():.1f} "
                    f"({arrived:,} of {n:,} acks arrived)"
                )
        if "live" in only:
            runs = (
                (f"paced 20,000/s, {LIVE_INTERVAL * 1e3:.0f} ms", 20_000.0, LIVE_INTERVAL),
                ("paced 20,000/s, 30 ms", 20_000.0, 0.03),
                ("paced 50,000/s", 50_000.0, LIVE_INTERVAL),
                (f"flat out, {LIVE_INTERVAL * 1e3:.0f} ms", None, LIVE_INTERVAL),
            )
            for label, target, interval in runs:
                got, lat = bench_live(live, d / "live.rrd", target, interval)
                print(
                    f"live      {label:<24} {got:>10,.0f} steps/s   ack→rerun latency ms: "
                    + (
                        f"p50 {np.percentile(lat, 50):.1f} p99 {np.percentile(lat, 99):.1f} "
                        f"max {lat.max():.1f} ({len(lat)} batches)"
                        if len(lat)
                        else "none (the run ended within one period: one batch, at the close)"
                    )
                )
    print(
        f"goals: recorded >= 200,000 steps/s; live >= 20,000 steps/s at <= {LIVE_INTERVAL:g} s "
        f"+ 100 ms; viewer <= {LIVE_INTERVAL:g} s + 200 ms, every ack; memory flat"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--live-steps", type=int, default=100_000)
    parser.add_argument("--monitor-steps", type=int, default=1_000_000)
    parser.add_argument("--monitor-rate", type=float, default=100_000.0, help="steps/s fed")
    parser.add_argument(
        "--only", nargs="+", choices=("recorded", "live", "monitor", "viewer", "layout"),
        default=["recorded", "live", "monitor", "viewer", "layout"],
    )  # fmt: skip
    parser.add_argument("--viewer-seconds", type=float, default=5.0, help="per rate")
    args = parser.parse_args()
    main(
        args.steps, args.live_steps, args.monitor_steps, args.monitor_rate, set(args.only),
        args.viewer_seconds,
    )  # fmt: skip
