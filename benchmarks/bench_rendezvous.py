"""What the default rendezvous costs: a board's time to its ready line, and a run's time.

Measured in the same run, round by round (best and median of ``--repeat``), on a
rendezvous port of its own (``$PIEZOVIZ_RENDEZVOUS``): a board that finds the port
free (it listens there and waits alone for peers), a second board that finds it
taken, and the baseline, a board given ``--listen`` (no rendezvous); then
``piezoviz run --board external`` (the paper's Table 1) to a rendezvous board
beside the same run to a board at an explicit endpoint.

    python benchmarks/bench_rendezvous.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

from piezoviz.ports import free_port

PIEZOVIZ = [sys.executable, "-m", "piezoviz"]


def _board(argv: list[str], env: dict[str, str]) -> tuple[subprocess.Popen[str], float]:
    """A board process and the seconds it took to print its ready line."""
    start = time.monotonic()
    proc = subprocess.Popen([*PIEZOVIZ, "board", *argv], stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if "ready" not in line:
        proc.kill()
        raise SystemExit(f"the board did not start: {line!r}")
    return proc, time.monotonic() - start


def _run(argv: list[str], env: dict[str, str]) -> float:
    start = time.monotonic()
    done = subprocess.run(
        [*PIEZOVIZ, "run", "--board", "external", *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    if done.returncode != 0:
        raise SystemExit(f"the run failed: {done.stderr.strip()}")
    return time.monotonic() - start


def _stop(*procs: subprocess.Popen[str]) -> None:
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.wait(10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    repeat = parser.parse_args().repeat
    times: dict[str, list[float]] = {k: [] for k in ("holder", "second", "explicit")}
    runs: dict[str, list[float]] = {k: [] for k in ("rendezvous", "explicit")}
    for i in range(repeat):
        env = {**os.environ, "PIEZOVIZ_RENDEZVOUS": f"tcp/127.0.0.1:{free_port()}"}
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        holder, t = _board(["--bench", f"h{i}"], env)  # the first: the port is free
        times["holder"].append(t)
        second, t = _board(["--bench", f"s{i}"], env)
        times["second"].append(t)
        explicit, t = _board(["--bench", f"e{i}", "--listen", endpoint], env)
        times["explicit"].append(t)
        runs["rendezvous"].append(_run(["--bench", f"s{i}"], env))
        runs["explicit"].append(_run(["--bench", f"e{i}", "--connect", endpoint], env))
        _stop(holder, second, explicit)
    base = statistics.median(times["explicit"])
    print(f"board to its ready line, best / median of {repeat} (s), ratio to --listen:")
    for name, values in times.items():
        med = statistics.median(values)
        print(f"  {name:9s} {min(values):6.3f} / {med:6.3f}   ×{med / base:.2f}")
    base = statistics.median(runs["explicit"])
    print("run --board external of Table 1, best / median (s), ratio to --connect:")
    for name, values in runs.items():
        med = statistics.median(values)
        print(f"  {name:11s} {min(values):6.3f} / {med:6.3f}   ×{med / base:.2f}")


if __name__ == "__main__":
    main()
