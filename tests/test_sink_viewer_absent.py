"""A viewer given by --rerun-connect that is not there: one warning line, the run goes on."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest
from cli_helpers import run_main
from viz_helpers import piezoviz

from piezoviz.ports import free_port
from piezoviz.viz.sinks import viewer_absent


def test_the_probe_tells_a_listening_port_from_a_closed_one() -> None:
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        assert viewer_absent(f"rerun+http://127.0.0.1:{port}/proxy") is None
    assert viewer_absent(f"rerun+http://127.0.0.1:{free_port()}/proxy") is not None


@pytest.mark.slow
def test_run_with_no_viewer_warns_once_and_saves_the_whole_run(tmp_path: Path) -> None:
    save = tmp_path / "run.rrd"
    start = time.monotonic()
    done = piezoviz("run", "--rerun-connect", str(free_port()), "--save", str(save))
    took = time.monotonic() - start
    print(f"run with an absent viewer: {took:.2f} s")  # was 12.7 s and exit 1
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr  # no Rust log lines, no traceback
    assert lines[0].startswith("piezoviz: warning: no rerun viewer at rerun+http://127.0.0.1:")
    assert "\x1b[" not in done.stderr
    assert "19/19 events acknowledged" in done.stdout  # the summary
    review = json.loads(run_main("review", str(save), "--format", "json").stdout)
    assert review["truncated"] is False
    assert (review["events"], review["acked"]) == (19, 19)


@pytest.mark.slow
def test_run_with_only_an_absent_viewer_runs_unrecorded() -> None:
    done = piezoviz("run", "--rerun-connect", str(free_port()))
    assert done.returncode == 0, done.stderr
    assert "nothing is recorded" in done.stderr
    assert len(done.stderr.splitlines()) == 1
    assert "19/19 events acknowledged" in done.stdout
