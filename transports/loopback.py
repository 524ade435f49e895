"""An in-process transport: every endpoint of a process on one bench shares queues.

For tests and for the internal board of ``piezoviz run``; messages are passed
as objects (no encoding), so it measures the bench's own logic, not a wire.
"""

from __future__ import annotations

import threading
from typing import ClassVar

from transports.base import Inbox, RoleLike, Transport, TransportError
from transports.messages import KEPT_STREAMS, STREAMS, Message, RunInfo, Stop
from transports.protocol import ANY_BENCH, HEARS, Role


class LoopbackTransport(Transport):
    """All ``LoopbackTransport`` endpoints of a ``channel`` see each other's messages."""

    name = "loopback"
    _lock: ClassVar[threading.Lock] = threading.Lock()
    _endpoints: ClassVar[dict[str, list[LoopbackTransport]]] = {}

    def __init__(
        self, bench: str, role: RoleLike, *, channel: str = "default", listens: bool = True
    ) -> None:
        super().__init__(bench, role)
        self.channel = channel
        self.listens = listens  # False: an endpoint that only sends
        # a monitor drops what does not fit; the others wait for room (see Inbox)
        self._inbox: Inbox[tuple[str, Message]] = Inbox(
            lossy=self.role == Role.MONITOR, tag=lambda item: (item[0], STREAMS[type(item[1])])
        )
        self._announced: RunInfo | None = None  # a planner's last announcement: asked for
        with self._lock:
            self._endpoints.setdefault(channel, []).append(self)

    def _wants(self, bench: str, msg: Message) -> bool:
        return (
            self.listens
            and self.bench in (ANY_BENCH, bench)
            and STREAMS[type(msg)] in HEARS[self.role]
        )

    def send(self, msg: Message) -> None:
        if self._closed:
            raise TransportError(f"loopback transport for bench {self.bench!r} is closed")
        with self._lock:
            peers = [p for p in self._endpoints.get(self.channel, ()) if p is not self]
        for peer in peers:
            if peer._wants(self.bench, msg):
                peer._inbox.put(
                    (self.bench, msg),
                    urgent=isinstance(msg, Stop),
                    keep=STREAMS[type(msg)] in KEPT_STREAMS,
                )
        if isinstance(msg, RunInfo):
            self._announced = msg
        self.sent += 1

    def ask_announcement(self, bench: str, run: int) -> bool:
        with self._lock:
            peers = [p for p in self._endpoints.get(self.channel, ()) if p is not self]
        for peer in peers:
            info = peer._announced
            if peer.role == Role.PLANNER and peer.bench == bench and info and info.run == run:
                self._inbox.put((bench, info), keep=True)
        return True

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        return self._inbox.get(timeout)

    def peer_alive(self) -> bool | None:
        with self._lock:
            peers = self._endpoints.get(self.channel, ())
            return any(
                p.role == Role.BOARD and p.bench == self.bench for p in peers if p is not self
            )

    def boards_up(self) -> frozenset[str] | None:
        with self._lock:
            peers = self._endpoints.get(self.channel, ())
            return frozenset(
                p.bench
                for p in peers
                if p.role == Role.BOARD and self.bench in (ANY_BENCH, p.bench)
            )

    def sibling(self, bench: str, role: RoleLike, *, listens: bool = True) -> LoopbackTransport:
        return LoopbackTransport(bench, role, channel=self.channel, listens=listens)

    def _close(self) -> None:
        with self._lock:
            peers = self._endpoints.get(self.channel, [])
            if self in peers:
                peers.remove(self)
        self._inbox.close()
