"""The bench over zenoh (eclipse-zenoh 1.x): :class:`ZenohTransport`.

Key expressions, one namespace per bench (the layout is :mod:`transports.protocol`'s)::

    piezo/<bench>/<stream>    a stream: step, stop, ack, telemetry, run (protocol.Stream)
    piezo/<bench>/run?run=<8 hex>  a planner's queryable: that run's RunInfo (asked by a
                              monitor that missed the announcement)
    piezo/<bench>/board       liveliness token, held while a board is up
    piezo/<bench>/board/<id>/<instance>  liveliness token of the board with that id and
                              process instance (8 hex digits each), declared once it has
                              claimed the bench (:meth:`claim_bench`)
    piezo/<bench>/board/starting/<id>/<instance>  liveliness token of a board while it
                              claims the bench

Each role subscribes to the streams it hears (:data:`~transports.protocol.HEARS`).
Payloads are the msgpack form of :mod:`transports.messages` (:mod:`transports.codec`,
encoding ``application/msgpack;piezoviz.messages/1``); one that does not decode, or
a message on the wrong key, is counted in ``rejected`` and dropped.  Order is kept
per key.  Defaults keep everything on this machine: peer mode, multicast scouting
off, a listener on ``tcp/127.0.0.1:0``, connections only to the endpoints given.
Commands are put with ``CongestionControl.BLOCK``: a slow board slows the planner
and nothing is lost; a monitor drops what it cannot take, and counts it by bench and
key (:meth:`~transports.base.Transport.dropped_by`), and holds at most
:data:`~transports.base.LOSSY_BYTES` of steps and telemetry: the acks, heartbeats,
rejects and announcements (:data:`~transports.messages.KEPT_STREAMS`) it always takes.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import threading
import time
import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final, Literal

import zenoh

from transports.base import (
    LOSSY_BYTES,
    BoardConflictError,
    Inbox,
    RoleLike,
    Transport,
    TransportError,
)
from transports.codec import MEDIA_TYPE, SCHEMA, CodecError, MessageCodec, kind_of
from transports.messages import KEPT_STREAMS, STREAMS, Message, RunInfo
from transports.protocol import (
    ANY_BENCH,
    HEARS,
    MessageKind,
    Role,
    Stream,
    bench_of_key,
    board_token,
    board_tokens,
    parse_board_token,
    parse_stream_key,
    stream_key,
)

Mode = Literal["peer", "client"]
MODES: Final = ("peer", "client")

#: The listener of a peer when neither the config file nor ``listen`` names one.
LOOPBACK_LISTEN: Final = "tcp/127.0.0.1:0"
#: Where a client looks for its router when nothing else is said.
DEFAULT_ROUTER: Final = "tcp/127.0.0.1:7447"
#: Samples a subscriber's zenoh FIFO channel holds (filled by zenoh's thread without the
#: GIL).  One thread per subscriber moves them into a bounded :class:`~transports.base.Inbox`
#: of as many: a board's or planner's, when full, makes the mover wait (and zenoh, in turn,
#: the sender); a monitor's drops what does not fit and counts it (``counts()["dropped"]``),
#: so nothing on the bench waits for a monitor.  A Stop goes to the inbox's urgent lane.
RECEIVE_CAPACITY: Final = 65536
#: Samples a ``newest_only`` monitor takes from zenoh's channel at once, at most, before
#: passing on each key's newest (a bound on how long it holds what it has).
NEWEST_BURST: Final = 4096
#: Samples of a stream a ``newest_only`` monitor's zenoh channel holds before it lets the
#: oldest go (a lab that is given too little CPU reads what is recent, not a backlog): a
#: fraction of a second of 64 benches' acks, and many of each bench's newest.
NEWEST_RING: Final = 1024
#: The messages of which a ``newest_only`` monitor keeps the newest (their tags).
_SUPERSEDED: Final = frozenset({MessageKind.ACK.value, MessageKind.TELEMETRY.value})
#: How long (s) after its last put a transport keeps its session open on close.  Closing
#: right after the last put can lose its tail for a slow subscriber behind a router (a
#: '*' monitor of many benches), and zenoh says nothing; neither the router's queues nor
#: its ``wait_before_close`` prevent it.
LINGER: Final = 0.5
#: ``connect/retry``: how a session re-connects to a router that went away (ms), unless
#: the config file sets it.  A client keeps its session while its router is away and
#: declares its subscribers and tokens again when it is back; a back-off shorter than
#: zenoh's own (1 s up to 4 s) notices a router back sooner.  What was put meanwhile is
#: lost (the planner re-syncs the board: :mod:`piezoviz.streaming`).  The first connection is
#: not retried: a client whose router is not up fails at once.  A router killed is
#: noticed at once; a frozen one after zenoh's lease.
RECONNECT_RETRY: Final = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}

#: How long a monitor's question for a run's announcement waits for answers (s).
ASK_TIMEOUT: Final = 2.0


def _bench_stream(item: tuple[str, bytes]) -> tuple[str, str]:
    """The bench and stream of a received sample (its key: ``piezo/<bench>/<stream>``)."""
    return parse_stream_key(item[0]) or (item[0], "")


def _payload_bytes(item: tuple[str, bytes]) -> int:
    """What a received sample costs in the inbox: its payload and key, and ~200 bytes of
    Python objects around them."""
    return len(item[1]) + len(item[0]) + 200


def encoding() -> zenoh.Encoding:
    """The zenoh encoding of the bench's payloads."""
    return zenoh.Encoding(MEDIA_TYPE).with_schema(SCHEMA)


def _insert(config: zenoh.Config, key: str, value: Any) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise TransportError(f"bad zenoh setting {key}={value!r}: {exc}") from None


def build_config(
    config_file: str | Path | None = None,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    mode: Mode | Literal["router"] = "peer",
) -> zenoh.Config:
    """A zenoh config that stays on loopback unless told otherwise.

    A JSON5 ``config_file`` replaces zenoh's defaults, but multicast scouting
    stays off unless the file turns it on, and zenoh's all-interface listener is
    replaced by :data:`LOOPBACK_LISTEN` unless the file or ``listen`` names one.
    ``mode`` overrides the file's mode only when the file does not set one.
    """
    if mode not in (*MODES, "router"):
        raise TransportError(f"unknown zenoh mode {mode!r}: use peer or client")
    defaults = zenoh.Config()
    if config_file is None:
        config = zenoh.Config()
    else:
        try:
            config = zenoh.Config.from_file(str(config_file))
        except zenoh.ZError as exc:
            first = str(exc).splitlines()[0].split(" at /")[0]
            raise TransportError(f"cannot read zenoh config {config_file}: {first}") from None
        from transports.tls import prepare

        prepare(config, Path(config_file))  # its TLS files: relative to it, and checked
    if config.get_json("mode") == "null" or config_file is None:
        _insert(config, "mode", mode)
    chosen = json.loads(config.get_json("mode"))
    if config.get_json("scouting/multicast/enabled") != "true":
        _insert(config, "scouting/multicast/enabled", False)
    if listen:
        _insert(config, "listen/endpoints", list(listen))
    elif chosen != "client" and config.get_json("listen/endpoints") == defaults.get_json(
        "listen/endpoints"
    ):
        _insert(config, "listen/endpoints", [LOOPBACK_LISTEN])
    if connect:
        _insert(config, "connect/endpoints", list(connect))
    elif chosen == "client" and config.get_json("connect/endpoints") == defaults.get_json(
        "connect/endpoints"
    ):
        _insert(config, "connect/endpoints", [DEFAULT_ROUTER])
    if config.get_json("connect/retry") == "null":
        _insert(config, "connect/retry", RECONNECT_RETRY)
    return config


def open_session(config: zenoh.Config) -> zenoh.Session:
    """``zenoh.open`` with a clear error (a client whose router is not up fails here)."""
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        text = str(exc).split(" at /")[0].strip()
        from transports.tls import explain_connect_failure, tls_behind_tcp

        why = explain_connect_failure(config) or tls_behind_tcp(config)
        if why is not None:
            raise TransportError(f"cannot connect: {why}") from None
        if json.loads(config.get_json("mode")) == "client":
            endpoints = json.loads(config.get_json("connect/endpoints")) or [DEFAULT_ROUTER]
            raise TransportError(
                f"no zenoh router at {', '.join(endpoints)}; start "
                f"`piezoviz router --listen {endpoints[0]}` (zenoh: {text})"
            ) from None
        raise TransportError(f"cannot open a zenoh session: {text}") from None


# Every open transport, closed at interpreter exit: zenoh-python runs callbacks
# on a non-daemon Python thread, which ``threading._shutdown`` would wait for
# forever, before any ``atexit`` hook runs.  ``threading._register_atexit`` (what
# concurrent.futures uses) runs before that wait; plain ``atexit`` is the fallback.
_OPEN: weakref.WeakSet[ZenohTransport] = weakref.WeakSet()


def newest_of(items: Sequence[tuple[str, bytes]]) -> list[tuple[str, bytes]]:
    """Of ``items`` (key, payload) heard in this order, what a ``newest_only`` monitor
    keeps: each key's newest ack and newest telemetry (an ack is cumulative, telemetry says
    where the board is now: the ones before say nothing more), and every other message.
    Each kept item stays in the order of its arrival."""
    kinds = [kind_of(payload) for _, payload in items]
    newest = {(key, kind): k for k, ((key, _), kind) in enumerate(zip(items, kinds, strict=True))
              if kind in _SUPERSEDED}  # fmt: skip
    kept = set(newest.values())
    return [item for k, item in enumerate(items) if k in kept or kinds[k] not in _SUPERSEDED]


def _close_all() -> None:
    for transport in list(_OPEN):
        transport.close()


_register: Any = getattr(threading, "_register_atexit", atexit.register)
_register(_close_all)


class ZenohTransport(Transport):
    """One endpoint of a bench over zenoh (see the module doc for keys and defaults).

    ``config_file``: a zenoh JSON5 config; ``listen``/``connect``: endpoints
    such as ``tcp/127.0.0.1:7447``; ``mode``: ``peer`` or ``client`` (a client
    needs a router: ``piezoviz router``).  ``session``: share an open session
    instead (then ``close`` leaves it open), opened with ``session_config`` if given
    (:meth:`why_unheard` reads it).  ``linger``: seconds after the
    last put that ``close`` waits before closing (:data:`LINGER`).
    ``queue_size``: the messages the receive queue holds (:data:`RECEIVE_CAPACITY`).
    ``hears``: the streams to subscribe to, of those the role hears (default: all of
    them, :data:`~transports.protocol.HEARS`); a monitor that needs only the boards'
    reports is spared the steps.  ``watches``: a planner or monitor watches the bench's
    boards' liveliness tokens (:meth:`peer_alive`, :meth:`boards_up`); False: an endpoint
    that only sends, at no cost of its own on the session.
    ``newest_only`` (a monitor that shows each board's state, as the lab page does):
    of what arrived together on a stream, each bench's newest ack and newest telemetry
    are kept and the ones they supersede let go (acks are cumulative; telemetry says where
    the board is now), with every heartbeat and reject among them; and a monitor more than
    :data:`NEWEST_RING` samples of a stream behind lets the oldest go (a stopped board says
    so again with each heartbeat).  Its work is then bounded, not by the benches' rate:
    one given too little CPU reads what is recent instead of an ever longer backlog.
    Announcements are all kept.
    A put before the peers have found each other is lost: a board declares its
    subscriber before its liveliness token, so a planner that waits for
    :meth:`peer_alive` before its first step has a route.
    """

    name = "zenoh"

    def __init__(
        self,
        bench: str,
        role: RoleLike,
        *,
        config_file: str | Path | None = None,
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        mode: Mode = "peer",
        session: zenoh.Session | None = None,
        session_config: zenoh.Config | None = None,
        linger: float = LINGER,
        queue_size: int = RECEIVE_CAPACITY,
        hears: Sequence[Stream] | None = None,
        newest_only: bool = False,
        watches: bool = True,
    ) -> None:
        super().__init__(bench, role)
        if newest_only and self.role != Role.MONITOR:
            raise TransportError(f"only a monitor keeps the newest only, not a {self.role}")
        self._newest_only = newest_only
        self._watches = watches and self.role != Role.BOARD
        heard = HEARS[self.role]
        if hears is not None and not set(hears) <= set(heard):
            unheard = ", ".join(sorted(set(hears) - set(heard)))
            raise TransportError(f"a {self.role} hears {', '.join(heard)}, not {unheard}")
        self._hears = heard if hears is None else tuple(s for s in heard if s in hears)
        if linger < 0:
            raise TransportError(f"linger must be >= 0 s (got {linger})")
        self._linger = linger
        self._last_put: float | None = None
        self._drains: list[threading.Thread] = []
        self._codec = MessageCodec()
        self._encoding = encoding()
        if queue_size < 1:
            raise TransportError(f"queue_size must be >= 1 message (got {queue_size})")
        lossy = self.role == Role.MONITOR
        self._inbox: Inbox[tuple[str, bytes]] = Inbox(
            queue_size,
            lossy=lossy,
            max_bytes=LOSSY_BYTES if lossy else None,
            size=_payload_bytes if lossy else None,
            tag=_bench_stream,
        )
        self._publishers: dict[Stream, zenoh.Publisher] = {}
        #: Held while a publisher is declared: a lab's Stop and its readiness check may ask
        #: for one stream's publisher from two threads at once, and declaring it twice would
        #: leave the first one undeclared until the session closes.
        self._declaring = threading.Lock()
        #: A planner's last announcement (run, payload) and the queryable that says it again.
        self._announced: tuple[int, bytes] | None = None
        self._queryable: zenoh.Queryable[None] | None = None
        self._subscribers: list[zenoh.Subscriber[Any]] = []
        self._token: zenoh.LivelinessToken | None = None
        self._claim: zenoh.LivelinessToken | None = None
        self._boards: set[str] = set()
        self._lock = threading.Lock()
        self._owns_session = session is None
        self._config = session_config  # what the session was opened with, to diagnose it
        if session is None:
            from transports.tls import check_identity

            config = build_config(config_file, listen=listen, connect=connect, mode=mode)
            check_identity(config, role, bench)
            session = open_session(config)
            self._config = config
        self._session = session
        _OPEN.add(self)
        try:
            self._declare()
        except BaseException:
            self.close()
            raise

    def _declare(self) -> None:
        for stream in self._hears:
            key = stream_key(self.bench, stream)
            newest = self._newest_only and stream in (Stream.ACK, Stream.TELEMETRY)
            channel: (
                zenoh.handlers.RingChannel[zenoh.Sample] | zenoh.handlers.FifoChannel[zenoh.Sample]
            ) = (
                zenoh.handlers.RingChannel(NEWEST_RING)
                if newest
                else zenoh.handlers.FifoChannel(RECEIVE_CAPACITY)
            )
            subscriber = self._session.declare_subscriber(key, channel)
            self._subscribers.append(subscriber)
            drain = threading.Thread(
                target=self._drain_newest if newest else self._drain,
                args=(subscriber.handler, stream == Stream.STOP, stream in KEPT_STREAMS),
                name=f"zenoh-drain-{key}",
                daemon=True,
            )
            drain.start()
            self._drains.append(drain)
        if self.role == Role.BOARD:
            self._token = self._session.liveliness().declare_token(board_token(self.bench))
        elif self._watches:
            self._subscribers.append(
                self._session.liveliness().declare_subscriber(
                    board_tokens(self.bench), self._on_liveliness, history=True
                )
            )

    # -- zenoh's threads and ours --------------------------------------------------
    def _drain(self, handler: zenoh.Handler[zenoh.Sample], urgent: bool, keep: bool) -> None:
        """Move samples from zenoh's channel to our inbox until it is closed (undeclared);
        ``keep``: a stream a monitor's inbox never lets go
        (:data:`~transports.messages.KEPT_STREAMS`)."""
        put = self._inbox.put
        while True:
            try:
                sample = handler.recv()
            except zenoh.ZError:  # channel empty and closed
                return
            put((str(sample.key_expr), sample.payload.to_bytes()), urgent=urgent, keep=keep)

    def _drain_newest(self, handler: zenoh.Handler[zenoh.Sample], urgent: bool, keep: bool) -> None:
        """:meth:`_drain`, passing on of what waits in zenoh's channel (up to
        :data:`NEWEST_BURST` samples at once) only what :func:`newest_of` keeps
        (``newest_only``)."""
        put = self._inbox.put
        while True:
            try:
                sample: zenoh.Sample | None = handler.recv()
            except zenoh.ZError:  # channel empty and closed
                return
            burst: list[tuple[str, bytes]] = []
            while sample is not None:
                burst.append((str(sample.key_expr), sample.payload.to_bytes()))
                if len(burst) >= NEWEST_BURST:
                    break
                try:
                    sample = handler.try_recv()
                except zenoh.ZError:
                    sample = None
            for item in newest_of(burst):
                put(item, urgent=urgent, keep=keep)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._boards.add(key)
            else:
                self._boards.discard(key)

    # -- the Transport surface -----------------------------------------------------
    def send(self, msg: Message) -> None:
        if self._closed:
            raise TransportError(f"zenoh transport for bench {self.bench!r} is closed")
        if self.bench == ANY_BENCH:
            raise TransportError("a monitor of every bench ('*') cannot send")
        publisher = self._publisher(type(msg))
        payload = self._codec.encode(msg)
        try:
            if isinstance(msg, RunInfo):
                self._announce(msg.run, payload)
            publisher.put(payload)
        except zenoh.ZError as exc:
            raise TransportError(f"zenoh refused to send on {publisher.key_expr}: {exc}") from None
        self._last_put = time.monotonic()
        self.sent += 1

    def _announce(self, run: int, payload: bytes) -> None:
        """Keep the run's announcement, and answer the questions for it from now on."""
        self._announced = (run, payload)
        if self._queryable is None:
            key = stream_key(self.bench, Stream.RUN)
            self._queryable = self._session.declare_queryable(key, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        """A monitor asks for the announcement of run ``?run=<8 hex>``: this planner's, if
        it is that run's (zenoh's thread)."""
        announced = self._announced
        if announced is not None and query.parameters.get("run") == f"{announced[0]:08x}":
            with contextlib.suppress(zenoh.ZError):  # the asker went meanwhile
                key = stream_key(self.bench, Stream.RUN)
                query.reply(key, announced[1], encoding=self._encoding)

    def ask_announcement(self, bench: str, run: int) -> bool:
        if self._closed or bench == ANY_BENCH:
            return False
        try:
            self._session.get(
                f"{stream_key(bench, Stream.RUN)}?run={run:08x}",
                self._on_reply,
                timeout=ASK_TIMEOUT,
            )
        except zenoh.ZError:
            return False
        return True

    def _on_reply(self, reply: zenoh.Reply) -> None:
        """A planner's answer: into the inbox, as its announcement would come (zenoh's thread)."""
        sample = reply.ok
        if sample is not None:
            self._inbox.put((str(sample.key_expr), sample.payload.to_bytes()), keep=True)

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        got = self._inbox.get(timeout)
        if got is None:
            return None
        key, payload = got
        try:
            msg = self._codec.decode(payload)
        except CodecError:
            self.rejected += 1
            return None
        where = parse_stream_key(key)
        if where is None or STREAMS.get(type(msg)) != where[1]:
            self.rejected += 1  # a message on a key it does not belong to
            return None
        return where[0], msg

    def claim_bench(self, board_id: int, wait_s: float, instance: int = 0) -> None:
        """Make this board the one of its bench, or refuse naming the one that is.

        A board first declares a *starting* token (``board/starting/<id>/<instance>``)
        and watches the bench's tokens for ``wait_s`` s (tokens take a moment to
        travel, so one look is not enough).  It refuses if a board already serves
        (a ``board/<id>/<instance>`` token of another board: another id, or this
        id in another process), or if another board is starting with a lower
        (id, instance); else it serves: it declares ``board/<id>/<instance>`` and
        takes its starting token back.  So of boards started at the same instant
        exactly one serves, and a board started late never displaces one that
        serves.
        """
        ours = (board_id, instance)
        serving: set[tuple[int, int]] = set()
        starting: set[tuple[int, int]] = set()
        lock = threading.Lock()

        def seen(sample: zenoh.Sample) -> None:
            # board/<id>/<instance>: serves; board/starting/<id>/<instance>: claims
            token = parse_board_token(str(sample.key_expr))
            if token is None or token[0] == ours:
                return
            who, claims = token
            into = starting if claims else serving
            with lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    into.add(who)
                else:
                    into.discard(who)

        def winner() -> tuple[int, int] | None:
            """Who keeps the bench if not this board (None: this board)."""
            with lock:
                if serving:
                    return min(serving)
                lower = sorted(s for s in starting if s < ours)
            return lower[0] if lower else None

        key = board_tokens(self.bench)
        liveliness = self._session.liveliness()
        claim = liveliness.declare_token(board_token(self.bench, ours, starting=True))
        watch = liveliness.declare_subscriber(key, seen, history=True)
        try:
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and winner() is None:
                time.sleep(0.02)
            for reply in liveliness.get(key, timeout=min(wait_s, 1.0)):
                if reply.ok is not None:
                    seen(reply.ok)
            other = winner()
            if other is None:
                self._claim = liveliness.declare_token(board_token(self.bench, ours))
        except zenoh.ZError as exc:
            raise TransportError(f"zenoh cannot look for other boards on {key}: {exc}") from None
        finally:
            watch.undeclare()  # type: ignore[no-untyped-call]
            claim.undeclare()  # type: ignore[no-untyped-call]
        if other is None:
            return
        with lock:
            serves = other in serving
        raise self._conflict(board_id, other, serves=serves)

    def _conflict(
        self, board_id: int, other: tuple[int, int], *, serves: bool
    ) -> BoardConflictError:
        """The refusal of a claim: ``other`` (id, instance) serves or claims the bench."""
        where = board_token(self.bench, other, starting=not serves)
        if other[0] == board_id:
            how = "" if serves else " started at the same time"
            return BoardConflictError(
                f"bench {self.bench} is already served by board {board_id:#010x}{how}: this "
                "board's own id in another process (the same --state file, shared or copied; "
                f"on one machine the file's lock names its pid), its zenoh liveliness token "
                f"{where}: stop that board first"
            )
        how = "" if serves else ", started at the same time with a lower id"
        return BoardConflictError(
            f"bench {self.bench} is already served by board {other[0]:#010x}{how} "
            f"(its zenoh liveliness token {where}): stop that one first, or use another --bench"
        )

    def peer_alive(self) -> bool | None:
        """Whether a board's liveliness token is up on this bench (None for a board, and
        for an endpoint that does not watch them, ``watches=False``)."""
        if not self._watches:
            return None
        with self._lock:
            return bool(self._boards)

    def why_unheard(self) -> str | None:
        """An endpoint this session connects to that is not what it is written as (a TLS
        endpoint written ``tcp/``): zenoh retries it silently, and a peer hears no one."""
        if self._config is None:
            return None
        from transports.tls import tls_behind_tcp

        return tls_behind_tcp(self._config)

    def boards_up(self) -> frozenset[str] | None:
        """The benches whose board's liveliness token (``piezo/<bench>/board``) is up."""
        if not self._watches:
            return None
        with self._lock:
            keys = list(self._boards)
        return frozenset(b for b in (k.split("/")[1] for k in keys) if board_token(b) in keys)

    def _publisher(self, kind: type[Message]) -> zenoh.Publisher:
        """The publisher of the stream ``kind`` travels on (declared on first use)."""
        stream = STREAMS.get(kind)
        if stream is None:
            raise TransportError(f"not a bench message: {kind.__name__}")
        publisher = self._publishers.get(stream)
        if publisher is not None:
            return publisher
        with self._declaring:
            publisher = self._publishers.get(stream)
            if publisher is None:
                publisher = self._session.declare_publisher(
                    stream_key(self.bench, stream),
                    encoding=self._encoding,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
                self._publishers[stream] = publisher
        return publisher

    def ready_to_send(self, kind: type[Message]) -> None:
        if self._closed:
            raise TransportError(f"zenoh transport for bench {self.bench!r} is closed")
        if self.bench != ANY_BENCH:
            self._publisher(kind)

    def sibling(self, bench: str, role: RoleLike, *, listens: bool = True) -> ZenohTransport:
        """An endpoint on this one's session (closing it leaves the session open)."""
        if self._closed:
            raise TransportError(f"zenoh transport for bench {self.bench!r} is closed")
        return ZenohTransport(
            bench, role, session=self._session, hears=None if listens else (), watches=listens
        )

    def serving_boards(self) -> dict[str, set[tuple[int, int]]] | None:
        """The boards whose serving token (``board/<id>/<instance>``) is up, by bench."""
        if not self._watches:
            return None
        with self._lock:
            keys = list(self._boards)
        up: dict[str, set[tuple[int, int]]] = {}
        for key in keys:
            token, bench = parse_board_token(key), bench_of_key(key)
            if token is not None and bench is not None and not token[1]:  # not claiming
                up.setdefault(bench, set()).add(token[0])
        return up

    def _close(self) -> None:
        _OPEN.discard(self)
        if self._last_put is not None and self._owns_session:
            time.sleep(max(0.0, self._last_put + self._linger - time.monotonic()))
        entities = [*self._subscribers, *self._publishers.values(), self._token, self._claim]
        for entity in [*entities, self._queryable]:
            if entity is not None:
                with contextlib.suppress(zenoh.ZError):  # the session went first
                    entity.undeclare()  # type: ignore[no-untyped-call]
        self._subscribers.clear()
        self._publishers.clear()
        self._inbox.close()
        for drain in self._drains:  # their channels are closed: they end at once
            drain.join(1.0)
        self._drains.clear()
        self._token = self._queryable = None
        if self._owns_session:
            self._session.close()  # type: ignore[no-untyped-call]
