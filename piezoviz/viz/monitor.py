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

A monitor that cannot keep up says so, never silently: steps of a run that the
board executed but the monitor never heard (a jump in the wire's sequence
numbers) are a gap, and messages its transport's bounded receive queue let go
(any count of :meth:`Transport.counts` named ``*drop*`` or ``*overflow*``) are
reported; each is a warning in the recording's event log (``metrics/missed``
counts a run's unheard steps) and goes to ``on_warning`` (the command prints it).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
import rerun as rr

from piezoviz.runinfo import replan_blocks
from piezoviz.viz.blueprint import default_blueprint
from piezoviz.viz.planwindow import PlanWindow
from piezoviz.viz.recorder import BATCH_ROWS, LIVE_INTERVAL, Recorder
from transports.base import Transport
from transports.messages import Ack, Heartbeat, Message, Reject, RunInfo, Steps, Sync, Telemetry
from transports.protocol import Role

#: A board silent for this long is reported offline (s); boards beat every 0.2 s.
OFFLINE_AFTER: Final = 2.0
#: How often the recording is flushed to its sinks (s), so that a kill loses little.
FLUSH_EVERY: Final = 0.5
#: Words that name a transport's count of messages let go (bounded receive queues).
DROP_WORDS: Final = ("drop", "overflow")


def dropped_count(counts: dict[str, int]) -> int:
    """Messages a transport let go: the sum of its counts named ``*drop*`` or ``*overflow*``."""
    return sum(v for k, v in counts.items() if any(w in k.lower() for w in DROP_WORDS))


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

    def totals(self) -> tuple[int, int, int, int, int]:
        """(runs, steps recorded, acknowledged, resent, executed but not heard), every run."""
        r = self.recorder
        return (
            self.runs,
            self.steps + r.steps_logged,
            self.acked + r.acked,
            self.resent + r.resent,
            self.missed + r.missed,
        )


class Monitor:
    """Logs every bench heard on ``transport`` to ``stream``.

    ``on_blueprint`` is called with a new layout whenever a bench appears
    (the sink sends it); ``actuators`` is the robots' c until telemetry says;
    ``interval`` (s) is each bench recorder's batch period
    (:func:`~piezoviz.viz.recorder.live_interval`: long when only a file records), and a
    batch starts sooner once :data:`~piezoviz.viz.recorder.BATCH_ROWS` steps wait;
    ``on_warning`` is called with each warning of data lost (gaps, drops).
    """

    def __init__(
        self,
        stream: rr.RecordingStream,
        transport: Transport,
        *,
        actuators: int = 3,
        offline_after: float = OFFLINE_AFTER,
        on_blueprint: Callable[[rr.blueprint.Blueprint], None] | None = None,
        interval: float = LIVE_INTERVAL,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        self.stream = stream
        self.on_warning = on_warning
        self.transport = transport
        self.actuators = actuators
        self.offline_after = offline_after
        self.on_blueprint = on_blueprint
        self.interval = interval
        self.benches: dict[str, _Bench] = {}
        self.messages = 0
        #: Messages the transport let go (its drop counters) since the monitor started.
        self.dropped = 0
        self._dropped_base = dropped_count(transport.counts())
        self._flushed_at = time.monotonic()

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
        )
        recorder.start_live(None)
        return recorder

    def _bench(self, bench: str, msg: Message) -> _Bench:
        state = self.benches.get(bench)
        c = len(msg.voltages) if isinstance(msg, Telemetry) and msg.voltages else self.actuators
        if state is None:
            state = _Bench(self._recorder(bench, c))
            self.benches[bench] = state
            state.recorder.note(f"monitoring bench {bench!r}")
            if self.on_blueprint is not None:
                prefixes = [self.prefix(b) for b in self.benches]
                self.on_blueprint(default_blueprint(prefixes, names=list(self.benches)))
        run = getattr(msg, "run", None)
        if isinstance(msg, (Steps, Sync, RunInfo)) and run is not None and run != state.run:
            if state.run is not None:  # a new run: fresh counters under the same path
                state.recorder.close()
                state.steps += state.recorder.steps_logged
                state.acked += state.recorder.acked
                state.resent += state.recorder.resent
                state.missed += state.recorder.missed
                state.recorder = self._recorder(bench, c)
            state.run = run
            state.runs += 1
            state.recorder.note(f"run 0x{run:08x} on bench {bench!r}")
        return state

    def handle(self, bench: str, msg: Message, now: float | None = None) -> None:
        """Log one message heard from ``bench``."""
        now = time.monotonic() if now is None else now
        self.messages += 1
        state = self._bench(bench, msg)
        from_board = isinstance(msg, (Ack, Telemetry, Reject)) or (
            isinstance(msg, Heartbeat) and msg.role == Role.BOARD
        )
        if from_board:
            state.heard_at = now
            if not state.online:
                state.online = True
                state.recorder.note(f"board on {bench!r} online")
        if isinstance(msg, RunInfo):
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
        )
        state.recorder.take_over(previous)
        window = PlanWindow(
            planned.blocks,
            events=planned.events,
            actuators=planned.actuators,
            fingerprint=planned.fingerprint,
        )
        state.recorder.start_live(window)
        state.recorder.note(f"run 0x{info.run:08x}: {planned.events} events planned")

    def tick(self, now: float | None = None) -> None:
        """Housekeeping: boards gone silent are offline; flush now and then."""
        now = time.monotonic() if now is None else now
        for bench, state in self.benches.items():
            if state.online and now - state.heard_at > self.offline_after:
                state.online = False
                state.recorder.note(f"board on {bench!r} offline", "WARN")
        if now - self._flushed_at >= FLUSH_EVERY:
            self._flushed_at = now
            self.check_drops()
            self.stream.flush(timeout_sec=0.0)  # start writing; the recorders batch themselves

    def check_drops(self) -> int:
        """Report messages the transport let go since the last check; returns how many.

        They cannot be told apart by bench: the warning goes to every bench's log.
        """
        total = dropped_count(self.transport.counts()) - self._dropped_base
        new = total - self.dropped
        if new <= 0:
            return 0
        self.dropped = total
        text = (
            f"the monitor fell behind: its transport let go {new:,} message(s) "
            f"({total:,} in all); what they carried is missing from this recording"
        )
        for state in self.benches.values():
            state.recorder.note(text, "WARN")
        if self.on_warning is not None:
            self.on_warning(text)
        return new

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

    def close(self) -> None:
        """Close every bench's recorder (sends what is buffered)."""
        self.check_drops()
        for state in self.benches.values():
            state.recorder.close()

    def summary(self) -> list[str]:
        """One line per bench (sorted): runs, steps and acks recorded, resends.

        Call after :meth:`close`, when the last batches are counted.
        """
        lines = []
        for bench in sorted(self.benches):
            runs, steps, acked, resent, missed = self.benches[bench].totals()
            lines.append(
                f"bench {bench}: {runs} run(s), {steps:,} steps and {acked:,} acks recorded, "
                f"{resent:,} resent, {missed:,} executed but not heard"
            )
        if self.dropped:
            lines.append(f"the transport let go {self.dropped:,} message(s): see the warnings")
        return lines
