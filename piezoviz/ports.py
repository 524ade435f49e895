"""TCP ports on loopback: a free one to listen on, and waiting until one accepts.

Used by the library (the rerun web server, in-process zenoh pairs), the tests,
benchmarks and examples alike: one helper per job.
"""

from __future__ import annotations

import socket
import subprocess
import time
from typing import Final

from piezoviz.errors import PiezovizError

LOOPBACK: Final = "127.0.0.1"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOOPBACK, 0))
        port: int = sock.getsockname()[1]
        return port


def wait_for_port(
    port: int,
    timeout: float,
    proc: subprocess.Popen[bytes] | subprocess.Popen[str] | None = None,
    *,
    what: str = "the server",
) -> None:
    """Wait until something accepts TCP connections on 127.0.0.1:``port``.

    ``proc``: the process meant to open it; its exit ends the wait at once.
    Raises :class:`PiezovizError` naming ``what`` when the port stays closed
    for ``timeout`` s or ``proc`` exits first.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise PiezovizError(f"{what} exited at once (code {proc.returncode})")
        try:
            with socket.create_connection((LOOPBACK, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise PiezovizError(f"{what} did not open {LOOPBACK}:{port} within {timeout:g} s")
