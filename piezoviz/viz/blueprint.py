"""The default layout: the 2D scene large, the time series and the event log beside it.

Sent as a rerun blueprint with every recording (``default_blueprint=`` on the
sink), so that an ``.rrd`` opens the same way in any viewer.  One tab per
prefix when several runs or benches share a recording.  The time panel starts
on the ``step`` timeline, following: a live view shows the step the board has
executed now (a recording opens at its end).  The plan's own series (``plan/``)
are a tab beside the event log, drawn on the ``plan_step`` timeline.

A live layout (``live=True``: a viewer watches a run as it goes) draws a window that
moves with the time cursor rather than everything up to it: the time series, the planned
points and the measured path show the last :data:`LIVE_WINDOW_STEPS` steps on ``step``
(:data:`LIVE_WINDOW_S` seconds on ``bench_time``), and the event log its notes and
warnings, not a line per step.  What a frame draws is then bounded however long the run,
as in rerun's scrolling-plot example; the recording keeps everything, and the whole
layout (``live=False``) is sent again when the run ends, so that the finished recording
shows all of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

import rerun.blueprint as rrb

from piezoviz.viz import scene

#: Steps a live layout's time series and trails show behind the cursor: a frame draws at
#: most this many points per series, however long the run.
LIVE_WINDOW_STEPS: Final = 2_000
#: The same window on the ``bench_time`` timeline (s).
LIVE_WINDOW_S: Final = 60.0
#: The most steps a viewer alone is shown whole when a run ends (its final layout); a
#: longer run's viewer keeps its moving window: a software-rendered frame of the whole
#: layout grows with the steps it draws, to seconds for a few hundred thousand.
WHOLE_VIEW_STEPS: Final = 100_000
#: What a live layout's event log shows: notes and warnings (a step's line is DEBUG).
LIVE_LOG_LEVELS: Final = ("INFO", "WARN", "ERROR")
#: Chunks a live layout sends a viewer per bench, and once (the viewport, the panels): a
#: blueprint is a recording of its own, a chunk for each container, view and property of a
#: view, and a new layout replaces the last whole (a viewer takes in every one sent).
LIVE_LAYOUT_CHUNKS_PER_BENCH: Final = 21
LIVE_LAYOUT_CHUNKS_ONCE: Final = 3


def live_layout_chunks(benches: int) -> int:
    """Chunks the live layout of ``benches`` benches sends (:func:`default_blueprint`; the
    tabs of several benches one more)."""
    tabs = 1 if benches > 1 else 0
    return LIVE_LAYOUT_CHUNKS_ONCE + LIVE_LAYOUT_CHUNKS_PER_BENCH * benches + tabs


def _join(prefix: str, relative: str) -> str:
    return f"/{prefix}/{relative}" if prefix else f"/{relative}"


def _ranges(*, live: bool) -> list[rrb.VisibleTimeRange]:
    """Up to the cursor: from the start, or (``live``) over the last window of steps."""
    if not live:
        return [
            rrb.VisibleTimeRange(
                scene.STEP_TIMELINE,
                start=rrb.TimeRangeBoundary.infinite(),
                end=rrb.TimeRangeBoundary.cursor_relative(),
            )
        ]
    return [
        rrb.VisibleTimeRange(
            scene.STEP_TIMELINE,
            start=rrb.TimeRangeBoundary.cursor_relative(seq=-LIVE_WINDOW_STEPS),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        ),
        rrb.VisibleTimeRange(
            scene.TIME_TIMELINE,
            start=rrb.TimeRangeBoundary.cursor_relative(seconds=-LIVE_WINDOW_S),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        ),
    ]


def _series(
    prefix: str, name: str, *relatives: str, root: str = "metrics", live: bool = False
) -> rrb.TimeSeriesView:
    """A time series view of some ``metrics/...`` (or ``root/...``) entities of one bench;
    ``live``: over the last window of steps only."""
    return rrb.TimeSeriesView(
        origin=_join(prefix, root),
        contents=[f"+ {_join(prefix, rel)}" for rel in relatives],
        name=name,
        time_ranges=_ranges(live=True) if live else None,
    )


def bench_layout(
    prefix: str = "", *, name: str | None = None, live: bool = False
) -> rrb.Horizontal:
    """The layout of one bench (entities under ``prefix``); ``live``: the moving window."""
    history = rrb.VisibleTimeRanges(_ranges(live=live))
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
    angles = _series(prefix, "θ (turns, + ccw) and α (°)", scene.THETA, scene.ALPHA, live=live)
    errors = _series(
        prefix,
        "ε planned and tracking error (curve units)",
        scene.ERROR,
        scene.TRACKING,
        # A viewer alone gets ε with the planned points, the tracking error with the path's.
        scene.PLAN_POINTS,
        scene.BOARD_PATH,
        live=live,
    )
    board = _series(
        prefix,
        "sector voltages (V), acks and resends (steps)",
        scene.VOLTAGE,
        scene.ACKS,
        scene.RESENDS,
        scene.MISSED,
        live=live,
    )
    events = rrb.TextLogView(
        origin=_join(prefix, "log"),
        name="events: notes and warnings" if live else "events",
        rows=rrb.archetypes.TextLogRows(filter_by_log_level=list(LIVE_LOG_LEVELS))
        if live
        else None,
    )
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


def time_panel() -> rrb.TimePanel:
    """The time panel on the ``step`` timeline, following: a live view shows the step the
    board has executed now (a recording opens at its end)."""
    return rrb.TimePanel(timeline=scene.STEP_TIMELINE, play_state="following")


def default_blueprint(
    prefixes: Sequence[str] = ("",), names: Sequence[str] = (), *, live: bool = False
) -> rrb.Blueprint:
    """The layout for benches under ``prefixes`` (one tab each when several); ``live``: the
    layout of a run being watched as it goes (a moving window, see the module doc)."""
    layouts = [
        bench_layout(prefix, name=names[i] if i < len(names) else None, live=live)
        for i, prefix in enumerate(prefixes)
    ]
    if not layouts:  # nothing known yet (a monitor that has heard no bench)
        return rrb.Blueprint(time_panel(), auto_layout=True, auto_views=True)
    root = layouts[0] if len(layouts) == 1 else rrb.Tabs(*layouts)
    return rrb.Blueprint(root, time_panel(), collapse_panels=False)


def live_blueprints(
    prefixes: Sequence[str] = ("",), names: Sequence[str] = (), *, viewer: bool
) -> tuple[rrb.Blueprint, rrb.Blueprint | None]:
    """The layout a recording opens with, and the one it ends with (None: the same): when a
    ``viewer`` watches, the live layout, then the whole one."""
    whole = default_blueprint(prefixes, names)
    if not viewer:
        return whole, None
    return default_blueprint(prefixes, names, live=True), whole
