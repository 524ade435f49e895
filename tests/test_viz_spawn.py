"""``--spawn``: rerun's native viewer, started for the recording, listens on loopback only.

The viewer needs a screen: Debian's Xvfb gives it one of its own (the test skips without).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
from display_helpers import has_xvfb, xvfb
from viz_helpers import ENV, piezoviz

from piezoviz.ports import LOOPBACK

pytestmark = [
    pytest.mark.slow,
    pytest.mark.xdist_group("browser"),  # one viewer at a time, as test_browser.py
    pytest.mark.skipif(not has_xvfb(), reason="needs Xvfb: apt-get install xvfb"),
]
#: How long the spawned viewer may take to appear among the machine's processes (s).
FIND_S = 30.0


def _viewers(display: str) -> list[psutil.Process]:
    """The rerun viewers on ``display`` (this test's own X server)."""
    found = []
    for proc in psutil.process_iter(["name"]):
        with contextlib.suppress(psutil.Error):
            if proc.info["name"] == "rerun" and proc.environ().get("DISPLAY") == display:
                found.append(proc)
    return found


@contextlib.contextmanager
def _ended(procs: list[psutil.Process]) -> Iterator[list[psutil.Process]]:
    try:
        yield procs
    finally:
        for proc in procs:
            with contextlib.suppress(psutil.Error):
                proc.kill()
        psutil.wait_procs(procs, timeout=10)


def test_the_spawned_viewer_listens_on_loopback_only() -> None:
    with xvfb((800, 600)) as screen:
        # The viewer's binary where rerun's own spawn looks for it too (PATH).
        path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
        env = dict(ENV, **screen, PATH=path)
        done = piezoviz("demo", "--spawn", "--scenario", "table1", "--no-progress", env=env)
        assert done.returncode == 0, done.stderr
        deadline = time.monotonic() + FIND_S
        while not (viewers := _viewers(screen["DISPLAY"])):
            assert time.monotonic() < deadline, "no viewer was spawned"
            time.sleep(0.1)
        with _ended(viewers):
            listening = {
                (c.laddr.ip, c.laddr.port)
                for proc in viewers
                for c in proc.net_connections(kind="inet")
                if c.status == psutil.CONN_LISTEN
            }
            assert listening, "the viewer listens on no port"
            assert {ip for ip, _port in listening} == {LOOPBACK}, listening
