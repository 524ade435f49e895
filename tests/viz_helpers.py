"""Test helpers for the rerun view: running piezoviz, reading recordings back, processes,
a zenoh router with a monitor recording every bench on it."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final

import numpy as np

from piezoviz.ports import free_port, wait_for_port

PIEZOVIZ: Final = [sys.executable, "-m", "piezoviz"]
ENV: Final = dict(os.environ, CI="1", PYTHONUNBUFFERED="1")
EXAMPLES: Final = Path(__file__).resolve().parent.parent / "examples"


def piezoviz(
    *args: str, timeout: float = 120.0, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m piezoviz ARGS`` (in ``env``, else :data:`ENV`) and capture its output."""
    return subprocess.run(
        [*PIEZOVIZ, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV if env is None else env,
        check=False,
    )


def run_example(
    script: str, *args: str, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """Run ``examples/<script> ARGS`` headless and capture its output."""
    return subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
        cwd=cwd,
        check=False,
    )


def read_columns(path: Path) -> dict[str, dict[str, list[np.ndarray[Any, Any]]]]:
    """entity path -> component/timeline name -> per-chunk flat arrays (temporal chunks only)."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list[np.ndarray[Any, Any]]]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            column = batch.column(name)
            if name == "rerun.controls.RowId":
                continue
            if name in ("step", "bench_time"):
                out[chunk.entity_path][name].append(np.asarray(column.to_numpy()))
            elif name.startswith("Scalars") or chunk.entity_path.endswith("data/steps"):
                out[chunk.entity_path][name].append(
                    np.asarray(column.flatten().to_numpy(zero_copy_only=False))
                )
    return out


def column(cols: dict[str, dict[str, list[Any]]], entity: str, name: str) -> np.ndarray[Any, Any]:
    """One column of one entity, chunks concatenated and sorted by step."""
    values = np.concatenate(cols[entity][name])
    steps = np.concatenate(cols[entity]["step"])
    return np.asarray(values[np.argsort(steps, kind="stable")])


def static_entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {c.entity_path for c in RrdReader(path).stream() if c.is_static}


def communicate_or_kill(proc: subprocess.Popen[str], timeout: float = 30.0) -> tuple[str, str]:
    """Wait for ``proc`` to end and return its (stdout, stderr); killed if it does not."""
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)


def running(procs: list[Any]) -> list[Any]:
    """The psutil processes of ``procs`` still running (zombies are ended)."""
    import psutil

    return [p for p in procs if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@contextmanager
def monitored_router(path: Path) -> Iterator[tuple[list[str], subprocess.Popen[str]]]:
    """A zenoh router on a free port and `piezoviz monitor --bench '*'` on it, both ended after.

    Yields the client options for the benches and the monitor's process.
    """
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    client = ["--mode", "client", "--zenoh-connect", endpoint]
    procs: list[subprocess.Popen[str]] = []
    try:
        router = [*PIEZOVIZ, "router", "--listen", endpoint]
        procs.append(
            subprocess.Popen(
                router, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True, env=ENV
            )
        )
        wait_for_port(port, 20.0)
        monitor = subprocess.Popen(
            [*PIEZOVIZ, "monitor", "--bench", "*", "--save", str(path), *client],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
        )
        procs.append(monitor)
        assert monitor.stdout is not None
        assert "monitoring" in monitor.stdout.readline()
        yield client, monitor
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.communicate(timeout=10)
