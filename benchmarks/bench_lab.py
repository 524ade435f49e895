"""The lab page under load: 64 benches at 1,000 events/s each, on one router.

``python benchmarks/bench_lab.py [--benches 64] [--processes 4] [--rate 1000] [--seconds 10]
[--lab-nice N]``

One ``piezoviz router``; the benches' boards in a few processes (``--processes``), each
holding its share of the benches as virtual boards on one zenoh session, and for each
bench a feeder that sends its board the steps of a long plan at ``--rate`` events/s, a
batch every 20 ms (a paced board acknowledges and reports every 20 ms: the same acks,
telemetry and heartbeats); every run announces itself.  One ``piezoviz lab`` hears them
all (``--verbose``: it logs each Stop's way), and headless Chromium shows its page.  The
lab runs at its own default priority (raised where it may), or with ``--lab-nice N`` at
that nice beside the boards, kept there (``--keep-priority``).

Figures, over ``--seconds`` s once every bench runs:

- how long a change waited to be shown: every 100 ms the page's rows are read (each
  bench's events executed, as the page shows them) and set against when its board first
  said it had executed more (heard by the baseline listener below, on the same machine's
  clock; 0 while the page shows the board's last word): the median, p99 and largest, in
  s, and in the first and last 2 s (a backlog that drains, or grows).  Beside it the time
  since the board said what is shown (that one holds the board's own cadence), and each
  leg of a change's way as the page's rows keep it: the board said it -> the lab heard it
  -> put in the push -> received by the page -> drawn -> the look;
- a Stop clicked on the page, where its button is on the screen (a click that cannot land
  is tried again after the page's next redraw), and its way from the click, each step's
  time from the page's own clock of the click: the page's request reaching the lab and the
  Stop put on the wire (the lab's log), the board's ``stopped`` heard by the baseline
  listener below and by the lab, the lab's answer, and the page showing the bench stopped
  and the answer (goal: within 1 s of the click);
- the CPU the ``piezoviz lab`` process used (% of one core), beside the baseline measured
  in the same run: a bare listener of the same keys of every bench (zenoh and decoding,
  nothing else), in a process of its own.

The machine is shared: figures move with its load (printed with them).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from soak import PIEZOVIZ, Proc, processes

from piezoviz.ports import free_port
from piezoviz.priority import NICE_STEP

if TYPE_CHECKING:
    from playwright.sync_api import Page

#: Seconds between two batches a feeder sends (a paced board's ack interval).
BATCH_S = 0.02
#: How often the page's rows are read (s).
LOOK_S = 0.1
#: The times of its way each row of the page keeps (its ``data-*``).
PAGE_WAY = ("heard", "pushed", "received", "drawn")
#: Tries of a click on a Stop, each after the page's next redraw.
CLICK_TRIES = 5
#: The lab's log of a Stop's way (``piezoviz lab --verbose``): what each line says.
STOP_LOG = {
    "the page's request reached the lab": "Stop clicked on the page",
    "the lab began the Stop": "Stop asked",
    "the lab's wire to the bench ready": "its Stop's wire is ready",
    "the Stop put on the wire": "Stop put on the wire",
    "the lab heard the board's stopped": "heard the board say stopped",
    "the lab had the answer": "Stop answered",
}


def click_stop(page: Page, bench: str) -> int:
    """Click ``bench``'s own Stop as a person does (where it is on the screen); the try it
    landed at.  A click Playwright cannot land (the button moved, or another element was
    in its way) is tried again after the page's next redraw."""
    from playwright.sync_api import Error as PlaywrightError

    button = page.locator(f'tr[data-bench="{bench}"] button.stop')
    for attempt in range(1, CLICK_TRIES + 1):
        drawn = page.evaluate("() => Number(document.body.dataset.updated || 0)")
        try:
            button.click(timeout=10_000)
            return attempt
        except PlaywrightError as exc:
            if attempt == CLICK_TRIES:
                raise
            print(f"the click on {bench}'s Stop did not land ({str(exc).splitlines()[0]}); "
                  "again after the page's next redraw")  # fmt: skip
            page.wait_for_function(
                "t => Number(document.body.dataset.updated || 0) > t", arg=drawn, timeout=30_000
            )
    raise AssertionError("unreachable")


def stop_log(lines: list[str], bench: str, since: float) -> dict[str, float]:
    """When the lab's log said each step of ``bench``'s Stop (s since 1970), from ``since``."""
    found: dict[str, float] = {}
    for line in lines:
        stamp, _, said = line.partition(" ")
        if f"bench {bench}: " not in said:
            continue
        try:
            at = float(stamp)
        except ValueError:
            continue
        for what, words in STOP_LOG.items():
            if words in said and at >= since and what not in found:
                found[what] = at
    return found


def generate(benches: list[str], endpoint: str, rate: float, seconds: float, go: Path) -> int:
    """A process of boards: ``benches`` served by virtual boards on one session, each fed
    at ``rate`` events/s from the wall time written to ``go`` until ``go`` says ``end``
    (or its plan of ``seconds`` s ends)."""
    from piezoviz.board import VirtualBoard
    from piezoviz.flow import plan_steps
    from piezoviz.runinfo import run_info
    from planner import ExplicitCurve, plan
    from transports.messages import Steps
    from transports.protocol import Role
    from transports.zenoh import ZenohTransport, build_config, open_session

    per_batch = max(1, round(rate * BATCH_S))
    events = per_batch * math.ceil(seconds / BATCH_S + 1)
    planned = plan(ExplicitCurve("sin(x)", x0=0, x_end=events * 0.05), alpha_deg=0, ds=0.1)
    steps = plan_steps(planned)
    session = open_session(build_config(mode="client", connect=[endpoint]))
    ends, boards, feeders = [], [], []
    try:
        for k, bench in enumerate(benches):
            end = ZenohTransport(bench, Role.BOARD, session=session)
            ends.append(end)
            boards.append(VirtualBoard(end).start())
            feeder = ZenohTransport(bench, Role.PLANNER, session=session, hears=())
            feeders.append(feeder)
            feeder.send(run_info(planned, 0x1000 + k))
        print(f"boards ready: {', '.join(benches)}", flush=True)
        while not go.exists() or not go.read_text().strip():
            time.sleep(0.05)
        start = float(go.read_text())
        late = 0.0
        sent = [0] * len(benches)
        while (now := time.time()) < start + seconds and "end" not in go.read_text():
            due = int((now - start) / BATCH_S) + 1 if now >= start else 0
            for k, feeder in enumerate(feeders):
                while sent[k] < due and (sent[k] + 1) * per_batch <= len(steps):
                    batch = steps[sent[k] * per_batch : (sent[k] + 1) * per_batch]
                    feeder.send(Steps(0x1000 + k, batch))
                    late = max(late, time.time() - (start + sent[k] * BATCH_S))
                    sent[k] += 1
            time.sleep(max(0.0, start + due * BATCH_S - time.time()))
        print(f"fed {sum(sent) * per_batch:,} events, at most {late:.3f} s late", flush=True)
    finally:
        for board in boards:
            board.stop()
        for end in [*ends, *feeders]:
            end.close()
        session.close()  # type: ignore[no-untyped-call]
    return 0


def listen(endpoint: str, out: Path) -> int:
    """The baseline: hear the same keys of every bench as the lab does, and note when each
    ack was heard (written to ``out`` at SIGTERM: the wire's side of the page's age)."""
    import signal

    import numpy as np

    from transports.messages import Ack, Heartbeat
    from transports.protocol import Role, Status, Stream
    from transports.zenoh import ZenohTransport

    heard: dict[str, list[tuple[float, int]]] = {}
    stopped: dict[str, float] = {}  # when each board first said it stopped
    stopping: list[int] = []
    signal.signal(signal.SIGTERM, lambda signum, frame: stopping.append(signum))
    with ZenohTransport(
        "*",
        Role.MONITOR,
        mode="client",
        connect=[endpoint],
        hears=(Stream.ACK, Stream.TELEMETRY, Stream.RUN),
    ) as ear:
        print("listening", flush=True)
        while not stopping:
            got = ear.recv_from(0.05)
            if got is not None and isinstance(got[1], Ack):
                heard.setdefault(got[0], []).append((time.time(), got[1].seq))
            elif (
                got is not None
                and isinstance(got[1], Heartbeat)
                and got[1].status == Status.STOPPED
            ):
                stopped.setdefault(got[0], time.time())
    arrays: dict[str, Any] = {bench: np.array(rows) for bench, rows in heard.items()}
    np.savez(out, **arrays)
    out.with_suffix(".stopped.json").write_text(json.dumps(stopped))
    return 0


class Look(NamedTuple):
    """One bench's row as the page showed it at one look (times in s since 1970)."""

    at: float  # the look (the page's clock)
    bench: str
    done: int  # events executed, as shown
    heard: float  # the lab heard the board say so
    pushed: float  # the lab wrote it to the page's event stream
    received: float  # the page received it
    drawn: float  # the page drew it


class Said:
    """When the listener first heard each bench's board say it had executed N events."""

    def __init__(self, acks: dict[str, Any]) -> None:
        self._acks = {
            b: (rows[:, 0], np.maximum.accumulate(rows[:, 1])) for b, rows in acks.items()
        }

    def __contains__(self, bench: str) -> bool:
        return bench in self._acks

    def __call__(self, bench: str, done: int) -> float:
        """When ``bench``'s board first said it had executed ``done`` events (inf: never)."""
        times, last = self._acks[bench]
        k = int(np.searchsorted(last, done - 1))
        return float(times[k]) if k < len(times) else math.inf


def spread(values: list[float]) -> str:
    return (f"median {statistics.median(values):.3f} s, p99 {percentile(values, 0.99):.3f} s, "
            f"largest {max(values):.3f} s")  # fmt: skip


def print_looks(looks: list[Look], said: Said) -> None:
    """How late the page was at its looks, and each leg of a change's way to it."""
    looks = [look for look in looks if look.bench in said]
    # A change waits from the moment the board said more than the page shows (0: the page
    # shows the board's last word).  The time since the board said what is shown is also a
    # cadence (the board's own, between two of its words): it is printed beside it.
    waited = [max(0.0, look.at - said(look.bench, look.done + 1)) for look in looks]
    since = [look.at - said(look.bench, look.done) for look in looks]
    within = sum(w <= 1.0 for w in waited) / len(waited)
    print(
        f"how long a change had waited to be shown, at a look ({len(looks):,} looks at a "
        f"bench): {spread(waited)}; {100 * within:.1f} % of the looks within 1 s (goal: all)"
    )
    first, last = looks[0].at, looks[-1].at
    for part, (a, b) in {"first": (first, first + 2), "last": (last - 2, last)}.items():
        some = [w for w, look in zip(waited, looks, strict=True) if a <= look.at <= b]
        print(f"  in the {part} 2 s of looks: {spread(some)}")
    print(f"  since the board said what the page shows (its own cadence included): {spread(since)}"
          f"; {100 * sum(a <= 1.0 for a in since) / len(since):.1f} % within 1 s")  # fmt: skip
    looks = [look for look in looks if look.heard > 0 and look.drawn > 0]
    if not looks:
        print("  the page keeps no times of a row's way")
        return
    print("  the way of what the page shows, leg by leg:")
    legs = {
        "the board said it -> the lab heard it": [k.heard - said(k.bench, k.done) for k in looks],
        "the lab heard it -> put in the push": [k.pushed - k.heard for k in looks],
        "put in the push -> the page received it": [k.received - k.pushed for k in looks],
        "the page received it -> drew it": [k.drawn - k.received for k in looks],
        "drawn -> the look (shown this long)": [k.at - k.drawn for k in looks],
    }
    for leg, values in legs.items():
        print(f"    {leg}: {spread(values)}")


def percentile(values: list[float], p: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(p * len(ordered)))] if ordered else math.nan


def print_stop(
    bench: str, tries: int, landing: float, clicked: float, way: dict[str, float]
) -> None:
    """The Stop clicked on the page: each step of its way, from the click (s)."""
    print(f"a Stop clicked on the page (bench {bench}): the click landed at try {tries}, "
          f"{landing:.3f} s after it was asked of the browser; from the click:")  # fmt: skip
    for what, at in sorted(way.items(), key=lambda item: item[1]):
        print(f"  +{at - clicked:.3f} s  {what}")
    for what in ("the page showed the bench stopped", "the page showed the answer"):
        if what not in way:
            print(f"  {what}: NOT within 30 s")
    if "the page showed the answer" in way:
        took = way["the page showed the answer"] - clicked
        print(f"the Stop's answer on the page {took:.3f} s after the click (goal: within 1 s)")


def main() -> int:  # noqa: PLR0915  a benchmark: its steps in the order it measures them
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--benches", type=int, default=64)
    parser.add_argument("--processes", type=int, default=4, help="processes of boards")
    parser.add_argument("--rate", type=float, default=1000.0, help="events/s per bench")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured for this long")
    parser.add_argument(
        "--lab-nice",
        type=int,
        help="start the lab at this nice relative to the boards' and keep it there "
        "(--keep-priority; below 0 puts it ahead of the boards' load); default: the lab's "
        "own default, which raises its priority where it may",
    )
    parser.add_argument("--generate", help=argparse.SUPPRESS)  # a process of boards
    parser.add_argument("--listen", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    parser.add_argument("--go", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.generate:
        return generate(args.generate.split(","), args.endpoint, args.rate, args.seconds, args.go)
    if args.listen:
        return listen(args.endpoint, args.listen)

    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    from playwright.sync_api import sync_playwright

    names = [f"b{k:02d}" for k in range(1, args.benches + 1)]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    me = [sys.executable, str(Path(__file__).resolve())]
    feed_s = args.seconds + 300.0  # at most: the feeders are told when the figures are in
    scratch = Path(tempfile.mkdtemp(prefix="piezoviz-bench-lab-"))
    go = scratch / "go"
    load = os.getloadavg()
    print(f"{args.benches} benches at {args.rate:,.0f} events/s each in {args.processes} "
          f"processes of boards; machine load {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} "
          f"on {os.cpu_count()} cores; the lab "
          + ("at its own default priority" if args.lab_nice is None
             else f"at nice {args.lab_nice} beside the boards, kept"))  # fmt: skip
    with processes() as started:

        def spawn(name: str, argv: list[str]) -> Proc:
            proc = Proc(name, argv)
            started.append(proc)
            return proc

        spawn("router", [*PIEZOVIZ, "router", "--listen", endpoint]).wait_for("router listening")
        client = ["--mode", "client", "--connect", endpoint]
        niced = ["nice", "-n", str(args.lab_nice)] if args.lab_nice else []
        kept = [] if args.lab_nice is None else ["--keep-priority"]
        lab = spawn("lab", [*niced, *PIEZOVIZ, "lab", *client, "--no-views", "--verbose", *kept])
        acks_file = scratch / "acks.npz"
        # The baseline at the lab's own priority (its default raise, or the nice it is kept
        # at): a listener behind a lab raised ahead of it would make the page's age negative.
        ahead = ["nice", "-n", str(-NICE_STEP if args.lab_nice is None else args.lab_nice)]
        baseline = spawn(
            "listener", [*ahead, *me, "--listen", str(acks_file), "--endpoint", endpoint]
        )
        share = -(-len(names) // args.processes)
        generators = [
            spawn(
                f"boards{g}",
                [
                    *me,
                    "--generate",
                    ",".join(names[g * share : (g + 1) * share]),
                    "--endpoint",
                    endpoint,
                    "--rate",
                    str(args.rate),
                    "--seconds",
                    str(feed_s),
                    "--go",
                    str(go),
                ],
            )
            for g in range(args.processes)
            if names[g * share : (g + 1) * share]
        ]
        lab.wait_for("hearing bench", 60)
        baseline.wait_for("listening", 60)
        for proc in generators:
            proc.wait_for("boards ready", 600)
        url = next(line for line in lab.out if line.startswith("lab page: ")).split()[-1]
        hearing = next(line for line in lab.out if line.startswith("hearing bench"))
        print(f"the lab: {hearing.split('; ')[-2]}; its nice {lab.ps.nice()}, the baseline "
              f"listener's {baseline.ps.nice()}, "
              f"the boards' {generators[0].ps.nice()}")  # fmt: skip
        looks: list[Look] = []
        running: list[int] = []  # benches shown running, at each look
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                profile, executable_path="/usr/bin/chromium", headless=True,
                args=["--headless", "--no-sandbox", "--disable-gpu",
                      "--disable-background-networking", "--disable-component-update",
                      "--disable-sync", "--no-first-run", "--disable-quic"],
                viewport={"width": 1600, "height": 900},
            )  # fmt: skip
            start = math.inf
            try:
                page = context.new_page()
                page.goto(url, timeout=60_000)
                start = time.time() + 1.0
                go.with_suffix(".new").write_text(f"{start!r}\n")
                go.with_suffix(".new").replace(go)  # every feeder begins at once
                page.wait_for_function(  # every bench on the page, each with steps executed
                    "n => [...document.querySelectorAll('tbody tr')]"
                    ".filter(r => Number(r.dataset.done) > 0).length >= n",
                    arg=len(names),
                    timeout=300_000,
                )
                settle = time.time()
                print(f"every bench shown executing {settle - start:.2f} s after the first batch "
                      "was due")  # fmt: skip
                for proc in (lab, baseline, *generators):
                    proc.sample()
                cpu0, base0, t0 = lab.cpu_s, baseline.cpu_s, time.monotonic()
                boards0 = sum(proc.cpu_s for proc in generators)
                while time.time() < settle + args.seconds:
                    now_ms, shown = page.evaluate(
                        "() => [Date.now(), [...document.querySelectorAll('tbody tr')]"
                        ".map(r => [r.dataset.bench, r.dataset.status, Number(r.dataset.done),"
                        " ...WAY.map(k => Number(r.dataset[k] || 0) / 1000)])]".replace(
                            "WAY", json.dumps(PAGE_WAY)
                        )
                    )
                    looks += [Look(now_ms / 1000, *row[:1], *row[2:]) for row in shown if row[2]]
                    running.append(sum(row[1] == "running" for row in shown))
                    page.wait_for_timeout(LOOK_S * 1000)
                for proc in (lab, baseline, *generators):
                    proc.sample()
                wall = time.monotonic() - t0
                boards_cpu = (sum(proc.cpu_s for proc in generators) - boards0) / wall
                lab_cpu = (lab.cpu_s - cpu0) / wall
                base_cpu = (baseline.cpu_s - base0) / wall
                target = names[len(names) // 2]
                asked = time.time()
                tries = click_stop(page, target)
                row = f'tr[data-bench="{target}"]'
                on_page: dict[str, float] = {}
                for what, shows, attr in (
                    ("the page showed the answer",
                     f'{row}[data-stop="stopped"], {row}[data-stop="failed"]', "data-answered"),
                    ("the page showed the bench stopped", f'{row}[data-status="stopped"]',
                     "data-since"),
                ):  # fmt: skip
                    with contextlib.suppress(PlaywrightTimeout):
                        page.wait_for_selector(shows, timeout=30_000)
                        on_page[what] = int(page.get_attribute(row, attr) or 0) / 1000
                on_page["click"] = int(page.get_attribute(row, "data-clicked") or 0) / 1000
                answer = page.inner_text(f'{row} [data-col="answer"]')
            finally:
                context.close()
                go.with_suffix(".new").write_text(f"{start!r}\nend\n")
                go.with_suffix(".new").replace(go)
        for proc in generators:
            proc.popen.wait(120)
        fed = [line.strip() for proc in generators for line in proc.out if line.startswith("fed")]
        lab.stop()
        baseline.stop()
        with np.load(acks_file) as saved:
            acks = {bench: saved[bench] for bench in saved.files}
        board_stopped = json.loads(acks_file.with_suffix(".stopped.json").read_text())
    clicked = on_page.pop("click")
    readied = [float(line.split()[0]) for line in lab.err if "Stop's wire made ready" in line]
    if readied:
        print(f"the lab made {len(readied)} benches' Stop ready, the last "
              f"{max(readied) - start:+.2f} s from the first batch due")  # fmt: skip
    way = stop_log(lab.err, target, clicked - 1.0)
    if target in board_stopped:
        way["the bare listener heard the board's stopped"] = board_stopped[target]
    way.update(on_page)
    shutil.rmtree(scratch)
    print(f"the feeders: {'; '.join(fed)}")
    print(f"benches shown running at a look: median {statistics.median(running):.0f} of "
          f"{len(names)}, fewest {min(running)}")  # fmt: skip
    print_looks(looks, Said(acks))
    print_stop(target, tries, clicked - asked, clicked, way)
    print(f"  its answer on the page: {answer}")
    print(f"CPU of the lab process: {100 * lab_cpu:.1f} % of one core (goal: under 100 %); "
          f"the bare listener of the same keys: {100 * base_cpu:.1f} %; ratio "
          f"{lab_cpu / base_cpu:.2f}x")  # fmt: skip
    print(f"CPU of the processes of boards and feeders: {100 * boards_cpu:.1f} % of one core "
          f"in all (the machine has {os.cpu_count()} cores)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
