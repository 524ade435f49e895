"""Run the paper's scenarios on an embedded bench and record them for rerun.

One after another: Table 1's parabola (y = x², α = 120°, Δs = 1, x from −2 to
2), the same parabola with Δs = 0.1 (Fig. 4) and Fig. 5's quartic
(y = (x+4)(x+1)(x−1)(x−3)/14 + 0.5, α = 30°, Δs = 1, x from −4 to 3).  Each
is planned, streamed to a virtual board over the bench's wire (zenoh peers on
127.0.0.1 by default, the board in this process) and logged live, each under
its own entity prefix ``demo/<scenario>`` and its own tab of the layout.

The recording goes to ``piezo-demo.rrd`` unless another sink is given; open
it with ``rerun piezo-demo.rrd`` or summarise it with ``piezoviz review``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Final

from piezoviz.scenarios import SCENARIOS

DEFAULT_FILE: Final = "piezo-demo.rrd"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from piezoviz.options.sinks import add_sink_arguments
    from piezoviz.options.transport import add_transport_arguments

    parser.add_argument(
        "--scenario",
        action="append",
        choices=[s.name for s in SCENARIOS],
        help="run only this scenario (repeatable; default: all, in order)",
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar (it goes to stderr)"
    )
    add_transport_arguments(parser)
    # After the transport, as in `piezoviz run`: zenoh keeps --connect, rerun's is --rerun-connect.
    add_sink_arguments(parser, default_save=DEFAULT_FILE)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from piezoviz.board import BoardConfig, VirtualBoard
    from piezoviz.options.sinks import sink_from_args
    from piezoviz.options.transport import wire_from_args
    from piezoviz.streaming import stream_plan
    from piezoviz.viz import Recorder
    from piezoviz.viz.blueprint import live_blueprints
    from piezoviz.viz.recorder import live_interval, live_scene_rate
    from piezoviz.viz.sinks import open_sink
    from piezoviz.wiring import internal_pair
    from planner import ExplicitCurve, plan
    from transports.messages import Ack, Message

    wire = wire_from_args(args)
    spec = sink_from_args(args, default_save=DEFAULT_FILE)
    chosen = [s for s in SCENARIOS if not args.scenario or s.name in args.scenario]
    curves = [ExplicitCurve(s.expression, x0=s.x0, x_end=s.x_end) for s in chosen]
    plans = [
        plan(c, alpha_deg=s.alpha_deg, ds=s.ds, actuators=3, direction=1)
        for s, c in zip(chosen, curves, strict=True)
    ]
    prefixes = [f"demo/{s.name}" for s in chosen]
    layout, final = live_blueprints(prefixes, [s.title for s in chosen], viewer=spec.viewer)
    results = []
    with (
        open_sink(
            spec, recording_name="piezoviz demo", blueprint=layout, final_blueprint=final
        ) as sink,
        tqdm(
            total=sum(len(p) for p in plans),
            unit="step",
            file=sys.stderr,
            disable=args.no_progress,
            dynamic_ncols=True,
        ) as bar,
    ):
        if sink.server is not None:
            print(f"web viewer: {sink.server.url}", flush=True)
        for scenario, curve, steps, prefix in zip(chosen, curves, plans, prefixes, strict=True):
            bar.set_description(scenario.name)
            # An ack per step: the measured path has a point at every step.
            config = BoardConfig(actuators=steps.actuators, ack_every=1)
            recorder = Recorder.for_plan(
                sink.stream,
                steps,
                curve=curve,
                prefix=prefix,
                transport=wire.transport,
                speed=config.linear_speed_mm_s,
                turn_rate=config.angular_speed_dps,
                interval=live_interval(spec.viewer, file=spec.save is not None),
                scene_rate=live_scene_rate(spec.viewer, file=spec.save is not None),
            )
            acked = [-1]

            def observe(
                msg: Message, recorder: Recorder = recorder, acked: list[int] = acked
            ) -> None:
                recorder.observe(msg)
                if isinstance(msg, Ack) and msg.seq > acked[0]:
                    bar.update(msg.seq - acked[0])
                    acked[0] = msg.seq

            with recorder:
                recorder.note(f"scenario {scenario.title}: {len(steps)} events")
                recorder.start_live(steps)
                with (
                    internal_pair(wire.wire, wire.bench) as (planner, board_wire),
                    VirtualBoard(board_wire, config),
                ):
                    recorder.note("board online")
                    result = stream_plan(steps, planner, observer=observe, on_note=recorder.note)
                    if result.resent:
                        recorder.count_resends(result.resent)
                recorder.note("board offline")
            results.append((scenario, steps, result))
    for scenario, steps, result in results:
        print(
            f"{scenario.name:<7} {scenario.title:<34} {len(steps):>4} events, "
            f"{result.acknowledged:>4} acknowledged, {steps.rotations:>3} turns "
            f"({steps.total_rotation_deg:.1f}°), largest ε {steps.max_error:.4g}"
        )
    if spec.save is not None:
        print(f"recorded to {spec.save}: open it with `rerun {spec.save}`")
        print(f"summarise it with `piezoviz review {spec.save}`")
    complete = all(r.complete for _, _, r in results)
    return 0 if complete else 1
