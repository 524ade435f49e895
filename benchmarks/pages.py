"""Write the documentation's benchmark pages from a run of the benchmark scripts themselves.

Each page of ``docs/benchmarks/`` is one script's own words and figures: its docstring (what it
measures and against which baseline), the command, the machine and its load, and what the script
printed, verbatim. Nothing on those pages is written by hand, so no figure drifts from the code
that measured it.

    python benchmarks/pages.py                 # every page (the soak and the planner: minutes)
    python benchmarks/pages.py transports viz  # some pages
    python benchmarks/pages.py --list          # the pages and their commands
    python benchmarks/pages.py live-view --from OUT.txt  # a page from a run saved before

``--from`` writes one page from what its script printed in runs made before (runs that had to
wait their turn for a quiet machine, as the live view's browser does; given again, a run more):
each run gives the command it printed on its first line (``command: ...``), else the page's own.
"""

from __future__ import annotations

import argparse
import ast
import datetime as dt
import os
import platform
import re
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGES = ROOT / "docs" / "benchmarks"


@dataclass(frozen=True)
class Page:
    """One page: a script and the arguments it runs with."""

    name: str
    title: str
    script: str
    args: tuple[str, ...] = ()

    @property
    def command(self) -> str:
        return " ".join(["python", f"benchmarks/{self.script}", *self.args])


#: Every page, in the order of the index.
REGISTRY: tuple[Page, ...] = (
    Page("planner", "Planner: speed and memory per plan size", "bench_planner.py"),
    Page("transports", "Transports: the raw wires and the bench over them", "bench_transports.py"),
    Page("bench", "The bench: steps/s and step → ack latency", "bench_bench.py"),
    Page(
        "run-memory",
        "A run's memory: 10 M events beside 100 k",
        "bench_run_memory.py",
        ("--case", "both", "--transport", "loopback"),
    ),
    Page("viz", "Logging to rerun: recorded, live and the monitor", "bench_viz.py"),
    Page(
        "recordings",
        "Recordings at scale: review and export of 100 k to 10 M events",
        "bench_recordings.py",
        ("--sizes", "100k,1M", "--footerless"),  # 10 M: far longer than a page should take
    ),
    Page(
        "live-chunks",
        "What a live view is sent: chunks and rows a second",
        "bench_live_chunks.py",
    ),
    Page(
        "live-view",
        "The live view on the screen: the viewer behind the board",
        "bench_live_view.py",
    ),
    Page(
        "viewer-frame",
        "One frame of the viewer, part by part",
        "bench_viewer_frame.py",
    ),
    Page(
        "viewer-repaints",
        "The frames the viewer draws for one live batch",
        "bench_viewer_repaints.py",
        ("--repeat", "2"),
    ),
    Page("soak", "Soak: a million steps with a monitor", "soak.py"),
    Page("many-benches", "Many benches on one router", "many_benches.py"),
    Page("closed-loop", "Closed loop beside open loop", "bench_closedloop.py"),
    Page(
        "closed-loop-step",
        "The closed loop's planning per step: floats beside arrays of one",
        "bench_closedloop_step.py",
    ),
    Page("secure", "The cost of a secure bench network", "bench_secure.py"),
    Page("rendezvous", "The default rendezvous", "bench_rendezvous.py"),
    Page("fuzz", "Fuzzing the decoders", "fuzz_decoders.py", ("--seconds", "60")),
    Page(
        "lab",
        "The lab page: 64 benches at 1,000 events/s",
        "bench_lab.py",
        ("--seconds", "10"),
    ),
)


def docstring(script: Path) -> str:
    """The script's module docstring as Markdown (reST's double back-quotes made single)."""
    text = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8"))) or ""
    text = re.sub(r":(?:class|func|meth|mod|data|attr):`~?([^`]+)`", r"`\1`", text)
    return text.replace("``", "`")


def free_rendezvous() -> str:
    """A loopback endpoint no other bench of this machine meets at."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{os.cpu_count()} cores ({cpu}), Python {platform.python_version()}, {platform.system()}"
    )


def load() -> str:
    try:
        return Path("/proc/loadavg").read_text(encoding="utf-8").split()[0]
    except OSError:
        return "unknown"


def run(page: Page) -> str:
    """Run ``page``'s script and return its page's Markdown (failing loudly if the script does)."""
    env = dict(os.environ, PIEZOVIZ_RENDEZVOUS=free_rendezvous(), CI="1")
    before, started = load(), time.monotonic()
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / page.script), *page.args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    took = time.monotonic() - started
    if done.returncode != 0:
        said = "\n".join(
            part.strip()[-2000:] for part in (done.stdout, done.stderr) if part.strip()
        )
        sys.exit(f"pages: {page.command} exited {done.returncode}:\n{said}")
    today = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d")
    ran = (
        f"`{page.command}`, on {today}: {machine()}; load average {before} at the start, "
        f"{load()} at the end; {took:.0f} s."
    )
    return text(page, [(ran, done.stdout)])


def text(page: Page, runs: list[tuple[str, str]], title: str = "The last run") -> str:
    """The page's Markdown: the script's docstring, then for each run how it went and what
    the script printed (``runs``: pairs of those)."""
    lines = [f"# {page.title}", "", docstring(ROOT / "benchmarks" / page.script), ""]
    for ran, output in runs:
        lines += [f"## {title}", "", f"{ran} The figures below are what the script printed."]
        lines += ["", "```text", output.rstrip(), "```", ""]
    return "\n".join(lines)


def saved(page: Page, outputs: list[Path]) -> str:
    """The page from ``outputs``, what its script printed in runs made before."""
    runs = []
    for output in outputs:
        printed = output.read_text(encoding="utf-8")
        first = printed.split("\n", 1)[0]
        command = first.removeprefix("command: ") if first.startswith("command: ") else page.command
        day = dt.datetime.fromtimestamp(output.stat().st_mtime, dt.UTC).strftime("%Y-%m-%d")
        ran = f"`{command}`, on {day}: {machine()}; the load is printed beside each figure."
        runs.append((ran, printed))
    return text(page, runs, title="A run" if len(runs) > 1 else "The last run")


def index() -> str:
    lines = [
        "# Benchmarks",
        "",
        "Speed and memory goals are met in `benchmarks/` scripts that print their figures beside",
        "a baseline measured in the same run. Each page below is one script's own output, written",
        "by `python benchmarks/pages.py` (which reruns them all, or the pages named); nothing on",
        "them is written by hand. Figures on a shared machine vary between runs: each page says",
        "the machine's load while it ran.",
        "",
    ]
    for page in REGISTRY:
        if (PAGES / f"{page.name}.md").exists():
            lines.append(f"- [{page.title}]({page.name}.md): `{page.command}`")
        else:
            lines.append(f"- {page.title}: `{page.command}` (not run yet)")
    return "\n".join([*lines, ""])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="pages to write (default: all)")
    parser.add_argument("--list", action="store_true", help="list the pages and their commands")
    parser.add_argument(
        "--from",
        dest="outputs",
        type=Path,
        action="append",
        metavar="OUTPUT",
        help="write the one page named from this output of its script, saved from a run before "
        "(again: another run)",
    )
    args = parser.parse_args()
    known = {page.name: page for page in REGISTRY}
    if args.list:
        for page in REGISTRY:
            print(f"{page.name:14} {page.command}")
        return
    unknown = [name for name in args.names if name not in known]
    if unknown:
        parser.error(f"no page {', '.join(unknown)}; pages: {', '.join(known)}")
    if args.outputs and len(args.names) != 1:
        parser.error("--from writes one page: name it")
    PAGES.mkdir(parents=True, exist_ok=True)
    if args.outputs:
        page = known[args.names[0]]
        (PAGES / f"{page.name}.md").write_text(saved(page, args.outputs), encoding="utf-8")
    else:
        for name in args.names or list(known):
            page = known[name]
            print(f"{page.command} ...", flush=True)
            (PAGES / f"{page.name}.md").write_text(run(page), encoding="utf-8")
    (PAGES / "index.md").write_text(index(), encoding="utf-8")


if __name__ == "__main__":
    main()
