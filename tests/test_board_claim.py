"""One board per bench when several start at the same instant: exactly one serves, the lowest
id among those claiming together, and every other refuses with one line naming another board.
Two processes never serve one board identity: a second board on the same ``--state`` file is
refused by the file's lock (naming the first's pid), one of the same id elsewhere (its state
file copied) by the claim, which tells two processes of one id apart by their instance.

In one process (boards released by a barrier, over zenoh and CAN), and as processes started
at once (clients of a zenoh router; python-can-remote).  A board that serves is never
displaced by one started later: test_run_safety.py and test_run_guards.py.
"""

from __future__ import annotations

import itertools
import os
import re
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
from process_helpers import PIEZOVIZ, Proc, can_remote_bus, spawn

from piezoviz.board import StateFileLockedError, StateLock, VirtualBoard, read_state
from piezoviz.ports import free_port
from piezoviz.resume import board_state
from piezoviz.runresult import BenchError
from transports.base import BoardConflictError, Transport, open_transport
from transports.protocol import Status

__all__ = ["spawn"]  # a fixture

_names = itertools.count()
BOARDS = 3
ROUNDS = 3


@contextmanager
def boards(kind: str, n: int) -> Iterator[list[VirtualBoard]]:
    """``n`` boards (not serving) of one fresh bench over ``kind``, each on its endpoint."""
    name = f"claim{next(_names)}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ExitStack() as stack:
        out = []
        for i in range(n):
            if kind == "zenoh":
                where = {"listen": [endpoint]} if i == 0 else {"connect": [endpoint]}
                t: Transport = open_transport(kind, name, "board", **where)
            else:
                t = open_transport(kind, name, "board", channel=f"pz-{name}")
            stack.callback(t.close)
            out.append(VirtualBoard(t))
        yield out


def claim_together(group: list[VirtualBoard]) -> list[BaseException | None]:
    """Every board of ``group`` claims its bench at once (a barrier); what each got."""
    n = len(group)
    barrier = threading.Barrier(n)
    got: list[BaseException | None] = [None] * n

    def claim(i: int) -> None:
        barrier.wait()
        try:
            group[i].claim_bench(0.6)
        except BoardConflictError as exc:
            got[i] = exc

    threads = [
        threading.Thread(target=claim, args=(i,), name=f"claim-{i}") for i in range(len(group))
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(10)
    return got


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["zenoh", "can"])
def test_boards_claiming_at_once_leave_exactly_the_lowest_id_serving(kind: str) -> None:
    for _ in range(ROUNDS):
        with boards(kind, BOARDS) as group:
            got = claim_together(group)
            ids = [b.board_id for b in group]
            serving = [b.board_id for b, exc in zip(group, got, strict=True) if exc is None]
            assert serving == [min(ids)], (ids, got)
            for board, exc in zip(group, got, strict=True):
                if exc is not None:
                    named = {int(h, 16) for h in re.findall(r"0x([0-9a-f]{8})", str(exc))}
                    assert named, exc
                    assert named <= set(ids) - {board.board_id}, (ids, exc)
            # the one that serves keeps its bench against a board started after it
            winner = group[ids.index(min(ids))]
            late = next(b for b, exc in zip(group, got, strict=True) if exc is not None)
            with winner, pytest.raises(BoardConflictError, match=f"{winner.board_id:08x}"):
                late.claim_bench(0.6)


def test_a_claiming_boards_heartbeat_is_starting_and_never_taken_for_the_benchs_board() -> None:
    with boards("can", 1) as (board,):
        planner = open_transport("can", board.transport.bench, "planner",
                                 channel=f"pz-{board.transport.bench}")  # fmt: skip
        with planner:
            claim = threading.Thread(target=board.claim_bench, args=(0.6,), name="claim")
            claim.start()
            heard = planner.recv(2.0)
            claim.join(5)
            assert heard is not None
            assert getattr(heard, "status", None) == Status.STARTING
            assert heard.board == board.board_id  # type: ignore[union-attr]
            with pytest.raises(BenchError, match="no board heartbeat"):
                board_state(planner, 0.3)  # claimed, not yet serving: only starting heard
            with board:
                assert board_state(planner, 5).status == Status.IDLE


def _wire(kind: str, spawn: Callable[[list[str]], Proc], *, routed: bool = True) -> list[str]:
    """Options of a wire between processes: python-can-remote, a zenoh router's clients, or
    zenoh peers (``routed=False``: they meet at this test run's rendezvous)."""
    if kind == "can":
        url = can_remote_bus(spawn, "claim")
        return ["--transport", "can", "--can-interface", "remote", "--can-channel", url]
    if not routed:
        return ["--transport", "zenoh"]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    spawn([*PIEZOVIZ, "router", "--listen", endpoint]).wait_for_line("router listening")
    return ["--transport", "zenoh", "--mode", "client", "--connect", endpoint]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["zenoh", "can"])
def test_boards_started_at_once_as_processes_leave_exactly_one_serving(
    kind: str,
    spawn: Callable[[list[str]], Proc],
    tmp_path: Path,
) -> None:
    wire = _wire(kind, spawn)
    n = 4
    states = [tmp_path / f"b{i}.state" for i in range(n)]
    procs = [spawn([*PIEZOVIZ, "board", *wire, "--bench", "lab1", "--state", str(s)])
             for s in states]  # fmt: skip
    ids: list[int] = []
    for state in states:  # each board writes its id before it claims
        ids.append(wait_for_state(state))
    refused = {}
    for i, proc in enumerate(procs):
        try:
            proc.wait_for_line("ready", timeout=30)
        except AssertionError:
            code, _, err = proc.finish(30)
            refused[i] = (code, err)
    assert len(refused) == n - 1, refused
    (winner,) = set(range(n)) - set(refused)
    assert procs[winner].popen.poll() is None  # serves on
    for i, (code, err) in refused.items():
        assert code == 2, err
        (line,) = err.strip().splitlines()
        assert "is already served by board 0x" in line, line
        named = {int(h, 16) for h in re.findall(r"0x([0-9a-f]{8})", line)}
        assert named, line
        assert named <= set(ids) - {ids[i]}, (ids, line)
    code, _, _ = procs[winner].stop()
    assert code == 0


def wait_for_state(path: Path, timeout: float = 30.0) -> int:
    """The board id in ``path`` once the board has written it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        state = read_state(path) if path.exists() else None
        if state is not None:
            return state.board_id
        time.sleep(0.02)
    raise AssertionError(f"no board state in {path} within {timeout} s")


# -- twins: two processes of one board identity ---------------------------------------------
def test_a_state_file_is_held_by_one_board_until_it_closes(tmp_path: Path) -> None:
    state = tmp_path / "s.state"
    with open_transport("loopback", "lock", "board") as wire:
        first = VirtualBoard(wire, state_file=state)
        with pytest.raises(
            StateFileLockedError, match=rf"in use by another board \(pid {os.getpid()} on host "
        ):
            VirtualBoard(wire, state_file=state)
        with pytest.raises(StateFileLockedError):
            StateLock(state)  # also before the state is read (the command's early check)
        first.close_state()
        second = VirtualBoard(wire, state_file=state)  # free again
        assert second.board_id == first.board_id  # the file's id, kept
        assert second.instance != first.instance
        second.close_state()


@pytest.mark.parametrize("kind", ["zenoh", "can"])
def test_a_board_of_the_same_id_is_refused_while_one_serves(kind: str) -> None:
    with boards(kind, 2) as (serving, twin):
        twin.board_id = serving.board_id  # a copied state file
        serving.claim_bench(0.6)
        with serving, pytest.raises(BoardConflictError, match="own id in another process") as got:
            twin.claim_bench(0.6)
        assert f"{serving.board_id:#010x}" in str(got.value)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["zenoh", "can"])
def test_boards_of_one_id_claiming_at_once_leave_exactly_one_serving(kind: str) -> None:
    for _ in range(3):
        with boards(kind, 3) as group:
            for board in group[1:]:
                board.board_id = group[0].board_id
            got = claim_together(group)
            assert sum(exc is None for exc in got) == 1, got
            lowest = min(b.instance for b in group)
            (winner,) = (b for b, exc in zip(group, got, strict=True) if exc is None)
            assert winner.instance == lowest
            for exc in got:
                if exc is not None:
                    assert "own id in another process" in str(exc), exc


def _refusal(proc: Proc) -> str:
    code, out, err = proc.finish(30)
    assert code == 2, (out, err)
    assert "ready" not in out, out
    (line,) = err.strip().splitlines()
    return line


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kind", "routed"),
    [("zenoh", False), ("zenoh", True), ("can", True)],
    ids=["peers", "router", "can"],
)
def test_a_second_board_on_one_state_file_is_refused_naming_the_first(
    kind: str, routed: bool, spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    wire = _wire(kind, spawn, routed=routed)
    state = tmp_path / "s.state"
    bench = f"twins-{kind}-{'router' if routed else 'peers'}"
    board = [*PIEZOVIZ, "board", *wire, "--bench", bench, "--state", str(state)]
    first = spawn(board)
    first.wait_for_line("ready", timeout=30)
    line = _refusal(spawn(board))
    assert f"in use by another board (pid {first.popen.pid} on host " in line, line
    # a copy of the file: the same id in another process, refused on the wire
    copy = tmp_path / "copy.state"
    copy.write_bytes(state.read_bytes())
    line = _refusal(spawn([*board[:-1], str(copy)]))
    assert "own id in another process" in line, line
    assert first.popen.poll() is None  # the first serves on
    # kill -9 frees the file at once: a restart serves
    first.popen.send_signal(signal.SIGKILL)
    first.finish(10)
    spawn(board).wait_for_line("ready", timeout=30)


def test_the_lock_is_released_by_the_kernel_when_its_holder_dies(tmp_path: Path) -> None:
    state = tmp_path / "s.state"
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child holds the lock and is killed with it held
        os.close(r)
        StateLock(state)
        os.write(w, b"1")
        signal.pause()
        os._exit(0)
    os.close(w)
    assert os.read(r, 1) == b"1"
    os.close(r)
    with pytest.raises(StateFileLockedError, match=f"pid {pid} "):
        StateLock(state)
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    StateLock(state).close()
    assert re.fullmatch(rf"{os.getpid()} \S+\n", (tmp_path / "s.state.lock").read_text())
