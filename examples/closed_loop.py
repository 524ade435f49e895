"""Follow the paper's Fig. 5 quartic open loop and closed loop on one slipping board; compare.

Both runs go to the same seeded virtual board (``--slip 0.02 --noise 0.01
--seed 3`` by default: each move off by at most 1 % in length and 0.01 rad in
direction; ``--noise-model gaussian`` for a Gaussian σ instead) over the
in-process wire, each recorded to an .rrd file with a
:class:`piezoviz.viz.Recorder`: the open loop streams the plan
(:func:`piezoviz.streaming.stream_plan`); the closed loop plans every step from
the pose the board acknowledged (:func:`piezoviz.closedloop.run_closed_loop`),
and its recording adds the re-planned path, the exact tracking error, each
step's correction and its chord's ε.  Then the two recordings are read back and
compared, as ``piezoviz review --compare`` does.

    python examples/closed_loop.py --out fig5.rrd      # fig5-open.rrd, fig5-closed.rrd
    piezoviz review --compare fig5-open.rrd fig5-closed.rrd
    rerun fig5-open.rrd fig5-closed.rrd                 # where there is a screen
"""

from __future__ import annotations

import argparse
from pathlib import Path

import rerun as rr

from piezoviz.board import BoardConfig, NoiseModel, VirtualBoard
from piezoviz.closedloop import run_closed_loop
from piezoviz.runresult import RunResult
from piezoviz.streaming import stream_plan
from piezoviz.viz import Recorder, default_blueprint, read_recording
from piezoviz.viz.closedloop_log import ClosedLoopRecording
from piezoviz.viz.compare import format_compare
from planner import ExplicitCurve
from planner.closedloop import ClosedLoop
from transports.loopback import LoopbackTransport

FIG5 = "(x + 4)*(x + 1)*(x - 1)*(x - 3)/14 + 0.5"


def record(out: Path, *, closed: bool, config: BoardConfig) -> RunResult:
    """One run of Fig. 5 (α = 30°, Δs = 0.01) on a board of ``config``, recorded to ``out``."""
    curve = ExplicitCurve(FIG5, x0=-4, x_end=3)
    loop = ClosedLoop(curve, alpha_deg=30, ds=0.01)
    stream = rr.RecordingStream("piezoviz")
    stream.save(str(out), default_blueprint=default_blueprint())
    bench = "closed" if closed else "open"
    with (
        Recorder.for_plan(stream, loop.planned, curve=curve, transport="loopback") as recorder,
        LoopbackTransport(bench, "board", channel=bench) as board_side,
        LoopbackTransport(bench, "planner", channel=bench) as planner,
        VirtualBoard(board_side, config),
    ):
        if closed:
            recording = ClosedLoopRecording(recorder)
            recorder.start_live(None)  # the steps are logged as they are re-planned
            followed = run_closed_loop(loop, planner, observer=recording.observe)
            recording.log_result(followed)
            result: RunResult = followed
        else:
            recorder.start_live(loop.planned)
            result = stream_plan(loop.planned, planner, observer=recorder.observe, linger=0.2)
    stream.disconnect()  # writes the file's footer
    return result


def main(out: Path, config: BoardConfig) -> None:
    files = {
        mode: out.with_name(f"{out.stem}-{mode}{out.suffix or '.rrd'}")
        for mode in ("open", "closed")
    }
    for mode, path in files.items():
        result = record(path, closed=mode == "closed", config=config)
        print(f"{mode} loop → {path}")
        print(result.summary())
    print()
    print(format_compare(read_recording(files["open"]), read_recording(files["closed"])))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("fig5.rrd"))
    parser.add_argument("--slip", type=float, default=0.02)
    parser.add_argument("--noise", type=float, default=0.01)
    parser.add_argument("--noise-model", choices=tuple(NoiseModel), default=NoiseModel.BOUNDED)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    board = BoardConfig(
        slip=args.slip, noise=args.noise, noise_model=NoiseModel(args.noise_model), seed=args.seed
    )
    main(args.out, board)
