"""A real browser: rerun's web viewer, served on 127.0.0.1, shows a demo recording.

Debian's Chromium, driven through Playwright (headless, no sandbox, no GPU,
no background networking), renders the viewer through WebGL2 (SwiftShader).
The test waits for the viewer to load and draw, takes a screenshot, and checks
that the recording's own colours are on screen: the planned points (amber)
and the measured path (cyan) — not a blank page, a loading screen or an error.
Set ``PIEZOVIZ_UPDATE_SCREENSHOT=1`` to also write it to ``docs/screenshot.png``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest
from viz_helpers import piezoviz

from piezoviz.options.sinks import LOOPBACK, WebServer
from piezoviz.viz import scene

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
#: Seconds the viewer gets to load the wasm, stream the recording and draw.
SETTLE_S = 15.0
DOCS = Path(__file__).resolve().parent.parent / "docs" / "screenshot.png"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="session")
def chromium() -> Path:
    """Debian's Chromium, installed with apt-get when missing and we may (root)."""
    if CHROMIUM.exists():
        return CHROMIUM
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        pytest.skip("needs /usr/bin/chromium (apt-get install chromium, as root)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    for cmd in (["apt-get", "update", "-q"], ["apt-get", "install", "-y", "-q", "chromium"]):
        done = subprocess.run(
            cmd, capture_output=True, text=True, timeout=900, env=env, check=False
        )
        if done.returncode != 0:
            pytest.skip(f"could not install chromium: {' '.join(cmd)} failed: {done.stderr[-300:]}")
    if not CHROMIUM.exists():
        pytest.skip("apt-get installed chromium but /usr/bin/chromium is missing")
    return CHROMIUM


@pytest.fixture(scope="module")
def demo_rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("browser") / "demo.rrd"
    done = piezoviz("demo", "--scenario", "table1", "--scenario", "fig5", "--save", str(path),
                    "--no-progress")  # fmt: skip
    assert done.returncode == 0, done.stderr
    return path


@pytest.fixture
def server(demo_rrd: Path) -> Iterator[WebServer]:
    with WebServer(demo_rrd) as srv:
        yield srv


def _near(pixels: np.ndarray, color: tuple[int, int, int, int], tol: int = 40) -> int:
    diff = np.abs(pixels[..., :3].astype(int) - np.array(color[:3]))
    return int(np.count_nonzero(np.all(diff <= tol, axis=-1)))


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


def test_headless_chromium_shows_the_recording(
    chromium: Path, server: WebServer, tmp_path: Path
) -> None:
    from PIL import Image
    from playwright.sync_api import sync_playwright

    shot = tmp_path / "screenshot.png"
    console: list[str] = []
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile,
            executable_path=str(chromium),
            headless=True,
            args=FLAGS,
            viewport={"width": 1600, "height": 900},
        )
        try:
            page = context.new_page()
            page.on("console", lambda m: console.append(m.text))
            page.goto(server.url, timeout=30_000)
            page.wait_for_selector("canvas", timeout=30_000)
            page.wait_for_timeout(SETTLE_S * 1000)
            page.screenshot(path=str(shot))
        finally:
            context.close()
    pixels = np.asarray(Image.open(shot).convert("RGBA"))
    assert pixels.std() > 20, "a blank page"
    assert len(np.unique(pixels.reshape(-1, 4), axis=0)) > 200, "a nearly uniform page"
    assert _near(pixels, scene.PLAN_COLOR) > 30, "the planned points are not drawn"
    assert _near(pixels, scene.BOARD_COLOR) > 100, "the measured path is not drawn"
    assert not [m for m in console if "panicked" in m], console
    assert any("Starting app" in m for m in console), "the viewer did not start"
    if os.environ.get("PIEZOVIZ_UPDATE_SCREENSHOT"):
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
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("web viewer: http://127.0.0.1:"), line
        url = line.split()[-1]
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200
        servers = list(psutil.Process(proc.pid).children(recursive=True))
        assert servers, "no rerun server process"
        assert "serving the web viewer" in proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "19 acknowledged" in out
    assert not [p for p in servers if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
