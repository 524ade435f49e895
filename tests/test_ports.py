"""Loopback ports: a free one to listen on, and waiting until one accepts (piezoviz.ports)."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from piezoviz import ports
from piezoviz.errors import PiezovizError
from piezoviz.ports import LOOPBACK, wait_for_port

#: The library's own (tests/conftest.py gives the other tests ports of their worker's).
free_port = getattr(ports.free_port, "__wrapped__", ports.free_port)


def test_a_free_port_can_be_listened_on_at_once() -> None:
    port = free_port()
    assert 1024 <= port <= 65535
    with socket.socket() as sock:
        sock.bind((LOOPBACK, port))
        sock.listen()
        wait_for_port(port, 5.0)  # returns: something accepts


def test_waiting_for_a_closed_port_ends_in_one_message_naming_what_was_awaited() -> None:
    port = free_port()
    closed = rf"^the relay did not open 127\.0\.0\.1:{port} within "
    with pytest.raises(PiezovizError, match=closed):
        wait_for_port(port, 0.3, what="the relay")


def test_a_process_that_exits_ends_the_wait_at_once_with_its_code() -> None:
    proc = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    proc.wait(30)
    with pytest.raises(PiezovizError, match=r"^the relay exited at once \(code 3\)$"):
        wait_for_port(free_port(), 60.0, proc, what="the relay")
