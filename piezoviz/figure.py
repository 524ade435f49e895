"""Figures in the seed paper's style (its Figs. 3–5), drawn with matplotlib.

The path y = f(x) (or any curve) in the bench plane, the chords the robot
follows, and at every step point the robot: its centre, its ring, and the
axis of the actuator that drives the next move (along the chord; the last
point shows the axis of the last move).  Axes are in the curve's units, with
equal scales.  Drawn from a plan (:func:`plan_figure`), or from a recording,
the planned steps beside the board's measured poses (:func:`run_figure`).

matplotlib's Agg backend is used, so nothing needs a display; importing this
module does not import rerun.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import numpy.typing as npt

from piezoviz.errors import UsageError
from piezoviz.notation import label_notation
from piezoviz.writable import unwritable

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FloatArray = npt.NDArray[np.float64]

#: Colours (matplotlib RGB hex): each element of the figure has its own, so that a test
#: (or a reader) can tell them apart.
CURVE_COLOR: Final = "#1f5fbf"  # the path y = f(x)
CHORD_COLOR: Final = "#e08a00"  # the straight moves
ROBOT_COLOR: Final = "#202020"  # centre and ring
MEASURED_COLOR: Final = "#00a0c8"  # the board's measured poses
AXIS_COLORS: Final = ("#d62728", "#2ca02c", "#9467bd", "#8c564b")  # actuator 1, 2, 3, ...
#: Output formats by suffix.
FORMATS: Final = (".svg", ".png", ".pdf")
DEFAULT_SIZE_IN: Final = (8.0, 5.0)
#: A recorded run: two panels side by side.
RUN_SIZE_IN: Final = (12.0, 5.0)
DEFAULT_DPI: Final = 100
MAX_PIXELS: Final = 16_384  # a PNG's longest side (16384² RGBA is 1 GiB to render)
#: Robots drawn at most per panel (every k-th step point beyond that; a long path stays legible).
MAX_ROBOTS: Final = 400
#: Events of a recorded run read for its figure at most (about; every k-th beyond that, and
#: every k-th the board reported on): far more points than a figure's pixels.
MAX_POINTS: Final = 20_000
#: A turn's kind: the planner's name, and the exported tables'.
_TURNS: Final = ("rotate", "turn")


@dataclass(frozen=True, slots=True)
class Steps:
    """The step points of one run: centres (x, y), α after the turn, and the actuator driving
    the move from each point (0 at the last point)."""

    x: FloatArray
    y: FloatArray
    alpha_deg: FloatArray
    actuator: npt.NDArray[np.int64]
    actuators: int

    @classmethod
    def from_columns(
        cls,
        kind: Sequence[str],
        x: Sequence[float],
        y: Sequence[float],
        alpha_deg: Sequence[float],
        actuator: Sequence[int],
        actuators: int,
    ) -> Steps:
        """The start and move rows of a plan's events (turns change only α and the actuator)."""
        at = [i for i, k in enumerate(kind) if k not in _TURNS]
        xs = np.array([x[i] for i in at], dtype=np.float64)
        ys = np.array([y[i] for i in at], dtype=np.float64)
        # The heading and actuator of the move *from* each point: those of the next move.
        nxt = [*at[1:], None]
        alpha = np.array(
            [alpha_deg[j] if j is not None else alpha_deg[i] for i, j in zip(at, nxt, strict=True)]
        )
        act = np.array([actuator[j] if j is not None else 0 for j in nxt], dtype=np.int64)
        return cls(xs, ys, alpha, act, actuators)


def _curve_xy(curve: Any, samples: int = 2000) -> tuple[FloatArray, FloatArray]:
    xs, ys = curve.sample(samples)
    return np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)


def axis_color(actuator: int) -> str:
    """The colour of actuator ``actuator``'s axis (1-based; the colours repeat after four)."""
    return AXIS_COLORS[(actuator - 1) % len(AXIS_COLORS)]


def legend_entries(actuators: int, *, curve: bool, moves: str) -> list[tuple[str, str, str]]:
    """(label, colour, marker or line) of each thing a panel draws, the actuators' axes by
    colour: ``actuator 1``, or ``actuators 1, 5`` where colours repeat."""
    entries = [("curve", CURVE_COLOR, "-")] if curve else []
    entries += [(moves, "", "-"), ("robot: centre and ring", ROBOT_COLOR, "o")]
    for k in range(min(actuators, len(AXIS_COLORS))):
        sharing = list(range(k + 1, actuators + 1, len(AXIS_COLORS)))
        names = ", ".join(map(str, sharing))
        label = f"actuators {names} axes" if len(sharing) > 1 else f"actuator {names} axis"
        entries.append((label, AXIS_COLORS[k], "-"))
    return entries


def draw_steps(
    ax: Axes,
    steps: Steps,
    *,
    curve_xy: tuple[FloatArray, FloatArray] | None,
    radius: float,
    robot_color: str = ROBOT_COLOR,
    chord_color: str = CHORD_COLOR,
    title: str | None = None,
    units: str = "units",
    moves: str = "moves (chords)",
) -> None:
    """One panel: curve, chords, and the robot (centre, ring, active axis) at each point,
    with a legend beside it (``moves`` names the chords in it)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    if curve_xy is not None:
        ax.plot(*curve_xy, color=CURVE_COLOR, linewidth=2.0, label="curve", zorder=1)
    ax.plot(steps.x, steps.y, color=chord_color, linewidth=1.5, label="chords", zorder=2)
    c = steps.actuators
    dense = len(steps.x) > 60
    every = max(1, math.ceil(len(steps.x) / MAX_ROBOTS))
    for i in range(0, len(steps.x), every):
        x, y = float(steps.x[i]), float(steps.y[i])
        ax.add_patch(
            Circle(
                (x, y),
                radius,
                fill=False,
                edgecolor=robot_color,
                linewidth=0.6 if dense else 1.2,
                zorder=3,
            )
        )
        j = int(steps.actuator[i])
        if j > 0:
            # After the turn, actuator j's axis points along the move (the paper's step 7).
            heading = math.radians(float(steps.alpha_deg[i]) + 360.0 / c * (j - 1))
            ax.plot(
                [x, x + radius * math.cos(heading)],
                [y, y + radius * math.sin(heading)],
                color=axis_color(j),
                linewidth=1.0 if dense else 2.0,
                zorder=4,
            )
    dense = len(steps.x) > 60
    ax.plot(
        steps.x,
        steps.y,
        "o",
        color=robot_color,
        markersize=1.5 if dense else 3,
        zorder=5,
        label="centres",
    )
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x ({units})")
    ax.set_ylabel(f"y ({units})")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    if title:
        ax.set_title(title, fontsize=10)
    handles = [
        Line2D([], [], color=color or chord_color, linestyle="none" if mark == "o" else "-",
               marker="o" if mark == "o" else None, linewidth=2.0, label=label)
        for label, color, mark in legend_entries(c, curve=curve_xy is not None, moves=moves)
    ]  # fmt: skip
    # Beside the panel, never over the path.
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)


def _new_figure(panels: int, size_in: tuple[float, float], dpi: int) -> tuple[Figure, list[Axes]]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=size_in, dpi=dpi, layout="constrained")
    axes = [fig.add_subplot(1, panels, k + 1) for k in range(panels)]
    return fig, axes


def ring_radius(ds: float, ring: float | None) -> float:
    """The ring's drawn radius: ``ring`` (curve units), else 0.3 Δs."""
    return float(ring) if ring is not None else 0.3 * ds


def plan_figure(
    plan: Any,
    curve: Any,
    *,
    ring: float | None = None,
    title: str | None = None,
    size_in: tuple[float, float] = DEFAULT_SIZE_IN,
    dpi: int = DEFAULT_DPI,
) -> Figure:
    """The figure of a plan along ``curve``."""
    meta = dict(plan.meta or {})
    ds = float(meta.get("ds", 1.0))
    from planner.events import KINDS

    kinds = [KINDS[k] for k in plan.kind.tolist()]
    steps = Steps.from_columns(
        kinds,
        plan.x.tolist(),
        plan.y.tolist(),
        plan.alpha_deg.tolist(),
        plan.actuator.tolist(),
        plan.actuators,
    )
    fig, (ax,) = _new_figure(1, size_in, dpi)
    draw_steps(ax, steps, curve_xy=_curve_xy(curve), radius=ring_radius(ds, ring), title=title)
    return fig


def run_figure(
    run: Any,
    *,
    ring: float | None = None,
    size_in: tuple[float, float] = RUN_SIZE_IN,
    dpi: int = DEFAULT_DPI,
) -> Figure:
    """A recorded run (:class:`~piezoviz.viz.tables.RunEvents`): planned beside measured
    (planned alone when no board reported a pose)."""
    t = run.table.to_pydict()
    props = run.properties
    ds = float(props.get("ds", 1.0) or 1.0)
    c = int(props.get("c", 3) or 3)
    planned = Steps.from_columns(t["kind"], t["x"], t["y"], t["alpha_deg"], t["actuator"], c)
    have = [i for i, v in enumerate(t["measured_x"]) if v is not None]
    curve_xy = (run.curve[:, 0], run.curve[:, 1]) if run.curve is not None else None
    radius = ring_radius(ds, ring)
    name = label_notation(str(props.get("curve", run.name)))
    if not have:  # a plan recorded without a board: what was planned is all there is
        fig, (only,) = _new_figure(1, (size_in[0] / 2 + 1, size_in[1]), dpi)
        draw_steps(only, planned, curve_xy=curve_xy, radius=radius, title="planned (no board)")
        fig.suptitle(f"{name}  ({run.name})", fontsize=10)
        return fig
    measured = Steps.from_columns(
        [t["kind"][i] for i in have],
        [t["measured_x"][i] for i in have],
        [t["measured_y"][i] for i in have],
        [t["measured_alpha_deg"][i] for i in have],
        [t["actuator"][i] for i in have],
        c,
    )
    fig, (left, right) = _new_figure(2, size_in, dpi)
    fig.suptitle(f"{name}  ({run.name})", fontsize=10)
    draw_steps(left, planned, curve_xy=curve_xy, radius=radius, title="planned")
    draw_steps(
        right,
        measured,
        curve_xy=curve_xy,
        radius=radius,
        chord_color=MEASURED_COLOR,
        moves="measured moves",
        title=f"measured by the board ({len(measured.x)} of {len(planned.x)} step points reported)",
    )
    # One scale for both panels: the union of their limits.
    xs = [*left.get_xlim(), *right.get_xlim()]
    ys = [*left.get_ylim(), *right.get_ylim()]
    for ax in (left, right):
        ax.set_xlim(min(xs), max(xs))
        ax.set_ylim(min(ys), max(ys))
    return fig


def save(fig: Figure, outputs: Sequence[Path]) -> None:
    """Write ``fig`` to each of ``outputs`` (the format from the suffix)."""
    for out in outputs:
        check_output(out)
        try:
            fig.savefig(out, format=out.suffix.lstrip("."))
        except OSError as exc:  # a read-only directory, a full disk
            raise UsageError(f"piezoviz figure: cannot write {out}: {exc.strerror}") from None


def check_output(out: Path) -> None:
    """Refuse an output the figure cannot be written to, before anything is drawn."""
    if out.suffix.lower() not in FORMATS:
        raise UsageError(
            f"piezoviz figure: cannot write {out}: the name must end in {', '.join(FORMATS)}"
        )
    why = unwritable(out)
    if why:
        raise UsageError(f"piezoviz figure: cannot write {out}: {why}")


def check_raster(outputs: Sequence[Path], size_in: tuple[float, float], dpi: int) -> None:
    """Refuse a PNG larger than :data:`MAX_PIXELS` on a side (it would not fit in memory)."""
    if not any(out.suffix.lower() == ".png" for out in outputs):
        return
    w, h = (round(side * dpi) for side in size_in)
    if max(w, h) > MAX_PIXELS:
        raise UsageError(
            f"piezoviz figure: a {w}x{h}-pixel PNG ({size_in[0]:g}x{size_in[1]:g} in at "
            f"{dpi} dpi) is larger than {MAX_PIXELS} pixels on a side: lower --dpi or --size"
        )
