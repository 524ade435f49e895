"""The live view on the screen: how far behind the board rerun's web viewer is, in a browser.

``python benchmarks/bench_live_view.py [--case NAME ...] [--baseline REV] [--repeat N]
[--rasteriser swiftshader|llvmpipe]``

Each case is a paced board and a run on a bench of its own behind a zenoh router on
127.0.0.1, watched by rerun's web viewer in headless Chromium (Debian's, software
rendering, 1600 × 900), as a user would: the viewer page is loaded first (the viewer
started, and settled: it has drawn what it was sent and its frames are idle), then the run
starts.  Every ``--every`` seconds of the run, and after it until the view has caught up,
the benchmark reads what the viewer shows against the step the board had executed at that
moment (heard on the bench's wire):

* ``shown``: the step under the viewer's time cursor (the step its time panel shows), read
  from the viewer in the page (``tests/browser_helpers.py``); ``lag`` is how old that step
  is — the time since the board executed it (0 when the view is at the board's step);
* ``answer``: how long the page took to answer that read (the page's responsiveness: a
  busy viewer answers once its frame is done); ``shot``, how long a screenshot took, as a
  screen grab takes it (one DevTools ``Page.captureScreenshot``: the browser draws the page's
  next frame), and with ``--playwright`` ``pw``, Playwright's screenshot right after it (it
  first hides the caret by a style and waits for the page's fonts: more of the page's
  frames, which the view then has to catch up);
* ``frame``: the time between the page's animation frames since the last moment, median
  and largest (ms): one frame of the viewer, its ingestion included (both run on the
  page's one thread); ``idle frame`` is the same once the run is over and the view has
  caught up (drawing only: the frame time of the views at the run's end);
* ``ocr``: the time panel's step and the latency badge as tesseract reads them on the
  screenshot (after the case, so that it takes no CPU from the viewer);
* after each case, the browser's CPU during the run by part: the software rasteriser's
  threads, the page's thread (the viewer's wasm: ingestion and UI), the GPU process's
  main thread, and the rest.

Cases (``--case``; all by default): ``monitor-40``, ``monitor-1k`` and ``monitor-10k`` —
``piezoviz monitor --serve-web`` of one bench at ~40, ~1,250 and ~10,000 events/s (the
first is the Fig. 5 quartic by Δs = 0.015 on a board at 20 °/s and 0.5 units/s; the others
y = sin(x) by Δs = 0.01); ``run-1k`` and ``run-10k`` — ``piezoviz run --serve-web`` at ~1,250
and ~10,000 events/s;
``demo`` — ``piezoviz demo --serve-web`` (its boards at the nominal pace, in its own
process: the board's step is the demo's own count of acknowledged steps);
``monitor-8x1k`` — ``piezoviz monitor --bench '*'`` of 8 benches at ~1,250 events/s each
(the shown step is the cursor of the one timeline all benches share, against the board
furthest on), and ``monitor-2x1k``, ``monitor-4x1k`` the same of 2 and 4 benches (each
run starts as its board is ready; ``--boards-first``: every board up, and the page settled
on the benches' layout, before the runs start, as on a bench whose boards are on);
``spawn-40`` and ``spawn-1k`` — ``piezoviz run --spawn`` at ~40 and ~1,250 events/s,
rerun's native viewer on a screen of its own (Debian's Xvfb, Mesa's software Vulkan), read
through rerun's viewer-control API: its time cursor, and the screenshots it paints of its
window (``shot``; ``frame``: the time between two small ones, a frame each); skipped,
saying why, where Xvfb or Mesa's software Vulkan is missing.

Goals (software rendering, 2 cores): at 40 and 1,000 events/s the view ≤ 2 s behind the
board and not growing with the run; at 10,000 the page answers within 2 s and is ≤ 5 s
behind.  ``--baseline REV`` runs every case a second time on the code of git revision
``REV`` (checked out in a temporary worktree), the two alternating, and prints both.  The
machine's load (``/proc/loadavg``) is printed beside every figure: a software rasteriser
on a loaded machine draws fewer frames, and the figures move with it.  The benchmark and
every process it starts run at nice -15, their sessions too (``--nice 0``: as the machine's
other work): it measures the viewer, not what else the machine runs.  Each case is printed
look by look as it goes and takes at most ``--budget`` seconds (300 by default).

``--rasteriser llvmpipe`` changes one thing, the browser's software rasteriser: Chromium
headed on an Xvfb of its own, drawing WebGL through ANGLE on Mesa's llvmpipe, instead of
headless Chromium's SwiftShader (the renderer the page reports is printed).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from browser_helpers import VIEWPORT, ViewerPage, ocr_time_panel, viewer_page  # noqa: E402
from display_helpers import fill_screen, native_viewer_missing, xvfb  # noqa: E402
from playwright.sync_api import Error as PlaywrightError  # noqa: E402
from playwright.sync_api import TimeoutError as PlaywrightTimeout  # noqa: E402
from priority_helpers import HIGH, Priority, priority  # noqa: E402

from piezoviz.ports import free_port, wait_for_port  # noqa: E402

#: The X screen of a headed browser (``--rasteriser llvmpipe``): room for its window's own bar
#: around the 1600 × 900 page.
SCREEN = (1920, 1200)
#: A screenshot at every this many looks (the others read the viewer's cursor only).
SHOT_EVERY = 4
#: The longest a look at the page may take (s): past it the page is called unresponsive.
LOOK_DEADLINE_S = 30.0
#: The longest one case may take by default (s): loading the viewer, the run, catching up.
CASE_BUDGET_S = 300.0
#: The longest the view may take to catch up after the run's end (s).
CATCH_UP_S = 60.0
QUARTIC = "1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5"


@dataclass(frozen=True)
class Case:
    """One set-up: what watches (``sink``), the path, and the board's pace."""

    name: str
    sink: str  # "monitor", "run" or "demo"
    path: tuple[str, ...] = ()
    pace: tuple[str, ...] = ()
    benches: int = 1


#: y = sin(x) by Δs = 0.01 over [0, 250] on a board at 400 °/s and 10 units/s: 60,791 events
#: in ~48 s (~1,250 a second); over [0, 2000] at 3,200 °/s and 80 units/s: ~10,000 a second.
SINE = ("--curve", "sin(x)", "--x0", "0", "--x-end", "250", "--ds", "0.01")
SINE_LONG = ("--curve", "sin(x)", "--x0", "0", "--x-end", "2000", "--ds", "0.01")
PACE_1K = ("--speed", "400", "10")
PACE_10K = ("--speed", "3200", "80")
#: The Fig. 5 quartic by Δs = 0.015 on a board at 20 °/s and 0.5 units/s: 1,865 events in
#: ~48 s (~40 a second).
QUARTIC_RUN = ("--curve", QUARTIC, "--x0", "-4", "--x-end", "3", "--alpha", "30", "--ds", "0.015")
PACE_40 = ("--speed", "20", "0.5")

CASES = (
    Case("monitor-40", "monitor", QUARTIC_RUN, PACE_40),
    Case("monitor-1k", "monitor", SINE, PACE_1K),
    Case("monitor-10k", "monitor", SINE_LONG, PACE_10K),
    Case("run-1k", "run", SINE, PACE_1K),
    Case("run-10k", "run", SINE_LONG, PACE_10K),
    Case("demo", "demo"),
    Case("spawn-40", "spawn", QUARTIC_RUN, PACE_40),
    Case("spawn-1k", "spawn", SINE, PACE_1K),
    Case("monitor-8x1k", "monitor", SINE, PACE_1K, benches=8),
    Case("monitor-2x1k", "monitor", SINE, PACE_1K, benches=2),
    Case("monitor-4x1k", "monitor", SINE, PACE_1K, benches=4),
)


def busy_cpu_s() -> float:
    """CPU seconds the machine's cores have been busy since boot (every process's)."""
    times = psutil.cpu_times()
    return float(times.user + times.nice + times.system)


def load() -> str:
    """The machine's load averages (1, 5 min)."""
    return " ".join(Path("/proc/loadavg").read_text().split()[:2])


# -- processes -------------------------------------------------------------------------------
@dataclass
class Proc:
    """A child process in a process group of its own; its output lines collected."""

    name: str
    argv: list[str]
    env: dict[str, str]
    cwd: Path
    popen: subprocess.Popen[str] = field(init=False)
    out: list[str] = field(default_factory=list)
    err: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.popen = subprocess.Popen(
            self.argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            env=self.env,
            cwd=self.cwd,
            start_new_session=True,
        )
        for stream, sink in ((self.popen.stdout, self.out), (self.popen.stderr, self.err)):
            threading.Thread(target=self._pump, args=(stream, sink), daemon=True).start()
        self.tree: set[int] = {self.popen.pid}

    @staticmethod
    def _pump(stream: Any, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)

    def remember_children(self) -> None:
        """Note the process's descendants (a rerun server runs in a session of its own)."""
        with contextlib.suppress(psutil.Error):
            self.tree |= {c.pid for c in psutil.Process(self.popen.pid).children(recursive=True)}

    def wait_for(self, text: str, timeout_s: float) -> str:
        """The first output line holding ``text`` (RuntimeError after ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for line in list(self.out):
                if text in line:
                    return line
            if self.popen.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"{self.name} did not say {text!r}: {''.join(self.out)[-400:]}"
                    f"{''.join(self.err)[-800:]}"
                )
            time.sleep(0.05)

    def stop(self) -> None:
        """SIGTERM, then SIGKILL to the process's group and to every descendant noted."""
        self.remember_children()
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, signal.SIGTERM)
            try:
                self.popen.wait(20)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(10)
        for pid in self.tree:
            with contextlib.suppress(psutil.Error):
                child = psutil.Process(pid)
                child.kill()
                child.wait(5)


#: :meth:`Starter.cpu_by_process`'s key for the processes that have ended.
REAPED = "(reaped)"


class Starter:
    """``start(name, *args)`` runs ``piezoviz *args`` on the code in ``code`` (``extra``: more
    environment), and keeps every process it started (:attr:`started`)."""

    def __init__(self, code: Path, extra: dict[str, str] | None = None) -> None:
        env = dict(os.environ, CI="1", PYTHONPATH=str(code), PYTHONUNBUFFERED="1", **(extra or {}))
        # As in an activated environment: `run --spawn` looks for the `rerun` viewer on PATH.
        env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
        self.env, self.code = env, code
        self.started: list[Proc] = []

    def __call__(self, name: str, *args: str) -> Proc:
        proc = Proc(name, [sys.executable, "-m", "piezoviz", *args], self.env, self.code)
        self.started.append(proc)
        return proc

    def cpu_by_process(self) -> dict[str, float]:
        """CPU time (s) of each running process started here, its descendants included, by
        name; under :data:`REAPED`, that of the processes that have ended and been waited
        for (``RUSAGE_CHILDREN``: only processes started here are)."""
        out: dict[str, float] = {}
        for proc in self.started:
            if proc.popen.returncode is not None:
                continue
            proc.remember_children()
            for pid in proc.tree:
                with contextlib.suppress(psutil.Error):
                    times = psutil.Process(pid).cpu_times()
                    out[proc.name] = out.get(proc.name, 0.0) + times.user + times.system
        reaped = resource.getrusage(resource.RUSAGE_CHILDREN)
        out[REAPED] = reaped.ru_utime + reaped.ru_stime
        return out

    def cpu_since(self, before: dict[str, float]) -> dict[str, float]:
        """CPU time (s) spent since :meth:`cpu_by_process` gave ``before``, by role: the first
        word of a process's name (``router``, ``board``, ``run``, ``monitor``, ``demo``).  The
        processes that ended meanwhile count under their role if they share one (the runs),
        else under ``ended``."""
        now = self.cpu_by_process()
        roles: dict[str, float] = {}
        for name, spent in now.items():
            if name != REAPED:
                role = name.split()[0]
                roles[role] = roles.get(role, 0.0) + spent - before.get(name, 0.0)
        ended = [name for name in before if name not in now]
        if ended:
            kinds = {name.split()[0] for name in ended}
            role = kinds.pop() if len(kinds) == 1 else "ended"
            spent = now[REAPED] - before[REAPED] - sum(before[name] for name in ended)
            roles[role] = roles.get(role, 0.0) + spent
        return roles


@contextlib.contextmanager
def processes(code: Path, extra: dict[str, str] | None = None) -> Iterator[Starter]:
    """A :class:`Starter` on the code in ``code``; every process it started is stopped at the
    end of the block."""
    start = Starter(code, extra)
    try:
        yield start
    finally:
        for proc in reversed(start.started):
            proc.stop()


# -- the board's step over time -------------------------------------------------------------
class BoardSteps:
    """The steps the boards report (acks and telemetry) as they are heard: per bench, the
    first time each new highest step was heard."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.heard: dict[str, tuple[list[float], list[int]]] = {}

    def take(self, bench: str, seq: int, at: float) -> None:
        with self._lock:
            times, seqs = self.heard.setdefault(bench, ([], []))
            if not seqs or seq > seqs[-1]:
                times.append(at)
                seqs.append(seq)

    def at(self, t: float) -> int:
        """The furthest step any board had reported at ``t`` (-1: none)."""
        import bisect

        best = -1
        with self._lock:
            for times, seqs in self.heard.values():
                i = bisect.bisect_right(times, t)
                if i:
                    best = max(best, seqs[i - 1])
        return best

    def reached(self, step: int) -> float | None:
        """When the first board reported ``step`` or beyond (None: none has yet)."""
        import bisect

        first: float | None = None
        with self._lock:
            for times, seqs in self.heard.values():
                i = bisect.bisect_left(seqs, step)
                if i < len(seqs):
                    first = times[i] if first is None else min(first, times[i])
        return first

    def per_board(self) -> str:
        """What each board reached: its last step reported, at how many a second."""
        with self._lock:
            reached = [
                (seqs[-1] + 1, (seqs[-1] + 1) / max(times[-1] - times[0], 1e-9))
                for times, seqs in self.heard.values()
                if len(seqs) > 1
            ]
        if len(reached) < 2:
            return ""
        steps, rates = zip(*reached, strict=True)
        return (f"{len(reached)} boards: {min(steps):,}-{max(steps):,} steps at "
                f"{min(rates):,.0f}-{max(rates):,.0f}/s")  # fmt: skip

    def started(self) -> float | None:
        with self._lock:
            starts = [times[0] for times, _ in self.heard.values() if times]
        return min(starts) if starts else None


@contextlib.contextmanager
def listening(endpoint: str, steps: BoardSteps) -> Iterator[None]:
    """Hear every bench on the router at ``endpoint`` (a monitor's view of the wire)."""
    from transports.messages import Ack, Telemetry
    from transports.zenoh import ZenohTransport

    done = threading.Event()
    with ZenohTransport("*", "monitor", mode="client", connect=[endpoint]) as ear:

        def listen() -> None:
            while not done.is_set():
                got = ear.recv_from(timeout=0.05)
                if got is not None and isinstance(got[1], (Ack, Telemetry)):
                    steps.take(got[0], got[1].seq, time.monotonic())

        thread = threading.Thread(target=listen, daemon=True)
        thread.start()
        try:
            yield
        finally:
            done.set()
            thread.join(5)


# -- the native viewer ----------------------------------------------------------------------
class NativeViewer:
    """``run --spawn``'s viewer window under Xvfb, read through rerun's viewer-control API
    (its time cursor, and screenshots of its window as it paints them).  Beside each, the
    X screen as a person would see it (``NNN-screen.png``), grabbed from the X server."""

    def __init__(self, client: Any, pid: int) -> None:
        self.client = client
        self.pid = pid
        self._until = float("inf")
        #: The X display the viewer is on (None: no grab of the screen beside its shots).
        self.display: str | None = None

    def _call(self, method: str, *args: Any, **kwargs: Any) -> Any:
        """A call of the client, asked again while it times out (each try gives up after
        15 s) until the deadline; RuntimeError past it."""
        while True:
            try:
                return getattr(self.client, method)(*args, **kwargs)
            except TimeoutError:
                if time.monotonic() > self._until:
                    raise RuntimeError(f"the viewer did not answer {method}") from None

    def cpu_s(self) -> float:
        """CPU time the viewer process has used so far (s)."""
        with contextlib.suppress(psutil.Error):
            times = psutil.Process(self.pid).cpu_times()
            return float(times.user + times.system)
        return 0.0

    @staticmethod
    def find(run: Proc, timeout_s: float) -> NativeViewer:
        """The viewer ``run`` spawned: its gRPC port, among its process tree's listeners."""
        from rerun.experimental import ViewerClient

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            run.remember_children()
            for pid in run.tree - {run.popen.pid}:
                with contextlib.suppress(psutil.Error):
                    for conn in psutil.Process(pid).net_connections(kind="tcp"):
                        if conn.status == psutil.CONN_LISTEN:
                            client = ViewerClient.connect(
                                f"rerun+http://127.0.0.1:{conn.laddr.port}/proxy"
                            )
                            with contextlib.suppress(Exception):
                                client.get_state()
                                print(f"  (the spawned viewer listens on {conn.laddr.ip})")
                                return NativeViewer(client, pid)
            time.sleep(0.5)
        raise RuntimeError(f"no spawned viewer answered in {timeout_s:.0f} s: {run.err[-5:]}")

    @contextlib.contextmanager
    def deadline(self, seconds: float) -> Iterator[None]:
        """The calls in the block give up ``seconds`` from now."""
        self._until = time.monotonic() + seconds
        try:
            yield
        finally:
            self._until = float("inf")

    def frame_gaps(self) -> list[float]:
        return []

    def cursor(self) -> Any:
        from browser_helpers import Cursor

        state = self._call("get_state")
        for rec in state.recordings:
            if rec.store_id == state.active_recording:
                return Cursor(rec.store_id, rec.current_timeline or "", rec.current_time)
        return None

    def screenshot(self, path: Path, timeout_s: float = 60.0) -> tuple[float, float]:
        before = time.monotonic()
        with self.deadline(timeout_s):
            path.write_bytes(self._call("take_screenshot"))
        after = time.monotonic()
        if self.display is not None:
            from PIL import ImageGrab

            screen = ImageGrab.grab(xdisplay=self.display)
            screen.save(path.with_name(f"{path.stem}-screen.png"))
        return before, after

    def capture(self, path: Path, timeout_s: float = 60.0) -> tuple[float, float]:
        """The viewer paints its screenshots itself: :meth:`screenshot`."""
        return self.screenshot(path, timeout_s)

    def drawing_frames(self, seconds: float) -> list[float]:
        """The time between screenshots taken one after another (ms): the viewer paints a
        frame for each."""
        gaps = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t = time.monotonic()
            self._call("take_screenshot", max_size=64)
            gaps.append((time.monotonic() - t) * 1000)
        return gaps


# -- one moment ----------------------------------------------------------------------------
@dataclass
class Moment:
    t: float  # s since the run's first step
    board: int
    shown: int | None
    lag_s: float | None
    answer_s: float
    shot_s: float | None  # the screen grabbed (DevTools' capture): what the screen shows now
    pw_s: float | None  # Playwright's screenshot after it (it waits on the page's thread)
    frames: list[float]
    cpu_s: float  # the viewer's CPU time since the last look
    load: str
    shot: Path | None = None
    ocr: str = ""


def look(
    page: ViewerPage | NativeViewer,
    steps: BoardSteps,
    t0: float,
    shot: Path | None,
    cpu0: float,
    playwright: bool = False,
) -> Moment:
    """What the viewer shows now, against the board's step now (``cpu0``: the viewer's CPU
    time at the last look; ``playwright``: a Playwright screenshot after the screen grab)."""
    with page.deadline(LOOK_DEADLINE_S):
        frames = page.frame_gaps()
        asked = time.monotonic()
        cursor = page.cursor()
        answered = time.monotonic()
    board = steps.at(asked)
    shown = cursor.time if cursor is not None else None
    lag: float | None = None
    if shown is not None:
        reached = steps.reached(shown + 1)  # the board's next step: when this one grew old
        lag = 0.0 if reached is None or reached > asked else asked - reached
    shot_s = pw_s = None
    if shot is not None:
        try:
            before, after = page.capture(shot, timeout_s=30)
            shot_s = after - before
            if playwright and isinstance(page, ViewerPage):
                before, after = page.screenshot(shot.with_name(f"{shot.stem}-pw.png"), 30)
                pw_s = after - before
        except (PlaywrightTimeout, RuntimeError):  # too busy for a screenshot: say so, go on
            shot = None
    cpu = page.cpu_s() - cpu0
    return Moment(
        asked - t0, board, shown, lag, answered - asked, shot_s, pw_s, frames, cpu, load(), shot
    )


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else float("nan")


# -- one case ------------------------------------------------------------------------------
@dataclass
class Outcome:
    case: str
    code: str
    moments: list[Moment]
    events: int
    run_s: float
    caught_up_s: float | None  # after the run's end, until the view showed its last step
    idle_frames: list[float]
    note: str = ""
    cpu_parts: dict[str, float] = field(default_factory=dict)  # the browser's, during the run
    #: The benches' own processes' CPU (s) by role, the machine's busy CPU (s) and the seconds
    #: both were measured over: the run, or until the page stopped answering.
    own_cpu: dict[str, float] = field(default_factory=dict)
    machine_cpu: float = 0.0
    measured_s: float = 0.0


def demo_last_step() -> int:
    """The last step of the demo's longest scenario (all share the ``step`` timeline)."""
    from piezoviz.scenarios import SCENARIOS
    from planner import ExplicitCurve, plan

    return max(
        len(plan(ExplicitCurve(s.expression, x0=s.x0, x_end=s.x_end), alpha_deg=s.alpha_deg,
                 ds=s.ds, actuators=3, direction=1))
        for s in SCENARIOS
    ) - 1  # fmt: skip


def start_sink(case: Case, start: Callable[..., Proc], endpoint: str, benches: list[str]) -> Proc:
    """What serves the viewer: the demo, a monitor of the bench(es), or the run itself (which
    waits for its board meanwhile)."""
    client = ["--mode", "client", "--connect", endpoint]
    if case.sink == "demo":
        return start("demo", "demo", "--serve-web", "--no-progress")
    if case.sink == "monitor":
        bench = "*" if case.benches > 1 else benches[0]
        return start("monitor", "monitor", "--bench", bench, *client, "--serve-web")
    sink = "--spawn" if case.sink == "spawn" else "--serve-web"
    return start("run", "run", "--bench", benches[0], "--board", "external", *client,
                 *case.path, "--board-timeout", "900", sink)  # fmt: skip


def start_runs(
    case: Case,
    start: Callable[..., Proc],
    endpoint: str,
    benches: list[str],
    sink: Proc,
    boards_up: Callable[[], None] | None = None,
) -> list[Proc]:
    """The boards and the runs (the sink itself, for the demo and ``run --serve-web``): each
    bench's run as soon as its board is ready, or (``boards_up``, called once every board is
    ready) every run after it."""
    client = ["--mode", "client", "--connect", endpoint]
    runs = [sink] if case.sink in ("demo", "run", "spawn") else []

    def run(bench: str) -> None:
        if case.sink == "monitor":
            runs.append(start(f"run {bench}", "run", "--bench", bench, "--board", "external",
                              *client, *case.path))  # fmt: skip

    for bench in benches if case.sink != "demo" else ():
        board = start(f"board {bench}", "board", "--bench", bench, *client, *case.pace)
        board.wait_for("ready", 60)
        if boards_up is None:
            run(bench)
    if boards_up is not None:
        boards_up()
        for bench in benches:
            run(bench)
    return runs


@dataclass
class Follow:
    """What following a run on the page gave."""

    moments: list[Moment] = field(default_factory=list)
    caught_up_s: float | None = None
    idle_frames: list[float] = field(default_factory=list)
    unresponsive: str = ""
    #: The browser's CPU during the run (s) by part (:meth:`ViewerPage.cpu_by_part`).
    cpu_parts: dict[str, float] = field(default_factory=dict)
    own_cpu: dict[str, float] = field(default_factory=dict)  # as :class:`Outcome`'s
    machine_cpu: float = 0.0
    measured_s: float = 0.0


def follow(
    page: ViewerPage | NativeViewer,
    steps: BoardSteps,
    start: Starter,
    runs: list[Proc],
    every: float,
    shots: Path,
    deadline: float,
    shot_every: int = 1,
    playwright: bool = False,
) -> Follow:
    """Look at the page every ``every`` s from the run's first step until the view shows its
    last (or :data:`CATCH_UP_S` after the run's end, or the case's ``deadline``), printing
    each look as it is taken; then the frame time of drawing only.  A screenshot is taken
    at every ``shot_every``-th look only (0: none): each is a frame the viewer must draw,
    several seconds long at this size in software, which the view then has to catch up
    (``playwright``: and Playwright's screenshot after it, more frames still)."""
    while steps.started() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    t0 = steps.started() or time.monotonic()
    out = Follow()
    cpu = page.cpu_s()
    parts = page.cpu_by_part() if isinstance(page, ViewerPage) else {}
    own, machine, began = start.cpu_by_process(), busy_cpu_s(), time.monotonic()

    def measured() -> None:  # the benches' own CPU and the machine's, over the same time
        if not out.measured_s:
            out.own_cpu = start.cpu_since(own)
            out.machine_cpu = busy_cpu_s() - machine
            out.measured_s = time.monotonic() - began

    next_at = time.monotonic()
    finished_at: float | None = None
    while time.monotonic() < deadline:
        time.sleep(max(0.0, next_at - time.monotonic()))
        next_at += every
        if finished_at is None and all(
            p.popen.poll() is not None or "serving the web viewer" in "".join(p.out) for p in runs
        ):
            finished_at = time.monotonic()
            measured()
            if isinstance(page, ViewerPage):
                after = page.cpu_by_part()
                out.cpu_parts = {k: after[k] - parts.get(k, 0.0) for k in after}
        try:
            k = len(out.moments)
            # Not at the first look: the viewer is still taking in the layout and the run's start.
            due = shot_every and k % shot_every == shot_every - 1
            shot = shots / f"{k:03d}.png" if due else None
            moment = look(page, steps, t0, shot, cpu, playwright)
            cpu += moment.cpu_s
        except (PlaywrightError, RuntimeError):  # killed: it did not answer in time
            measured()
            now = time.monotonic()
            out.unresponsive = (
                f"the page did not answer for {LOOK_DEADLINE_S:.0f} s at t = {now - t0:.0f} s "
                f"(board at #{steps.at(now)})"
            )
            break
        out.moments.append(moment)
        print(row(moment), flush=True)
        shown = -1 if moment.shown is None else moment.shown
        if finished_at is not None and shown >= steps.at(time.monotonic()):
            out.caught_up_s = time.monotonic() - finished_at
            try:
                with page.deadline(LOOK_DEADLINE_S):
                    out.idle_frames = page.drawing_frames(5.0)
            except (PlaywrightError, RuntimeError):  # the whole recording's frames: too slow
                out.unresponsive = f"no frame drawn within {LOOK_DEADLINE_S:.0f} s after the end"
            break
        if finished_at is not None and time.monotonic() - finished_at > CATCH_UP_S:
            break
    return out


def open_viewer(
    stack: contextlib.ExitStack,
    case: Case,
    sink: Proc,
    display: dict[str, str] | None,
    rasteriser: str,
    left: Callable[[], float],
) -> ViewerPage | NativeViewer:
    """The viewer of ``sink``, ready: a native one on ``display``, or the web viewer in
    Chromium (headless, or headed on an Xvfb of its own for ``rasteriser`` llvmpipe),
    started and settled: it has drawn what it was sent before the run (its first views
    take frames of seconds in software) and is idle, as a page a user has opened is."""
    if case.sink == "spawn":
        native = NativeViewer.find(sink, min(120, left()))
        assert display is not None
        native.display = display["DISPLAY"]
        fill_screen(native.display, VIEWPORT)  # the browser's page size, for the same frames
        return native
    url = sink.wait_for("web viewer:", min(120, left())).split()[-1]
    sink.remember_children()
    on = stack.enter_context(xvfb(SCREEN))["DISPLAY"] if rasteriser == "llvmpipe" else None
    page = stack.enter_context(viewer_page(url, timeout_s=left(), display=on))
    page.wait_started(left())
    settled = page.wait_settled(left())
    print(f"  the page settled {settled:.1f} s after the viewer started", flush=True)
    return page


def run_case(
    case: Case,
    code: Path,
    label: str,
    every: float,
    work: Path,
    budget_s: float,
    shot_every: int = 1,
    rasteriser: str = "swiftshader",
    playwright: bool = False,
    boards_first: bool = False,
) -> Outcome:
    """One case on the code in ``code``: the page loaded first, then the run (for a
    ``run --serve-web``: the run waiting for its board, the page, then the board; with
    ``boards_first``, every board up and the page settled again before any run starts);
    within ``budget_s`` (what is not done by then is reported as such)."""
    deadline = time.monotonic() + budget_s

    def left() -> float:
        return max(deadline - time.monotonic(), 1.0)

    print(f"\n{case.name} [{label}]: starting (load {load()})", flush=True)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    benches = [f"live-{case.name}-{k}" for k in range(case.benches)]
    steps = BoardSteps()
    shots = work / f"{case.name}-{label.replace('/', '_')}"
    shots.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        display = stack.enter_context(xvfb(VIEWPORT)) if case.sink == "spawn" else None
        start = stack.enter_context(processes(code, display))
        if case.sink != "demo":
            start("router", "router", "--listen", endpoint)
            wait_for_port(port, 30)
            stack.enter_context(listening(endpoint, steps))
        sink = start_sink(case, start, endpoint, benches)
        page = open_viewer(stack, case, sink, display, rasteriser, left)
        print(f"  viewer ready after {budget_s - left():.0f} s (load {load()})", flush=True)
        print(HEADER, flush=True)

        def boards_up() -> None:
            if isinstance(page, ViewerPage):
                settled = page.wait_settled(left())
                print(f"  every board up; the page settled {settled:.1f} s after", flush=True)

        runs = start_runs(case, start, endpoint, benches, sink, boards_up if boards_first else None)
        if case.sink == "demo":  # its boards are in its process: it has executed every step
            sink.wait_for("serving the web viewer", left())  # of its plans once it serves
            steps.take("demo", demo_last_step(), time.monotonic())
        seen = follow(page, steps, start, runs, every, shots, deadline, shot_every, playwright)
        if isinstance(page, ViewerPage) and not seen.unresponsive:  # asked last: a context
            print(f"  drawn by {page.renderer()}", flush=True)  # of its own in the page
        t0 = steps.started() or 0.0
        events = steps.at(time.monotonic()) + 1
        run_s = (steps.reached(events - 1) or time.monotonic()) - t0
        failed = [p.name for p in runs if p.popen.poll() not in (None, 0)]
        notes = [f"FAILED: {', '.join(failed)}"] if failed else []
        if steps.per_board():
            notes.append(steps.per_board())
    for moment in seen.moments:  # after the case: tesseract takes no CPU from the viewer meanwhile
        if moment.shot is not None:
            panel = ocr_time_panel(moment.shot)
            step = f"#{panel.step}" if panel.step is not None else "-"
            badge = f"{panel.latency_s:.1f} s" if panel.latency_s is not None else "-"
            moment.ocr = f"{step} {badge}"
    return Outcome(
        case.name,
        label,
        seen.moments,
        events,
        run_s,
        seen.caught_up_s,
        seen.idle_frames,
        "; ".join([*notes, seen.unresponsive] if seen.unresponsive else notes),
        seen.cpu_parts,
        seen.own_cpu,
        seen.machine_cpu,
        seen.measured_s,
    )


HEADER = (f"  {'t (s)':>6} {'board':>8} {'shown':>8} {'lag (s)':>8} {'answer':>7} "
          f"{'shot':>6} {'pw':>5} {'frame p50/max (ms)':>19} {'cpu':>5}  "
          f"{'ocr: step, badge':<22} load")  # fmt: skip


def row(m: Moment) -> str:
    """One look, as a line of the case's table."""
    shown = f"#{m.shown}" if m.shown is not None else "-"
    lag = f"{m.lag_s:.1f}" if m.lag_s is not None else "-"
    shot = f"{m.shot_s:.1f}" if m.shot_s is not None else "none"
    pw = f"{m.pw_s:.1f}" if m.pw_s is not None else "-"
    frames = (f"{statistics.median(m.frames):.0f}/{max(m.frames):.0f}"
              if m.frames else "no frame")  # fmt: skip
    return (f"  {m.t:6.1f} {m.board:8d} {shown:>8} {lag:>8} {m.answer_s:6.2f}s {shot:>6} "
            f"{pw:>5} {frames:>19} {m.cpu_s:5.1f}  {m.ocr or '(later)':<22} {m.load}")  # fmt: skip


def run_lags(out: Outcome) -> tuple[list[float], int]:
    """The lags of the looks taken during the run, and where its second half starts."""
    lags = [m.lag_s for m in out.moments if m.lag_s is not None and m.t <= out.run_s]
    return lags, len(lags) // 2


def summary_row(out: Outcome) -> str:
    """One line of the closing summary: a case on one code."""
    lags, half = run_lags(out)
    rate = f"{out.events / out.run_s:,.0f}" if out.run_s > 1 else "-"  # the demo's: unseen
    # Each look's median frame (a look's frames since the last: many short ones before a run).
    frames = [statistics.median(m.frames) for m in out.moments if m.t <= out.run_s and m.frames]
    loads = [float(m.load.split()[0]) for m in out.moments]

    def s(value: float | None) -> str:
        return "-" if value is None else f"{value:.1f}"

    load_range = f"{min(loads):.1f}-{max(loads):.1f}" if loads else "-"
    caught = s(out.caught_up_s) if out.caught_up_s is not None else f">{CATCH_UP_S:.0f}"
    frame = f"{statistics.median(frames) / 1000:.1f}" if frames else "-"
    worst = s(max(lags)) if lags else "-"
    first = s(max(lags[:half] or lags)) if lags else "-"
    second = s(max(lags[half:])) if lags else "-"
    return (f"  {out.case:<14} {out.code:<8} {rate:>8} {len(lags):>5} {worst:>6} {first:>7} "
            f"{second:>7} {caught:>7} {frame:>6}  {load_range}"
            f"{'  ' + out.note if out.note else ''}")  # fmt: skip


SUMMARY_HEADER = (
    "  case           code     events/s looks    max 1st half 2nd half  caught  frame  load\n"
    "  (lag of the view behind the board during the run, s; caught up after its end, s;\n"
    "   frame: median of the looks' median frames during the run, s; load: 1-minute, least-most)"
)


def report(out: Outcome, held: Priority | None) -> None:
    """The case's table again, with what tesseract read on each screenshot, and its summary."""
    rate = out.events / max(out.run_s, 1e-9)
    note = f" {out.note}" if out.note else ""
    print(f"{out.case} [{out.code}]: {out.events:,} steps in {out.run_s:.1f} s ({rate:,.0f}/s)"
          f"{note}")  # fmt: skip
    print(f"  priority: {held.describe() if held else 'nice 0'}")
    print(HEADER)
    for m in out.moments:
        print(row(m))
    lags, half = run_lags(out)
    if lags:
        print(
            f"  lag during the run: max {max(lags):.1f} s; first half max "
            f"{max(lags[:half] or lags):.1f} s, second half max {max(lags[half:]):.1f} s"
        )
    caught = (f"{out.caught_up_s:.1f} s" if out.caught_up_s is not None
              else f"not within {CATCH_UP_S:.0f} s")  # fmt: skip
    idle = (f"p50 {statistics.median(out.idle_frames):.0f} ms, p95 "
            f"{percentile(out.idle_frames, 0.95):.0f} ms" if out.idle_frames else "-")  # fmt: skip
    print(
        f"  caught up {caught} after the run's end; frame time drawing only (the pointer "
        f"moving over the views, nothing arriving) at the end: {idle}"
    )
    if total := sum(out.cpu_parts.values()):
        parts = ", ".join(f"{k} {v:.1f} s ({v / total:.0%})" for k, v in out.cpu_parts.items())
        print(f"  the browser's CPU during the run: {total:.1f} s: {parts}")
    if out.measured_s:
        cores = os.cpu_count() or 1
        own = sum(out.own_cpu.values())
        roles = ", ".join(f"{k} {v:.1f} s" for k, v in out.own_cpu.items())
        print(
            f"  the benches' own processes over {out.measured_s:.0f} s: {own:.1f} s of CPU "
            f"({own / out.measured_s:.2f} of the {cores} cores; {roles}); the machine "
            f"busy {out.machine_cpu / out.measured_s:.2f} of {cores} cores"
        )


@contextlib.contextmanager
def checkout(rev: str) -> Iterator[Path]:
    """The code of git revision ``rev`` in a temporary worktree (removed at the end)."""
    with tempfile.TemporaryDirectory(prefix="piezoviz-baseline-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev],
                       check=True, capture_output=True)  # fmt: skip
        try:
            yield tree
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                           check=False, capture_output=True)  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--case", action="append", choices=[c.name for c in CASES])
    parser.add_argument("--baseline", metavar="REV", help="also run every case on REV's code")
    parser.add_argument("--repeat", type=int, default=1, help="run each case N times")
    parser.add_argument("--every", type=float, default=5.0, help="seconds between two looks")
    parser.add_argument(
        "--shot-every",
        type=int,
        default=SHOT_EVERY,
        metavar="N",
        help=f"a screenshot (for OCR) at every N-th look only (default {SHOT_EVERY}; 0: none)",
    )
    parser.add_argument(
        "--playwright",
        action="store_true",
        help="after each screen grab, a Playwright screenshot too (pw): it costs the page "
        "more frames, which the view then has to catch up",
    )
    parser.add_argument(
        "--boards-first",
        action="store_true",
        help="start every board, and let the page settle (a monitor lays out each bench it "
        "hears), before any run; by default each run starts as soon as its board is ready",
    )
    parser.add_argument("--keep", type=Path, help="keep the screenshots in this folder")
    parser.add_argument(
        "--budget",
        type=float,
        default=CASE_BUDGET_S,
        help=f"the longest one case may take, s (default {CASE_BUDGET_S:.0f})",
    )
    parser.add_argument(
        "--nice",
        type=int,
        default=HIGH,
        help=f"the priority of the benchmark and every process it starts (default {HIGH}; "
        "0: as the machine's other work)",
    )
    parser.add_argument(
        "--rasteriser",
        choices=("swiftshader", "llvmpipe"),
        default="swiftshader",
        help="the browser's software rasteriser: headless Chromium's SwiftShader (default), "
        "or Mesa's llvmpipe (a headed Chromium under Xvfb, WebGL through ANGLE on GL)",
    )
    parser.add_argument(
        "--code", type=Path, default=ROOT, help="run the cases on the code in this folder"
    )
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # finally blocks stop everything
    chosen = [c for c in CASES if not args.case or c.name in args.case]
    print(f"command: python benchmarks/{Path(__file__).name} {' '.join(sys.argv[1:])}".rstrip())
    if missing := native_viewer_missing():
        for case in (c for c in chosen if c.sink == "spawn"):
            print(f"{case.name}: skipped: {missing}")
        chosen = [c for c in chosen if c.sink != "spawn"]
    print(f"load at start: {load()}; chromium {VIEW}, software rendering ({args.rasteriser})")
    outcomes: list[Outcome] = []
    with contextlib.ExitStack() as stack:
        held = stack.enter_context(priority(args.nice, include_self=True)) if args.nice else None
        print(f"priority: {held.describe() if held else 'as the machine (nice 0)'}")
        work = args.keep or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        codes = [("this" if args.code == ROOT else str(args.code), args.code)]
        if args.baseline:
            codes.append((args.baseline, stack.enter_context(checkout(args.baseline))))
        for case in chosen:
            for _ in range(args.repeat):
                for label, code in codes:
                    try:
                        outcome = run_case(
                            case,
                            code,
                            label,
                            args.every,
                            work,
                            args.budget,
                            args.shot_every,
                            args.rasteriser,
                            args.playwright,
                            args.boards_first,
                        )
                    except (RuntimeError, AssertionError) as exc:
                        print(f"\n{case.name} [{label}]: FAILED: {exc}")
                        continue
                    report(outcome, held)
                    outcomes.append(outcome)
    print("\nsummary")
    print(SUMMARY_HEADER)
    for outcome in outcomes:
        print(summary_row(outcome))
    return 0


VIEW = "1600x900"

if __name__ == "__main__":
    sys.exit(main())
