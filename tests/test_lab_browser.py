"""The lab page in headless Chromium: three boards, two runs, a Stop, a kill, a fault.

Processes as a lab has them — a zenoh router, three ``piezoviz board``, two
``piezoviz run``, one ``piezoviz lab`` — and Debian's Chromium driven by
Playwright reading the page as a person sees it.  A listener of the test's own
hears the bench, so that each change on the page is timed from the moment it
happened on the wire: every state is on the page within 1 s of its change, a
Stop halts its bench within one step and no other, a board killed shows
``gone`` within the liveliness time, a board whose state file cannot be saved
shows ``fault`` (and keeps it once it has gone).  The test waits for the page's
events (its table's rows), never for a fixed time.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from browser_helpers import CHROMIUM, FLAGS
from process_helpers import PIEZOVIZ, Proc, spawn

from piezoviz.board.state import SavedState
from piezoviz.lab.table import GONE_AFTER
from piezoviz.ports import free_port
from transports.messages import Ack, Heartbeat, Message, Telemetry
from transports.protocol import NO_RUN, Role, Status

if TYPE_CHECKING:
    from playwright.sync_api import Page

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("browser")]  # as test_browser.py
__all__ = ["spawn"]  # the fixture: processes killed when a test ends

#: A change is on the page within this of its happening on the wire (s).
ON_THE_PAGE_S = 1.0
#: A circle by Δs 0.2 (62 events) on boards turning 40 °/s and moving 0.7 mm/s: every turn
#: is 11.5° and every move 0.2, each ~0.29 s, long beside the way of a Stop to its board.
RUN = ["--parametric", "cos(t); sin(t)", "--t0", "0", "--t1", "6", "--ds", "0.2", "--alpha", "90"]
PACE = ["--speed", "40", "0.7"]
DOCS = Path(__file__).resolve().parent.parent / "docs" / "screenshot-lab.png"


class Wire:
    """What the test's own listener heard from each bench's board: (time, message), the
    time as the page's clock counts it (s since 1970: both on this machine)."""

    def __init__(self) -> None:
        self.heard: dict[str, list[tuple[float, Message]]] = {}
        self._lock = threading.Lock()

    def take(self, bench: str, msg: Message) -> None:
        with self._lock:
            self.heard.setdefault(bench, []).append((time.time(), msg))

    def first(self, bench: str, what: Callable[[Message], bool]) -> float | None:
        with self._lock:
            return next((t for t, m in self.heard.get(bench, []) if what(m)), None)

    def last_seq(self, bench: str, before: float = math.inf) -> int:
        with self._lock:
            seqs = [
                m.seq
                for t, m in self.heard.get(bench, [])
                if t <= before and isinstance(m, Ack | Telemetry)
            ]
        return max(seqs, default=-1)

    def seqs_after(self, bench: str, t: float) -> list[int]:
        with self._lock:
            return [
                m.seq
                for at, m in self.heard.get(bench, [])
                if at > t and isinstance(m, Ack | Telemetry)
            ]


def said(status: Status) -> Callable[[Message], bool]:
    return lambda m: isinstance(m, Heartbeat | Telemetry) and m.status == status


def of_a_run(m: Message) -> bool:
    return isinstance(m, Ack | Telemetry) and m.run != NO_RUN and m.seq >= 0


@contextlib.contextmanager
def browser_page(chromium: Path, height: int) -> Iterator[Page]:
    """A page of headless Chromium, 1600 CSS pixels wide (the browser closed after)."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=str(chromium), headless=True, args=list(FLAGS),
            viewport={"width": 1600, "height": height},
        )  # fmt: skip
        try:
            yield context.new_page()
        finally:
            context.close()


@pytest.fixture(scope="session")
def chromium() -> Path:
    """Debian's Chromium (installed by ``.ci/system-packages``, never by a test)."""
    if not CHROMIUM.exists():
        pytest.skip(f"needs {CHROMIUM}: apt-get install chromium (.ci/system-packages)")
    return CHROMIUM


@pytest.fixture
def wire() -> Iterator[tuple[str, Wire]]:
    """A router on a free port, and the test's listener of every bench on it."""
    from transports.zenoh import ZenohTransport

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Proc([*PIEZOVIZ, "router", "--listen", endpoint])
    heard = Wire()
    done = threading.Event()
    try:
        router.wait_for_line("router listening", timeout=90)
        with ZenohTransport("*", Role.MONITOR, mode="client", connect=[endpoint]) as ear:

            def listen() -> None:
                while not done.is_set():
                    got = ear.recv_from(0.05)
                    if got is not None:
                        heard.take(*got)

            listener = threading.Thread(target=listen, name="lab-test-ear")
            listener.start()
            try:
                yield endpoint, heard
            finally:
                done.set()
                listener.join(5)
    finally:
        router.stop()


def test_the_lab_page_shows_every_bench_and_stops_one(
    chromium: Path,
    wire: tuple[str, Wire],
    spawn: Callable[[list[str]], Proc],
    tmp_path: Path,
) -> None:
    endpoint, heard = wire
    client = ["--mode", "client", "--connect", endpoint]
    # Bench lab-c's state file can be read but not saved: its next save (of a Stop) fails.
    state = tmp_path / "c.state"
    state.write_bytes(SavedState(NO_RUN, -1, 0.0, 0.0, 0.0, 0.0, 0xC0FFEE).pack())
    (tmp_path / "c.state.tmp").mkdir()
    boards = {
        bench: spawn([*PIEZOVIZ, "board", "--bench", bench, *client, *PACE, *extra])
        for bench, extra in (("lab-a", []), ("lab-b", []), ("lab-c", ["--state", str(state)]))
    }
    lab = spawn([*PIEZOVIZ, "lab", *client, "--no-views"])
    for board in boards.values():  # deadlines for a loaded machine's start-up, not waits
        board.wait_for_line("ready", timeout=90)
    url = lab.wait_for_line(r"^lab page: http://127\.0\.0\.1:\d+/", timeout=90).split()[-1]
    lab.wait_for_line("hearing bench", timeout=30)

    with browser_page(chromium, 700) as page:
        page.goto(url, timeout=30_000)

        def row(bench: str, **data: str) -> str:
            attrs = "".join(f'[data-{k}="{v}"]' for k, v in data.items())
            return f'tr[data-bench="{bench}"]{attrs}'

        def shown(bench: str, timeout_s: float = 30.0, **data: str) -> float:
            """When the page began to show ``bench``'s status as it is once it shows its
            row so (s since 1970; it waits for the page's events)."""
            found = page.wait_for_selector(row(bench, **data), timeout=timeout_s * 1000)
            assert found is not None
            return int(found.get_attribute("data-since") or 0) / 1000

        for bench in boards:
            shown(bench, status="idle")

        runs = {
            bench: spawn([*PIEZOVIZ, "run", "--board", "external", "--bench", bench, *RUN, *client])
            for bench in ("lab-a", "lab-b")
        }
        for bench in runs:
            on_page = shown(bench, status="running")
            began = heard.first(bench, of_a_run)
            assert began is not None
            assert on_page - began <= ON_THE_PAGE_S, f"{bench}: {on_page - began:.2f} s"

        # Stop bench lab-a: it halts within one step; lab-b goes on.
        while heard.last_seq("lab-a") < 6:  # well into its run (an event: its acks)
            page.wait_for_timeout(50)
        page.click(f"{row('lab-a')} button.stop")
        on_page = shown("lab-a", status="stopped", stop="stopped")
        stopped = heard.first("lab-a", said(Status.STOPPED))
        assert stopped is not None
        assert on_page - stopped <= ON_THE_PAGE_S
        answer = page.inner_text(f'{row("lab-a")} [data-col="answer"]')
        step = re.search(r"at step (\d+), pose x=\S+ y=\S+ α=\S+°", answer)
        assert step is not None, answer
        # Where the board was when the page sent the Stop (the click as the page had it).
        clicked = int(page.get_attribute(row("lab-a"), "data-clicked") or 0) / 1000
        at_click = heard.last_seq("lab-a", before=clicked)
        assert at_click <= int(step.group(1)) <= at_click + 1, (at_click, answer)
        b_then = heard.last_seq("lab-b")
        while heard.last_seq("lab-b") < b_then + 3:  # lab-b still executes
            page.wait_for_timeout(50)
        assert page.query_selector(row("lab-b", status="running")) is not None
        assert heard.first("lab-b", said(Status.STOPPED)) is None
        code, _, err = runs["lab-a"].finish(60)
        assert code == 1
        assert f"was stopped at step {step.group(1)}" in err, err
        shot = tmp_path / "lab.png"
        page.screenshot(path=str(shot))

        # A board killed is gone within the liveliness time.
        boards["lab-b"].popen.send_signal(signal.SIGKILL)
        killed = time.time()
        on_page = shown("lab-b", status="gone", timeout_s=GONE_AFTER + 5)
        assert on_page - killed <= GONE_AFTER + ON_THE_PAGE_S

        # Stop all: lab-a again (harmless: it stays where it stopped), lab-c's state
        # file cannot be saved: fault, kept after that board has gone.
        page.click("#stop-all")
        shown("lab-c", status="fault", stop="failed")
        page.wait_for_selector("#all-answer:has-text('Stop all: 1 stopped')")
        again = page.inner_text(f'{row("lab-a")} [data-col="answer"]')
        assert f"at step {step.group(1)}," in again, again
        assert "in fault" in page.inner_text(f'{row("lab-c")} [data-col="answer"]')
        code, _, err = boards["lab-c"].finish(30)
        assert code == 1
        assert "cannot save the board state file" in err
        page.wait_for_selector(f"{row('lab-c', status='fault')}:has-text('then went')")
        # Nothing of lab-a's run moved after its Stop was answered, the second included.
        assert set(heard.seqs_after("lab-a", stopped)) <= {int(step.group(1))}
        if os.environ.get("PIEZOVIZ_UPDATE_SCREENSHOT"):
            shutil.copyfile(shot, DOCS)
    code, out, err = lab.stop()
    assert code == 0, err
    assert "heard 3 bench(es): lab-a, lab-b, lab-c" in out


def test_a_stop_aimed_at_while_the_rows_change_lands_on_that_bench(chromium: Path) -> None:
    """A person aims at a bench's Stop; before the click the page redraws what moves a
    table's layout (a bench heard for the first time that sorts above, a long refusal in a
    status, a long answer of another bench's Stop, counts that grow by digits); the click
    at the aimed point stops that bench, and no Stop moved."""
    from playwright.sync_api import Route

    from piezoviz.lab.access import PageAccess
    from piezoviz.lab.listen import Lab
    from piezoviz.lab.table import StopAnswer
    from piezoviz.lab.web import LabPage
    from transports.loopback import LoopbackTransport
    from transports.messages import Reject
    from transports.protocol import RejectCode

    channel = f"aim-{time.monotonic_ns()}"
    names = [f"b{k:02d}" for k in range(1, 13)]
    ear = LoopbackTransport("*", Role.MONITOR, channel=channel)
    ends = {b: LoopbackTransport(b, Role.BOARD, channel=channel) for b in names}
    beating = threading.Event()

    def beat(bench: str, seq: int, status: Status = Status.MOVING) -> None:
        k = [*names, "a00"].index(bench)
        end = ends.get(bench) or ends.setdefault(
            bench, LoopbackTransport(bench, Role.BOARD, channel=channel)
        )
        end.send(Ack(0x100 + k, seq, 0.5 * k, -0.25 * k, 1.5 * k, 0xB0 + k))
        end.send(Heartbeat(Role.BOARD, status, 0x100 + k, seq, 0xB0 + k))

    def keep_beating() -> None:  # the boards stay up (not "gone") while the test runs
        while not beating.wait(0.2):
            for bench in names:
                beat(bench, 9)

    lab = Lab(ear).start()
    served = LabPage(lab, PageAccess(), push_period=0.05).start()
    beater = threading.Thread(target=keep_beating, name="lab-test-boards")
    beater.start()
    try:
        with browser_page(chromium, 900) as page:

            def answer(route: Route) -> None:  # a Stop's answer, the board's stand-in
                route.fulfill(json={"ok": True, "text": "stopped"})

            page.route("**/api/stop/*", answer)
            page.goto(served.url, timeout=30_000)
            page.wait_for_function(
                "n => document.querySelectorAll('tbody tr').length === n", arg=len(names)
            )

            def aims() -> dict[str, tuple[float, float]]:
                return {
                    bench: (box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
                    for bench in names
                    if (box := page.locator(f'tr[data-bench="{bench}"] button.stop')
                        .bounding_box()) is not None
                }  # fmt: skip

            aimed = aims()
            target = "b06"
            # What moves a table's layout, each shown on the page before the click.
            beat("a00", 0)
            ends["b05"].send(
                Reject(0x104, 12, RejectCode.GAP, "a step beyond the next one " * 6, 0xB4)
            )
            lab.table.stop_answered(
                "b07", StopAnswer(ok=False, text="no board answered the Stop " * 8)
            )
            for bench in names:
                beat(bench, 1_234_567)
            page.wait_for_selector('tr[data-bench="a00"]')
            page.wait_for_selector('tr[data-bench="b05"] .note:has-text("a step beyond")')
            page.wait_for_selector('tr[data-bench="b07"] .answer:has-text("no board")')
            page.wait_for_function(
                "() => [...document.querySelectorAll('tbody tr')]"
                ".filter(r => r.dataset.done === '1234568').length === 12"
            )
            # the Stop of whichever bench the click lands on (on none: no request)
            with page.expect_request("**/api/stop/*", timeout=10_000) as sent:
                page.mouse.click(*aimed[target])
            assert sent.value.url.rsplit("/", 1)[-1] == target
            assert aims() == aimed
    finally:
        beating.set()
        beater.join(5)
        served.close()
        lab.close()
        for end in [*ends.values(), ear]:
            end.close()
