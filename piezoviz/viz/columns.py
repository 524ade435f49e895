"""Bench data as rerun columns: wire steps as compact rows, rows as a plan's columns, and the
Arrow columns the recorder sends (numbers, the event log's lines and levels, timelines).

Everything here is a pure conversion, vectorised (no Python loop per event where it can
be helped): the recorder's hot path at hundreds of thousands of steps a second.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc
import rerun as rr
from msgspec.structs import astuple

from piezoviz.viz import scene
from piezoviz.viz.scene import FloatArray
from planner.events import FIELDS, Plan, StepKind
from transports.messages import Step


def seq_time(steps: npt.ArrayLike, times: npt.ArrayLike) -> list[rr.TimeColumn]:
    """The timelines ``step`` (sequence) and ``bench_time`` (s) of rows."""
    return [
        rr.TimeColumn(scene.STEP_TIMELINE, sequence=np.asarray(steps, dtype=np.int64)),
        rr.TimeColumn(scene.TIME_TIMELINE, duration=np.asarray(times, dtype=np.float64)),
    ]


STEP_FIELDS: Final = 9  # seq, kind, actuator, direction, theta_deg, ds, x, y, alpha_deg


def step_rows(steps: list[Step]) -> FloatArray:
    """Wire steps as an ``(n, 9)`` float64 array of their fields (seq exact below 2**53)."""
    flat = np.fromiter(
        (v for s in steps for v in astuple(s)), dtype=np.float64, count=STEP_FIELDS * len(steps)
    )
    return flat.reshape(len(steps), STEP_FIELDS)


def wire_plan(rows: FloatArray, actuators: int) -> Plan:
    """Wire steps (``(n, 9)`` rows) as a plan's columns; ε does not travel: NaN."""
    return Plan(
        rows[:, 1].astype(np.int8),
        rows[:, 2].astype(np.int64),
        rows[:, 3].astype(np.int8),
        rows[:, 4].copy(),  # theta_deg
        rows[:, 5].copy(),  # ds
        rows[:, 6].copy(),  # x
        rows[:, 7].copy(),  # y
        rows[:, 8].copy(),  # alpha_deg
        np.full(len(rows), np.nan),
        actuators=actuators,
    )


def record_columns(rows: Plan) -> dict[str, npt.NDArray[Any]]:
    """The step record's columns of ``rows``: the plan's (:data:`~planner.events.FIELDS`
    but ``seq``), in its order, its codes (kind, direction) as 64-bit integers."""
    columns = {name: np.asarray(getattr(rows, name)) for name in FIELDS[1:]}
    for code in ("kind", "direction"):
        columns[code] = columns[code].astype(np.int64)
    return columns


def any_columns(**arrays: npt.ArrayLike) -> rr.ComponentColumnList:
    """``rr.AnyValues.columns`` of numpy arrays, handed over as Arrow (rerun converts a list
    element by element)."""
    return rr.AnyValues.columns(**{k: pa.array(np.asarray(v)) for k, v in arrays.items()})


def text_column(values: npt.ArrayLike, decimals: int | None = None) -> pa.Array:
    array = pa.array(np.asarray(values))
    if decimals is not None:
        array = pc.round(array, decimals)
    return pc.cast(array, pa.string())


def step_texts(seq: npt.NDArray[np.int64], rows: Plan) -> pa.Array:
    """One line per event for the text log, formatted by Arrow (no Python loop per event).

    Each kind's line is formatted for the rows of that kind only, then put back in order.
    """
    join = pc.binary_join_element_wise
    kind = rows.kind
    parts: list[pa.Array] = []
    order: list[npt.NDArray[np.intp]] = []
    for code in (StepKind.ROTATE, StepKind.MOVE, StepKind.START):
        (where,) = np.nonzero(kind == code)
        if not len(where):
            continue
        s, a = text_column(seq[where]), text_column(rows.actuator[where])
        if code == StepKind.ROTATE:
            direction = pc.take(
                pa.array(["", "cw", "ccw"]), pa.array(rows.direction[where].astype(np.int64))
            )
            theta = text_column(rows.theta_deg[where], 5)
            line = join("#", s, " rotate ", direction, " ", theta, "° → actuator ", a, "")
        else:
            x, y = text_column(rows.x[where], 6), text_column(rows.y[where], 6)
            if code == StepKind.MOVE:
                ds, eps = text_column(rows.ds[where], 6), text_column(rows.error[where], 6)
                line = join("#", s, " move A", a, " Δs=", ds, " → (", x, ", ", y, ") ε=", eps, "")
            else:
                line = join("#", s, " start at (", x, ", ", y, ")", "")
        parts.append(line)
        order.append(where)
    if not parts:
        return pa.array([], type=pa.string())
    texts = pa.concat_arrays(parts)
    inverse = np.empty(len(kind), dtype=np.int64)
    inverse[np.concatenate(order)] = np.arange(len(kind))
    return texts.take(pa.array(inverse))


def levels(kind: npt.NDArray[np.int8]) -> pa.Array:
    return pc.if_else(pc.equal(pa.array(kind.astype(np.int64)), StepKind.START), "INFO", "DEBUG")
