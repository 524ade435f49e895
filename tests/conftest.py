"""Shared test set-up: rerun analytics off, and nothing left running after a test."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

import pytest

os.environ.setdefault("CI", "1")  # rerun: no analytics
os.environ.setdefault("RERUN_STRICT", "0")
if "PIEZOVIZ_RENDEZVOUS" not in os.environ:  # processes with no endpoint meet this run's only
    from piezoviz.ports import free_port

    os.environ["PIEZOVIZ_RENDEZVOUS"] = f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture(autouse=True)
def _no_thread_left_behind() -> Iterator[None]:
    """Every thread a test starts must be finished (or at least stopping) when it ends."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 3.0
    while True:
        extra = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if not extra or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not extra, f"threads left running: {[t.name for t in extra]}"
