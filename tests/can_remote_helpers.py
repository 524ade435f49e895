"""A python-can-remote server for tests and benchmarks: a CAN bus over a websocket on loopback."""

from __future__ import annotations

import contextlib
import subprocess
import time
from collections.abc import Iterator

import can

from transports.base import TransportError
from transports.can import DEFAULT_CHANNEL, remote_server_command


@contextlib.contextmanager
def remote_server(
    port: int, *, channel: str = DEFAULT_CHANNEL, timeout: float = 15.0
) -> Iterator[str]:
    """Run :func:`remote_server_command` until the block ends; yields its ``ws://`` URL.

    Returns once a client can connect (TransportError after ``timeout`` s).
    """
    server = subprocess.Popen(
        remote_server_command(port, channel=channel),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"ws://127.0.0.1:{port}/"
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                can.Bus(interface="remote", channel=url).shutdown()
                break
            except (OSError, can.CanError) as exc:
                if server.poll() is not None or time.monotonic() > deadline:
                    raise TransportError(
                        f"python-can-remote did not start on {url}: {exc}"
                    ) from None
                time.sleep(0.1)
        yield url
    finally:
        server.terminate()
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(timeout=10)
