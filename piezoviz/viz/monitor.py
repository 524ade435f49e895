"""A passive recorder of benches: whatever runs on the wire, logged per bench.

A :class:`Monitor` listens on a transport opened with role ``monitor`` (one
bench, or ``'*'`` for all) and logs every bench under ``benches/<bench>/`` with
a :class:`~piezoviz.viz.recorder.Recorder` of its own: the steps the planner
sends (θ, α, planned points, resends), the board's acks and telemetry (the
measured path, voltages), rejects, and the board coming and going (no message
for ``offline_after`` seconds).  It needs nobody: planners and boards can
start, stop and restart around it; a new run on a bench starts a new recorder
under the same path.  A run that announces itself (``RunInfo``, see
:mod:`piezoviz.runinfo`) is planned again here and recorded as the run's own
recording has it: its properties, the planned ε, the curve.

A monitor that cannot keep up says so, never silently, and counts what it lost run by
run.  Its transport may let steps and telemetry go when its receive queue is full, but
never the board's acks, heartbeats and rejects, nor the runs' announcements
(:data:`~transports.messages.KEPT_CHANNELS`): the board's word on what it executed
always arrives.  A board message of a run not heard before starts that run's recording
(its steps may all have been let go), and a board's heartbeats, which carry its last
executed step, count as its acks.  So every step the board executed is either in the
recording (from the plan planned again, when the run was announced, whether or not its
step messages arrived; else from the wire) or counted as executed but not recorded in
``metrics/missed``, with a warning.  What the transport let go is reported by bench, in
that bench's event log (naming the run it was in) and to ``on_warning``.

A run heard without its announcement (its first messages let go, or put before zenoh had
linked its planner to this monitor, or the monitor started late) is asked for: the
monitor asks the run's planner to say it again (:meth:`~transports.base.Transport.
ask_announcement`; on a wire that cannot ask, the planner's periodic announcement comes
instead), and plans the run from the answer, whenever it comes: the steps counted as not
recorded meanwhile are recorded from the plan and no longer counted.  A run whose planner
does not answer within :data:`ASK_FOR_S` (gone, or out of reach) is said so, recorded
with a property ``announced = False`` and counted in the bench's summary.  When the
monitor stops it first takes what its transport has queued.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import rerun as rr

from piezoviz import __version__
from piezoviz.runinfo import replan_blocks
from piezoviz.streaming import ANNOUNCE_EVERY_S
from piezoviz.viz.batcher import Pacer, Ticker
from piezoviz.viz.blueprint import default_blueprint, live_layout_chunks
from piezoviz.viz.planwindow import PlanWindow
from piezoviz.viz.recorder import BATCH_ROWS, LIVE_INTERVAL, VIEWER_CHUNKS_PER_S, Recorder
from transports.base import Transport
from transports.messages import Ack, Heartbeat, Message, Reject, RunInfo, Steps, Sync, Telemetry
from transports.protocol import NO_RUN, Role, Status, board_token

#: A board silent for this long is reported offline (s); boards beat every 0.2 s.
OFFLINE_AFTER: Final = 2.0
#: A board whose token is up but none of whose heartbeats came for this long (s, ten of
#: its beats: a loaded machine delays a few) is not being heard: said at once.
UNHEARD_AFTER: Final = OFFLINE_AFTER
#: How often the boards' tokens are looked at (s).
TOKENS_EVERY_S: Final = 0.2
#: How often the recording is flushed to its sinks (s), so that a kill loses little.
FLUSH_EVERY: Final = 0.5
#: Words that name a transport's count of messages let go (bounded receive queues).
DROP_WORDS: Final = ("drop", "overflow")
#: Seconds a stopping monitor spends at most on what its transport still holds.
DRAIN_S: Final = 10.0
#: A board's heartbeat in one of these states says the board is working on its run (one in
#: another, e.g. idle after the run, does not start the recording of a run not heard).
ACTIVE: Final = frozenset({Status.ROTATING, Status.MOVING, Status.FAULT})
#: The layout thread looks for new benches this often (s): benches that appear together
#: (a '*' monitor started among running benches) make one layout, not one each.
LAYOUT_EVERY_S: Final = 0.5
#: Layout chunks a second a live monitor sends its viewer at most: the next layout waits
#: until the last one's chunks have had their time at this rate
#: (:func:`~piezoviz.viz.blueprint.live_layout_chunks`), so that benches appearing one after
#: another make a few layouts, not one each (every layout of all benches sent replaces the
#: last, and the viewer takes each in whole, a few chunks a frame).
LAYOUT_CHUNKS_PER_S: Final = VIEWER_CHUNKS_PER_S
#: A run heard without its announcement: its planner is asked for it this often (s)...
ASK_EVERY_S: Final = 0.25
#: ... for this long (s), past the planner's own repeat of it; then it is said not to come.
ASK_FOR_S: Final = ANNOUNCE_EVERY_S + 1.0


def dropped_count(counts: dict[str, int]) -> int:
    """Messages a transport let go: the sum of its counts named ``*drop*`` or ``*overflow*``."""
    return sum(v for k, v in counts.items() if any(w in k.lower() for w in DROP_WORDS))


@dataclass
class _Token:
    """A board up by its liveliness token: seen since, and whether it is said unheard."""

    since: float
    unheard: bool = False


@dataclass
class _Bench:
    recorder: Recorder
    run: int | None = None
    online: bool = False
    heard_at: float = 0.0
    runs: int = 0  # runs heard
    steps: int = 0  # steps, acks, resends, unheard steps of the runs before the current one
    acked: int = 0
    resent: int = 0
    missed: int = 0
    #: Every run id heard on this bench (a late message of an old run starts nothing).
    seen: set[int] = field(default_factory=set)
    #: The run whose announcement was heard (its recorder has the plan, or says why not).
    announced: int | None = None
    #: Messages of this bench the transport let go, in all and during the current run.
    dropped: int = 0
    run_dropped: int = 0
    #: Runs recorded without their announcement (its planner never answered).
    unannounced: int = 0
    #: The current run's announcement asked for since (monotonic s; None: not asked),
    #: last asked at, and whether asking is over (given up).
    asking_since: float | None = None
    asked_at: float = -float("inf")
    asked_out: bool = False
    #: When each board's (id, instance) last heartbeat was heard (instance 0: not said),
    #: and the run it was in.
    beats: dict[tuple[int, int], float] = field(default_factory=dict)
    beat_runs: dict[tuple[int, int], int] = field(default_factory=dict)
    #: Runs the board's heartbeats reported that no recording was started for (they ran
    #: before this monitor heard the board): run -> the last step it said it executed.
    reported: dict[int, int] = field(default_factory=dict)

    def last_beat(self, board: tuple[int, int]) -> float | None:
        """When a heartbeat of ``board`` (id, instance) was last heard (None: never)."""
        times = [self.beats[b] for b in (board, (board[0], 0)) if b in self.beats]
        return max(times, default=None)

    def totals(self) -> tuple[int, int, int, int, int]:
        """(runs, steps recorded, acknowledged, resent, executed but not recorded), every run."""
        r = self.recorder
        return (
            self.runs,
            self.steps + r.steps_logged,
            self.acked + r.acked,
            self.resent + r.resent,
            self.missed + r.missed,
        )


def _not_recorded(state: _Bench, tokens: dict[tuple[int, int], _Token]) -> str:
    """What a bench's summary adds for what its board did that this monitor did not hear:
    boards up by their token (``tokens``) but not heard at the end, runs only their
    heartbeats told of."""
    parts = [
        f"; board 0x{board[0]:08x} up but "
        + ("never heard" if state.last_beat(board) is None else "not heard at the end")
        + ": what it executed is not in this recording"
        for board, token in sorted(tokens.items())
        if token.unheard
    ]
    parts += [
        f"; run 0x{run:08x} (its board reports {seq + 1:,} steps executed) not recorded: it "
        "ran before this monitor heard the board"
        for run, seq in sorted(state.reported.items())
    ]
    return "".join(parts)


def _from_board(msg: Message) -> bool:
    return isinstance(msg, (Ack, Telemetry, Reject)) or (
        isinstance(msg, Heartbeat) and msg.role == Role.BOARD
    )


def _starts_run(msg: Message, state: _Bench) -> bool:
    """Whether ``msg`` begins the recording of a run on its bench: a planner's message of
    another run than the one recorded, or a board's of a run never heard there (its
    steps, its announcement may have been let go; a heartbeat while it works, or of a run
    it began after this monitor heard it)."""
    run = msg.run
    if run in (NO_RUN, state.run):
        return False
    if isinstance(msg, RunInfo) and run in state.seen:
        return False  # an old run's, said again or asked for late: its recording is over
    if isinstance(msg, (Steps, Sync, RunInfo)):
        return True
    if run in state.seen or not _from_board(msg):
        return False
    if not isinstance(msg, Heartbeat) or msg.status in ACTIVE:
        return True
    # An idle board's run: one it began after it was heard in another (or in none).
    return state.beat_runs.get((msg.board, msg.instance), run) != run


class Monitor:
    """Logs every bench heard on ``transport`` to ``stream``.

    ``on_blueprint`` is called with a new layout whenever a bench appears (the sink sends
    it), from a thread of its own within :data:`LAYOUT_EVERY_S`: a layout takes tens of ms
    to build and send, more as benches add up, and the wire is not kept waiting meanwhile
    (a live one at most :data:`LAYOUT_CHUNKS_PER_S` chunks a second: benches appearing
    meanwhile wait for the next);
    ``actuators`` is the robots' c until telemetry says;
    ``interval`` (s) is each bench recorder's batch period
    (:func:`~piezoviz.viz.recorder.live_interval`: long when only a file records), and a
    batch starts sooner once :data:`~piezoviz.viz.recorder.BATCH_ROWS` steps wait;
    ``on_warning`` is called with each warning of data lost (gaps, drops); ``live``: a
    viewer watches, and the layouts sent are live ones (:meth:`layout` gives the whole);
    ``scene_rate``: each recorder's (:func:`~piezoviz.viz.recorder.live_scene_rate`);
    ``pacer``: the recorders' batches go out through it, in turn within one viewer's budget
    (:func:`~piezoviz.viz.recorder.viewer_pacer`; its owner stops it after :meth:`close`);
    ``laid_out``: the benches whose layout the sink was opened with (a monitor of one named
    bench lays it out before it hears it), not sent again until another bench appears.
    """

    def __init__(
        self,
        stream: rr.RecordingStream,
        transport: Transport,
        *,
        actuators: int = 3,
        offline_after: float = OFFLINE_AFTER,
        unheard_after: float = UNHEARD_AFTER,
        on_blueprint: Callable[[rr.blueprint.Blueprint], None] | None = None,
        interval: float = LIVE_INTERVAL,
        on_warning: Callable[[str], None] | None = None,
        live: bool = False,
        scene_rate: float | None = None,
        pacer: Pacer | None = None,
        laid_out: Sequence[str] = (),
    ) -> None:
        self.stream = stream
        #: A viewer watches: ``on_blueprint`` gets the live layout (see :func:`default_blueprint`).
        self.live = live
        self.on_warning = on_warning
        self.transport = transport
        self.actuators = actuators
        self.offline_after = offline_after
        self.unheard_after = unheard_after
        #: The boards up by their token, by bench (the transport's word), and when the
        #: tokens were last looked at.
        self._tokens: dict[str, dict[tuple[int, int], _Token]] = {}
        self._tokens_at = -float("inf")
        self.on_blueprint = on_blueprint
        self.interval = interval
        self.scene_rate = scene_rate
        self.pacer = pacer
        self.benches: dict[str, _Bench] = {}
        self.messages = 0
        #: Messages the transport let go (its drop counters) since the monitor started.
        self.dropped = 0
        self._dropped_base = dropped_count(transport.counts())
        self._dropped_before: dict[str, int] = {}
        for (bench, _stream), count in transport.dropped_by().items():
            self._dropped_before[bench] = self._dropped_before.get(bench, 0) + count
        self._flushed_at = time.monotonic()
        #: The benches heard (a new list each time: the layout thread reads it), the
        #: benches the layout was last made for, and the thread that makes it.
        self._names: list[str] = []
        self._laid_out: list[str] = list(laid_out)
        #: When the next live layout may go (monotonic s; see :data:`LAYOUT_CHUNKS_PER_S`).
        self._layout_free_at = -float("inf")
        self._layout = Ticker(self._send_layout, LAYOUT_EVERY_S, name="piezoviz-monitor-layout")
        if on_blueprint is not None:
            self._layout.start()

    @staticmethod
    def prefix(bench: str) -> str:
        return f"benches/{bench}"

    def _recorder(self, bench: str, actuators: int) -> Recorder:
        recorder = Recorder(
            self.stream,
            prefix=self.prefix(bench),
            actuators=actuators,
            interval=self.interval,
            on_warning=self.on_warning,
            batch_rows=BATCH_ROWS,
            scene_rate=self.scene_rate,
            pacer=self.pacer,
        )
        recorder.start_live(None)
        return recorder

    def layout(
        self, *, live: bool = False, names: list[str] | None = None
    ) -> rr.blueprint.Blueprint:
        """The layout of every bench heard so far, or of ``names`` (``live``: the live one)."""
        names = self._names if names is None else names
        return default_blueprint([self.prefix(b) for b in names], names=names, live=live)

    def _bench(self, bench: str, msg: Message) -> _Bench:
        state = self.benches.get(bench)
        c = len(msg.voltages) if isinstance(msg, Telemetry) and msg.voltages else self.actuators
        if state is None:
            state = self._new_bench(bench, c)
        if _starts_run(msg, state):
            run = msg.run
            if state.run is not None:  # a new run: fresh counters under the same path
                self._end_run(bench, state)
                state.steps += state.recorder.steps_logged
                state.acked += state.recorder.acked
                state.resent += state.recorder.resent
                state.missed += state.recorder.missed
                state.recorder = self._recorder(bench, c)
            state.run = run
            state.seen.add(run)
            state.reported.pop(run, None)
            state.runs += 1
            state.run_dropped = 0
            state.asking_since, state.asked_out = None, False
            state.recorder.note(f"run 0x{run:08x} on bench {bench!r}")
            if state.recorder.run_id is None:  # the run is this one, whatever started it
                state.recorder.run_id = run
        return state

    def _new_bench(self, bench: str, actuators: int) -> _Bench:
        state = _Bench(self._recorder(bench, actuators))
        self.benches[bench] = state
        state.recorder.note(f"monitoring bench {bench!r}")
        self._names = [*self._names, bench]
        return state

    def _send_layout(self, *, wait: bool = True) -> None:
        """A layout of every bench heard, if one appeared since the last (layout thread);
        a live one once the last has had its time (``wait``, :data:`LAYOUT_CHUNKS_PER_S`)."""
        names = self._names
        if self.on_blueprint is None or not names or names == self._laid_out:
            return
        now = time.monotonic()
        if wait and now < self._layout_free_at:
            return
        self._laid_out = names
        if self.live:
            self._layout_free_at = now + live_layout_chunks(len(names)) / LAYOUT_CHUNKS_PER_S
        self.on_blueprint(self.layout(live=self.live, names=names))

    def _end_run(self, bench: str, state: _Bench) -> None:
        """The recording of the bench's current run ends (another run, or the monitor
        stops): close its recorder, and say what it could not record of the run."""
        run = state.run
        if run is not None and state.announced != run:
            state.unannounced += 1
            state.recorder.note(
                f"run 0x{run:08x}: its announcement was never heard by this monitor: recorded "
                "from the wire's steps (no ε, no planned path)",
                "WARN",
            )
            # What the recording knows of the run: not its plan's inputs (α, Δs, D).
            prefix = self.prefix(bench)
            self.stream.send_property(
                "run." + prefix.replace("/", "."),
                rr.AnyValues(
                    curve="unknown: the run's announcement was not heard",
                    c=state.recorder.actuators,
                    announced=False,
                    run=f"0x{run:08x}",
                    transport=self.transport.name,
                    piezoviz_version=__version__,
                    prefix=prefix,
                ),
            )
        if run is not None and state.run_dropped:
            state.recorder.note(
                f"run 0x{run:08x}: the transport let go {state.run_dropped:,} message(s) of "
                f"bench {bench!r} during it",
                "WARN",
            )
        state.recorder.close()

    def handle(self, bench: str, msg: Message, now: float | None = None) -> None:
        """Log one message heard from ``bench``."""
        now = time.monotonic() if now is None else now
        self.messages += 1
        state = self._bench(bench, msg)
        if _from_board(msg):
            state.heard_at = now
            if not state.online:
                state.online = True
                state.recorder.note(f"board on {bench!r} online")
            if isinstance(msg, Heartbeat):
                self._beat(bench, state, msg, now)
            faulty = isinstance(msg, Heartbeat) and msg.status == Status.FAULT
            if msg.run != state.run and not faulty:
                return  # another run's (an old one's, late), or no run: not this recording's
        if isinstance(msg, RunInfo):
            if state.announced == msg.run or msg.run != state.run:
                return  # announced again (for monitors that missed it), or an old run's
            state.announced = msg.run
            self._announced(bench, state, msg)
        state.recorder.observe(msg)

    def _announced(self, bench: str, state: _Bench, info: RunInfo) -> None:
        """A run announced itself: plan it again, and record it as the run's own recording
        does (its properties, the planned ε, the curve); else say why not and go on.

        The plan is pulled in blocks as the board executes it (a :class:`PlanWindow`: a
        few blocks held, never the whole plan, and the wire is not kept waiting meanwhile);
        its fingerprint is checked once the last block is pulled: an announcement that
        plans again to another plan is then a warning in the recording (its ε and planned
        path are not the run's), not a refusal before the run: the run is recorded whole.
        """
        planned = replan_blocks(info)
        if planned is None:
            state.recorder.note(
                f"run 0x{info.run:08x}: its announcement does not plan again to the same plan "
                "(fingerprint): recording the wire's steps only",
                "WARN",
            )
            return
        # The announcement travels on a key of its own: the run's first steps may have come
        # first.  The planned recorder takes over from the one that logged them.
        previous = state.recorder
        previous.hand_over()  # what it holds ahead is this plan's: the new one logs it
        previous.close()
        state.recorder = Recorder.for_run(
            self.stream,
            meta=planned.meta,
            events=planned.events,
            actuators=planned.actuators,
            points=(np.empty(0), np.empty(0)),  # drawn as the plan is pulled
            curve=planned.curve,
            prefix=self.prefix(bench),
            transport=self.transport.name,
            interval=self.interval,
            on_warning=self.on_warning,
            batch_rows=BATCH_ROWS,
            scene_rate=self.scene_rate,
            pacer=self.pacer,
        )
        state.recorder.take_over(previous)
        if previous.missed:
            text = (
                f"run 0x{info.run:08x} on bench {bench!r}: its announcement came late: the "
                f"{previous.missed:,} executed step(s) counted as not recorded are recorded "
                "from its plan"
            )
            state.recorder.note(text)
            if self.on_warning is not None:
                self.on_warning(text)
        window = PlanWindow(
            planned.blocks,
            events=planned.events,
            actuators=planned.actuators,
            fingerprint=planned.fingerprint,
        )
        state.recorder.start_live(window)
        state.recorder.note(f"run 0x{info.run:08x}: {planned.events} events planned")

    def _beat(self, bench: str, state: _Bench, beat: Heartbeat, now: float) -> None:
        """A board's heartbeat: it is heard (said, if it was said unheard), and a run it
        reports that is not recorded here is kept for the summary."""
        state.beats[(beat.board, beat.instance)] = now
        state.beat_runs[(beat.board, beat.instance)] = beat.run
        for board, token in self._tokens.get(bench, {}).items():
            if token.unheard and beat.board == board[0] and beat.instance in (0, board[1]):
                token.unheard = False
                self._warn(
                    state,
                    f"bench {bench!r}: board 0x{board[0]:08x} heard again: its heartbeats "
                    "reach this monitor; what it executed meanwhile is counted from them",
                )
        if beat.run not in (NO_RUN, state.run) and beat.run not in state.seen:
            state.reported[beat.run] = max(state.reported.get(beat.run, -1), beat.seq)

    def _watch_boards(self, now: float) -> None:
        """Say at once a board whose token is up but whose heartbeats do not come (none
        within :data:`UNHEARD_AFTER` of its token, or none for as long since the last)."""
        up = self.transport.serving_boards()
        if up is None:
            return
        for bench, boards in up.items():
            tokens = self._tokens.setdefault(bench, {})
            for board in boards:
                token = tokens.setdefault(board, _Token(now))
                state = self.benches.get(bench)
                last = None if state is None else state.last_beat(board)
                silent = now - max(token.since, last or token.since)
                if token.unheard or silent <= self.unheard_after:
                    continue
                token.unheard = True
                if state is None:  # not one message of the bench heard
                    state = self._new_bench(bench, self.actuators)
                what = (
                    "none of its heartbeats reached this monitor"
                    if last is None
                    else "its heartbeats stopped reaching this monitor"
                )
                self._warn(
                    state,
                    f"bench {bench!r}: board 0x{board[0]:08x} is up (its zenoh liveliness "
                    f"token {board_token(bench, board)}) but {what} for {silent:.1f} s: "
                    "its acks, telemetry and the runs it executes are not being recorded "
                    "(the board frozen, or zenoh has not linked it to this monitor)",
                )

    def tick(self, now: float | None = None) -> None:
        """Housekeeping: boards gone silent are offline; a run without its announcement is
        asked for; flush now and then."""
        now = time.monotonic() if now is None else now
        if now - self._tokens_at >= TOKENS_EVERY_S:
            self._tokens_at = now
            self._watch_boards(now)
        for bench, state in self.benches.items():
            if state.online and now - state.heard_at > self.offline_after:
                state.online = False
                state.recorder.note(f"board on {bench!r} offline", "WARN")
            if state.run is not None and state.announced != state.run and not state.asked_out:
                self._ask(bench, state, now)
        if now - self._flushed_at >= FLUSH_EVERY:
            self._flushed_at = now
            self.check_drops()
            self.stream.flush(timeout_sec=0.0)  # start writing; the recorders batch themselves

    def _ask(self, bench: str, state: _Bench, now: float) -> None:
        """Ask the current run's planner for its announcement, every :data:`ASK_EVERY_S`
        for :data:`ASK_FOR_S` at most; then say it did not come."""
        run = state.run
        assert run is not None
        if state.asking_since is None:
            state.asking_since = now
        if now - state.asking_since > ASK_FOR_S:
            state.asked_out = True
            self._warn(
                state,
                f"run 0x{run:08x} on bench {bench!r}: its announcement did not come within "
                f"{ASK_FOR_S:g} s (its planner gone, or out of this monitor's reach): "
                "recording the wire's steps; the executed steps not heard are counted",
            )
        elif now - state.asked_at >= ASK_EVERY_S:
            state.asked_at = now
            self.transport.ask_announcement(bench, run)

    def check_drops(self) -> int:
        """Report messages the transport let go since the last check; returns how many.

        Each bench's go to its event log, naming the run it was in, and to ``on_warning``;
        a transport that cannot tell whose they were warns every bench.
        """
        total = dropped_count(self.transport.counts()) - self._dropped_base
        new = total - self.dropped
        if new <= 0:
            return 0
        self.dropped = total
        by_bench: dict[str, dict[str, int]] = {}
        for (bench, stream), count in self.transport.dropped_by().items():
            by_bench.setdefault(bench, {})[stream or "other"] = count
        told = 0
        for bench in sorted(by_bench):
            state = self.benches.get(bench)
            if state is None:  # every message of it let go so far
                state = self._new_bench(bench, self.actuators)
            in_all = sum(by_bench[bench].values()) - self._dropped_before.get(bench, 0)
            fresh = in_all - state.dropped
            if fresh <= 0:
                continue
            told += fresh
            state.dropped += fresh
            state.run_dropped += fresh
            what = ", ".join(f"{n:,} {ch}" for ch, n in sorted(by_bench[bench].items()))
            during = f" during run 0x{state.run:08x}" if state.run is not None else ""
            self._warn(
                state,
                f"the monitor fell behind: its transport let go {fresh:,} message(s) of "
                f"bench {bench!r}{during} ({in_all:,} in all, by stream: {what}); what "
                "the board executed meanwhile is recorded from its acks and the plan, or "
                "counted as not recorded",
            )
        if told < new:  # drops the transport cannot attribute
            text = (
                f"the monitor fell behind: its transport let go {new - told:,} message(s) of "
                f"unknown benches ({total:,} in all); what they carried is missing from this "
                "recording"
            )
            for state in self.benches.values():
                state.recorder.note(text, "WARN")
            if self.on_warning is not None:
                self.on_warning(text)
        return new

    def _warn(self, state: _Bench, text: str) -> None:
        state.recorder.note(text, "WARN")
        if self.on_warning is not None:
            self.on_warning(text)

    def run(
        self, *, duration: float | None = None, should_stop: Callable[[], bool] | None = None
    ) -> None:
        """Listen until ``duration`` s have passed or ``should_stop()`` (default: forever)."""
        end = None if duration is None else time.monotonic() + duration
        while (end is None or time.monotonic() < end) and not (should_stop and should_stop()):
            got = self.transport.recv_from(timeout=0.05)
            if got is not None:
                self.handle(*got)
            self.tick()

    def drain(self, limit_s: float = DRAIN_S) -> int:
        """Take what the transport has queued (at most ``limit_s`` s); returns how many."""
        end, taken = time.monotonic() + limit_s, 0
        while time.monotonic() < end:
            got = self.transport.recv_from(timeout=0.0)
            if got is None:
                break
            self.handle(*got)
            taken += 1
        return taken

    def close(self) -> None:
        """Take what the transport still holds, then close every bench's recorder (sends
        what is buffered, and what each run lacks)."""
        if not self.transport.closed:
            self.drain()
        self.check_drops()
        self._layout.stop()
        with self._layout.exclusive():
            self._send_layout(wait=False)  # the last benches' layout, if not sent yet
        for bench, state in self.benches.items():
            self._end_run(bench, state)
        if self.live and self.benches and self.on_blueprint is not None:
            self.on_blueprint(self.layout())  # the finished recording shows everything

    def summary(self) -> list[str]:
        """One line per bench (sorted): runs, steps and acks recorded, resends.

        Call after :meth:`close`, when the last batches are counted.
        """
        lines = []
        for bench in sorted(self.benches):
            state = self.benches[bench]
            runs, steps, acked, resent, missed = state.totals()
            let_go = f", {state.dropped:,} of its messages let go" if state.dropped else ""
            unheard = (
                f", {state.unannounced} run(s) recorded without their announcement"
                if state.unannounced
                else ""
            )
            lines.append(
                f"bench {bench}: {runs} run(s), {steps:,} steps and {acked:,} acks recorded, "
                f"{resent:,} resent, {missed:,} executed but not recorded{unheard}{let_go}"
                f"{_not_recorded(state, self._tokens.get(bench, {}))}"
            )
        if self.dropped:
            lines.append(f"the transport let go {self.dropped:,} message(s): see the warnings")
        return lines
