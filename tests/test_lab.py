"""The lab's table and its Stops, without a browser: what a bench is doing, and stopping it.

The table is driven by messages and a clock of the test's own; the Stops go to
virtual boards over the in-process wire (loopback) and over zenoh; the page's
server is read with aiohttp's client; the command's refusals are one line.
"""

from __future__ import annotations

import asyncio
import base64
import json
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
from cli_helpers import run_main
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from plan_helpers import fig4_plan
from process_helpers import PIEZOVIZ, Proc, spawn, wait_until

from piezoviz.board import BoardConfig, VirtualBoard
from piezoviz.board.state import SavedState
from piezoviz.driver import BoardInFaultError, stop_board
from piezoviz.errors import UsageError
from piezoviz.flow import FlowControl
from piezoviz.lab.access import PageAccess, is_loopback, read_password
from piezoviz.lab.listen import Lab
from piezoviz.lab.table import GONE_AFTER, BenchTable, LabStatus
from piezoviz.lab.web import POST_HEADER, LabPage
from piezoviz.runinfo import run_info
from piezoviz.streaming import stream_plan
from planner import ParametricCurve, Plan, plan
from transports.loopback import LoopbackTransport
from transports.messages import Ack, Heartbeat, Message, RunInfo, Telemetry
from transports.protocol import NO_RUN, Role, Status, Stream

__all__ = ["spawn"]  # the fixture: processes killed when a test ends

RUN = 0x1234
BOARD = 0xB0A4D


def beat(status: Status, run: int = RUN, seq: int = -1, board: int = BOARD) -> Heartbeat:
    return Heartbeat(Role.BOARD, status, run, seq, board)


def ack(seq: int, run: int = RUN, x: float = 0.0, y: float = 0.0) -> Ack:
    return Ack(run, seq, x, y, 0.0, BOARD)


def _info(events: int, run: int) -> RunInfo:
    info = run_info(fig4_plan(), run)
    props = json.loads(info.properties)
    props["events"] = events
    return RunInfo(run, info.fingerprint, json.dumps(props))


# -- the table ---------------------------------------------------------------------------


def test_a_bench_goes_idle_running_stopped_and_gone() -> None:
    table = BenchTable()
    table.hear("A", beat(Status.IDLE, NO_RUN), 0.0)
    (row,) = table.rows(0.1)
    assert (row.status, row.board, row.done) == (LabStatus.IDLE, BOARD, 0)
    table.hear("A", _info(100, RUN), 0.2)
    for k in range(9):  # a fast board says idle between its batches: it runs all the same
        table.hear("A", ack(10 * k + 9, x=1.0, y=1.0), 0.3 + 0.1 * k)
        table.hear("A", beat(Status.IDLE, RUN, 10 * k + 9), 0.3 + 0.1 * k)
    row = table.rows(1.15)[0]
    assert row.status == LabStatus.RUNNING
    assert (row.done, row.events, row.curve) == (90, 100, "y = x**2")
    assert row.rate == pytest.approx(100.0, rel=0.15)  # 10 events every 0.1 s
    assert row.pose == (1.0, 1.0, 0.0)
    assert row.tracking_error == pytest.approx(0.0, abs=1e-3)  # (1, 1) is on y = x²
    table.hear("A", ack(99, x=1.0, y=1.0), 1.2)
    assert table.rows(1.25)[0].status == LabStatus.IDLE  # its run is done
    assert table.rows(1.25)[0].note == "its run is done"
    assert table.rows(1.25)[0].done == 100
    table.hear("A", beat(Status.STOPPED, RUN, 99), 2.0)
    assert table.rows(2.0)[0].status == LabStatus.STOPPED
    assert table.rows(2.0 + GONE_AFTER + 0.01)[0].status == LabStatus.GONE  # silent
    assert table.rows(2.0 + GONE_AFTER + 0.01)[0].rate == 0.0


def test_benches_that_run_one_curve_share_its_distance_made_once() -> None:
    """The first rows of 64 benches starting one curve at once do not make its polyline 64
    times (the page's first look after they start would wait for it)."""
    from piezoviz.lab.table import _distance_to

    _distance_to.cache_clear()
    table = BenchTable()
    for bench in ("A", "B", "C"):
        table.hear(bench, _info(100, RUN), 0.0)
        table.hear(bench, ack(9, x=1.0, y=1.0), 0.1)
    rows = table.rows(0.2)
    assert [r.tracking_error for r in rows] == [pytest.approx(0.0, abs=1e-3)] * 3
    assert _distance_to.cache_info().misses == 1


def test_a_board_whose_token_goes_is_gone_at_once_and_fault_is_kept_after_it() -> None:
    table = BenchTable()
    table.hear("A", beat(Status.IDLE), 0.0)
    table.hear("B", beat(Status.IDLE), 0.0)
    table.boards_up(frozenset({"A", "B"}), 0.0)
    table.hear("B", beat(Status.FAULT), 0.1)
    table.boards_up(frozenset(), 0.2)
    rows = {r.bench: r for r in table.rows(0.2)}
    assert rows["A"].status == LabStatus.GONE
    assert rows["A"].note == "its liveliness token went"
    assert rows["B"].status == LabStatus.FAULT  # what it said last, not only that it went
    assert rows["B"].note == "the board said fault, then went"
    table.hear("B", beat(Status.IDLE, board=0xD1FF), 5.0)  # another board serves bench B
    table.boards_up(frozenset({"B"}), 5.0)
    assert table.row("B", 5.0) is not None
    assert table.rows(5.0)[1].status == LabStatus.IDLE


def test_a_new_run_starts_its_counts_afresh_and_an_unannounced_run_says_so() -> None:
    table = BenchTable()
    table.hear("A", ack(50), 0.0)
    table.hear("A", ack(60), 0.5)
    row = table.rows(0.5)[0]
    assert (row.done, row.events, row.curve, row.tracking_error) == (61, None, "", None)
    table.hear("A", ack(3, run=RUN + 1), 0.6)
    row = table.rows(0.6)[0]
    assert (row.run, row.done, row.rate) == (RUN + 1, 4, 0.0)
    assert row.to_json()["run"] == f"{RUN + 1:#010x}"


messages = st.lists(
    st.tuples(
        st.sampled_from(["hb", "ack", "tel"]),
        st.sampled_from([RUN, RUN + 1]),
        st.integers(-1, 500),
        st.sampled_from(list(Status)),
        st.floats(0.0, 0.5),
    ),
    max_size=40,
)


@pytest.mark.slow
@settings(max_examples=examples(200), deadline=None)
@given(messages, st.floats(0.0, 5.0))
def test_the_row_says_what_the_wire_said_last(heard: list[tuple], later: float) -> None:  # type: ignore[type-arg]
    """Progress is the last step executed of the run heard last; a board silent beyond
    GONE_AFTER is gone (or in fault); the rate is never negative."""
    table = BenchTable()
    now = 0.0
    top: dict[int, int] = {}
    last_run = None
    status = None
    for kind, run, seq, said, gap in heard:
        now += gap
        msg: Message
        if kind == "hb":
            msg = beat(said, run, seq)
        elif kind == "ack":
            msg = ack(seq, run)
        else:
            msg = Telemetry(run, seq, 0.0, 0.0, 0.0, 0.0, 0, [], said, 0.0, BOARD)
        if run != last_run:
            top[run] = -1
        last_run = run
        top[run] = max(top[run], seq)
        if kind != "ack":
            status = said
        table.hear("A", msg, now)
    rows = table.rows(now + later)
    if not heard:
        assert rows == []
        return
    (row,) = rows
    assert last_run is not None
    assert row.run == last_run
    assert row.done == top[last_run] + 1
    assert row.rate >= 0.0
    if later > GONE_AFTER:
        assert row.status in (LabStatus.GONE, LabStatus.FAULT)
    if status == Status.FAULT:
        assert row.status == LabStatus.FAULT


# -- Stops over a wire -------------------------------------------------------------------

#: Paced boards on a circle by Δs 0.2: every turn 11.5° and every move 0.2, each ~0.1 s.
PACED = BoardConfig(angular_speed_dps=120.0, linear_speed_mm_s=2.0, as_fast_as_possible=False)


def circle() -> Plan:
    return plan(ParametricCurve("cos(t)", "sin(t)", 0.0, 6.0), alpha_deg=90, ds=0.2)


@pytest.fixture
def two_benches() -> Iterator[tuple[Lab, dict[str, VirtualBoard]]]:
    """Benches A and B, each a paced virtual board running the Fig. 4 path; a lab of both."""
    channel = f"lab-{time.monotonic_ns()}"
    ends = {b: LoopbackTransport(b, Role.BOARD, channel=channel) for b in "AB"}
    boards = {b: VirtualBoard(t, PACED).start() for b, t in ends.items()}
    planners = {b: LoopbackTransport(b, Role.PLANNER, channel=channel) for b in "AB"}
    ear = LoopbackTransport("*", Role.MONITOR, channel=channel)
    ending = threading.Event()
    runs = [
        threading.Thread(target=_run, args=(planners[b], ending), name=f"run-{b}", daemon=True)
        for b in "AB"
    ]
    lab = Lab(ear, stop_timeout=5.0).start()
    try:
        for t in runs:
            t.start()
        yield lab, boards
    finally:
        # The planners end first: a planner whose board stopped answering would wait out
        # its board timeout before it gave up.
        ending.set()
        for t in runs:
            t.join(10)
        for board in boards.values():
            board.stop()
        lab.close()
        for end in [*ends.values(), *planners.values(), ear]:
            end.close()


def _run(planner: LoopbackTransport, ending: threading.Event) -> None:
    def end_when_asked(_msg: Message) -> None:
        if ending.is_set():
            raise SystemExit  # as at a Ctrl-C: the planner stops its run, then returns

    planned = circle()
    try:
        planner.send(run_info(planned, RUN))
        stream_plan(
            planned, planner, FlowControl(batch=8, board_timeout=5.0), run_id=RUN,
            observer=end_when_asked,
        )  # fmt: skip
    except (Exception, SystemExit):
        return


@pytest.mark.slow
def test_a_stop_halts_its_bench_within_a_step_and_no_other(
    two_benches: tuple[Lab, dict[str, VirtualBoard]],
) -> None:
    lab, boards = two_benches
    wait_until(lambda: all(b.last_seq >= 5 for b in boards.values()), 20, "both boards run")
    wait_until(
        lambda: {r.status for r in lab.rows()} == {LabStatus.RUNNING}, 5, "the lab sees both run"
    )
    before = boards["A"].last_seq
    answer = lab.stop("A")
    assert answer.ok, answer.text
    assert before <= answer.seq <= before + 1  # the step in progress completes, no more
    assert boards["A"].last_seq == answer.seq
    assert answer.text.startswith(f"stopped: board {boards['A'].board_id:#010x}, run ")
    b_then = boards["B"].last_seq
    wait_until(lambda: boards["B"].last_seq >= b_then + 3, 10, "bench B goes on")
    rows = {r.bench: r for r in lab.rows()}
    assert rows["B"].status == LabStatus.RUNNING
    wait_until(lambda: lab.rows()[0].status == LabStatus.STOPPED, 5, "the lab sees A stopped")
    again = lab.stop("A")  # a second click: the board stays where it stopped
    assert again.ok
    assert again.seq == answer.seq == boards["A"].last_seq
    assert lab.rows()[0].stop == again


@pytest.mark.slow
def test_stops_clicked_together_send_one_and_share_its_answer(
    two_benches: tuple[Lab, dict[str, VirtualBoard]],
) -> None:
    lab, boards = two_benches
    wait_until(lambda: boards["A"].last_seq >= 3, 20, "bench A runs")
    wait_until(lambda: "A" in lab.table.benches(), 5, "the lab hears A")
    answers = []
    clicks = [threading.Thread(target=lambda: answers.append(lab.stop("A"))) for _ in range(4)]
    for click in clicks:
        click.start()
    for click in clicks:
        click.join(10)
    assert len(answers) == 4
    assert all(a.ok for a in answers)
    assert len({a.seq for a in answers}) == 1
    assert boards["A"].stopped_count <= 2  # one Stop (resent once at most while unanswered)
    assert boards["B"].stopped_count == 0


def test_a_bench_heard_has_its_stop_made_ready_and_nothing_is_sent(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from transports.messages import Stop

    readied: list[tuple[str, str, type[Message]]] = []
    monkeypatch.setattr(
        LoopbackTransport,
        "ready_to_send",
        lambda self, kind: readied.append((self.bench, self.role, kind)),
    )
    channel = f"ready-{time.monotonic_ns()}"
    with (
        LoopbackTransport("*", Role.MONITOR, channel=channel) as ear,
        LoopbackTransport("A", Role.BOARD, channel=channel) as board,
        Lab(ear) as lab,
    ):
        board.send(beat(Status.MOVING, RUN, 3))
        wait_until(lambda: readied != [], 5, "A's Stop made ready")
        assert board.recv(0.3) is None  # nothing was sent to the board
        for _ in range(3):
            board.send(beat(Status.MOVING, RUN, 4))
        wait_until(lambda: lab.rows()[0].done == 5, 5, "the lab hears A again")
        assert readied == [("A", Role.PLANNER, Stop)]  # once


def test_a_stop_of_a_bench_never_heard_is_refused() -> None:
    with LoopbackTransport("*", Role.MONITOR, channel="lab-none") as ear, Lab(ear) as lab:
        with pytest.raises(Exception, match="no bench 'Z' has been heard"):
            lab.stop("Z")
        assert lab.stop_all() == {}


def test_a_board_that_cannot_save_its_state_answers_a_stop_with_fault(tmp_path: Path) -> None:
    """The Stop is saved before it is answered; a save that fails is a fault, said at once
    (not a Stop unanswered until the timeout)."""
    state = tmp_path / "board.state"
    state.write_bytes(SavedState(NO_RUN, -1, 0.0, 0.0, 0.0, 0.0, BOARD).pack())
    (tmp_path / "board.state.tmp").mkdir()  # where the next save goes: it cannot
    with (
        LoopbackTransport("F", Role.BOARD, channel="lab-fault") as end,
        LoopbackTransport("F", Role.PLANNER, channel="lab-fault") as stopper,
        VirtualBoard(end, state_file=state) as board,
    ):
        started = time.monotonic()
        with pytest.raises(BoardInFaultError, match="in fault after step -1"):
            stop_board(stopper, timeout=10.0)
        assert time.monotonic() - started < 5.0
        assert board.status == Status.FAULT
        assert "Is a directory" in (board.fault or "")


# -- the page's server -------------------------------------------------------------------


@pytest.fixture
def page() -> Iterator[tuple[LabPage, LoopbackTransport]]:
    """A page of a lab hearing bench A's (fake) board on loopback, with a password."""
    channel = f"page-{time.monotonic_ns()}"
    ear = LoopbackTransport("*", Role.MONITOR, channel=channel)
    board = LoopbackTransport("A", Role.BOARD, channel=channel)
    lab = Lab(ear).start()
    served = LabPage(lab, PageAccess(password="s3cret"), push_period=0.05).start()
    try:
        board.send(beat(Status.IDLE, NO_RUN))
        wait_until(lambda: lab.rows() != [], 5, "the lab hears A")
        yield served, board
    finally:
        served.close()
        lab.close()
        board.close()
        ear.close()


def _auth(password: str) -> dict[str, str]:
    return {"Authorization": "Basic " + base64.b64encode(f"x:{password}".encode()).decode()}


def test_the_page_asks_for_its_password_and_a_post_needs_the_page_header(
    page: tuple[LabPage, LoopbackTransport],
) -> None:
    import aiohttp

    served, _board = page

    async def look() -> list[int]:
        url = served.url
        async with aiohttp.ClientSession() as client:
            codes = []
            for method, path, headers in [
                ("GET", "", {}),
                ("GET", "", _auth("wrong")),
                ("GET", "", _auth("s3cret")),
                ("GET", "api/benches", _auth("s3cret")),
                ("POST", "api/stop/A", _auth("s3cret")),  # no page header: another site's
                ("GET", "api/benches", {**_auth("s3cret"), "Host": "rebound.example"}),
            ]:
                async with client.request(method, url + path, headers=headers) as got:
                    codes.append(got.status)
                    if path == "" and got.status == 200:
                        assert "frame-ancestors 'none'" in got.headers["Content-Security-Policy"]
                        assert "<title>piezoviz lab</title>" in await got.text()
            return codes

    assert asyncio.run(look()) == [401, 401, 200, 200, 403, 421]


def test_the_event_stream_sends_every_row_then_what_changed(
    page: tuple[LabPage, LoopbackTransport],
) -> None:
    import aiohttp

    served, board = page

    async def listen() -> list[dict[str, Any]]:
        got: list[dict[str, Any]] = []
        async with (
            aiohttp.ClientSession(headers=_auth("s3cret")) as client,
            client.get(served.url + "events") as stream,
        ):
            async for line in stream.content:
                if line.startswith(b"data: "):
                    got.append(json.loads(line[6:]))
                    if len(got) == 1:
                        board.send(beat(Status.STOPPED, RUN, 7))
                    else:
                        return got
        return got

    first, second = asyncio.run(asyncio.wait_for(listen(), 10))
    assert first["full"] is True
    assert [r["status"] for r in first["rows"]] == ["idle"]
    assert second["full"] is False
    (row,) = second["rows"]
    assert (row["bench"], row["status"], row["done"]) == ("A", "stopped", 8)


def test_a_post_with_the_page_header_stops_and_answers(
    page: tuple[LabPage, LoopbackTransport],
) -> None:
    import aiohttp

    served, board = page

    def answer_stops() -> None:
        msg = board.recv(5.0)
        if msg is not None:
            board.send(Ack(RUN, 4, 1.0, 2.0, 30.0, BOARD))
            board.send(beat(Status.STOPPED, RUN, 4))

    answering = threading.Thread(target=answer_stops)
    answering.start()

    async def click() -> dict[str, object]:
        headers = {**_auth("s3cret"), POST_HEADER[0]: POST_HEADER[1]}
        async with (
            aiohttp.ClientSession() as client,
            client.post(served.url + "api/stop/A", headers=headers) as got,
        ):
            answer: dict[str, object] = await got.json()
            return answer

    answer = asyncio.run(click())
    answering.join(10)
    assert answer["ok"] is True
    assert answer["text"] == (
        f"stopped: board {BOARD:#010x}, run {RUN:#010x} at step 4, "
        "pose x=1.000000 y=2.000000 α=30.000000°"
    )


def test_a_stops_news_is_pushed_at_once_not_at_the_next_push_period() -> None:
    """The page looks at the table once a minute here: a Stop's answer is pushed all the
    same, as it comes."""
    import aiohttp

    channel = f"news-{time.monotonic_ns()}"
    ear = LoopbackTransport("*", Role.MONITOR, channel=channel)
    board = LoopbackTransport("A", Role.BOARD, channel=channel)
    lab = Lab(ear).start()
    served = LabPage(lab, PageAccess(), push_period=60.0).start()

    def answer_stops() -> None:
        if board.recv(10.0) is not None:
            board.send(Ack(RUN, 4, 1.0, 2.0, 30.0, BOARD))
            board.send(beat(Status.STOPPED, RUN, 4))

    async def listen() -> list[dict[str, Any]]:
        got: list[dict[str, Any]] = []
        clicks: list[asyncio.Task[None]] = []
        async with (
            aiohttp.ClientSession() as client,
            client.get(served.url + "events") as stream,
        ):

            async def click() -> None:
                headers = {POST_HEADER[0]: POST_HEADER[1]}
                async with client.post(served.url + "api/stop/A", headers=headers) as answer:
                    await answer.read()

            async for line in stream.content:
                if not line.startswith(b"data: "):
                    continue
                rows = json.loads(line[6:])["rows"]
                got += rows
                if len(got) == 1:  # every row: A's, as it was heard
                    clicks.append(asyncio.create_task(click()))
                if any(r["stop"] for r in rows):
                    await asyncio.gather(*clicks)
                    return got
        return got

    answering = threading.Thread(target=answer_stops)
    try:
        board.send(beat(Status.MOVING, RUN, 3))
        wait_until(lambda: lab.rows() != [], 5, "the lab hears A")
        answering.start()
        rows = asyncio.run(asyncio.wait_for(listen(), 10))
    finally:
        if answering.ident is not None:
            answering.join(10)
        served.close()
        lab.close()
        board.close()
        ear.close()
    assert rows[-1]["status"] == "stopped"
    assert rows[-1]["stop"]["ok"] is True


# -- who may open the page ------------------------------------------------------------------


def test_the_page_refuses_a_network_address_unless_the_network_is_secure(tmp_path: Path) -> None:
    cert, key = tmp_path / "page.pem", tmp_path / "page.key"
    for host in ("127.0.0.1", "127.0.0.9", "::1", "localhost"):
        assert is_loopback(host)
        PageAccess(host=host).check(secure_network=False)
    for host in ("0.0.0.0", "10.0.0.5", "lab.example", "::"):
        assert not is_loopback(host)
    cases = [
        (PageAccess(host="0.0.0.0"), False, "only on the secure bench network"),
        (PageAccess(host="0.0.0.0", password="x"), False, "only on the secure bench network"),
        (PageAccess(host="10.0.0.5"), True, "must ask for a password"),
        (PageAccess(host="10.0.0.5", password="x"), True, "password travels in clear"),
        (PageAccess(certificate=cert), False, "go together"),
        (PageAccess(client_ca=cert), False, "over TLS"),
    ]
    for access, secure, said in cases:
        with pytest.raises(UsageError, match=said):
            access.check(secure_network=secure)
    PageAccess(host="10.0.0.5", password="x", certificate=cert, key=key).check(secure_network=True)
    PageAccess(host="10.0.0.5", client_ca=cert, certificate=cert, key=key).check(
        secure_network=True
    )
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(UsageError, match="no password on its first line"):
        read_password(tmp_path / "empty")
    (tmp_path / "pw").write_text("  hunter2  \nignored\n")
    assert read_password(tmp_path / "pw") == "hunter2"


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["--bind", "0.0.0.0"], "--bind 0.0.0.0 is not loopback"),
        (["--bind", "10.1.2.3", "--password-file", "pw"], "only on the secure bench network"),
        (["--port", "70000"], "expected a TCP port"),
        (["--bench", "a/b"], "bad bench name"),
        (["--web-cert", "x.pem"], "--web-cert and --web-key go together"),
        (["--password-file", "missing"], "cannot read the password file missing"),
    ],
)
def test_the_command_refuses_in_one_line_before_the_wire(
    argv: list[str], said: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "pw").write_text("secret\n")
    monkeypatch.chdir(tmp_path)
    done = run_main("lab", *argv)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert said in lines[0]


@pytest.mark.slow
def test_the_lab_command_does_not_import_rerun() -> None:
    done = subprocess.run(
        [*PIEZOVIZ, "lab", "--help"], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0
    probe = (
        "import sys; import piezoviz.commands.lab, piezoviz.lab.web, piezoviz.lab.listen; "
        "print('rerun' in sys.modules)"
    )
    out = subprocess.run(
        [PIEZOVIZ[0], "-c", probe], capture_output=True, text=True, timeout=60, check=True
    ).stdout
    assert out.strip() == "False"


def test_over_zenoh_the_lab_sees_boards_come_and_go_and_stops_one_through_a_sibling() -> None:
    """A '*' monitor hearing only the boards' reports: no command reaches it; its liveliness says
    which benches' boards are up; its sibling planner's Stop reaches that bench alone."""
    from piezoviz.ports import free_port
    from transports.messages import Stop
    from transports.zenoh import ZenohTransport

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        ExitStack() as stack,
        ZenohTransport(
            "*", Role.MONITOR, listen=[endpoint], hears=(Stream.ACK, Stream.TELEMETRY, Stream.RUN)
        ) as ear,
    ):
        boards = {b: ZenohTransport(b, Role.BOARD, connect=[endpoint]) for b in ("za", "zb")}
        for board in boards.values():
            stack.callback(board.close)
        wait_until(lambda: ear.boards_up() == frozenset({"za", "zb"}), 10, "both boards' tokens")
        with ear.sibling("za", Role.PLANNER) as planner:
            wait_until(lambda: planner.peer_alive() is True, 10, "the sibling sees za's board")
            planner.ready_to_send(Stop)  # declares its way, sends nothing
            assert boards["za"].recv(0.3) is None
            planner.send(Stop(NO_RUN))
            assert boards["za"].recv(5.0) == Stop(NO_RUN)
        assert boards["zb"].recv(0.5) is None  # nothing for the other bench
        boards["za"].send(ack(3))
        got = ear.recv_from(5.0)
        while got is not None and not isinstance(got[1], Ack):
            got = ear.recv_from(5.0)
        assert got is not None
        assert got[0] == "za"
        assert ear.recv_from(0.3) is None  # nor did the Stop: the lab hears no commands
        boards.pop("za").close()
        wait_until(lambda: ear.boards_up() == frozenset({"zb"}), 10, "za's token gone")


@pytest.mark.slow
def test_a_bench_links_to_its_live_view_a_monitor_the_lab_starts_and_ends(
    spawn: Callable[[list[str]], Proc],
) -> None:
    import urllib.request

    import psutil

    from piezoviz.ports import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    board = spawn([*PIEZOVIZ, "board", "--bench", "lab-v", "--listen", endpoint])
    board.wait_for_line("ready")
    lab = spawn([*PIEZOVIZ, "lab", "--connect", endpoint])
    url = lab.wait_for_line("^lab page: ").split()[-1]
    # The lab raises its own priority where it may, and says so; its live views keep the
    # priority it was started at (this test's).
    hearing = lab.wait_for_line("^hearing bench ")
    started_at, at = psutil.Process().nice(), psutil.Process(lab.popen.pid).nice()
    if "priority raised" in hearing:
        assert f"priority raised to nice {at} (from {started_at})" in hearing
        assert at < started_at
    else:
        assert f"priority kept at nice {started_at} (" in hearing
        assert at == started_at

    def post(path: str) -> dict[str, Any]:
        ask = urllib.request.Request(url + path, method="POST", headers=dict([POST_HEADER]))
        with urllib.request.urlopen(ask, timeout=90) as got:
            answer: dict[str, Any] = json.loads(got.read())
            return answer

    def benches() -> list[str]:
        with urllib.request.urlopen(url + "api/benches", timeout=10) as got:
            return [r["bench"] for r in json.loads(got.read())["rows"]]

    wait_until(lambda: benches() == ["lab-v"], 20, "the lab hears bench lab-v")
    first = post("api/view/lab-v")
    assert first["url"].startswith("http://127.0.0.1:"), first
    with urllib.request.urlopen(first["url"], timeout=30) as viewer:
        assert viewer.status == 200
    assert post("api/view/lab-v") == first  # one monitor per bench, kept
    monitors = [
        p
        for p in psutil.Process(lab.popen.pid).children()
        if "monitor" in p.cmdline() and "lab-v" in p.cmdline()
    ]
    assert len(monitors) == 1
    assert "--serve-web" in monitors[0].cmdline()
    assert monitors[0].nice() == started_at
    code, _, err = lab.stop()
    assert code == 0, err
    assert not [p for p in monitors if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


def test_a_stop_on_its_way_says_what_it_waits_for_then_its_answer() -> None:
    from piezoviz.lab.table import StopAnswer

    table = BenchTable()
    table.hear("A", beat(Status.MOVING), 0.0)
    table.stop_sent("A")
    assert table.rows(0.0)[0].stopping == "stopping…"
    table.stop_waits("A", "stopping after the step in progress, 3.0 s")
    assert table.rows(0.0)[0].to_json()["stopping"] == "stopping after the step in progress, 3.0 s"
    table.stop_answered("A", StopAnswer(ok=True, text="stopped: here", seq=4))
    row = table.rows(0.0)[0]
    assert (row.stopping, row.to_json()["stop"]) == (
        "",
        {"ok": True, "text": "stopped: here", "seq": 4, "waiting": False},
    )


@pytest.mark.parametrize(
    ("status", "ok", "said"),
    [
        (Status.STOPPED, True, "stopped: board 0x000b0a4d, run 0x00001234 at step 41, pose x=2."),
        (Status.FAULT, False, "the board 0x000b0a4d is in fault after step 41"),
    ],
)
def test_a_stop_unanswered_in_its_time_takes_the_boards_later_word_as_its_answer(
    status: Status, ok: bool, said: str
) -> None:
    from piezoviz.lab.table import StopAnswer

    table = BenchTable()
    table.hear("A", beat(Status.MOVING, seq=40), 0.0)
    table.hear("A", ack(41, x=2.0), 0.0)
    table.stop_sent("A")
    table.stop_answered("A", StopAnswer(ok=False, text="no answer yet", waiting=True))
    assert table.rows(0.0)[0].to_json()["stop"]["waiting"] is True
    table.hear("A", beat(Status.MOVING, seq=41), 0.1)  # not an answer: still none
    assert table.rows(0.1)[0].stop == StopAnswer(ok=False, text="no answer yet", waiting=True)
    table.hear("A", beat(status, seq=41), 0.2)
    answer = table.rows(0.2)[0].stop
    assert answer is not None
    assert (answer.ok, answer.seq, answer.waiting) == (ok, 41, False)
    assert answer.text.startswith(said)
    assert "came after the Stop's time" in answer.text
    table.hear("A", beat(Status.IDLE, seq=41), 0.3)  # the answer stays what it was
    assert table.rows(0.3)[0].stop == answer


@pytest.mark.slow
def test_a_lab_that_hears_the_boards_stopped_after_its_timeout_says_so_when_it_does() -> None:
    """A lab behind its benches hears a board's answer after the Stop's time: it says no
    answer yet (not that no board answered), then the board's answer once heard."""
    channel = f"late-{time.monotonic_ns()}"
    with (
        LoopbackTransport("*", Role.MONITOR, channel=channel) as ear,
        LoopbackTransport("A", Role.BOARD, channel=channel) as board,
        Lab(ear, stop_timeout=0.3) as lab,
    ):
        board.send(beat(Status.MOVING, seq=6))
        wait_until(lambda: lab.table.benches() == ["A"], 5, "the lab hears A")
        answer = lab.stop("A")
        assert board.recv(1.0) is not None  # the Stop went; the board is slow to say so
        assert (answer.ok, answer.waiting) == (False, True), answer.text
        assert answer.text.startswith("no answer yet: the Stop went")
        assert "answered" not in answer.text
        board.send(ack(7, x=1.5))
        board.send(beat(Status.STOPPED, seq=7))

        def late() -> bool:
            got = lab.rows()[0].stop
            return got is not None and got.ok

        wait_until(late, 5, "the late answer")
        row = lab.rows()[0]
        assert row.stop is not None
        assert row.stop.seq == 7
        assert "pose x=1.500000" in row.stop.text


def test_a_stop_of_a_bench_whose_board_went_says_no_board_answered() -> None:
    """No board up: the Stop never goes, and the answer says no board answered (not "no
    answer yet")."""
    channel = f"gone-{time.monotonic_ns()}"
    with (
        LoopbackTransport("*", Role.MONITOR, channel=channel) as ear,
        LoopbackTransport("A", Role.BOARD, channel=channel) as board,
        Lab(ear, stop_timeout=0.3, table=BenchTable(gone_after=0.05)) as lab,
    ):
        board.send(beat(Status.MOVING, seq=6))
        wait_until(lambda: lab.rows() != [] and lab.rows()[0].status == LabStatus.GONE, 5,
                   "A gone")  # fmt: skip
        answer = lab.stop("A")
        assert (answer.ok, answer.waiting) == (False, False)
        assert "no board on bench 'A' answered a Stop" in answer.text
        assert board.recv(0.1) is None


# -- the lab's own priority ---------------------------------------------------------------


class _Scheduler:
    """os.getpriority and os.setpriority of a thread at ``nice``, which may lower it or not."""

    def __init__(self, nice: int, *, may_raise: bool) -> None:
        self.nice = nice
        self.may_raise = may_raise

    def get(self, which: int, who: int) -> int:
        return self.nice

    def set(self, which: int, who: int, nice: int) -> None:
        if nice < self.nice and not self.may_raise:
            raise PermissionError(13, "Permission denied")
        self.nice = nice


@pytest.mark.parametrize(
    ("nice", "may_raise", "then", "said"),
    [
        (0, True, -10, "priority raised to nice -10 (from 0)"),
        (5, True, -5, "priority raised to nice -5 (from 5)"),
        (-15, True, -20, "priority raised to nice -20 (from -15)"),
        (-20, True, -20, "priority kept at nice -20 (it is the highest already)"),
        (0, False, 0, "priority kept at nice 0 (raising it needs root or CAP_SYS_NICE)"),
    ],
)
def test_the_priority_is_raised_where_it_may_be_and_kept_where_not(
    monkeypatch: pytest.MonkeyPatch, nice: int, may_raise: bool, then: int, said: str
) -> None:
    import os

    from piezoviz.priority import raise_priority

    scheduler = _Scheduler(nice, may_raise=may_raise)
    monkeypatch.setattr(os, "getpriority", scheduler.get)
    monkeypatch.setattr(os, "setpriority", scheduler.set)
    priority = raise_priority()
    assert (priority.now, scheduler.nice, priority.describe()) == (then, then, said)
    argv = ["piezoviz", "monitor"]
    lowered = priority.lowered(argv)
    assert lowered == (argv if then == nice else ["nice", "-n", str(nice - then), *argv])
