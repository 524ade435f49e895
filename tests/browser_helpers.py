"""rerun's web viewer in headless Chromium, and what it shows: for the browser tests and the
live-view benchmark (``benchmarks/bench_live_view.py``).

Debian's Chromium, driven through Playwright (headless, no sandbox, no GPU, no background
networking), renders the viewer through WebGL2 in software (SwiftShader).  :func:`viewer_page`
opens the viewer's page and closes the browser (every process of it) when the block ends.

What the viewer shows is read from the viewer itself, not from the server behind it:

* :meth:`ViewerPage.cursor` — the time cursor of the recording on screen (the step the time
  panel shows).  The page the ``rerun`` server serves keeps its ``WebHandle`` to itself;
  the viewer's script is given one line more on its way to the page, which keeps the handle
  where this module can call it (``viewer_state()``: rerun's viewer-control state, encoded
  as protobuf, read between two frames);
* :meth:`ViewerPage.frame_gaps` — the time between two animation frames of the page (ms):
  the viewer paints and ingests on the page's one thread, so a gap is what one frame of it
  cost, ingestion included;
* :func:`ocr_time_panel` — the step on the time panel and the latency badge, read from a
  screenshot with tesseract (a check of the cursor by another route: the pixels).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

CHROMIUM: Final = Path("/usr/bin/chromium")
FLAGS: Final = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
)
#: A headed Chromium on an X display (Xvfb) draws WebGL through ANGLE on the display's GL:
#: Mesa's llvmpipe, another software rasteriser than the headless one's SwiftShader.
LLVMPIPE_FLAGS: Final = (
    *(flag for flag in FLAGS if flag not in ("--headless", "--disable-gpu")),
    "--use-angle=gl",
    "--ignore-gpu-blocklist",  # llvmpipe is on it: without this, no WebGL at all
)
#: The issue's browser: 1600 × 900 CSS pixels.
VIEWPORT: Final = (1600, 900)
#: A frame shorter than this (ms) is an idle page's (a display's 60 Hz is ~17 ms).
IDLE_FRAME_MS: Final = 100.0
#: How long the viewer's frames must stay idle for it to count as settled (s).
SETTLED_S: Final = 1.0

#: Appended to the viewer's script: keeps the page's WebHandle where :class:`ViewerPage` finds it.
_KEEP_HANDLE: Final = """
;(function () {
  const Base = wasm_bindgen.WebHandle;
  wasm_bindgen.WebHandle = class extends Base {
    constructor(options) { super(options); window.__piezoviz_viewer = this; }
  };
})();
"""
_RENDERER: Final = """() => {
  const gl = document.createElement('canvas').getContext('webgl2');
  if (!gl) return 'no WebGL2';
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  return gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER);
}"""
#: Before any script of the page: the time of every animation frame, kept until read.
_FRAME_PROBE: Final = """
window.__piezoviz_frames = [];
(function tick(t) {
  const f = window.__piezoviz_frames;
  if (f.length < 100000) f.push(t);
  requestAnimationFrame(tick);
})(performance.now());
"""
_READ_STATE: Final = """() => {
  const h = window.__piezoviz_viewer;
  if (h === undefined) return null;
  const b = h.viewer_state();
  let s = "";
  for (let i = 0; i < b.length; i += 8192) s += String.fromCharCode(...b.subarray(i, i + 8192));
  return btoa(s);
}"""
_READ_FRAMES: Final = """() => {
  const f = window.__piezoviz_frames;
  window.__piezoviz_frames = f.length ? [f[f.length - 1]] : [];
  return f;
}"""


# -- the viewer's state: a few fields of rerun's GetViewerStateResponse --------------------
def _varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = buf[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def _fields(buf: bytes) -> Iterator[tuple[int, int | bytes]]:
    """(field number, value) of a protobuf message: an int (varint) or bytes (the rest)."""
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        value: int | bytes
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 2:
            size, i = _varint(buf, i)
            value, i = buf[i : i + size], i + size
        elif wire == 1:
            value, i = buf[i : i + 8], i + 8
        elif wire == 5:
            value, i = buf[i : i + 4], i + 4
        else:
            raise ValueError(f"protobuf wire type {wire} at byte {i}")
        yield number, value


def _first(buf: bytes, number: int) -> int | bytes | None:
    return next((v for n, v in _fields(buf) if n == number), None)


@dataclass(frozen=True, slots=True)
class Cursor:
    """The time cursor of the recording on screen."""

    store_id: str
    timeline: str
    time: int | None  # None: not set yet (the recording is arriving)


def decode_cursor(state: bytes) -> Cursor | None:
    """The active recording's cursor in an encoded ``GetViewerStateResponse`` (rerun 0.41:
    ``active_store_id`` = 2, ``recordings`` = 3; a recording's ``store_id`` = 1 and
    ``current_time`` = 3, a ``TimeCursor`` of ``timeline`` = 1 (its ``name`` = 1) and
    ``time`` = 3 (its value = 1)).  None: no recording yet."""
    active = _first(state, 2)
    for number, recording in _fields(state):
        if number != 3 or not isinstance(recording, bytes):
            continue
        store = _first(recording, 1)
        if not isinstance(store, bytes) or (isinstance(active, bytes) and store != active):
            continue
        cursor = _first(recording, 3)
        if not isinstance(cursor, bytes):
            return Cursor(store.decode(), "", None)
        timeline = _first(cursor, 1)
        name = _first(timeline, 1) if isinstance(timeline, bytes) else None
        at = _first(cursor, 3)
        value = _first(at, 1) if isinstance(at, bytes) else None
        if isinstance(value, int) and value >= 2**63:  # int64 two's complement
            value -= 2**64
        return Cursor(
            store.decode(),
            name.decode() if isinstance(name, bytes) else "",
            value if isinstance(value, int) else None,
        )
    return None


# -- the page ------------------------------------------------------------------------------
#: What the browser's CPU goes to (:meth:`ViewerPage.cpu_by_part`).
CPU_PARTS: Final = ("rasteriser", "page", "gpu", "rest")
_RASTERISER_THREAD: Final = re.compile(r"Thread<\d+>|llvmpipe-\d+")


def _cpu_part(thread: str, process: str, *, main: bool) -> str:
    """The part of the browser a thread of ``process`` (its ``--type``) is, by its name."""
    if _RASTERISER_THREAD.fullmatch(thread):
        return "rasteriser"
    if main and process == "renderer":
        return "page"
    if main and process == "gpu-process":
        return "gpu"
    return "rest"


@dataclass
class ViewerPage:
    """One page of the viewer (a Playwright ``Page``) and what its console said."""

    page: Any
    console: list[str]
    profile: str  # the browser's profile folder: its processes name it

    def browser_pids(self) -> list[int]:
        """The browser's processes (those started with this page's profile)."""
        import psutil

        pids = []
        for proc in psutil.process_iter(["pid", "cmdline"]):
            with contextlib.suppress(psutil.Error):
                if any(self.profile in arg for arg in proc.info["cmdline"] or ()):
                    pids.append(proc.info["pid"])
        return pids

    def cpu_s(self) -> float:
        """CPU time the browser's processes have used so far (s): what drawing and ingesting
        cost, whatever else the machine runs (a busy machine slows the page, not this)."""
        import psutil

        total = 0.0
        for pid in self.browser_pids():
            with contextlib.suppress(psutil.Error):
                times = psutil.Process(pid).cpu_times()
                total += times.user + times.system + times.children_user + times.children_system
        return total

    def cpu_by_part(self) -> dict[str, float]:
        """CPU time the browser's threads have used so far (s), by what they do:
        ``rasteriser`` (the software rasteriser's workers: SwiftShader's ``Thread<N>``,
        llvmpipe's ``llvmpipe-N``), ``page`` (the page's main thread: the viewer's wasm,
        its ingestion and its UI), ``gpu`` (the GPU process's main thread: WebGL's
        commands) and ``rest``."""
        parts = dict.fromkeys(CPU_PARTS, 0.0)
        tick = os.sysconf("SC_CLK_TCK")
        for pid in self.browser_pids():
            with contextlib.suppress(OSError):
                # Chromium rewrites its arguments as one string: split them at spaces.
                args = Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ").split()
                kind = next((a[7:] for a in args if a.startswith("--type=")), "browser")
                for task in Path(f"/proc/{pid}/task").iterdir():
                    with contextlib.suppress(OSError):
                        stat = (task / "stat").read_text()
                        name = stat[stat.index("(") + 1 : stat.rindex(")")]
                        fields = stat[stat.rindex(")") + 2 :].split()
                        used = (int(fields[11]) + int(fields[12])) / tick
                        main = int(task.name) == pid
                        parts[_cpu_part(name, kind, main=main)] += used
        return parts

    @contextlib.contextmanager
    def deadline(self, seconds: float) -> Iterator[None]:
        """Within ``seconds``, or the browser is killed (a call into a page that never
        answers then fails instead of hanging)."""
        import os
        import signal
        import threading

        done = threading.Event()

        def watch() -> None:
            if not done.wait(seconds):
                for pid in self.browser_pids():
                    with contextlib.suppress(OSError):
                        os.kill(pid, signal.SIGKILL)

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        try:
            yield
        finally:
            done.set()
            watcher.join()

    def started(self) -> bool:
        """Whether the viewer's app has started (its console says so)."""
        return any("Starting app" in m for m in self.console)

    def wait_started(self, timeout_s: float) -> None:
        """Until the app has started and its handle is kept; AssertionError after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not (self.started() and self.page.evaluate("() => !!window.__piezoviz_viewer")):
            assert time.monotonic() < deadline, f"the viewer did not start in {timeout_s:.0f} s"
            assert not self.panicked(), self.console[-5:]
            self.page.wait_for_timeout(100)

    def wait_settled(self, timeout_s: float, quiet_s: float = SETTLED_S) -> float:
        """Until the viewer has drawn what it was sent and is idle: ``quiet_s`` of animation
        frames each shorter than :data:`IDLE_FRAME_MS` (a started viewer still builds its
        first views, their shaders compiled in software, in frames of seconds).  Returns the
        seconds it took; AssertionError after ``timeout_s``."""
        start = time.monotonic()
        self.frame_gaps()
        quiet_since = start
        while True:
            self.page.wait_for_timeout(100)
            now = time.monotonic()
            if any(gap >= IDLE_FRAME_MS for gap in self.frame_gaps()):
                quiet_since = now
            elif now - quiet_since >= quiet_s:
                return now - start
            assert now - start < timeout_s, f"the viewer did not settle in {timeout_s:.0f} s"
            assert not self.panicked(), self.console[-5:]

    def renderer(self) -> str:
        """The WebGL renderer the page draws with (the rasteriser, in software rendering)."""
        return str(self.page.evaluate(_RENDERER))

    def panicked(self) -> bool:
        return any("panicked" in m or "Rerun has crashed" in m for m in self.console)

    def cursor(self) -> Cursor | None:
        """The time cursor of the recording on screen (None: no recording yet)."""
        import base64

        encoded = self.page.evaluate(_READ_STATE)
        return None if encoded is None else decode_cursor(base64.b64decode(encoded))

    def frame_stamps(self) -> list[float]:
        """The times (ms, the page's ``performance.now()``) of the animation frames since the
        last call, the last one that call returned first."""
        return [float(t) for t in self.page.evaluate(_READ_FRAMES)]

    def frame_gaps(self) -> list[float]:
        """The time between consecutive animation frames since the last call (ms)."""
        return [b - a for a, b in itertools.pairwise(self.frame_stamps())]

    def drawing_frames(self, seconds: float) -> list[float]:
        """The frame gaps (ms) while the pointer moves over the page for ``seconds``: the
        viewer draws a frame for every move (egui repaints on input), so with nothing
        arriving a gap is what drawing the views once costs."""
        w, h = self.page.viewport_size["width"], self.page.viewport_size["height"]
        self.frame_gaps()
        end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < end:
            k += 1
            self.page.mouse.move(w * (0.3 + 0.05 * (k % 2)), h * 0.4)
            self.page.wait_for_timeout(20)
        return self.frame_gaps()

    def screenshot(self, path: Path, timeout_s: float = 60.0) -> tuple[float, float]:
        """A screenshot to ``path`` by Playwright; returns (monotonic time it was asked, and
        it came).  Playwright first hides the caret with a style and waits for the page's
        fonts, each a task of the page's thread: on a busy viewer, several of its frames."""
        before = time.monotonic()
        self.page.screenshot(path=str(path), timeout=timeout_s * 1000)
        return before, time.monotonic()

    def capture(self, path: Path, timeout_s: float = 60.0) -> tuple[float, float]:
        """The page as the browser shows it now, to ``path`` (PNG), as a screen grab takes
        it: one DevTools ``Page.captureScreenshot``, nothing asked of the page's scripts
        first; returns (monotonic time it was asked, and it came).  After ``timeout_s`` the
        browser is killed (:meth:`deadline`)."""
        import base64

        with self.deadline(timeout_s):
            session = self.page.context.new_cdp_session(self.page)
            try:
                before = time.monotonic()
                data = session.send(
                    "Page.captureScreenshot", {"format": "png", "optimizeForSpeed": True}
                )["data"]
                came = time.monotonic()
            finally:
                session.detach()
        path.write_bytes(base64.b64decode(data))
        return before, came


@contextlib.contextmanager
def viewer_page(
    url: str,
    *,
    viewport: tuple[int, int] = VIEWPORT,
    chromium: Path = CHROMIUM,
    timeout_s: float = 60.0,
    display: str | None = None,
) -> Iterator[ViewerPage]:
    """The viewer at ``url`` in a fresh headless Chromium (a profile of its own, removed at
    the end, with the browser's every process); on an X ``display``, a headed one drawing
    through Mesa's llvmpipe (:data:`LLVMPIPE_FLAGS`)."""
    from playwright.sync_api import Route, sync_playwright

    def keep_handle(route: Route) -> None:
        response = route.fetch()
        route.fulfill(response=response, body=response.text() + _KEEP_HANDLE)

    with (
        tempfile.TemporaryDirectory(prefix="piezoviz-chromium-") as profile,
        sync_playwright() as pw,
    ):
        context = pw.chromium.launch_persistent_context(
            profile,
            executable_path=str(chromium),
            headless=display is None,
            args=list(FLAGS if display is None else LLVMPIPE_FLAGS),
            env=None if display is None else {**os.environ, "DISPLAY": display},
            viewport={"width": viewport[0], "height": viewport[1]},
        )
        try:
            page = context.new_page()
            console: list[str] = []
            page.on("console", lambda m: console.append(m.text))
            page.add_init_script(_FRAME_PROBE)
            page.route("**/re_viewer.js", keep_handle)
            page.goto(url, timeout=timeout_s * 1000)
            page.wait_for_selector("canvas", timeout=timeout_s * 1000)
            yield ViewerPage(page, console, profile)
        finally:
            context.close()


# -- what a screenshot says ----------------------------------------------------------------
#: The step on the time panel ("#1234"), and the latency badge ("23.6 s latency", "850 ms").
#: (The viewer groups digits with a thin space: "#4 607".)
_STEP_TEXT: Final = re.compile(r"#\s?(\d[\d,\u2009\u202f ]*\d|\d)")
_LATENCY_TEXT: Final = re.compile(r"([\d.]+)\s*(ms|s)\s+latency", re.IGNORECASE)


@dataclass(frozen=True, slots=True)
class PanelText:
    """What tesseract read on a screenshot: the time panel's step, the latency badge (s)."""

    step: int | None
    latency_s: float | None
    text: str


def ocr_time_panel(png: Path) -> PanelText:
    """The step on the time panel and the latency badge of a screenshot of the viewer.

    The time panel is the bottom strip of the page and the badge is in the top bar; each
    strip is enlarged 3× in grey before tesseract reads it (small light-on-dark text)."""
    from PIL import Image, ImageOps

    if shutil.which("tesseract") is None:
        return PanelText(None, None, "(tesseract is not installed)")
    image = Image.open(png).convert("L")
    w, h = image.size
    texts = []
    for box in ((0, int(0.80 * h), w, h), (0, 0, w, int(0.06 * h))):
        strip = ImageOps.invert(image.crop(box))
        strip = strip.resize((strip.width * 3, strip.height * 3), Image.Resampling.LANCZOS)
        with tempfile.NamedTemporaryFile(suffix=".png") as tmp:
            strip.save(tmp.name)
            done = subprocess.run(
                ["tesseract", tmp.name, "-", "--psm", "11"],
                capture_output=True,
                text=True,
                timeout=60,
                check=False,
            )
        texts.append(done.stdout)
    panel, top = texts
    steps = [int(re.sub(r"\D", "", m)) for m in _STEP_TEXT.findall(panel)]
    latency = _LATENCY_TEXT.search(top.replace("\n", " "))
    latency_s = None
    if latency is not None:
        value = float(latency.group(1))
        latency_s = value / 1000 if latency.group(2).lower() == "ms" else value
    return PanelText(max(steps) if steps else None, latency_s, (panel + "\n" + top).strip())
