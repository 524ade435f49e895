"""Helpers for tests that run ``piezoviz`` commands as separate processes.

:class:`Proc` reads a child's output line by line so a test waits for a line,
never for a fixed time; the :func:`spawn` fixture kills every child when the
test ends; :func:`can_remote_bus` starts a python-can-remote server carrying a
virtual bus between processes; the :func:`router` fixture gives the options of
a wire between processes (a zenoh router's clients, or a python-can-remote
bus).  The rest read what a board and a planner print and leave behind (their
summaries, a board's ``--state`` file) for the crash and fault tests.
"""

from __future__ import annotations

import os
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import NamedTuple

import pytest

from piezoviz.ports import free_port, wait_for_port
from planner import ExplicitCurve, plan

PIEZOVIZ = [sys.executable, "-m", "piezoviz"]
#: How long a process may take to start and get going (its ready line, its first steps):
#: a deadline, not a wait.  Seconds of CPU at most, but minutes of wall clock are seen
#: when the suite's workers share two cores with other work.
STARTUP_S = 90.0
QUARTIC = [
    "--curve",
    "1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5",
    "--x0",
    "-4",
    "--x-end",
    "3",
    "--alpha",
    "30",
]


class Proc:
    """A child process whose stdout and stderr are read line by line, by two threads,
    so that waiting for a line never misses one (no select on a buffered pipe)."""

    def __init__(self, argv: list[str]) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.argv = argv
        self.popen = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        self.started = time.monotonic()
        self._out: dict[str, list[str]] = {"stdout": [], "stderr": []}
        self._seen = {"stdout": 0, "stderr": 0}  # lines already matched by wait_for_line
        self._changed = threading.Condition()
        self._readers = [
            threading.Thread(target=self._read, args=(name,), name=f"proc-{name}", daemon=True)
            for name in self._out
        ]
        for reader in self._readers:
            reader.start()
        self.result: tuple[int, str, str] | None = None

    def _read(self, name: str) -> None:
        stream = getattr(self.popen, name)
        for line in stream:
            with self._changed:
                self._out[name].append(line)
                self._changed.notify_all()
        stream.close()
        with self._changed:
            self._changed.notify_all()

    @property
    def lines(self) -> list[str]:
        with self._changed:
            return list(self._out["stdout"])

    def wait_for_line(
        self, pattern: str, timeout: float = STARTUP_S, stream: str = "stdout"
    ) -> str:
        """The next line of ``stream`` (after those matched before) that matches ``pattern``."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                lines = self._out[stream]
                while self._seen[stream] < len(lines):
                    line = lines[self._seen[stream]]
                    self._seen[stream] += 1
                    if re.search(pattern, line):
                        return line
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.popen.poll() is not None:
                    raise AssertionError(
                        f"{self.argv[3:5]} did not print {pattern!r} on {stream}: {self._out}"
                    )
                self._changed.wait(min(remaining, 0.1))

    def stderr(self) -> str:
        with self._changed:
            return "".join(self._out["stderr"])

    def stop(self, timeout: float = 10.0) -> tuple[int, str, str]:
        """SIGTERM, wait, SIGKILL if needed; returns (exit code, stdout, stderr)."""
        if self.result is not None:
            return self.result
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        return self.finish(timeout)

    def finish(self, timeout: float = 60.0) -> tuple[int, str, str]:
        """Wait for the process to end by itself (killed after ``timeout`` s)."""
        if self.result is not None:
            return self.result
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(5)
        for reader in self._readers:
            reader.join(5)
        with self._changed:
            out, err = ("".join(self._out[name]) for name in ("stdout", "stderr"))
        self.result = (self.popen.returncode, out, err)
        return self.result


@pytest.fixture
def spawn() -> Iterator[Callable[[list[str]], Proc]]:
    """Start processes; every one is killed at the end of the test, whatever happens."""
    with ExitStack() as stack:

        def start(argv: list[str]) -> Proc:
            proc = Proc(argv)
            stack.callback(proc.stop)
            return proc

        yield start


#: ``python -c HELD MODULES ARGV``: ``piezoviz ARGV`` once the process gets SIGUSR1, the
#: command's MODULES (comma-separated) imported and "held" printed before.  For a test that
#: needs a command to act at a moment (within a lease, mid-run): starting Python and
#: importing zenoh or rerun takes seconds of wall clock on a loaded machine.
HELD = """
import importlib, signal, sys
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR1})
for name in sys.argv[1].split(","):
    importlib.import_module(name)
from piezoviz.cli import main
print("held", flush=True)
signal.sigwait({signal.SIGUSR1})
sys.exit(main(sys.argv[2:]))
"""
#: What a planner or a board imports once it runs, on either wire.
WIRES = ("piezoviz.commands.run", "piezoviz.commands.board", "transports.zenoh", "transports.can",
         "can_remote")  # fmt: skip


def held(
    spawn: Callable[[list[str]], Proc], argv: list[str], modules: tuple[str, ...] = WIRES
) -> Proc:
    """``argv`` (a ``piezoviz`` command) started with ``modules`` imported, ready to run
    at :func:`release`."""
    assert argv[: len(PIEZOVIZ)] == PIEZOVIZ, argv
    proc = spawn([sys.executable, "-c", HELD, ",".join(modules), *argv[len(PIEZOVIZ) :]])
    proc.wait_for_line("^held$")
    return proc


def release(proc: Proc) -> None:
    """Let a :func:`held` command run."""
    proc.popen.send_signal(signal.SIGUSR1)


def can_remote_bus(spawn: Callable[[list[str]], Proc], channel: str) -> str:
    """Start a python-can-remote server of a virtual bus on loopback; its client channel."""
    pytest.importorskip("can_remote")
    from transports.can import remote_server_command

    port = free_port()
    spawn(remote_server_command(port, channel=channel))
    wait_for_port(port, 20.0, what="python-can-remote")
    return f"ws://127.0.0.1:{port}/"


def run_external(args: list[str], timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*PIEZOVIZ, "run", "--board", "external", "--board-timeout", "10", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def check_exactly_once(run: subprocess.CompletedProcess[str], board_out: str, n: int) -> None:
    assert run.returncode == 0, run.stderr
    assert f"{n}/{n} events acknowledged, {n} step sends (0 steps sent again" in run.stdout
    diff = re.search(r"largest difference: (\S+) mm, (\S+)°", run.stdout)
    assert diff is not None, run.stdout
    assert float(diff.group(1)) <= 1e-6
    assert float(diff.group(2)) <= 1e-6
    counts = re.findall(r"run \S+: (\d+) executed, (\d+) duplicates, (\d+) rejected", board_out)
    assert counts == [(str(n), "0", "0")], board_out


#: A path of ~970 steps; a board paced with PACE takes ~1.3 s for it.
CURVE = ["--curve", "sin(x)", "--x0", "0", "--x-end", "40", "--ds", "0.1", "--alpha", "0"]
PACE = ["--speed", "3600", "50"]
#: ~4.4 s for the path: long enough for a second planner to start while the first runs.
SLOW = ["--speed", "900", "16"]


def curve_steps() -> int:
    return len(plan(ExplicitCurve("sin(x)", x0=0, x_end=40), alpha_deg=0, ds=0.1))


def state_last_seq(path: Path) -> int:
    """The last step a board with ``--state path`` executed (-1: none yet)."""
    data = path.read_bytes() if path.exists() else b""
    if len(data) < 24:
        return -1
    last: int = struct.unpack_from("<q", data, 16)[0]
    return last


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def wait_for_fifth(state: Path, n: int, planner: Proc | subprocess.Popen[str]) -> None:
    """Until the board of ``state`` has executed a fifth of the run's ``n`` events; a
    planner that ends before (a stall past a short lease on a loaded machine, say) fails
    the test at once with its own words."""
    popen = planner.popen if isinstance(planner, Proc) else planner
    deadline = time.monotonic() + STARTUP_S
    while state_last_seq(state) < n // 5:
        if popen.poll() is not None:
            err = planner.stderr() if isinstance(planner, Proc) else popen.communicate()[1]
            raise AssertionError(
                f"the planner exited {popen.returncode} before the board got a fifth "
                f"through (step {state_last_seq(state)} of {n}): {err}"
            )
        assert time.monotonic() < deadline, "timed out waiting for the board to get a fifth through"
        time.sleep(0.01)


def wait_until_still(path: Path, quiet: float = 0.5, timeout: float = 30) -> int:
    """The board's last step once it has not moved for ``quiet`` s."""
    deadline = time.monotonic() + timeout
    last, since = state_last_seq(path), time.monotonic()
    while time.monotonic() - since < quiet:
        assert time.monotonic() < deadline, "the board never came to rest"
        time.sleep(0.02)
        now = state_last_seq(path)
        if now != last:
            last, since = now, time.monotonic()
    return last


def executed_counts(board_out: str) -> list[tuple[int, int, int]]:
    """Per run, from a board's summary: (executed, duplicates, rejected)."""
    found = re.findall(r"run \S+: (\d+) executed, (\d+) duplicates, (\d+) rejected", board_out)
    return [(int(a), int(b), int(c)) for a, b, c in found]


def refusals(board_out: str) -> tuple[int, int, int]:
    """From a board's summary: how many messages it refused as busy, resumes as held, and
    messages of a stopped run."""
    found = re.search(r"rejects \((\d+) busy, (\d+) held, (\d+) after a stop\)", board_out)
    assert found is not None, board_out
    return int(found.group(1)), int(found.group(2)), int(found.group(3))


class Planned(NamedTuple):
    """A planner's summary: its run id and counts."""

    run: str
    acknowledged: int
    steps: int
    sent: int
    resent: int


def planned(out: str) -> Planned:
    match = re.search(
        r"^run (0x[0-9a-f]{8}): (\d+)/(\d+) events acknowledged, "
        r"(\d+) step sends \((\d+) steps sent again",
        out,
        re.M,
    )
    assert match is not None, out
    run, *counts = match.groups()
    return Planned(run, *map(int, counts))


@pytest.fixture(scope="module", params=["zenoh", "can"])
def router(request: pytest.FixtureRequest) -> Iterator[list[str]]:
    """The wire's options: clients of a zenoh router, or a python-can-remote bus.

    One router (or bus server) per module and wire, shared by its tests: each test's
    boards and planners are gone when it ends (``spawn``), and the router keeps nothing
    of them (a board's liveliness token goes with its session).
    """
    with ExitStack() as stack:

        def start(argv: list[str]) -> Proc:
            proc = Proc(argv)
            stack.callback(proc.stop)
            return proc

        if request.param == "can":
            url = can_remote_bus(start, "crash")
            yield ["--transport", "can", "--bench", "crash", "--can-interface", "remote",
                   "--can-channel", url]  # fmt: skip
            return
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        start([*PIEZOVIZ, "router", "--listen", endpoint]).wait_for_line("router listening")
        yield ["--transport", "zenoh", "--bench", "crash", "--mode", "client", "--connect",
               endpoint]  # fmt: skip


def start_board(
    spawn: Callable[[list[str]], Proc],
    router: list[str],
    state: Path,
    *options: str,
) -> Proc:
    board = spawn([*PIEZOVIZ, "board", *router, "--state", str(state), *options])
    board.wait_for_line("ready")
    return board


def planner_argv(router: list[str], *options: str) -> list[str]:
    return [*PIEZOVIZ, "run", "--board", "external", "--board-timeout", "20", *CURVE, *router,
            *options]  # fmt: skip
