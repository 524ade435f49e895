"""Two processes never serve one board identity: a second board on the same ``--state``
file is refused at once by the file's lock (naming the first's pid), and a board of the
same id elsewhere (its state file copied) is refused by the claim on the wire, which tells
two processes of one id apart by their instance.

Over zenoh (peers, and clients of a router) and CAN (the in-process virtual bus, and
python-can-remote between processes); a ``kill -9`` of the holder frees the file at once.
"""

from __future__ import annotations

import os
import re
import signal
from collections.abc import Callable
from pathlib import Path

import pytest
from process_helpers import PIEZOVIZ, Proc, can_remote_bus, spawn
from test_board_claim import boards, claim_together

from piezoviz.board import StateFileLockedError, StateLock, VirtualBoard
from piezoviz.ports import free_port
from transports.base import BoardConflictError, open_transport

__all__ = ["spawn"]  # a fixture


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


def _wire(kind: str, spawn: Callable[[list[str]], Proc], *, routed: bool) -> list[str]:
    if kind == "can":
        url = can_remote_bus(spawn, "twins")
        return ["--transport", "can", "--can-interface", "remote", "--can-channel", url]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    if not routed:  # peers: they meet at this test run's rendezvous
        return ["--transport", "zenoh"]
    spawn([*PIEZOVIZ, "router", "--listen", endpoint]).wait_for_line("router listening")
    return ["--transport", "zenoh", "--mode", "client", "--connect", endpoint]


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
