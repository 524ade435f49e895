"""The bench over a CAN bus (python-can), frames of ``piezo.dbc`` (:mod:`transports.canframes`).

Any python-can interface works: ``virtual`` (the default: in-process only),
``socketcan`` (``vcan0`` where the kernel has AF_CAN), ``remote``
(python-can-remote, a bus over a websocket: ``channel="ws://127.0.0.1:PORT/"``
after ``python -m can_remote -H 127.0.0.1 -p PORT -i virtual -c piezo``), ...
With ``interface=None`` python-can's own configuration decides (``CAN_INTERFACE``,
``CAN_CHANNEL``, ``CAN_BITRATE``, ``~/.canrc``), and ``virtual`` when it says
nothing.

The bench is a node id (0..63) in the low bits of every frame id, by default
the bench's trailing number (:func:`~transports.canframes.node_of`); a ``'*'``
monitor hears every node and reports node ``n`` as bench ``f"bench{n}"``.
``log`` records every frame sent and received with python-can's
``can.Logger`` (format by extension: ``.log`` candump, ``.asc``, ``.blf``, ...).
A board is alive while any of its frames (heartbeats at least) arrived within
``heartbeat_timeout`` seconds: 0.6 s by default, three of the board's 0.2 s
heartbeats, so that a planner polling every 0.1 s notices a dead board within
the 1 s the bench promises.

Receive queue: decoded messages wait in a queue of ``queue_size``
(:data:`~transports.base.RECEIVE_QUEUE`); a batch weighs its steps there, any
other message 1.  A STOP frame goes to its front, and with
:attr:`CanTransport.stops_first` (a paced board sets it) each receive first takes
what the bus already holds as far as the queue has room, so a STOP behind queued
steps overtakes them.

What python-can keeps below that queue is the interface's: SocketCAN, the
kernel's socket buffer (bounded; it drops when full); ``virtual``, one
``queue.Queue`` per bus, unbounded (python-can's ``rx_queue_size`` bounds it by
making the *senders* wait and then fail, which would let a monitor stall the
bench, so it is not used); ``remote``, the websocket (the server's own virtual
bus queues for a client that does not read).  So:

* A **monitor** has a reader thread that takes every frame off the bus as it
  comes and decodes it into the queue, which drops steps and telemetry that do not fit
  (``counts()["dropped"]``, by bench in ``dropped_by()``; acks, heartbeats and
  announcements it keeps up to twice its size): what python-can holds stays as small as the reader
  is fast, however slowly the monitor reads, and no sender waits for it
  (``tests/test_can_monitor_queue.py``: python-can's queue empties behind a
  monitor that never reads).
* A **board or planner** reads the bus when it receives (no thread): what waits
  in python-can is what its peer has in flight, bounded by the peer's flow
  control (a planner's window of steps, a board's acks and telemetry for them,
  heartbeats every 0.2 s).

Bus faults:

* **Error frames** (a controller's error signalling: python-can's
  ``Message.is_error_frame``) are not data: they are counted in
  :attr:`CanTransport.error_frames`, never decoded nor counted as rejects,
  and never fatal.  The first one, and then every tenfold, is logged as a
  warning on the ``transports.can`` logger (stderr in the command line).
* **A bus that refuses frames** (``send`` raises ``can.CanError`` or
  ``OSError``, e.g. a full transmit queue, a bus-off controller, a receiver
  whose queue is full on the virtual bus): the frame is tried again with
  back-off (:data:`SEND_BACKOFF_S` doubling to :data:`SEND_BACKOFF_MAX_S`),
  each try waiting at most :data:`SEND_TRY_TIMEOUT_S` for the bus, for
  ``send_timeout`` seconds (:data:`DEFAULT_SEND_TIMEOUT_S`) in all; then one
  :class:`~transports.base.TransportError` says ``CAN bus refuses frames: …
  after N tries over S s``.  Retries that succeeded are counted in
  :attr:`CanTransport.send_retries`.  A message's frames still go back to
  back and in order (the same frame is retried before the next).
"""

from __future__ import annotations

import collections
import logging
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any, Final

import can

from transports.base import (
    RECEIVE_QUEUE,
    BoardConflictError,
    RoleLike,
    Transport,
    TransportError,
)
from transports.canframes import (
    BOARD_FRAMES,
    MAX_NODE,
    NODE_MASK,
    FrameDecoder,
    FrameEncoder,
    frames_heard,
    max_seq,
    node_of,
)
from transports.messages import (
    KEPT_STREAMS,
    STREAMS,
    Ack,
    Heartbeat,
    Message,
    Reject,
    Steps,
    Stop,
    Telemetry,
)
from transports.protocol import ANY_BENCH, NO_RUN, Role, Status

DEFAULT_INTERFACE: Final = "virtual"
DEFAULT_CHANNEL: Final = "piezo"
#: A board is lost after this long without any of its frames (three 0.2 s heartbeats).
HEARTBEAT_TIMEOUT_S: Final = 0.6
#: How long a message missing frames waits for them before it is dropped and counted (s).
#: Nothing of a batch is executed before it is whole, so waiting costs nothing but its
#: memory, and a sender that stalls mid-batch (a loaded machine: seconds) need not send it
#: again; a board's lease (2 s) ends a silent planner's run anyway.  The sender's next
#: message drops it at once.
PARTIAL_TIMEOUT: Final = 2.0
#: how long a frame the bus refuses is tried again before the send fails (s)
DEFAULT_SEND_TIMEOUT_S: Final = 3.0
#: how long one try may wait for room on the bus (``BusABC.send``'s timeout, s)
SEND_TRY_TIMEOUT_S: Final = 0.05
#: the first pause after a refused frame, doubled after each refusal up to the maximum (s)
SEND_BACKOFF_S: Final = 0.001
SEND_BACKOFF_MAX_S: Final = 0.25
#: How often a board claiming its node announces itself (s): a serving board's heartbeat.
CLAIM_HEARTBEAT_S: Final = 0.2
#: What a claim's refusal adds when the other board has this board's own id.
_TWIN: Final = (
    "this board's own id in another process (the same --state file, shared or copied; "
    "on one machine the file's lock names its pid)"
)
#: How long a monitor's reader waits on the bus at a time (s): how soon it sees a close.
READER_POLL_S: Final = 0.05
#: The most frames a monitor's reader takes off the bus before it hands them over.
READER_BURST: Final = 256

log = logging.getLogger(__name__)


def af_can_available() -> bool:
    """Whether this kernel has SocketCAN (``socket.AF_CAN`` raw sockets)."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (AttributeError, OSError):
        return False
    return True


def remote_server_command(port: int, *, channel: str = DEFAULT_CHANNEL) -> list[str]:
    """The python-can-remote server carrying a virtual bus on 127.0.0.1:``port``."""
    return [sys.executable, "-m", "can_remote", "-H", "127.0.0.1", "-p", str(port),
            "-i", "virtual", "-c", channel]  # fmt: skip


def _configured_interface() -> str | None:
    """The interface python-can's own configuration names (``can.rc``, CAN_INTERFACE,
    ``~/.canrc``...), or None."""
    for source in (can.rc, can.util.load_environment_config(), can.util.load_file_config()):
        named = source.get("interface") or source.get("bustype")
        if named:
            return str(named)
    return None


def bus_config(interface: str | None, channel: str | None, bitrate: int | None) -> dict[str, Any]:
    """The ``can.Bus`` arguments: the given ones over python-can's config, over virtual."""
    config: dict[str, Any] = {}
    if interface is None:
        try:
            config = dict(can.util.load_config(config={"channel": channel} if channel else None))
        except can.CanInterfaceNotImplementedError as exc:
            # python-can also raises this when nothing names an interface at all
            if _configured_interface() is not None:
                raise TransportError(f"python-can's configuration is not usable: {exc}") from None
        config = {k: v for k, v in config.items() if v is not None}
        if "interface" not in config:
            config = {"interface": DEFAULT_INTERFACE}
    else:
        config["interface"] = interface
    if channel is not None:
        config["channel"] = channel
    config.setdefault(
        "channel", DEFAULT_CHANNEL if config["interface"] == DEFAULT_INTERFACE else None
    )
    if bitrate is not None:
        config["bitrate"] = bitrate
    if config["channel"] is None:
        raise TransportError(f"the {config['interface']} CAN interface needs a channel")
    return config


class CanTransport(Transport):
    """One endpoint of a bench on a CAN bus (see the module doc).

    ``interface``, ``channel``, ``bitrate``: as for ``can.Bus`` (``interface=None``:
    python-can's config); ``node``: the bench's node id (default from the bench
    name); ``log``: a capture file; ``bus``: use an open bus instead (then
    ``close`` leaves it open); ``bus_options``: more ``can.Bus`` arguments;
    ``send_timeout`` (s): how long a frame the bus refuses is retried before
    :meth:`send` fails (see the module doc); ``queue_size``: the decoded messages
    the receive queue holds (a monitor's drops the excess, counted in
    ``counts()["dropped"]``; a board's or planner's leaves it on the bus);
    ``monitor_reader``: a monitor takes the frames off the bus in a thread as they
    come (False: when it receives, as a board or planner does; e.g. to test the
    decoding synchronously).
    """

    name = "can"

    def __init__(  # noqa: PLR0915  the bus, its node, its capture and its reader, opened in order
        self,
        bench: str,
        role: RoleLike,
        *,
        interface: str | None = DEFAULT_INTERFACE,
        channel: str | None = None,
        bitrate: int | None = None,
        log: str | Path | None = None,
        node: int | None = None,
        heartbeat_timeout: float = HEARTBEAT_TIMEOUT_S,
        bus: can.BusABC | None = None,
        bus_options: dict[str, Any] | None = None,
        send_timeout: float = DEFAULT_SEND_TIMEOUT_S,
        queue_size: int = RECEIVE_QUEUE,
        monitor_reader: bool = True,
    ) -> None:
        super().__init__(bench, role)
        if not send_timeout >= 0:
            raise TransportError(f"CAN send timeout must be >= 0 s, not {send_timeout!r}")
        self.send_timeout = send_timeout
        #: Error frames seen on the bus (counted, never decoded, never fatal).
        self.error_frames = 0
        #: Frames the bus refused at first (each one retried with back-off) ...
        self.refusals = 0
        #: ... and those of them it took on a later try.
        self.send_retries = 0
        if node is None:
            node = None if bench == ANY_BENCH else node_of(bench)
        elif not 0 <= node <= MAX_NODE:
            raise TransportError(f"CAN node must be 0..{MAX_NODE}, not {node}")
        self.node = node
        self.max_seq = max_seq()
        self.heartbeat_timeout = heartbeat_timeout
        self._encoder = FrameEncoder(node or 0)
        self._decoder = FrameDecoder(node, frames_heard(self.role))
        self._board_ids = frozenset(
            f.base_id for f in self._encoder.frames.values() if f.name in BOARD_FRAMES
        )
        self._ready: collections.deque[tuple[int, Message]] = collections.deque()
        self._held = 0  # what _ready holds, by weight (see _weight)
        #: Guards _ready for a monitor, whose reader thread fills it; signals an arrival.
        self._arrived = threading.Condition(threading.Lock())
        self._reader: threading.Thread | None = None
        self._reader_error: TransportError | None = None
        if queue_size < 1:
            raise TransportError(f"queue_size must be >= 1 message (got {queue_size})")
        self.queue_size = queue_size
        #: Read ahead of the queue so that a STOP frame overtakes it: a paced board asks for
        #: it; a board as fast as possible does not, as reading ahead costs it throughput
        #: for a backlog it executes at once anyway.
        self.stops_first = False
        self._dropped = 0
        self._dropped_by: collections.Counter[tuple[str, str]] = collections.Counter()
        self._high_water = 0
        self._last_board = -1e9  # monotonic time of the last board frame
        self._last_frame = time.monotonic()  # of the last frame received
        self._send_lock = threading.Lock()
        self._recv_lock = threading.Lock()  # the frame decoder has state
        self._logger: can.Listener | None = None
        self._owns_bus = bus is None
        if bus is None:
            config = bus_config(interface, channel, bitrate)
            if config["interface"] == "socketcan" and not af_can_available():
                raise TransportError(
                    "no AF_CAN in this kernel: SocketCAN needs Linux with the can and vcan "
                    "modules (use --can-interface virtual or remote here)"
                )
            try:
                bus = can.Bus(**config, **(bus_options or {}))
            except (can.CanError, OSError, ValueError, ImportError) as exc:
                where = f"{config['interface']} channel {config['channel']!r}"
                raise TransportError(f"cannot open the CAN bus ({where}): {exc}") from None
        self.bus: can.BusABC = bus
        name = str(getattr(bus, "channel_id", None) or channel or DEFAULT_CHANNEL)
        # The channel the capture names: binary formats (.blf, .asc) keep a small
        # number, which python-can reads out of the name ("vcan0" -> 0); a name
        # whose digits make no such number is logged as the writer's default.
        number = can.util.channel2int(name)
        self._channel: str | None = name if number is None or 0 <= number < 255 else None
        if log is not None:
            try:
                self._logger = can.Logger(str(log))
            except (OSError, ValueError) as exc:
                self.close()
                raise TransportError(f"cannot record CAN traffic to {log}: {exc}") from None
        if self.role == Role.MONITOR and monitor_reader:
            self._reader = threading.Thread(
                target=self._read_bus, name=f"can-reader-{bench}", daemon=True
            )
            self._reader.start()

    def counts(self) -> dict[str, int]:
        """The base counts, and the bus's faults: error frames, refused and retried frames."""
        return {
            **super().counts(),
            "error_frames": self.error_frames,
            "refused_frames": self.refusals,
            "send_retries": self.send_retries,
        }

    def send(self, msg: Message) -> None:
        if self._closed:
            raise TransportError(f"CAN transport for bench {self.bench!r} is closed")
        if self.node is None:
            raise TransportError("a monitor of every bench ('*') cannot send")
        frames = self._encoder.encode(msg)  # refuses out-of-range values before sending any
        bus, logger = self.bus, self._logger
        # One can.Message, refilled per frame: every interface (and every capture
        # writer) takes what it needs from it during the call.
        frame = can.Message(is_extended_id=False, channel=self._channel, is_rx=False, dlc=8)
        with self._send_lock:  # a message's frames go back to back
            for arbitration_id, data in frames:
                frame.arbitration_id = arbitration_id
                frame.data = bytearray(data)
                frame.dlc = len(data)
                if logger is not None:
                    frame.timestamp = time.time()
                try:
                    bus.send(frame, SEND_TRY_TIMEOUT_S)
                except (can.CanError, OSError) as exc:
                    self._send_again(frame, exc)
                if logger is not None:
                    logger.on_message_received(frame)
        self.sent += 1

    def _send_again(self, frame: can.Message, first: BaseException) -> None:
        """Try a refused frame again with back-off; TransportError after ``send_timeout``."""
        start = time.monotonic()
        deadline = start + self.send_timeout
        tries, pause, error = 1, SEND_BACKOFF_S, first
        self.refusals += 1
        if str(self.refusals).rstrip("0") == "1":  # the 1st, 10th, 100th, ...
            log.warning(
                "the CAN bus refused a frame (%s; %d time(s) so far): retrying for up to %g s",
                first,
                self.refusals,
                self.send_timeout,
            )
        while (now := time.monotonic()) < deadline:
            time.sleep(min(pause, deadline - now))
            pause = min(2.0 * pause, SEND_BACKOFF_MAX_S)
            tries += 1
            try:
                self.bus.send(frame, min(SEND_TRY_TIMEOUT_S, max(0.0, deadline - time.monotonic())))
            except (can.CanError, OSError) as exc:
                error = exc
                continue
            self.send_retries += 1
            return
        raise TransportError(
            f"CAN bus refuses frames: {str(error) or type(error).__name__} (frame "
            f"{frame.arbitration_id:#05x}) after {tries} tries over "
            f"{time.monotonic() - start:.1f} s; is the bus connected and another node "
            f"acknowledging (bus-off, full queue)?"
        )

    def _error_frame(self) -> None:
        self.error_frames += 1
        n = self.error_frames
        if str(n).rstrip("0") == "1":  # the 1st, 10th, 100th, ...
            log.warning(
                "%d error frame(s) on the CAN bus (%s): counted, not decoded",
                n,
                self._channel or DEFAULT_CHANNEL,
            )

    def _feed(self, frame: can.Message) -> None:
        if self._logger is not None:
            frame.channel = self._channel
            self._logger.on_message_received(frame)
        arbitration_id = frame.arbitration_id
        self._last_frame = now = time.monotonic()
        if frame.is_error_frame:
            self._error_frame()
            return
        if frame.is_remote_frame:  # nothing of ours asks for frames
            self._decoder.rejected += 1
            self.rejected += 1
            return
        decoder = self._decoder
        before = decoder.rejected
        got = decoder.feed(arbitration_id, frame.data, extended=frame.is_extended_id)
        self.rejected += decoder.rejected - before
        if arbitration_id & ~NODE_MASK in self._board_ids and self.node in (
            None,
            arbitration_id & NODE_MASK,
        ):
            self._last_board = now
        for item in got:
            self._queue_message(item)

    def _queue_message(self, item: tuple[int, Message]) -> None:
        """A decoded message into the ready queue: a Stop first, the rest in order; a
        monitor's queue drops what does not fit (counted)."""
        ready, weight = self._ready, _weight(item[1])
        stream = STREAMS[type(item[1])]
        # A monitor keeps what its counts rest on (acks, heartbeats, announcements) past
        # its bound, up to twice it.
        room = self.queue_size * (2 if stream in KEPT_STREAMS else 1)
        if isinstance(item[1], Stop):
            ready.appendleft(item)
        elif self.role != Role.MONITOR or not ready or self._held + weight <= room:
            ready.append(item)
        else:
            self._dropped += 1
            self._dropped_by[self._bench_of(item[0]), stream] += 1
            return
        self._held += weight
        self._high_water = max(self._high_water, self._held)

    def _take(self) -> tuple[str, Message]:
        node, msg = self._ready.popleft()
        self._held -= _weight(msg)
        return self._bench_of(node), msg

    @property
    def dropped(self) -> int:
        return self._dropped

    def dropped_by(self) -> dict[tuple[str, str], int]:
        with self._arrived:
            return dict(self._dropped_by)

    @property
    def queue_high_water(self) -> int:
        return self._high_water

    def _bench_of(self, node: int) -> str:
        return self.bench if self.bench != ANY_BENCH else f"bench{node}"

    def _recv_internal(self, timeout: float | None) -> tuple[str, Message] | None:
        if self._reader is not None:
            return self._recv_read(timeout)
        with self._recv_lock:
            return self._recv_locked(timeout)

    def _recv_read(self, timeout: float | None) -> tuple[str, Message] | None:
        """A monitor's receive: what its reader thread has queued."""
        with self._arrived:
            if not self._ready and (timeout is None or timeout > 0):
                self._arrived.wait_for(
                    lambda: self._ready or self._reader_error or self._closed, timeout
                )
            if self._ready:
                return self._take()
            if self._reader_error is not None:
                raise self._reader_error
            return None

    def _read_bus(self) -> None:
        """A monitor's reader (a thread): take every frame off the bus as it comes, so
        that what python-can holds below us does not grow behind a slow monitor, and
        decode it into the ready queue, which drops what it has no room for (counted)."""
        recv = self.bus.recv
        while not self._closed:
            try:
                frames = [recv(READER_POLL_S)]
                while frames[-1] is not None and len(frames) < READER_BURST:
                    frames.append(recv(0.0))
            except (can.CanError, OSError, ValueError) as exc:
                with self._arrived:
                    if not self._closed:
                        self._reader_error = TransportError(f"the CAN bus failed: {exc}")
                    self._arrived.notify_all()
                return
            with self._arrived:
                for frame in frames:
                    if frame is not None:
                        self._feed(frame)
                if self._decoder.pending and time.monotonic() - self._last_frame >= PARTIAL_TIMEOUT:
                    self._give_up_partials()
                if self._ready:
                    self._arrived.notify_all()

    def _recv_locked(self, timeout: float | None) -> tuple[str, Message] | None:
        ready, recv, feed = self._ready, self.bus.recv, self._feed
        deadline = None if timeout is None else time.monotonic() + timeout
        monitor = self.role == Role.MONITOR
        room = monitor or (self.stops_first and self._held < self.queue_size)
        try:
            # A monitor takes all the bus holds, dropping what its queue has no room for
            # (python-can's own queue does not grow behind it); with stops_first, what the
            # bus holds as far as the queue has room, so that a Stop overtakes the queue.
            while room and (frame := recv(0.0)) is not None:
                feed(frame)
                room = monitor or self._held < self.queue_size
            while not ready:
                frame = recv(0.0)
                if frame is not None:
                    feed(frame)
                    continue
                now = time.monotonic()
                wait = None if deadline is None else deadline - now
                if self._decoder.pending:  # a batch missing frames: wait for them, not forever
                    if now - self._last_frame >= PARTIAL_TIMEOUT:
                        self._give_up_partials()
                        continue
                    left = PARTIAL_TIMEOUT - (now - self._last_frame)
                    wait = left if wait is None else min(wait, left)
                if wait is not None and wait <= 0.0:
                    return None
                frame = recv(wait)
                if frame is not None:
                    feed(frame)
        except can.CanError as exc:
            raise TransportError(f"the CAN bus failed: {exc}") from None
        return self._take()

    def _give_up_partials(self) -> None:
        """Drop (and count) the messages still missing frames: a batch never goes in part."""
        before = self._decoder.rejected
        self._decoder.flush()
        self.rejected += self._decoder.rejected - before

    def claim_bench(  # noqa: PLR0912  one branch per frame a claiming board may hear
        self, board_id: int, wait_s: float, instance: int = 0
    ) -> None:
        """Make this board the one of its node, or refuse naming the one that is.

        For ``wait_s`` s the board announces itself with ``starting`` heartbeats
        (CANopen's boot-up message) carrying its ``instance``, one every
        :data:`CLAIM_HEARTBEAT_S`, and listens on its node.  Any other frame of a
        board there (a heartbeat at least every 0.2 s) is a board that serves, of
        this bench or of another bench whose name maps to the same node: refused;
        so is a board of this board's own id (its state file copied or shared),
        since this one does not serve yet.  A ``starting`` heartbeat of another id,
        or of this id and another instance, is a board started at the same time:
        the lowest (id, instance) serves, the others refuse.  A planner's frames
        heard meanwhile are kept for the board.
        """
        if self.node is None:
            return
        decoder = FrameDecoder(self.node, BOARD_FRAMES)
        announce = Heartbeat(Role.BOARD, Status.STARTING, NO_RUN, -1, board_id, 0, instance)
        serving: set[int] = set()  # board ids (0: a board whose message was cut short)
        starting: set[tuple[int, int]] = set()  # (board id, instance)
        now = time.monotonic()
        deadline, due = now + wait_s, now
        with self._recv_lock:
            # (a lower starting id refuses too, but the whole window is heard: a board that
            # serves by then is the one to name)
            while now < deadline and not serving:
                if now >= due:
                    self.send(announce)
                    due = now + CLAIM_HEARTBEAT_S
                try:
                    frame = self.bus.recv(max(0.0, min(deadline, due) - now))
                except can.CanError as exc:
                    raise TransportError(f"the CAN bus failed: {exc}") from None
                now = time.monotonic()
                if frame is None or frame.is_error_frame or frame.is_extended_id:
                    continue
                if frame.arbitration_id & ~NODE_MASK not in self._board_ids:
                    self._feed(frame)  # a planner's frame: keep it for the board
                    continue
                if frame.arbitration_id & NODE_MASK != self.node:
                    continue
                for _, msg in decoder.feed(frame.arbitration_id, frame.data):
                    board = (
                        msg.board if isinstance(msg, Ack | Telemetry | Reject | Heartbeat) else 0
                    )
                    if isinstance(msg, Heartbeat) and msg.status == Status.STARTING:
                        if (board, msg.instance) != (board_id, instance):  # else our echo
                            starting.add((board, msg.instance))
                    else:
                        serving.add(board)  # this board does not serve yet: never its own
        if decoder.pending and not serving and not starting:
            serving.add(0)  # a board's frames, cut short: a board all the same
        if serving or starting:
            self._refuse_claim(board_id, instance, serving, starting)

    def _refuse_claim(
        self, board_id: int, instance: int, serving: set[int], starting: set[tuple[int, int]]
    ) -> None:
        """Raise :class:`BoardConflictError` naming the board that keeps the node, if one
        does (see :meth:`claim_bench`)."""
        if serving:
            other = board_id if board_id in serving else max(serving)
            who = f"board {other:#010x}" if other else "another board"
        elif (lower := sorted(s for s in starting if s < (board_id, instance))) != []:
            other = lower[0][0]
            who = f"board {other:#010x}, started at the same time"
            if other != board_id:
                who += " with a lower id"
        else:
            return
        if other == board_id:
            raise BoardConflictError(
                f"CAN node {self.node} (bench {self.bench}) is already served by {who}: "
                f"{_TWIN}; stop that board first"
            )
        raise BoardConflictError(
            f"CAN node {self.node} (bench {self.bench}) is already served by {who}: "
            "another board of this bench, or of a bench whose name maps to the same node; "
            "stop it, or give each bench its own --can-node"
        )

    def peer_alive(self) -> bool | None:
        """Whether a board frame arrived within ``heartbeat_timeout`` s (None for a board).

        Reads what the bus already holds (without waiting), so that it can be
        polled before anything is received.
        """
        if self.role == Role.BOARD or self._closed:
            return None
        if self._reader is None and self._recv_lock.acquire(
            blocking=False
        ):  # else another thread is receiving
            try:
                while (frame := self.bus.recv(0.0)) is not None:
                    self._feed(frame)
            finally:
                self._recv_lock.release()
        return time.monotonic() - self._last_board <= self.heartbeat_timeout

    def _close(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            with self._arrived:
                self._arrived.notify_all()
            reader.join(5 * READER_POLL_S + 1.0)
        if self._logger is not None:
            self._logger.stop()
            self._logger = None
        if self._owns_bus and hasattr(self, "bus"):
            self.bus.shutdown()


def _weight(msg: Message) -> int:
    """What a message weighs in a receive queue: a batch its steps, any other message 1."""
    return max(1, len(msg.steps)) if isinstance(msg, Steps) else 1
