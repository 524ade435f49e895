"""A recording's chunks as numpy columns: the bench they belong to, their timelines, their
one-value-per-row components, when their rows were logged.

A piezoviz recording puts a bench's entities under a prefix (``<prefix>/world/...``,
``<prefix>/data/steps``); a record (``data/...``) holds one value per row in each
component, on the ``step`` and ``bench_time`` timelines.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np
import numpy.typing as npt

from piezoviz.viz import scene

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Entity roots: a bench's prefix is what comes before the first of them.
ROOTS: Final = ("world", "metrics", "log", "data")
#: Where rerun keeps a recording's properties (``/__properties/run...``: a run's).
PROPERTIES: Final = "/__properties"
ROW_ID: Final = "rerun.controls.RowId"
SCALARS: Final = "Scalars:scalars"


def split_prefix(entity: str) -> tuple[str, str] | None:
    """(prefix, path relative to it): the prefix is what comes before ``world``, ``data``, ..."""
    parts = entity.strip("/").split("/")
    for i, part in enumerate(parts):
        if part in ROOTS:
            return "/".join(parts[:i]), "/".join(parts[i:])
    return None


def run_name(bench: str, run: int) -> str:
    """``<bench>/0x<run>``, ``run/0x<run>`` for a recording's root bench."""
    return f"{bench or 'run'}/0x{run:08x}"


# -- columns of a chunk ------------------------------------------------------------
def flat(batch: Any, name: str) -> FloatArray:
    """The values of a one-value-per-row list column as float64 (NaN where a row has none)."""
    column = batch.column(name)
    values = column.flatten()
    if len(values) == len(column) and column.null_count == 0:
        return np.asarray(values.to_numpy(zero_copy_only=False), dtype=np.float64)
    out = np.full(len(column), np.nan)
    for i, item in enumerate(column.to_pylist()):
        if item:
            out[i] = float(item[0])
    return out


def timelines(batch: Any) -> tuple[IntArray, FloatArray] | None:
    """(step, bench time s) of a temporal chunk's rows (NaN times without a bench time)."""
    import pyarrow as pa

    names = batch.schema.names
    if scene.STEP_TIMELINE not in names:
        return None
    seq = np.asarray(batch.column(scene.STEP_TIMELINE).to_numpy(), dtype=np.int64)
    if scene.TIME_TIMELINE not in names:
        return seq, np.full(len(seq), np.nan)
    column = batch.column(scene.TIME_TIMELINE).cast(pa.int64())
    ns = np.asarray(column.to_numpy(zero_copy_only=False), dtype=np.float64)
    return seq, ns / 1e9


def logged_ns(batch: Any) -> int | None:
    """When the chunk's first row was logged (ns since the epoch): its row id's time."""
    if ROW_ID not in batch.schema.names or batch.num_rows == 0:
        return None
    column = batch.column(ROW_ID)
    storage = getattr(column, "storage", column)
    first = storage[0].as_py()
    return int.from_bytes(first[:8], "big") if first else None
