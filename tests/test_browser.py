"""A real browser: rerun's web viewer, served on 127.0.0.1, shows a demo recording.

Debian's Chromium, driven through Playwright (headless, no sandbox, no GPU,
no background networking), renders the viewer through WebGL2 (SwiftShader).
The test waits for the viewer to load and draw, takes a screenshot, and checks
that the recording's own colours are on screen: the planned points (amber)
and the measured path (cyan) — not a blank page, a loading screen or an error.
Set ``PIEZOVIZ_UPDATE_SCREENSHOT=1`` to also write it to ``docs/screenshot.png``.

These tests measure the viewer, not the machine: every process a test of this module
starts (rerun's server, Chromium, the boards and monitors it watches) runs at a high
priority (``priority_helpers``), ahead of what else shares the cores, and a screenshot is
asked for only once the viewer has started (until then the page's one thread compiles the
viewer and answers nothing), with the time left of its deadline.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import numpy as np
import psutil
import pytest
from browser_helpers import CHROMIUM, VIEWPORT, ViewerPage, viewer_page
from priority_helpers import Priority, priority
from viz_helpers import piezoviz

from piezoviz.ports import LOOPBACK, wait_for_port
from piezoviz.viz import scene
from piezoviz.viz.sinks import WebServer

#: The longest the viewer may take to stream the recording and draw (s): a deadline, not a
#: wait (the screenshot is taken again until the recording is on it).
DRAW_DEADLINE_S = 90.0
#: The longest the page may take to load and start the viewer (s): compiling its wasm takes
#: tens of seconds of CPU, more when the machine's other work shares the cores.
LOAD_DEADLINE_S = 180.0
#: The page of the tests that look at a picture, not at the issue's screen: a software
#: rasteriser's frame costs in proportion to its pixels (the paced test keeps 1600 × 900).
SMALL_VIEWPORT = (1024, 576)
#: How often a screenshot is taken again while waiting for the viewer to draw (ms).
POLL_MS = 1000
DOCS = Path(__file__).resolve().parent.parent / "docs" / "screenshot.png"

#: One worker runs every browser test (the rerun viewer, the lab page, the native viewer),
#: one at a time: each runs a software-rendered viewer at high priority, and two at once
#: would starve each other and the rest of the suite.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("browser")]


#: The browser tests' processes' nice: ahead of the rest of the suite, without taking it all.
SUITE_NICE = -5


@pytest.fixture(scope="module", autouse=True)
def viewer_priority() -> Iterator[Priority]:
    """Every process the module's tests start, at a higher priority (see the module doc):
    :data:`SUITE_NICE`, not the benchmark's, since the suite's other workers run processes
    that keep leases and ack timeouts, and a viewer at -15 starved them."""
    with priority(SUITE_NICE) as held:
        yield held


@pytest.fixture(scope="session")
def chromium() -> Path:
    """Debian's Chromium (installed by ``.ci/system-packages``, never by a test)."""
    if not CHROMIUM.exists():
        pytest.skip(f"needs {CHROMIUM}: apt-get install chromium (.ci/system-packages)")
    return CHROMIUM


@pytest.fixture(scope="module")
def server() -> Iterator[WebServer]:
    """One viewer server for the tests that only look at it, holding the demo recording.

    The demo streams to it, as ``--serve-web`` commands do, rather than the server reading
    a file: ``rerun --serve-web FILE`` keeps a core busy for as long as it serves the file,
    which the other tests (and the browser) would share."""
    with WebServer() as srv:
        done = piezoviz("demo", "--scenario", "table1", "--scenario", "fig5",
                        "--rerun-connect", srv.grpc_url, "--no-progress")  # fmt: skip
        assert done.returncode == 0, done.stderr
        yield srv


def _near(pixels: np.ndarray, color: tuple[int, int, int, int], tol: int = 40) -> int:
    diff = np.abs(pixels[..., :3].astype(int) - np.array(color[:3]))
    return int(np.count_nonzero(np.all(diff <= tol, axis=-1)))


def _pixels(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGBA"))


def _recording_drawn(pixels: np.ndarray) -> bool:
    """Whether the demo recording's planned points and measured path are on screen."""
    return _near(pixels, scene.PLAN_COLOR) > 30 and _near(pixels, scene.BOARD_COLOR) > 100


def test_the_served_viewer_binds_loopback_only(server: WebServer) -> None:
    # The `rerun` script may run the viewer's binary as a child: look at the whole tree.
    root = psutil.Process(server.pid)
    ports = {
        c.laddr.port: c.laddr.ip
        for proc in [root, *root.children(recursive=True)]
        for c in proc.net_connections(kind="tcp")
        if c.status == psutil.CONN_LISTEN
    }
    assert ports.get(server.grpc_port) == LOOPBACK
    assert ports.get(server.web_port) == LOOPBACK
    assert set(ports.values()) == {LOOPBACK}


@contextmanager
def _started(url: str, viewport: tuple[int, int]) -> Iterator[ViewerPage]:
    """The viewer at ``url`` in headless Chromium, once it has started (within the load
    deadline)."""
    import time

    deadline = time.monotonic() + LOAD_DEADLINE_S
    with viewer_page(url, viewport=viewport, timeout_s=LOAD_DEADLINE_S) as page:
        page.wait_started(max(deadline - time.monotonic(), 1.0))
        yield page


def _shot(page: ViewerPage, path: Path, deadline: float) -> tuple[float, float]:
    """A screenshot with the time left until ``deadline`` (monotonic s): (asked, came)."""
    import time

    return page.screenshot(path, timeout_s=max(deadline - time.monotonic(), 1.0))


def test_headless_chromium_shows_the_recording(
    chromium: Path, server: WebServer, tmp_path: Path
) -> None:
    import time

    shot = tmp_path / "screenshot.png"
    update = bool(os.environ.get("PIEZOVIZ_UPDATE_SCREENSHOT"))
    with _started(server.url, VIEWPORT if update else SMALL_VIEWPORT) as page:
        deadline = time.monotonic() + DRAW_DEADLINE_S
        while True:  # until the viewer has drawn the recording, or the deadline
            _shot(page, shot, deadline)
            if _recording_drawn(_pixels(shot)) or time.monotonic() > deadline:
                break
            page.page.wait_for_timeout(POLL_MS)
        console = list(page.console)
    pixels = _pixels(shot)
    assert pixels.std() > 20, "a blank page"
    assert len(np.unique(pixels.reshape(-1, 4), axis=0)) > 200, "a nearly uniform page"
    assert _near(pixels, scene.PLAN_COLOR) > 30, "the planned points are not drawn"
    assert _near(pixels, scene.BOARD_COLOR) > 100, "the measured path is not drawn"
    assert not [m for m in console if "panicked" in m], console
    assert any("Starting app" in m for m in console), "the viewer did not start"
    if update:
        DOCS.parent.mkdir(exist_ok=True)
        shutil.copyfile(shot, DOCS)


def test_demo_serve_web_serves_on_loopback_until_interrupted() -> None:
    import signal
    import sys
    import urllib.request

    from viz_helpers import ENV

    proc = subprocess.Popen(
        [sys.executable, "-m", "piezoviz", "demo", "--serve-web", "--scenario", "table1",
         "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        # A background job of a non-interactive shell ignores SIGINT: give it its default.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509
    )  # fmt: skip
    servers: list[psutil.Process] = []
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("web viewer: http://127.0.0.1:"), line
        url = line.split()[-1]
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200
        servers = psutil.Process(proc.pid).children(recursive=True)
        assert servers, "no rerun server process"
        assert "serving the web viewer" in proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
        left = [p for p in servers if _alive(p)]
        for server in left:  # judged below; a failed test leaves no rerun server behind
            server.kill()
        psutil.wait_procs(left, timeout=10)
    assert proc.returncode == 0, err
    assert "19 acknowledged" in out
    assert not left, f"the rerun server outlived the demo: {left}"


def _alive(process: psutil.Process) -> bool:
    try:
        return bool(process.is_running() and process.status() != psutil.STATUS_ZOMBIE)
    except psutil.NoSuchProcess:
        return False


# -- a live run: the robot drawn where the board is --------------------------------------
#: The paced run: y = x² by Δs = 0.5 (a robot large on the screen) on a board moving
#: 1 unit/s: a move in half a second.  The run is halted at each moment judged, until the
#: view has caught up with the board, and resumed: a viewer tens of seconds behind under
#: the suite's load still shows the robot mid-run (the paced test below follows a board at
#: its nominal pace without halts).
LIVE_RUN = ["--curve", "x**2", "--x0", "-2", "--x-end", "2", "--alpha", "120", "--ds", "0.5"]
LIVE_PACE = ["--speed", "90", "1"]
#: The robot as the monitor draws it on that run's curve (y = x² over [-2, 2], Δs 0.5).
LIVE_ROBOT = scene.RobotShape.for_path(np.array([-2.0, 2.0]), np.array([0.0, 4.0]), 0.5)
#: How far (events: a turn and a move are two) the robot drawn may be from the board.
FEW_STEPS = 6


class PoseLog:
    """The board's reported poses (acks and telemetry) as they arrive: (time, seq, x, y), and
    its heartbeats saying it stands stopped."""

    def __init__(self) -> None:
        import threading

        self.rows: list[tuple[float, int, float, float]] = []
        self.stops: list[tuple[float, int]] = []  # (time, seq) of the board's stopped heartbeats
        self._lock = threading.Lock()

    def take(self, msg: object) -> None:
        import time

        from transports.messages import Ack, Heartbeat, Telemetry
        from transports.protocol import Role, Status

        if isinstance(msg, (Ack, Telemetry)):
            with self._lock:
                self.rows.append((time.monotonic(), msg.seq, msg.x, msg.y))
        elif isinstance(msg, Heartbeat) and msg.role is Role.BOARD and msg.status is Status.STOPPED:
            with self._lock:
                self.stops.append((time.monotonic(), msg.seq))

    def stopped_since(self, t: float) -> int | None:
        """The step after which the board said it stands stopped, in a heartbeat heard after
        ``t`` (None: none yet)."""
        with self._lock:
            return next((seq for at, seq in self.stops if at > t), None)

    def at(self, t: float) -> tuple[int, float, float]:
        """(seq, x, y) last reported at or before ``t``."""
        with self._lock:
            before = [r for r in self.rows if r[0] <= t]
        _, seq, x, y = before[-1]
        return seq, x, y

    def seq_near_x(self, x: float) -> int:
        """The seq whose reported pose is nearest in x (x grows along y = x²)."""
        with self._lock:
            rows = list(self.rows)
        return min(rows, key=lambda r: abs(r[2] - x))[1]

    def top(self) -> int:
        with self._lock:
            return max((r[1] for r in self.rows), default=-1)


def _mask(pixels: np.ndarray, color: tuple[int, ...], tol: int) -> np.ndarray:
    diff = np.abs(pixels[..., :3].astype(int) - np.array(color[:3]))
    near: np.ndarray = np.all(diff <= tol, axis=-1)
    return near


class LiveScene(NamedTuple):
    """What a screenshot of the live view shows, in the board's step numbers."""

    robot: np.ndarray  # the robot's pixel (x, y)
    drawn: int  # the step whose reported pose is where the robot is drawn
    newest: int  # the step of the newest measured point drawn (the viewer's data)
    lo: int  # the board's step when the screenshot began ...
    hi: int  # ... and when it ended


def _live_scene(
    pixels: np.ndarray, poses: PoseLog, before: float, after: float
) -> LiveScene | None:
    """The live scene on a screenshot taken from ``before`` to ``after`` (None: not drawn
    yet).  The newest point is the rightmost (x grows along y = x²)."""
    try:
        robot, centres = _scene_pixels(pixels)
    except AssertionError:
        return None
    drawn = poses.seq_near_x(_bench_x(centres, robot[0]))
    newest = poses.seq_near_x(_bench_x(centres, float(centres[:, 0].max())))
    return LiveScene(robot, drawn, newest, poses.at(before)[0], poses.at(after)[0])


def _scene_pixels(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The robot's pixel (x, y), and the pixel centres of the points of the path behind.

    Only the left part of the page (the plane view) is searched: the time series
    on the right use the same colours.  The robot is its ring and cylinders near
    the points.
    """
    from scipy import ndimage

    h, w = pixels.shape[:2]
    view = np.zeros((h, w), dtype=bool)
    view[int(0.07 * h) : int(0.78 * h), int(0.17 * w) : int(0.52 * w)] = True
    # The planned point (amber) and the measured pose over it (cyan): one disc per move.
    # (Not the A3 arrow, (250, 190, 40), nor the A2 one, (60, 160, 255).)
    dots = view & (_mask(pixels, scene.PLAN_COLOR, 20) | _mask(pixels, scene.BOARD_COLOR, 45))
    labels, count = ndimage.label(dots)
    sizes = ndimage.sum(dots, labels, range(1, count + 1))
    keep = [i + 1 for i, size in enumerate(sizes) if size >= 4]
    assert len(keep) >= 4, "the planned points and the measured path are not drawn"
    centres = np.array(ndimage.center_of_mass(dots, labels, keep))[:, ::-1]  # (x, y)
    x0, y0 = centres.min(axis=0)
    x1, y1 = centres.max(axis=0)
    margin = int(0.25 * max(x1 - x0, y1 - y0))
    near = np.zeros_like(view)
    near[
        max(int(y0) - margin, 0) : int(y1) + margin, max(int(x0) - margin, 0) : int(x1) + margin
    ] = True
    # Light grey is also the colour of the viewer's text and of the anti-aliased edges of
    # the curve: the robot is found by its shape, its ring's two circles at their radii
    # in pixels (the plane's scale from the points drawn, as in `_bench_x`).
    ring = near & view & _mask(pixels, scene.RING_COLOR, 12)
    radius = LIVE_ROBOT.radius * -1 / np.polyfit(centres[:, 0], centres[:, 1], 2)[0]
    assert 4 <= radius <= 200, f"the plane is drawn at an unexpected scale ({radius:.1f} px)"
    reach = int(np.ceil(radius)) + 2
    dy, dx = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    distance = np.hypot(dx, dy)
    kernel = (np.abs(distance - radius) <= 1.5) | (np.abs(distance - 0.55 * radius) <= 1.5)
    # Scored only around the ring's pixels (all of them within reach): the same scores,
    # and the same first best, as over the whole page, for a fraction of the work.
    ys, xs = np.nonzero(ring)
    assert len(ys) > 0, "the robot is not drawn"
    top, left = max(int(ys.min()) - reach, 0), max(int(xs.min()) - reach, 0)
    box = ring[top : int(ys.max()) + reach + 1, left : int(xs.max()) + reach + 1]
    score = ndimage.correlate(box.astype(float), kernel.astype(float), mode="constant")
    y, x = np.unravel_index(int(np.argmax(score)), score.shape)
    assert score[y, x] >= 0.3 * kernel.sum(), "the robot is not drawn"
    return np.array([float(left + x), float(top + y)]), centres


def _bench_x(centres: np.ndarray, px: float) -> float:
    """The bench's x at pixel column ``px``, from the points of y = x² drawn.

    The plane is drawn to one scale s, y up: a point (x, x²) is at pixel
    (px0 + s·x, py0 − s·x²), so the points' pixels lie on py = py0 − (px − px0)²/s:
    a parabola fitted through them gives px0 and s whatever the zoom.
    """
    a, b, _c = np.polyfit(centres[:, 0], centres[:, 1], 2)
    px0, scale = -b / (2 * a), -1 / a
    return float((px - px0) / scale)


@contextmanager
def _processes() -> Iterator[Callable[..., subprocess.Popen[str]]]:
    """``start(*argv)`` runs ``piezoviz *argv`` (its output piped) in a session of its own, so
    that the module's priority reaches its scheduling group too (the test's own session is
    left as it is: pytest's other workers share it); every process started is ended when the
    block ends."""
    import sys

    from viz_helpers import ENV

    procs: list[subprocess.Popen[str]] = []

    def start(*argv: str) -> subprocess.Popen[str]:
        proc = subprocess.Popen(
            [sys.executable, "-m", "piezoviz", *argv], stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True,
        )  # fmt: skip
        procs.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate(timeout=10)


def _watched_board(
    start: Callable[..., subprocess.Popen[str]], port: int, client: list[str], pace: list[str]
) -> str:
    """A router on ``port``, a board at ``pace`` and `piezoviz monitor --serve-web`, all on the
    bench of ``client``; returns the web viewer's address."""
    start("router", "--listen", f"tcp/127.0.0.1:{port}")
    wait_for_port(port, 20.0)
    board = start("board", *client, *pace)
    assert board.stdout is not None
    assert "ready" in board.stdout.readline()
    monitor = start("monitor", *client, "--serve-web")
    assert monitor.stdout is not None
    url = monitor.stdout.readline().split()[-1]
    assert url.startswith("http://127.0.0.1:"), url
    assert "monitoring" in monitor.stdout.readline()
    return url


def _halted_at(run: subprocess.Popen[str], poses: PoseLog, step: float) -> int:
    """Once the board has reported ``step``, the planner ``run`` interrupted (SIGTERM): the
    board halts at its next step boundary.  Returns the step it stopped at, as the board
    says it (the planner waits only about a step for that answer before it exits)."""
    import signal
    import time

    deadline = time.monotonic() + DRAW_DEADLINE_S
    while poses.top() < step:
        assert run.poll() is None, f"the run ended before step {step:.0f}: {run.communicate()}"
        assert time.monotonic() < deadline, f"the board did not reach step {step:.0f}"
        time.sleep(0.05)
    interrupted = time.monotonic()
    run.send_signal(signal.SIGTERM)
    _out, err = run.communicate(timeout=60)
    assert run.returncode == 130, err
    while (halted := poses.stopped_since(interrupted)) is None:
        assert time.monotonic() < deadline, f"the board did not say it stopped: {err}"
        time.sleep(0.05)
    return halted


def _caught_up(page: ViewerPage, poses: PoseLog, step: int, shot: Path) -> float:
    """Screenshots of the view of a board halted after ``step`` until one shows the scene
    with the newest measured point drawn within a few steps of it; returns how long the
    viewer took (s) from the board's halt: the browser's ingest, not asserted."""
    import time

    started = time.monotonic()
    deadline = started + DRAW_DEADLINE_S
    # Until the viewer's own cursor (the step its time panel shows) is at the halt ...
    while (shown := page.cursor()) is None or (shown.time or -1) < step:
        assert time.monotonic() < deadline, (
            f"the view did not reach step {step} within {DRAW_DEADLINE_S:.0f} s "
            f"(it shows {shown}; the board is at #{poses.top()})"
        )
        page.page.wait_for_timeout(200)
    # ... and its picture too: drawing lags the cursor by a frame or more.
    while True:
        before, after = _shot(page, shot, deadline)
        seen = _live_scene(_pixels(shot), poses, before, after)
        if seen is not None and seen.newest >= step - FEW_STEPS:
            return after - started
        assert after < deadline, f"{shot.name}: the view did not draw step {step} ({seen})"
        page.page.wait_for_timeout(POLL_MS)


def test_the_live_view_draws_the_robot_where_the_board_is(chromium: Path, tmp_path: Path) -> None:
    """A paced run watched by `piezoviz monitor --serve-web` in headless Chromium: at two
    moments the robot drawn is within a few steps of the newest measured point the viewer
    draws and never ahead of the board's reported pose, and the two screenshots differ
    where it moved.  At each moment the run is interrupted (the board halts at a step
    boundary) until the view shows that step, then resumed: how long the viewer took to
    catch up is printed — that is the browser's ingest (seconds with a software rasteriser
    on a loaded machine), waited for, not asserted."""
    import threading

    from piezoviz.ports import free_port
    from planner import ExplicitCurve, plan
    from transports.zenoh import ZenohTransport

    planned = plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=0.5)
    n = len(planned)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    client = ["--bench", "live", "--mode", "client", "--connect", endpoint]
    poses = PoseLog()
    done = threading.Event()
    shots: list[tuple[Path, int, float]] = []  # (screenshot, the step halted at, catch-up s)
    with _processes() as start:
        url = _watched_board(start, port, client, LIVE_PACE)
        with (
            ZenohTransport("live", "monitor", mode="client", connect=[endpoint]) as ear,
            _started(url, SMALL_VIEWPORT) as page,
        ):

            def listen() -> None:
                while not done.is_set():
                    got = ear.recv(timeout=0.05)
                    if got is not None:
                        poses.take(got)

            listener = threading.Thread(target=listen, daemon=True)
            listener.start()
            try:
                resume: list[str] = []
                for fraction in (0.5, 0.8):  # enough of the parabola drawn for its scale
                    run = start("run", "--board", "external", *resume, *LIVE_RUN, *client)
                    halted = _halted_at(run, poses, fraction * n)
                    shot = tmp_path / f"live{fraction}.png"
                    shots.append((shot, halted, _caught_up(page, poses, halted, shot)))
                    resume = ["--resume"]
                run = start("run", "--board", "external", *resume, *LIVE_RUN, *client)
                _out, err = run.communicate(timeout=120)
                assert run.returncode == 0, err
            finally:
                done.set()
                listener.join(timeout=5)
    drawn = []
    for shot, halted, took in shots:
        pixels = _pixels(shot)
        reached = next(t for t, seq, _x, _y in poses.rows if seq >= halted)
        seen = _live_scene(pixels, poses, reached, reached)
        assert seen is not None, f"{shot.name}: the viewer has not drawn the live scene"
        print(f"{shot.name}: the board halted at #{halted}, the robot drawn at #{seen.drawn}, "
              f"the newest measured point drawn #{seen.newest} (the view took {took:.1f} s "
              "to catch up)")  # fmt: skip
        # The robot is where the newest data the viewer holds puts the board: the acked pose,
        # not the plan's (main drew it at the plan's end) and never ahead of the board.
        assert abs(seen.drawn - seen.newest) <= FEW_STEPS, seen
        assert seen.drawn <= halted + FEW_STEPS, seen
        drawn.append((pixels, seen.robot))
    (first, at1), (second, at2) = drawn
    assert np.linalg.norm(at2 - at1) > 20, "the robot did not move on screen"
    changed = np.any(first[..., :3] != second[..., :3], axis=-1)
    for at in (at1, at2):  # where it stood, and where it stands: the pictures differ
        x, y = int(at[0]), int(at[1])
        assert changed[y - 15 : y + 15, x - 15 : x + 15].mean() > 0.05
    if os.environ.get("PIEZOVIZ_UPDATE_SCREENSHOT"):
        shutil.copyfile(shots[0][0], DOCS.with_name("screenshot-live.png"))


# -- a live run at the board's own pace: the view keeps up ------------------------------------
#: y = sin(x) by Δs = 0.05 on a board at its nominal pace (90 °/s, 10 units/s): ~20 s,
#: ~2,100 events (~100 a second: a move every ~20 ms).
PACED_RUN = ["--curve", "sin(x)", "--x0", "0", "--x-end", "45", "--ds", "0.05"]
NOMINAL_PACE = ["--speed", "90", "10"]
#: The most the view may be behind the board (s): how old the step it shows may be.
MAX_LAG_S = 2.0
#: The machine's load (1-minute average, per core) above which the paced view is not judged:
#: a software-rendered viewer sharing the cores with other work (the suite's other workers)
#: is seconds behind or does not answer, which measures the machine, not the view.
QUIET_LOAD_PER_CORE = 0.75


def test_the_live_view_keeps_within_two_seconds_of_a_paced_board(chromium: Path) -> None:
    """`piezoviz monitor --serve-web` watched in headless Chromium (1600 × 900), opened and
    settled before the run starts, while a board executes a run at its nominal pace: about
    every second, the step under the viewer's time
    cursor is read from the viewer in the page, and its age — the time since the board
    reported the step after it — is at most 2 s at every look, from the first look that
    shows the run to the board's last step.  Judged on a quiet machine only (skipped, saying
    so, under load such as the full suite's: ``benchmarks/bench_live_view.py`` measures the
    same at several rates)."""
    import threading
    import time

    from playwright.sync_api import Error as PlaywrightError

    cores = os.cpu_count() or 1
    load = os.getloadavg()[0]
    if load > QUIET_LOAD_PER_CORE * cores:
        pytest.skip(
            f"the machine is busy (load {load:.1f} on {cores} cores): a software-rendered "
            "viewer's lag would measure the machine; benchmarks/bench_live_view.py measures it"
        )

    from piezoviz.ports import free_port
    from transports.messages import Ack, Telemetry
    from transports.zenoh import ZenohTransport

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    client = ["--bench", "paced", "--mode", "client", "--connect", endpoint]
    heard: list[tuple[float, int]] = []  # (time, step) each time the board's step grew
    done = threading.Event()
    looks: list[tuple[float, int, float]] = []  # (time, step shown, its age)
    with _processes() as start:
        url = _watched_board(start, port, client, NOMINAL_PACE)
        with (
            ZenohTransport("paced", "monitor", mode="client", connect=[endpoint]) as ear,
            _started(url, VIEWPORT) as page,
        ):

            def listen() -> None:
                while not done.is_set():
                    got = ear.recv(timeout=0.05)
                    if isinstance(got, (Ack, Telemetry)) and (not heard or got.seq > heard[-1][1]):
                        heard.append((time.monotonic(), got.seq))

            listener = threading.Thread(target=listen, daemon=True)
            listener.start()
            page.wait_settled(LOAD_DEADLINE_S)  # opened, as a user opens it before a run
            try:
                run = start("run", "--board", "external", *PACED_RUN, *client)
                deadline = time.monotonic() + DRAW_DEADLINE_S
                while run.poll() is None:
                    assert time.monotonic() < deadline, "the run did not end"
                    try:
                        with page.deadline(DRAW_DEADLINE_S):
                            asked = time.monotonic()
                            cursor = page.cursor()
                    except PlaywrightError:  # killed by the deadline
                        pytest.fail(
                            f"the viewer's page did not answer for {DRAW_DEADLINE_S:.0f} s while "
                            f"the board ran (looks so far: {looks}): the view is far behind"
                        )
                    if cursor is not None and cursor.time is not None and heard:
                        later = [t for t, seq in list(heard) if seq > cursor.time]
                        age = asked - later[0] if later and later[0] < asked else 0.0
                        looks.append((asked, cursor.time, age))
                    page.page.wait_for_timeout(1000)
            finally:
                done.set()
                listener.join(timeout=5)
        _out, err = run.communicate(timeout=60)
        assert run.returncode == 0, err
    t0 = heard[0][0]
    print("the view's lag at each look (s into the run: step shown, its age):")
    print(", ".join(f"{t - t0:.0f} s: #{step} {age:.1f} s" for t, step, age in looks))
    judged = [look for look in looks if look[0] <= heard[-1][0]]
    assert len(judged) >= 5, f"too few looks during the run: {looks}"
    worst = max(judged, key=lambda look: look[2])
    assert worst[2] <= MAX_LAG_S, (
        f"the view fell {worst[2]:.1f} s behind the board at {worst[0] - t0:.0f} s into the "
        f"run (showing #{worst[1]})"
    )
