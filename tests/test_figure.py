"""`piezoviz figure`: the paper's kind of figure, its size, its colours where the geometry is."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bench_recording import Bench, record_runs
from cli_helpers import run_main
from matplotlib.colors import to_rgb
from PIL import Image
from plan_helpers import PARABOLA, QUARTIC, fig5_plan, table1_plan

from piezoviz import figure
from planner import plan as planner_plan


def _pixels(path: Path) -> np.ndarray[Any, Any]:
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"), dtype=np.int64)


def _near(img: np.ndarray[Any, Any], ax: Any, x: float, y: float, color: str, r: int = 2) -> bool:
    """Whether a pixel within ``r`` of the data point (x, y) has ``color``."""
    px, py = ax.transData.transform((x, y))
    row, col = round(img.shape[0] - py), round(px)
    patch = img[max(row - r, 0) : row + r + 1, max(col - r, 0) : col + r + 1]
    want = np.array([round(255 * v) for v in to_rgb(color)])
    return bool((np.abs(patch - want).sum(axis=2) < 40).any())


@pytest.mark.slow
def test_a_plan_figure_draws_curve_chords_and_robot_where_they_are(tmp_path: Path) -> None:
    plan = table1_plan()
    fig = figure.plan_figure(plan, PARABOLA, ring=0.3, size_in=(8, 5), dpi=100)
    out = tmp_path / "fig3.png"
    figure.save(fig, [out])
    img = _pixels(out)
    assert img.shape[:2] == (500, 800)
    (ax,) = fig.axes
    moves = [i for i, k in enumerate(plan.kind.tolist()) if k == 2]
    # The curve where it leaves the chord most (mid-chord), away from every ring.
    worst = max(moves, key=lambda i: plan.error[i])
    x0, x1 = plan.x[worst - 2], plan.x[worst]
    xm = 0.5 * (x0 + x1)
    assert _near(img, ax, xm, xm**2, figure.CURVE_COLOR)
    assert not _near(img, ax, xm, xm**2, figure.ROBOT_COLOR)
    # The chord at its middle; the robot's ring at a right angle to its first move.
    assert _near(img, ax, xm, 0.5 * (plan.y[worst - 2] + plan.y[worst]), figure.CHORD_COLOR)
    heading = math.radians(plan.alpha_deg[1] + 120.0 * (plan.actuator[1] - 1))
    cx, cy = plan.x[0], plan.y[0]
    ring = (cx + 0.3 * math.cos(heading + math.pi / 2), cy + 0.3 * math.sin(heading + math.pi / 2))
    assert _near(img, ax, *ring, figure.ROBOT_COLOR)
    # The active axis (actuator 2 drives the first move) along the first chord, in its colour.
    axis = (cx + 0.2 * math.cos(heading), cy + 0.2 * math.sin(heading))
    assert _near(img, ax, *axis, figure.AXIS_COLORS[int(plan.actuator[1]) - 1])
    # Nothing where nothing is: the top left corner of the axes is blank.
    assert not _near(img, ax, -1.8, 3.6, figure.CURVE_COLOR, r=6)


@pytest.mark.slow
def test_the_commands_for_figs_3_to_5_write_svg_and_png(tmp_path: Path) -> None:
    svg, png = tmp_path / "fig5.svg", tmp_path / "fig5.png"
    done = run_main(
        "figure",
        "--curve", "1/14*(x+4)*(x+1)*(x-1)*(x-3)+0.5", "--x0", "-4", "--x-end", "3",
        "--alpha", "30", "-o", str(svg), "-o", str(png),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert f"{fig5_plan().moves} moves" in done.stdout
    assert svg.read_text().lstrip().startswith(("<?xml", "<svg"))
    assert _pixels(png).shape[:2] == (500, 800)


@pytest.mark.slow
def test_a_recorded_run_is_drawn_planned_beside_measured(tmp_path: Path) -> None:
    rrd = tmp_path / "slip.rrd"
    plan = planner_plan(QUARTIC, alpha_deg=30, ds=1, actuators=3, direction=1)
    record_runs(rrd, [Bench("b", plan, QUARTIC, slip=0.05)])
    from piezoviz.viz.tables import read_events

    (run,) = read_events(rrd).runs
    fig = figure.run_figure(run, ring=0.3, size_in=(12, 5), dpi=100)
    out = tmp_path / "run.png"
    figure.save(fig, [out])
    img = _pixels(out)
    assert img.shape[:2] == (500, 1200)
    left, right = fig.axes
    t = run.table.to_pydict()
    moves = [i for i, k in enumerate(t["kind"]) if k == "move"]
    i = moves[len(moves) // 2]
    j = i - 2
    planned_mid = (0.5 * (t["x"][i] + t["x"][j]), 0.5 * (t["y"][i] + t["y"][j]))
    measured_mid = (
        0.5 * (t["measured_x"][i] + t["measured_x"][j]),
        0.5 * (t["measured_y"][i] + t["measured_y"][j]),
    )
    assert _near(img, left, *planned_mid, figure.CHORD_COLOR)
    assert _near(img, right, *measured_mid, figure.MEASURED_COLOR)
    assert not _near(img, left, *measured_mid, figure.MEASURED_COLOR)
    assert fig.get_suptitle() == f"y = 1/14·(x + 4)(x + 1)(x − 1)(x − 3) + 0.5  ({run.name})"
    legend = right.get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()][:2] == ["curve", "measured moves"]


def _renderer(fig: Any) -> Any:
    """A renderer of ``fig`` laid out as its PNG was (same size and dpi)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()  # type: ignore[no-untyped-call]
    return canvas.get_renderer()  # type: ignore[no-untyped-call]


def _legend_colors(img: np.ndarray[Any, Any], fig: Any, ax: Any) -> set[str]:
    """Which of the figure's colours the PNG shows inside the panel's legend."""
    box = ax.get_legend().get_window_extent(_renderer(fig))
    rows = slice(round(img.shape[0] - box.y1), round(img.shape[0] - box.y0))
    inside = img[rows, round(box.x0) : round(box.x1)]
    colors = [figure.CURVE_COLOR, figure.CHORD_COLOR, figure.ROBOT_COLOR, *figure.AXIS_COLORS]
    return {
        c
        for c in colors
        if (np.abs(inside - np.array([round(255 * v) for v in to_rgb(c)])).sum(axis=2) < 40).any()
    }


@pytest.mark.slow
@pytest.mark.parametrize(
    ("actuators", "axes"),
    [
        (3, ["actuator 1 axis", "actuator 2 axis", "actuator 3 axis"]),
        (6, ["actuators 1, 5 axes", "actuators 2, 6 axes", "actuator 3 axis", "actuator 4 axis"]),
    ],
)
def test_a_legend_beside_the_panel_names_every_colour_it_shows(
    tmp_path: Path, actuators: int, axes: list[str]
) -> None:
    plan = planner_plan(PARABOLA, alpha_deg=120, ds=0.5, actuators=actuators, direction=1)
    fig = figure.plan_figure(plan, PARABOLA, size_in=(8, 5), dpi=100)
    out = tmp_path / "legend.png"
    figure.save(fig, [out])
    (ax,) = fig.axes
    legend = ax.get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()] == [
        "curve", "moves (chords)", "robot: centre and ring", *axes,
    ]  # fmt: skip
    renderer = _renderer(fig)
    assert not legend.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer))
    shown = _legend_colors(_pixels(out), fig, ax)
    used = figure.AXIS_COLORS[: min(actuators, len(figure.AXIS_COLORS))]
    assert {figure.CURVE_COLOR, figure.CHORD_COLOR, figure.ROBOT_COLOR, *used} <= shown
    assert not set(figure.AXIS_COLORS[len(used) :]) & shown  # no colour the panel does not use


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "title"),
    [
        (["--curve", "x**2"], "y = x²: α = 120°, Δs = 1, c = 3"),
        (
            ["--implicit", "x**2 + y**2 - 4", "--start", "2,0", "--ds", "0.5"],
            "x² + y² − 4 = 0: α = 120°, Δs = 0.5, c = 3",
        ),
        (
            ["--parametric", "2*cos(t); sin(t)**2", "--t1", "3", "--ds", "0.2"],
            "x(t) = 2cos(t), y(t) = sin(t)²: α = 120°, Δs = 0.2, c = 3",
        ),
    ],
)
def test_the_title_writes_the_curve_as_mathematics_not_as_python(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, argv: list[str], title: str
) -> None:
    from piezoviz.cli import main

    drawn: list[Any] = []
    monkeypatch.setattr(figure, "save", lambda fig, outputs: drawn.append(fig))
    assert main(["figure", *argv, "-o", str(tmp_path / "f.svg")]) == 0
    (fig,) = drawn
    assert fig.axes[0].get_title() == title


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["-o", "fig.jpg"], "must end in"),
        (["-o", "nowhere/fig.png"], "no such directory"),
        (["-o", "fig.png", "--ring", "-1"], "a positive number"),
        (["-o", "fig.png", "--size", "8by5"], "WxH"),
        (["-o", "fig.png", "--from", "missing.rrd"], "no such recording"),
        (["-o", "fig.png", "--curve", "x**"], "piezoviz"),
        (["-o", "fig.png", "--dpi", "100000"], "expected a number in [1, 16384], not '100000'"),
        (["-o", "fig.png", "--dpi", "0.5"], "expected a number in [1, 16384], not '0.5'"),
        (["-o", "fig.png", "--dpi", "5000"], "larger than 16384 pixels"),
        (["-o", "fig.png", "--from", "missing.rrd", "--dpi", "5000"], "larger than"),
        (["-o", "/proc/fig.png"], "cannot write /proc/fig.png"),
        (["-o", "figdir.png"], "it is a directory"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str], message: str) -> None:
    (tmp_path / "figdir.png").mkdir()
    done = run_main(
        "figure", *(str(tmp_path / a) if a.startswith(("fig", "nowhere")) else a for a in args)
    )
    assert done.returncode == 2, done
    assert message in done.stderr
    assert done.stderr.count("\n") == 1


def test_a_recording_without_a_board_is_drawn_as_planned(tmp_path: Path) -> None:
    from bench_recording import record_plan

    from piezoviz.viz.tables import read_events

    plan = table1_plan()
    (run,) = read_events(record_plan(tmp_path / "plan.rrd", plan, PARABOLA)).runs
    fig = figure.run_figure(run, ring=0.3, size_in=(12, 5), dpi=100)
    out = tmp_path / "plan.png"
    figure.save(fig, [out])
    img = _pixels(out)
    assert img.shape[:2] == (500, 700)  # one panel
    (ax,) = fig.axes
    mid = (0.5 * (plan.x[0] + plan.x[2]), 0.5 * (plan.y[0] + plan.y[2]))
    assert _near(img, ax, *mid, figure.CHORD_COLOR)
