"""Shared test set-up: rerun analytics off, a rendezvous of this process's own, hypothesis
profiles, and nothing left running after a test."""

from __future__ import annotations

import itertools
import os
import random
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

import piezoviz.ports
from piezoviz.ports import LOOPBACK

os.environ.setdefault("CI", "1")  # rerun: no analytics
os.environ.setdefault("RERUN_STRICT", "0")
# The suite starts hundreds of Python processes: each would compile piezoviz's modules
# from source again (~0.4 s of CPU) and each xdist worker rewrite every test module's
# asserts, where bytecode is not written (PYTHONDONTWRITEBYTECODE=1).  Caches go to the
# checkout's __pycache__ directories, which git ignores.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False
# tmp_path in memory: a board with --state saves it atomically at every step (write, fsync
# of the file and of its directory), which on a disk takes longer than the step and in tmpfs
# nothing.  The tests kill processes, never the machine, so what they check is the same
# there.  pytest still makes its numbered directories (the last three kept) in pytest-of-<user>.
if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK | os.X_OK):
    os.environ.setdefault("PYTEST_DEBUG_TEMPROOT", "/dev/shm")

#: Where this run's rendezvous ports are drawn from: below the kernel's ephemeral range, so
#: that no port a test gets from ``free_port()`` (a router's, a server's) can be one of them.
RENDEZVOUS_PORTS = range(20000, 32768)
#: Ports between one worker's first candidate and the next worker's.
WORKER_SPACING = 64


def _ephemeral_start() -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def _free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((LOOPBACK, port))
        except OSError:
            return False
        return True


def _ports() -> range:
    """The ports a run's rendezvous and test servers are drawn from."""
    return range(RENDEZVOUS_PORTS.start, min(RENDEZVOUS_PORTS.stop, _ephemeral_start()))


def _worker_slot() -> int:
    """This process's slot: 0 without xdist, 1 + n for worker "gwn"."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    return int(worker[2:]) + 1 if worker.startswith("gw") else 0


def own_rendezvous() -> str:
    """A rendezvous for the processes this pytest process starts with no endpoint.

    Each process of a run has its own, whatever ``$PIEZOVIZ_RENDEZVOUS`` said outside the
    tests: pytest-xdist's workers inherit the controller's environment, and neither they nor
    a developer's boards started by hand may meet another's peers.  The controller draws one
    random base for the run (other runs on the machine draw theirs), each worker takes the
    first free port from its own slot above it.
    """
    ports = _ports()
    base = int(os.environ.setdefault("PIEZOVIZ_TEST_PORT_BASE", str(random.randrange(len(ports)))))
    slot = _worker_slot()
    for k in range(len(ports)):
        port = ports[(base + slot * WORKER_SPACING + k) % len(ports)]
        if _free(port):
            return f"tcp/{LOOPBACK}:{port}"
    raise RuntimeError(f"no free port in {ports} for a rendezvous")


os.environ["PIEZOVIZ_RENDEZVOUS"] = own_rendezvous()

#: Where a worker's :func:`worker_port` draws from, above the rendezvous slots.
TEST_PORTS_OFFSET = 4096
#: Ports of one worker's :func:`worker_port` before they wrap.
TEST_PORTS_PER_WORKER = 512
_test_ports = itertools.count()


def worker_port() -> int:
    """A free port for a test's router or server, below the kernel's ephemeral range.

    ``piezoviz.ports.free_port`` asks the kernel for one of its ephemeral ports: between the
    test taking it and the router binding it, an outgoing connection of any process on the
    machine (the suite's other workers connect all the time) may get it as its source
    port, and the router fails "Address already in use".  Ports outside that range are
    never given to a connection; each worker draws from a slot of its own, as the
    rendezvous do, and skips a port something listens on.
    """
    ports = _ports()
    base = int(os.environ["PIEZOVIZ_TEST_PORT_BASE"]) + TEST_PORTS_OFFSET
    slot = _worker_slot()
    for _ in range(TEST_PORTS_PER_WORKER):
        k = next(_test_ports) % TEST_PORTS_PER_WORKER
        port = ports[(base + slot * TEST_PORTS_PER_WORKER + k) % len(ports)]
        if _free(port):
            return port
    raise RuntimeError(f"no free port in this worker's slot of {ports}")


# Every test (and library code run in the test's process) that asks for a free port gets
# one of worker_port()'s: patched before the test modules import it (the kernel's own, for
# tests/test_ports.py, as its ``__wrapped__``).
worker_port.__wrapped__ = piezoviz.ports.free_port  # type: ignore[attr-defined]
piezoviz.ports.free_port = worker_port

# Hypothesis: "full" (the default, and CI's) runs the counts the tests ask for; "quick" (the
# developer's loop, --hypothesis-profile=quick) a tenth of them, at least 2 (see examples()).
settings.register_profile("full", deadline=None)
settings.register_profile("quick", deadline=None, max_examples=10)
settings.load_profile("full")


def pytest_configure(config: pytest.Config) -> None:
    """Under ``-n``, tests are dealt to the workers one at a time (or one ``xdist_group`` at
    a time), in the order of :func:`pytest_collection_modifyitems`.

    xdist's default ``--dist load`` first hands each worker a quarter of its share of the
    collection as one consecutive block: with the slow tests first, the first worker got
    every one of them and the run ended on it.  ``loadgroup`` deals work units as workers
    free up; a module whose tests share an expensive module-scoped fixture marks itself
    ``xdist_group`` so that its tests stay together and the fixture is made once.
    """
    if getattr(config.option, "dist", None) == "load":
        config.option.dist = "loadgroup"
    if hasattr(config, "workerinput"):  # a worker: it sends the controller the groups
        config.option.loadgroup = True


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The slow tests first, the groups of slow tests (the longest work units) before the
    others, then the rest, each in their order: with ``-n`` the workers start on the long
    ones and finish on the short, not one worker on a long test at the end.

    A group's tests of one wire (the ``router`` fixture's parameter) are a group of their
    own: the fixture is made once per wire anyway, and the two halves run on two workers
    instead of one after the other."""
    for item in items:
        callspec = getattr(item, "callspec", None)
        wire = None if callspec is None else callspec.params.get("router")
        if wire is not None and item.get_closest_marker("xdist_group") is not None:
            item.add_marker(pytest.mark.xdist_group(f"wire-{wire}"))
    items.sort(
        key=lambda item: (
            item.get_closest_marker("slow") is None,
            item.get_closest_marker("xdist_group") is None,
        )
    )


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
