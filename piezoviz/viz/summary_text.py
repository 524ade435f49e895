"""A recording's summary as text: a table per bench (a column per run), then the total.

The cells say what the figures are: a run that stopped short is
``INCOMPLETE`` with its count of acknowledged events, a plan recorded
without a board says so, executed steps a monitor never heard are a ``GAP``.
:func:`fmt`, :data:`LABELS` and :func:`grid` are shared with the comparison.
"""

from __future__ import annotations

from typing import Any, Final

from piezoviz.viz.summary import RecordingSummary, RunSummary

LABELS: Final = {
    "events": "events",
    "turns": "turns",
    "moves": "moves",
    "total_rotation_deg": "total turn (°)",
    "max_error": "largest ε",
    "rms_error": "RMS ε",
    "max_tracking_error": "largest tracking error",
    "rms_tracking_error": "RMS tracking error",
    "measured_events": "events measured (pose reported)",
    "acked": "events acknowledged",
    "resent": "events resent",
    "max_position_difference": "largest planned–measured distance",
    "max_heading_difference_deg": "largest planned–measured heading (°)",
    "final_pose": "final pose (x, y, α°)",
}
WIDTH: Final = 36


def fmt(value: Any) -> str:
    """A cell: ``—`` for nothing, yes/no, floats to 6 significant digits, poses joined."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return ", ".join(fmt(v) for v in value.values())
    return str(value)


def grid(head: list[str], rows: list[list[str]], indent: str = "  ") -> list[str]:
    """Rows of cells, the first column labels, the others as wide as their widest cell."""
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    widths[0] = max(widths[0], WIDTH)
    return [
        indent + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
        for r in [head, *rows]
    ]


def figure_rows(columns: list[dict[str, Any]]) -> list[list[str]]:
    """One row per figure (:data:`LABELS`), a cell per column."""
    return [[label, *(fmt(col.get(key)) for col in columns)] for key, label in LABELS.items()]


def _notes(run: RunSummary, width: int) -> list[list[str]]:
    """What a run's figures do not say by themselves, as rows of the table."""
    pad = [""] * (width - 2)
    rows = []
    if run.planned_only:
        rows.append(
            [
                f"PLAN ONLY {run.run}",
                f"a plan of {run.events:,} events recorded without a board: none was run",
                *pad,
            ]
        )
    elif run.complete is False:
        rows.append(
            [
                f"INCOMPLETE {run.run}",
                f"{run.acked} of {run.planned_events} events acknowledged",
                *pad,
            ]
        )
    if run.missed:
        done = "complete, " if run.complete else ""
        rows.append(
            [
                f"GAP {run.run}",
                f"{done}{run.missed:,} executed events not recorded (see the log)",
                *pad,
            ]
        )
    return rows


def format_table(summary: RecordingSummary) -> str:
    """The summary as text: a table per bench (a column per run, and their total), then
    the recording's total."""
    lines = [f"recording {summary.path}" + ("  (TRUNCATED)" if summary.truncated else "")]
    if not summary.runs:
        described = [b for b in summary.benches if b.properties]
        for bench in described:  # a run announced, cut short before its first step
            lines.append("")
            lines.append(f"[{bench.prefix or 'run'}]")
            lines.extend(
                f"  {key:<{WIDTH}}  {fmt(value)}" for key, value in bench.properties.items()
            )
            lines.append(
                "  no step of it was sent or executed: the recording ends before the run began"
            )
        if not described:
            lines.append("no runs")
        return "\n".join(lines)
    for bench in summary.benches:
        if not bench.runs:
            continue
        lines.append("")
        lines.append(f"[{bench.prefix or 'run'}]")
        for key, value in bench.properties.items():
            lines.append(f"  {key:<{WIDTH}}  {fmt(value)}")
        columns = [r.as_dict() for r in bench.runs]
        head = ["run", *(r.run for r in bench.runs)]
        if len(bench.runs) > 1:
            columns.append(bench.total())
            head.append("total")
        rows = figure_rows(columns)
        for r in bench.runs:
            rows.extend(_notes(r, len(head)))
        lines.extend(grid(head, rows))
    if len(summary.benches) > 1:
        total = summary.total()
        lines.append("")
        lines.append(f"[all benches: {len(summary.benches)} benches, {len(summary.runs)} runs]")
        rows = [r for r in figure_rows([total]) if r[0] != LABELS["final_pose"]]
        rows += [[f"final pose of {p or 'run'}", fmt(v)] for p, v in total["final_poses"].items()]
        lines.extend(grid(["", "total"], rows))
    return "\n".join(lines)
