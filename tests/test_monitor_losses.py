"""A monitor loses nothing silently: every step a board executed is in the recording or
counted, run by run, as executed but not recorded, whatever its transport let go.

The wire is played to a :class:`Monitor` message by message, as a transport that drops
on purpose would hand it over: some step batches missing, the last acks missing, the
announcement missing.  The board's heartbeats carry its last executed step.  Then the
transports themselves: a monitor's receive queue lets steps and telemetry go, never the
board's acks and heartbeats nor the runs' announcements, and says whose bench it let go.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import rerun as rr

from piezoviz.flow import plan_steps
from piezoviz.runinfo import run_info
from piezoviz.viz import read_recording
from piezoviz.viz.monitor import UNHEARD_AFTER, Monitor
from piezoviz.viz.summary_text import format_table
from planner import ExplicitCurve, Plan, plan
from transports.base import RoleLike, Transport
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Heartbeat, Message, Steps, Sync
from transports.protocol import Role, Status

RUN = 0x0C0FFEE
BATCH = 64


def _plan() -> Plan:
    return plan(ExplicitCurve("sin(x)", x0=0, x_end=4), alpha_deg=0, ds=0.01)


def _wire(p: Plan, run: int = RUN) -> Iterator[Message]:
    """What a planner and a board say of a run of ``p``, in order: the first Sync, then
    each batch of steps, its ack, and a heartbeat of the board every fourth batch."""
    yield Sync(run, -1, float(p.x[0]), float(p.y[0]), float(p.alpha_deg[0]))
    steps = plan_steps(p)
    for b, lo in enumerate(range(0, len(steps), BATCH)):
        batch = steps[lo : lo + BATCH]
        yield Steps(run, batch)
        last = batch[-1]
        yield Ack(run, last.seq, last.x, last.y, last.alpha_deg, board=7)
        if b % 4 == 3:
            yield Heartbeat(Role.BOARD, Status.MOVING, run, last.seq, board=7)
    yield Heartbeat(Role.BOARD, Status.IDLE, run, len(p) - 1, board=7)


def _record(
    path: Path, messages: Iterator[Message], keep: Callable[[int, Message], bool]
) -> tuple[Monitor, list[str]]:
    """A monitor of bench ``b1`` hears the messages ``keep(i, msg)`` lets through."""
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    warnings: list[str] = []
    with LoopbackTransport("b1", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        for i, msg in enumerate(messages):
            if keep(i, msg):
                monitor.handle("b1", msg, now=0.0)
        monitor.close()
    stream.disconnect()
    return monitor, warnings


def _lossy(i: int, msg: Message) -> bool:
    """A third of the step batches let go, and every ack of the last quarter of the run
    (the heartbeats, fewer, come through)."""
    if isinstance(msg, Steps):
        return i % 3 != 0
    if isinstance(msg, Ack):
        return i < 0.75 * _MESSAGES
    return True


_MESSAGES = sum(1 for _ in _wire(_plan()))


def test_an_announced_run_is_recorded_whole_though_steps_and_its_last_acks_were_let_go(
    tmp_path: Path,
) -> None:
    """The plan planned again gives the steps not heard, the heartbeats the executed steps
    whose acks were not heard: the recording holds the whole run, review calls it complete."""
    p = _plan()
    path = tmp_path / "announced.rrd"
    wire = [run_info(p, RUN), *_wire(p)]
    monitor, _warnings = _record(path, iter(wire), lambda i, m: i == 0 or _lossy(i - 1, m))
    (run,) = read_recording(path).runs
    assert (run.events, run.acked, run.missed) == (len(p), len(p), 0)
    assert run.complete is True
    table = format_table(read_recording(path))
    assert "INCOMPLETE" not in table
    assert "GAP" not in table
    assert monitor.summary()[0].endswith("0 executed but not recorded")


def test_an_unannounced_run_counts_every_executed_step_it_did_not_record(tmp_path: Path) -> None:
    """No announcement: the wire's steps are all there is.  Every executed step is in the
    recording or counted as not recorded, on the monitor's lines, in ``metrics/missed``
    and in review; the run is marked as not announced."""
    p = _plan()
    path = tmp_path / "unannounced.rrd"
    monitor, warnings = _record(path, _wire(p), _lossy)
    summary = read_recording(path)
    (run,) = summary.runs
    assert run.acked == len(p)  # the last heartbeat: every step executed
    assert run.missed > 0
    assert run.events + run.missed == len(p)
    assert f"{run.missed:,} executed but not recorded" in monitor.summary()[0]
    assert any("executed but not heard" in w for w in warnings), warnings
    (bench,) = summary.benches
    assert bench.properties.get("announced") is False
    table = format_table(summary)
    assert f"GAP {run.run}" in table
    assert "INCOMPLETE" not in table


def test_a_run_heard_only_in_its_heartbeats_is_recorded_as_executed_and_not_heard(
    tmp_path: Path,
) -> None:
    """Every step and ack of a run let go, its heartbeats heard: the run is in the
    recording, every step it executed counted as not recorded."""
    p = _plan()
    path = tmp_path / "heartbeats.rrd"
    monitor, _warnings = _record(path, _wire(p), lambda i, m: isinstance(m, Heartbeat))
    (run,) = read_recording(path).runs
    assert (run.run, run.events, run.acked, run.missed) == (f"0x{RUN:08x}", 0, len(p), len(p))
    assert monitor.summary()[0].startswith("bench b1: 1 run(s), 0 steps")


def test_an_idle_boards_heartbeats_of_an_old_run_start_no_recording_and_say_the_run(
    tmp_path: Path,
) -> None:
    """A monitor started after a run ended hears the board idle in it: nothing to record,
    and the summary says which run the board reports and what it executed of it."""
    beats = iter([Heartbeat(Role.BOARD, Status.IDLE, RUN, 999, board=7)] * 3)
    monitor, _warnings = _record(tmp_path / "idle.rrd", beats, lambda i, m: True)
    assert read_recording(tmp_path / "idle.rrd").runs == []
    assert monitor.summary() == [
        "bench b1: 0 run(s), 0 steps and 0 acks recorded, 0 resent, 0 executed but not "
        "recorded; run 0x00c0ffee (its board reports 1,000 steps executed) not recorded: it "
        "ran before this monitor heard the board"
    ]


def test_a_run_an_idle_board_reports_after_it_was_heard_in_another_is_counted(
    tmp_path: Path,
) -> None:
    """Every message of a run lost but the board's idle heartbeat after it: the board was
    heard before the run, so the run happened while the monitor listened: it is recorded,
    its steps counted as executed but not recorded."""
    beats = iter(
        [
            Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=7),
            Heartbeat(Role.BOARD, Status.IDLE, RUN, 1858, board=7),
        ]
    )
    monitor, _warnings = _record(tmp_path / "lost.rrd", beats, lambda i, m: True)
    (run,) = read_recording(tmp_path / "lost.rrd").runs
    assert (run.run, run.events, run.acked, run.missed) == (f"0x{RUN:08x}", 0, 1859, 1859)
    assert monitor.summary() == [
        "bench b1: 1 run(s), 0 steps and 1,859 acks recorded, 0 resent, 1,859 executed but "
        "not recorded, 1 run(s) recorded without their announcement"
    ]


class _TokenUp(LoopbackTransport):
    """A monitor's loopback transport that says board 7 (instance 1) of ``b1`` is up, as
    zenoh's liveliness token says it whether or not the board's messages come."""

    def serving_boards(self) -> dict[str, set[tuple[int, int]]] | None:
        return {"b1": {(7, 1)}}


def test_a_board_up_by_its_token_but_never_heard_is_said_at_once_and_in_the_summary(
    tmp_path: Path,
) -> None:
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "unheard.rrd"))
    warnings: list[str] = []
    with _TokenUp("b1", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        monitor.tick(now=100.0)  # the token seen
        monitor.tick(now=100.0 + UNHEARD_AFTER / 2)
        assert warnings == []  # not yet: within ten of its heartbeats
        monitor.tick(now=100.0 + UNHEARD_AFTER + 0.25)
        (said,) = warnings
        assert said.startswith("bench 'b1': board 0x00000007 is up (its zenoh liveliness token")
        assert "piezo/b1/board/00000007/00000001" in said
        assert (
            f"none of its heartbeats reached this monitor for {UNHEARD_AFTER + 0.25:.1f} s" in said
        )
        assert "are not being recorded" in said
        monitor.tick(now=110.0)
        assert len(warnings) == 1  # said once
        monitor.close()
    stream.disconnect()
    (line,) = monitor.summary()
    assert line.startswith("bench b1: 0 run(s), 0 steps")
    assert line.endswith(
        "; board 0x00000007 up but never heard: what it executed is not in this recording"
    )


def test_a_board_whose_heartbeats_stop_while_its_token_is_up_is_said_then_heard_again(
    tmp_path: Path,
) -> None:
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "stopped.rrd"))
    warnings: list[str] = []
    beat = Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=7, instance=1)
    with _TokenUp("b1", "monitor") as transport:
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        monitor.tick(now=100.0)
        for k in range(5):  # heard, a beat each 0.2 s
            monitor.handle("b1", beat, now=100.0 + 0.2 * k)
            monitor.tick(now=100.0 + 0.2 * k)
        assert warnings == []
        monitor.tick(now=100.8 + UNHEARD_AFTER + 0.1)
        (said,) = warnings
        assert "board 0x00000007 is up" in said
        assert (
            f"its heartbeats stopped reaching this monitor for {UNHEARD_AFTER + 0.1:.1f} s" in said
        )
        monitor.handle("b1", beat, now=103.0)
        assert warnings[1] == (
            "bench 'b1': board 0x00000007 heard again: its heartbeats reach this monitor; "
            "what it executed meanwhile is counted from them"
        )
        monitor.close()
    stream.disconnect()
    assert monitor.summary() == [
        "bench b1: 0 run(s), 0 steps and 0 acks recorded, 0 resent, 0 executed but not recorded"
    ]


def test_late_board_messages_of_an_old_run_do_not_go_into_the_next_runs_recording(
    tmp_path: Path,
) -> None:
    """Acks travel on another key than steps: an ack of run A heard after run B began is
    not B's (it would advance B's executed steps)."""
    a, b = _plan().slice(0, 200), _plan().slice(0, 100)
    path = tmp_path / "two.rrd"
    wire = [*_wire(a, RUN), *_wire(b, RUN + 1)]
    late = Ack(RUN, 199, 0.0, 0.0, 0.0, board=7)
    # B's first steps, then A's last ack, late, then the rest of B.
    first_b = next(i for i, m in enumerate(wire) if isinstance(m, Steps) and m.run == RUN + 1)
    wire.insert(first_b + 1, late)
    _record(path, iter(wire), lambda i, m: True)
    runs = {r.run: r for r in read_recording(path).runs}
    assert runs[f"0x{RUN + 1:08x}"].acked == len(b)
    assert runs[f"0x{RUN + 1:08x}"].events == len(b)


class _Dropping(LoopbackTransport):
    """A monitor's loopback transport that says it let go messages of bench ``b1``."""

    let_go: dict[tuple[str, str], int] = {}  # noqa: RUF012  set per test

    def dropped_by(self) -> dict[tuple[str, str], int]:
        return dict(self.let_go)

    @property
    def dropped(self) -> int:
        return sum(self.let_go.values())


def test_messages_let_go_are_reported_in_the_benchs_own_log_naming_its_run(
    tmp_path: Path,
) -> None:
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(tmp_path / "drops.rrd"))
    warnings: list[str] = []
    with _Dropping("*", "monitor") as transport:
        _Dropping.let_go = {}
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        for msg in _wire(_plan().slice(0, 130)):
            monitor.handle("b1", msg, now=0.0)
            monitor.handle("b2", msg, now=0.0)
        _Dropping.let_go = {("b1", "step"): 5, ("b1", "telemetry"): 2}
        assert monitor.check_drops() == 7
        monitor.close()
    stream.disconnect()
    (said,) = warnings
    assert "7 message(s) of bench 'b1' during run 0x00c0ffee" in said
    assert "5 step" in said
    assert "2 telemetry" in said
    lines = monitor.summary()
    assert lines[0].endswith("7 of its messages let go")
    assert "let go" not in lines[1]


# -- the transports: what a monitor's receive queue lets go, and what it keeps ---------
def test_a_lossy_inbox_keeps_what_it_is_told_to_keep_past_its_bounds() -> None:
    from transports.base import Inbox

    inbox: Inbox[tuple[str, str]] = Inbox(
        4, lossy=True, max_bytes=100, size=lambda item: len(item[1]), tag=lambda item: item
    )
    assert inbox.put(("b1", "s" * 90))
    assert not inbox.put(("b1", "s" * 20))  # past the bytes: let go
    assert all(inbox.put(("b1", "a" * 20), keep=True) for _ in range(7))  # up to 2 x 4
    assert not inbox.put(("b1", "a"), keep=True)
    assert inbox.dropped == 2
    assert inbox.drops() == {("b1", "s" * 20): 1, ("b1", "a"): 1}


def _wait(condition: Callable[[], bool], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def _sent_and_heard(sender: Transport, msg: Message, ear: Transport) -> bool:
    """``msg`` sent once more, and whether ``ear`` heard something meanwhile."""
    sender.send(msg)
    return ear.recv(0.05) is not None


def _flood(planner: Transport, board: Transport, monitor: Transport, drops: int) -> list[Message]:
    """80 step batches and 40 acks to a monitor that does not read meanwhile, until it let
    ``drops`` go; then what it heard."""
    steps = plan_steps(_plan().slice(0, 16))
    for i in range(80):
        planner.send(Steps(RUN, steps))
        if i % 2:
            board.send(Ack(RUN, i // 2, 0.0, 0.0, 0.0, board=7))
    _wait(lambda: monitor.dropped >= drops)
    heard: list[Message] = []
    while (msg := monitor.recv(1.0)) is not None:
        heard.append(msg)
    return heard


def test_a_zenoh_monitor_lets_steps_go_keeps_acks_and_says_whose() -> None:
    from piezoviz.ports import free_port
    from transports.zenoh import ZenohTransport

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        ZenohTransport("b3", "board", listen=[endpoint]) as board,
        ZenohTransport("b3", "planner", connect=[endpoint]) as planner,
        ZenohTransport("*", "monitor", connect=[endpoint], queue_size=50) as monitor,
    ):
        _wait(lambda: planner.peer_alive() is True and monitor.peer_alive() is True)
        # Until the monitor hears one, its routes may not be up: a heartbeat sent once is
        # lost then, so it is sent until heard, and the ones still on their way drained.
        beat = Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=7)
        _wait(lambda: _sent_and_heard(board, beat, monitor))
        while monitor.recv(0.2) is not None:
            pass
        heard = _flood(planner, board, monitor, drops=30)  # 50 steps held at most
        assert [m.seq for m in heard if isinstance(m, Ack)] == list(range(40))
        assert monitor.dropped_by() == {("b3", "step"): monitor.dropped}
        assert monitor.dropped == 80 - sum(isinstance(m, Steps) for m in heard)


def test_a_can_monitor_lets_steps_go_keeps_acks_and_says_whose() -> None:
    from transports.can import CanTransport

    channel = f"pz-losses-{time.monotonic_ns()}"
    with (
        CanTransport("lab3", "monitor", channel=channel, queue_size=40) as monitor,
        CanTransport("lab3", "planner", channel=channel) as planner,
        CanTransport("lab3", "board", channel=channel) as board,
    ):
        heard = _flood(planner, board, monitor, drops=70)  # 40 steps held: 2 batches
        assert [m.seq for m in heard if isinstance(m, Ack)] == list(range(40))
        assert monitor.dropped_by() == {("lab3", "step"): monitor.dropped}
        assert monitor.dropped == 80 - sum(isinstance(m, Steps) for m in heard)


def test_a_planner_says_its_announcement_again_for_a_monitor_that_missed_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A monitor started late, or whose transport let the announcement go, hears it again:
    it plans the run again and records it from the plan."""
    import piezoviz.streaming
    from piezoviz.board import VirtualBoard
    from piezoviz.flow import FlowControl
    from piezoviz.streaming import stream_plan
    from transports.messages import RunInfo

    # At every turn of the planner's loop, whatever the machine's speed: the run has
    # hundreds of turns, so the monitor hears the announcement many times.
    monkeypatch.setattr(piezoviz.streaming, "ANNOUNCE_EVERY_S", 0.0)
    p = _plan()
    with (
        LoopbackTransport("ann1", "board", channel="ann1") as board_end,
        LoopbackTransport("ann1", "planner", channel="ann1") as planner,
        LoopbackTransport("ann1", "monitor", channel="ann1") as monitor,
        VirtualBoard(board_end),
    ):
        result = stream_plan(p, planner, FlowControl(window=4, batch=2))
        heard: list[Message] = []
        while (msg := monitor.recv(0.0)) is not None:
            heard.append(msg)
    infos = [m for m in heard if isinstance(m, RunInfo)]
    assert result.acknowledged == len(p)
    assert len(infos) >= 3
    assert {(i.run, i.fingerprint, i.properties) for i in infos} == {
        (infos[0].run, infos[0].fingerprint, infos[0].properties)
    }


# -- a run heard without its announcement: the monitor asks its planner -------------------------
def _open(
    kind: str, bench: str, role: RoleLike, endpoint: str, *, listen: bool = False
) -> Transport:
    if kind == "loopback":
        return LoopbackTransport(bench, role, channel=f"ask-{endpoint}")
    from transports.zenoh import ZenohTransport

    if listen:
        return ZenohTransport(bench, role, listen=[endpoint])
    return ZenohTransport(bench, role, connect=[endpoint])


def _endpoint() -> str:
    from piezoviz.ports import free_port

    return f"tcp/127.0.0.1:{free_port()}"


@pytest.mark.parametrize("kind", ["loopback", "zenoh"])
def test_a_planner_answers_a_monitors_question_for_its_runs_announcement(kind: str) -> None:
    """Put before the monitor was there to hear it, the announcement is said again to a
    monitor that asks for that run; nobody answers for another run."""
    p = _plan()
    endpoint = _endpoint()
    with (
        _open(kind, "q1", "board", endpoint, listen=True) as board,
        _open(kind, "q1", "planner", endpoint) as planner,
    ):
        _wait(lambda: planner.peer_alive() is True)
        planner.send(run_info(p, RUN))
        with _open(kind, "*", "monitor", endpoint) as monitor:
            beat = Heartbeat(Role.BOARD, Status.IDLE, 0, -1, board=7)
            # sent until heard (a heartbeat before its routes are up is lost): it hears the
            # bench now; a heartbeat still on its way is not what is looked for below
            _wait(lambda: _sent_and_heard(board, beat, monitor))
            heard: list[tuple[str, Message]] = []

            def ask() -> bool:  # zenoh links the planner and the monitor in a moment
                assert monitor.ask_announcement("q1", RUN + 1)
                assert monitor.ask_announcement("q1", RUN)
                got = monitor.recv_from(0.2)
                if got is not None and not isinstance(got[1], Heartbeat):
                    heard.append(got)
                return bool(heard)

            _wait(ask)
            while (more := monitor.recv_from(0.2)) is not None:
                if not isinstance(more[1], Heartbeat):
                    heard.append(more)
    assert {(bench, msg) for bench, msg in heard} == {("q1", run_info(p, RUN))}


@pytest.mark.parametrize("bench", ["u1", "*"])
def test_a_zenoh_monitor_knows_the_boards_up_by_their_tokens_not_their_messages(
    bench: str,
) -> None:
    """The boards that serve, by bench, from their liveliness tokens: what a monitor checks
    its heartbeats against (a board still claiming its bench is not one yet)."""
    endpoint = _endpoint()
    with (
        _open("zenoh", "u1", "board", endpoint, listen=True) as board,
        _open("zenoh", bench, "monitor", endpoint) as monitor,
    ):
        assert board.serving_boards() is None
        _wait(lambda: monitor.peer_alive() is True)  # the board's own token
        assert monitor.serving_boards() == {}
        board.claim_bench(7, 0.2, instance=3)
        _wait(lambda: monitor.serving_boards() == {"u1": {(7, 3)}})
    with _open("loopback", "u1", "monitor", endpoint) as loopback:
        assert loopback.serving_boards() is None


def test_a_can_monitor_cannot_ask_and_says_so() -> None:
    """On CAN the planner's repeated announcement is the way (every node hears the bus)."""
    from transports.can import CanTransport

    with CanTransport("lab4", "monitor", channel=f"pz-ask-{time.monotonic_ns()}") as monitor:
        assert monitor.ask_announcement("lab4", RUN) is False


def _gate(transport: Transport) -> tuple[threading.Event, threading.Event]:
    """Hold ``transport``'s second step batch until the gate opens: (held, gate)."""
    held, gate = threading.Event(), threading.Event()
    send, batches = transport.send, [0]

    def gated(msg: Message) -> None:
        if isinstance(msg, Steps):
            batches[0] += 1
            if batches[0] == 2:
                held.set()
                assert gate.wait(30), "the gate never opened"
        send(msg)

    setattr(transport, "send", gated)  # noqa: B010  an instance's method, for this test
    return held, gate


@pytest.mark.parametrize("kind", ["loopback", "zenoh"])
def test_a_monitor_that_missed_a_runs_start_asks_its_planner_and_records_the_run_whole(
    kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The run's announcement, its first steps and acks went before the monitor heard the
    bench (a short run put before zenoh linked its planner to a ready monitor, or a monitor
    started late): the monitor asks the planner, plans the run and records it whole."""
    import piezoviz.streaming
    from piezoviz.board import VirtualBoard
    from piezoviz.flow import FlowControl
    from piezoviz.streaming import stream_plan

    monkeypatch.setattr(piezoviz.streaming, "ANNOUNCE_EVERY_S", float("inf"))  # said once
    p = _plan()
    path = tmp_path / "asked.rrd"
    endpoint = _endpoint()
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    warnings: list[str] = []
    with (
        _open(kind, "g1", "board", endpoint, listen=True) as board_end,
        _open(kind, "g1", "planner", endpoint) as planner,
        VirtualBoard(board_end),
    ):
        held, gate = _gate(planner)
        results: list[int] = []
        streaming = threading.Thread(
            target=lambda: results.append(
                stream_plan(p, planner, FlowControl(window=256, batch=64)).run_id
            )
        )
        streaming.start()
        try:
            assert held.wait(30), "the planner sent no second batch"
            with _open(kind, "g1", "monitor", endpoint) as transport:
                _wait(lambda: transport.peer_alive() is True)
                monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
                stop = threading.Event()
                listening = threading.Thread(
                    target=monitor.run, kwargs={"should_stop": stop.is_set}
                )
                listening.start()
                gate.set()
                streaming.join(60)
                (run_id,) = results
                try:
                    _wait(lambda: "g1" in monitor.benches)
                    _wait(lambda: monitor.benches["g1"].announced == run_id)
                finally:
                    stop.set()
                    listening.join(30)
                    monitor.close()
        finally:
            gate.set()
            streaming.join(60)
    stream.disconnect()
    summary = read_recording(path)
    (run,) = summary.runs
    assert (run.run, run.events, run.acked, run.missed) == (f"0x{run_id:08x}", len(p), len(p), 0)
    (bench,) = summary.benches
    assert bench.properties.get("announced") is not False
    assert monitor.summary()[0].endswith("0 executed but not recorded"), monitor.summary()


def test_a_run_whose_planner_does_not_answer_is_said_counted_and_marked(tmp_path: Path) -> None:
    """The board's messages of a run, its planner gone: asked for a while, then a warning;
    the run is recorded from what was heard, counted as not announced, and marked so."""
    from piezoviz.viz.monitor import ASK_FOR_S

    p = _plan()
    path = tmp_path / "gone.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    warnings: list[str] = []
    with LoopbackTransport("b1", "monitor", channel="nobody-answers") as transport:
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        for msg in _wire(p):
            if not isinstance(msg, (Steps, Sync)):  # the planner's messages all missed
                monitor.handle("b1", msg, now=0.0)
        monitor.tick(now=0.0)
        monitor.tick(now=ASK_FOR_S - 0.1)
        assert not any("did not come" in w for w in warnings), warnings
        monitor.tick(now=ASK_FOR_S + 0.1)
        monitor.close()
    stream.disconnect()
    assert [w for w in warnings if "did not come" in w] == [
        f"run 0x{RUN:08x} on bench 'b1': its announcement did not come within {ASK_FOR_S:g} s "
        "(its planner gone, or out of this monitor's reach): recording the wire's steps; the "
        "executed steps not heard are counted"
    ]
    assert ", 1 run(s) recorded without their announcement" in monitor.summary()[0]
    summary = read_recording(path)
    (run,) = summary.runs
    assert (run.events, run.missed) == (0, len(p))
    assert summary.benches[0].properties.get("announced") is False


def test_an_announcement_after_the_gap_grace_leaves_no_count_of_steps_not_recorded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Steps let go, their gaps counted once the grace is over; then the announcement
    comes, and the plan records them: the count in review and on the monitor's line is
    what the recording lacks, none."""
    from piezoviz.viz import wiretracker

    monkeypatch.setattr(wiretracker, "GAP_GRACE", 0.0)  # the grace is over at once
    p = _plan()
    path = tmp_path / "late.rrd"
    stream = rr.RecordingStream("piezoviz-test")
    stream.save(str(path))
    warnings: list[str] = []
    wire = [m for m in _wire(p) if not isinstance(m, Steps)]  # every step let go
    half = len(wire) // 2
    with LoopbackTransport("b1", "monitor", channel="late-announcement") as transport:
        monitor = Monitor(stream, transport, interval=3600.0, on_warning=warnings.append)
        for msg in wire[:half]:
            monitor.handle("b1", msg, now=0.0)
        recorder = monitor.benches["b1"].recorder
        recorder.flush_live()
        recorder.flush_live()  # the second batch decides the first's gaps
        assert recorder.missed > 0
        monitor.handle("b1", run_info(p, RUN), now=0.0)
        for msg in wire[half:]:
            monitor.handle("b1", msg, now=0.0)
        monitor.close()
    stream.disconnect()
    (run,) = read_recording(path).runs
    assert (run.events, run.acked, run.missed) == (len(p), len(p), 0)
    assert "GAP" not in format_table(read_recording(path))
    assert monitor.summary()[0].endswith("0 executed but not recorded")
    assert any("its announcement came late" in w for w in warnings), warnings
