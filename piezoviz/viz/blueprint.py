"""The default layout: the 2D scene large, the time series and the event log beside it.

Sent as a rerun blueprint with every recording (``default_blueprint=`` on the
sink), so that an ``.rrd`` opens the same way in any viewer.  One tab per
prefix when several runs or benches share a recording.  The time panel starts
on the ``step`` timeline, following: a live view shows the step the board has
executed now (a recording opens at its end).  The plan's own series (``plan/``)
are a tab beside the event log, drawn on the ``plan_step`` timeline.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from piezoviz.viz import scene


def _join(prefix: str, relative: str) -> str:
    return f"/{prefix}/{relative}" if prefix else f"/{relative}"


def _series(prefix: str, name: str, *relatives: str, root: str = "metrics") -> rrb.TimeSeriesView:
    """A time series view of some ``metrics/...`` (or ``root/...``) entities of one bench."""
    return rrb.TimeSeriesView(
        origin=_join(prefix, root),
        contents=[f"+ {_join(prefix, rel)}" for rel in relatives],
        name=name,
    )


def bench_layout(prefix: str = "", *, name: str | None = None) -> rrb.Horizontal:
    """The layout of one bench (entities under ``prefix``)."""
    history = rrb.VisibleTimeRanges(
        timeline=scene.STEP_TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    world = rrb.Spatial2DView(
        # The space's origin is the bench, not its world: a view ignores its
        # origin's own transform, and world's (a y mirror) must apply.
        origin=prefix or "/",
        contents=[f"+ {_join(prefix, scene.WORLD)}/**"],
        name=f"{name or prefix or 'bench'}: plane (x, y in curve units)",
        # The planned points and the measured path accumulate up to the cursor.
        overrides={
            _join(prefix, scene.PLAN_POINTS): history,
            _join(prefix, scene.BOARD_PATH): history,
        },
    )
    angles = _series(prefix, "θ (turns, + ccw) and α (°)", scene.THETA, scene.ALPHA)
    errors = _series(
        prefix, "ε planned and tracking error (curve units)", scene.ERROR, scene.TRACKING
    )
    board = _series(
        prefix,
        "sector voltages (V), acks and resends (steps)",
        f"{scene.VOLTAGE}/**",
        scene.ACKS,
        scene.RESENDS,
        scene.MISSED,
    )
    events = rrb.TextLogView(origin=_join(prefix, "log"), name="events")
    planned = _series(
        prefix,
        f"plan ahead: θ, α, ε (timeline {scene.PLAN_TIMELINE})",
        scene.PLAN_THETA,
        scene.PLAN_ALPHA,
        scene.PLAN_ERROR,
        root="plan",
    )
    return rrb.Horizontal(
        world,
        rrb.Vertical(angles, errors, board, rrb.Tabs(events, planned), row_shares=[1, 1, 1, 1]),
        column_shares=[3, 2],
        name=name or prefix or "bench",
    )


def default_blueprint(prefixes: Sequence[str] = ("",), names: Sequence[str] = ()) -> rrb.Blueprint:
    """The layout for benches under ``prefixes`` (one tab each when several)."""
    layouts = [
        bench_layout(prefix, name=names[i] if i < len(names) else None)
        for i, prefix in enumerate(prefixes)
    ]
    # Follow the executed step: a live view shows now, a recording opens at its end.
    time_panel = rrb.TimePanel(timeline=scene.STEP_TIMELINE, play_state="following")
    if not layouts:  # nothing known yet (a monitor that has heard no bench)
        return rrb.Blueprint(time_panel, auto_layout=True, auto_views=True)
    root = layouts[0] if len(layouts) == 1 else rrb.Tabs(*layouts)
    return rrb.Blueprint(root, time_panel, collapse_panels=False)
