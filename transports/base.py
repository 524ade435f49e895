"""One transport abstraction, in the manner of python-can's ``BusABC``.

A :class:`Transport` is one endpoint on one bench's wire.  Backends implement a
small surface (:meth:`Transport.send`, :meth:`Transport._recv_internal`,
:meth:`Transport._close`); the base class does the common work once: timeouts,
counting, idempotent close, context manager and iteration.  Backends are named
in a lazy registry (:data:`BACKENDS`) so that ``--transport NAME`` imports only
the backend it needs, and a backend that cannot be imported is one clear
:class:`TransportError`.
"""

from __future__ import annotations

import importlib
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter, deque
from collections.abc import Callable, Iterator
from typing import Any, Final, Generic, Self, TypeVar

from transports.messages import Message
from transports.protocol import Role, RoleName, bench_name_problem

#: What a role is given as: the enum or its spelling.
RoleLike = Role | RoleName
ROLES: Final = tuple(r.value for r in Role)


class TransportError(Exception):
    """Anything the wire cannot do: say what, and what to do about it."""


class EndpointError(TransportError):
    """An endpoint that cannot exist: a bad bench name, an unknown role, a '*' that sends.

    The caller's input was wrong (the command line reports it as a usage error).
    """


T = TypeVar("T")

#: What a receive queue holds by default (messages or payloads).
RECEIVE_QUEUE: Final = 65536
#: Bytes of payload a lossy (monitor's) receive queue holds by default: a burst of the
#: fastest wire, no more.  A monitor's memory is bounded by bytes, not by messages (a
#: message may carry one ack or 64 steps).
LOSSY_BYTES: Final = 8 * 2**20


class Inbox(Generic[T]):
    """A bounded receive queue with an urgent lane (a Stop overtakes what is queued).

    ``lossy``: when full, :meth:`put` drops the new item and counts it in
    :attr:`dropped` (a monitor: the wire's senders never wait for it); else it
    waits for room (a board or planner: flow control, nothing lost).
    ``max_bytes`` (with ``size``, an item's bytes) also bounds a lossy inbox by
    the bytes it holds.  An item put with ``keep`` (small and essential: an ack, an
    announcement) is never dropped for the bytes held, and only past twice the
    capacity.  ``tag`` names what a dropped item was (e.g. its bench and stream):
    :attr:`dropped_by` counts the drops by it.  :attr:`high_water` is the most items
    it ever held.
    """

    def __init__(
        self,
        capacity: int = RECEIVE_QUEUE,
        *,
        lossy: bool = False,
        max_bytes: int | None = None,
        size: Callable[[T], int] | None = None,
        tag: Callable[[T], tuple[str, str]] | None = None,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"an inbox holds at least one item, not {capacity}")
        if max_bytes is not None and (max_bytes < 1 or size is None or not lossy):
            raise ValueError("a byte bound needs max_bytes >= 1, a size function and lossy")
        self.capacity, self.lossy = capacity, lossy
        self.max_bytes, self._size = max_bytes, size
        self.bytes = 0  # held now (with max_bytes)
        self._items: deque[T] = deque()
        self._urgent: deque[T] = deque()
        self._ready = threading.Condition(threading.Lock())
        self.dropped = 0
        #: Items dropped, by their ``tag``.
        self.dropped_by: Counter[tuple[str, str]] = Counter()
        self._tag = tag
        self.high_water = 0
        self._closed = False

    def __len__(self) -> int:
        return len(self._items) + len(self._urgent)

    def put(self, item: T, *, urgent: bool = False, keep: bool = False) -> bool:
        """Queue ``item``; False if it was dropped (lossy and full, or closed)."""
        with self._ready:
            if urgent:
                self._urgent.append(item)  # few and small: never refused
            else:
                capacity = 2 * self.capacity if keep and self.lossy else self.capacity
                while len(self._items) >= capacity and not self._closed:
                    if self.lossy:
                        return self._drop(item)
                    self._ready.wait(0.1)
                if self._closed:
                    return False
                if self._size is not None and self.max_bytes is not None:
                    n = self._size(item)
                    if self.bytes + n > self.max_bytes and self._items and not keep:
                        return self._drop(item)
                    self.bytes += n
                self._items.append(item)
            self.high_water = max(self.high_water, len(self._items) + len(self._urgent))
            self._ready.notify_all()
            return True

    def _drop(self, item: T) -> bool:
        """Count ``item`` as dropped (the lock is held); returns False, as :meth:`put` does."""
        self.dropped += 1
        if self._tag is not None:
            self.dropped_by[self._tag(item)] += 1
        return False

    def drops(self) -> dict[tuple[str, str], int]:
        """A copy of :attr:`dropped_by`."""
        with self._ready:
            return dict(self.dropped_by)

    def get(self, timeout: float | None) -> T | None:
        """The next item (urgent ones first), or None after ``timeout`` s."""
        with self._ready:
            if not (self._urgent or self._items):
                if timeout is not None and timeout <= 0:
                    return None
                self._ready.wait_for(lambda: self._urgent or self._items or self._closed, timeout)
            if self._urgent:
                item = self._urgent.popleft()
            elif self._items:
                item = self._items.popleft()
                if self._size is not None:
                    self.bytes -= self._size(item)
            else:
                return None
            self._ready.notify_all()
            return item

    def close(self) -> None:
        """Wake every waiter; later puts are dropped."""
        with self._ready:
            self._closed = True
            self._ready.notify_all()


class BoardConflictError(TransportError):
    """Another board already serves this bench (or this CAN node): this one must not start."""


class Transport(ABC):
    """One endpoint of a bench's wire.

    A ``planner`` sends :class:`~transports.messages.Steps`/``Sync`` and
    receives what boards say; a ``board`` receives steps and sends the rest; a
    ``monitor`` only listens, to everything.  ``bench`` names the bench; ``'*'``
    (monitors only) listens to every bench, and :meth:`recv_from` tells which.
    """

    name: str = "abstract"
    #: The largest sequence number every message of this wire carries (None: any).
    max_seq: int | None = None

    def __init__(self, bench: str, role: RoleLike) -> None:
        if role not in ROLES:
            raise EndpointError(f"unknown role {role!r}: use one of {', '.join(ROLES)}")
        problem = bench_name_problem(bench, any_allowed=role == Role.MONITOR)
        if problem is not None:
            raise EndpointError(problem)
        self.bench = bench
        self.role = Role(role)
        self.sent = 0
        self.received = 0
        #: Payloads or frames that arrived but did not decode (counted, never raised).
        self.rejected = 0
        self._closed = False

    # -- the backend's surface -------------------------------------------------
    @abstractmethod
    def send(self, msg: Message) -> None:
        """Send one message; raises :class:`TransportError` if the wire refuses it."""

    @abstractmethod
    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        """Wait up to ``timeout`` s (None: forever) for one decoded message.

        Returns ``(bench, message)``, or None on timeout.  Undecodable input is
        counted in :attr:`rejected` and skipped, never raised.
        """

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release the backend's resources (called once)."""

    def ready_to_send(self, kind: type[Message]) -> None:  # noqa: B027 - optional hook
        """Make ready now what the first :meth:`send` of a ``kind`` would (a backend that
        declares on first use), sending nothing: so that the first one (a Stop) goes at
        once when it is sent."""

    def peer_alive(self) -> bool | None:
        """Whether a board is up on this bench (None: this transport cannot tell)."""
        return None

    def why_unheard(self) -> str | None:
        """Why this transport may hear no one, if the backend can see a reason in its own
        settings (asked once nothing was heard: it may take a probe of the network)."""
        return None

    def boards_up(self) -> frozenset[str] | None:
        """The benches whose board is up as this endpoint sees them: its own bench, or
        every bench for a ``'*'`` monitor (None: this transport cannot tell; then a board
        is up while it is heard)."""
        return None

    def sibling(self, bench: str, role: RoleLike, *, listens: bool = True) -> Transport:
        """Another endpoint on this one's wire (a zenoh session, a loopback channel): as
        ``role`` on ``bench``, closed by whoever asked for it; ``listens=False``: one that
        only sends (it receives nothing, nor watches its boards: :meth:`peer_alive` is
        None where the wire would say).  A ``'*'`` monitor that must say something to
        one bench (a Stop) says it through a sibling."""
        raise TransportError(f"the {self.name} transport cannot open another endpoint on its wire")

    def serving_boards(self) -> dict[str, set[tuple[int, int]]] | None:
        """The boards that say they serve, apart from their messages (zenoh: their
        liveliness tokens), by bench: the (id, instance) of each.  A monitor that never
        hears the heartbeats of one of them knows that it is not hearing that board.
        None: this wire has no such word (its boards are known by their messages only)."""
        return None

    def claim_bench(  # noqa: B027 - optional
        self, board_id: int, wait_s: float, instance: int = 0
    ) -> None:
        """Make this board (role board, id ``board_id``) the only one of its bench.

        Looks ``wait_s`` s at most for another board of the bench and raises
        :class:`BoardConflictError`, naming it, if there is one; else announces
        this one (where the backend has a way).  ``instance`` (random per board
        process, not 0) tells this board from another of the same id: one whose
        state file was copied or is shared is another board all the same.  The
        default: nothing to look at.
        """

    def ask_announcement(self, bench: str, run: int) -> bool:
        """Ask the planner of run ``run`` on ``bench`` (a monitor's question) to say its
        announcement again, for a monitor that heard the run without it.  The answer, if
        that planner is there to give it, comes as a :class:`~transports.messages.RunInfo`
        from :meth:`recv_from`, as a planner's own announcement does.  False: this wire has
        no way to ask (a planner repeats its announcement while its run lasts instead)."""
        return False

    def counts(self) -> dict[str, int]:
        """What went through the wire, by name (backends add their faults, e.g. CAN's
        ``error_frames``): for summaries and tests.  ``dropped``: messages that arrived
        while the receive queue was full and were dropped (a monitor that cannot keep
        up; boards and planners wait instead); ``queue_high_water``: the most messages
        the receive queue held."""
        return {
            "sent": self.sent,
            "received": self.received,
            "rejected": self.rejected,
            "dropped": self.dropped,
            "queue_high_water": self.queue_high_water,
        }

    #: Whether a Stop must overtake what is already queued even where that costs (CAN
    #: reads ahead of its queue for it); a paced board sets it.
    stops_first = False
    #: The receive queue, for backends that keep one (see :class:`Inbox`).
    _inbox: Inbox[Any] | None = None

    @property
    def dropped(self) -> int:
        """Messages dropped because the receive queue was full (monitors only)."""
        return 0 if self._inbox is None else self._inbox.dropped

    def dropped_by(self) -> dict[tuple[str, str], int]:
        """The messages of :attr:`dropped`, by ``(bench, stream)`` (a
        :class:`~transports.protocol.Stream`'s value): whose they were, and what."""
        return {} if self._inbox is None else self._inbox.drops()

    @property
    def queue_high_water(self) -> int:
        """The most messages the receive queue held at once."""
        return 0 if self._inbox is None else self._inbox.high_water

    # -- common work -------------------------------------------------------------
    def recv(self, timeout: float | None = None) -> Message | None:
        """The next message, or None after ``timeout`` seconds."""
        got = self.recv_from(timeout)
        return None if got is None else got[1]

    def recv_from(self, timeout: float | None = None) -> tuple[str, Message] | None:
        """Like :meth:`recv`, with the bench the message came from."""
        if self._closed:
            raise TransportError(f"{self.name} transport for bench {self.bench!r} is closed")
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            got = self._recv_internal(remaining)
            if got is not None:
                self.received += 1
                return got
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def close(self) -> None:
        """Close the endpoint: prompt and idempotent."""
        if not self._closed:
            self._closed = True
            self._close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Message]:
        while not self._closed:
            msg = self.recv(timeout=0.1)
            if msg is not None:
                yield msg

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} bench={self.bench!r} role={self.role} {state}>"


#: name -> (module, class); imported only when used.
BACKENDS: Final[dict[str, tuple[str, str]]] = {
    "loopback": ("transports.loopback", "LoopbackTransport"),
    "zenoh": ("transports.zenoh", "ZenohTransport"),
    "can": ("transports.can", "CanTransport"),
}


def backend_class(name: str) -> type[Transport]:
    """The transport class registered as ``name``."""
    try:
        module_name, class_name = BACKENDS[name]
    except KeyError:
        raise TransportError(
            f"unknown transport {name!r}: use one of {', '.join(sorted(BACKENDS))}"
        ) from None
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise TransportError(
            f"the {name} transport needs a package that is not installed ({exc.name}): "
            f"pip install piezoviz"
        ) from exc
    cls: type[Transport] = getattr(module, class_name)
    return cls


def open_transport(name: str, bench: str, role: RoleLike, **options: Any) -> Transport:
    """Open a transport by registry name; ``options`` go to the backend."""
    return backend_class(name)(bench, role, **options)
