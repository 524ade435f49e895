"""A plan as text: CSV, JSON lines, or the paper's table (its Table 1 columns and α, ε).

Each writer takes a whole :class:`~planner.Plan` or its blocks and writes them as
they come, so the first lines go out at once and a plan of any length needs no
more memory than one block.  CSV and JSON lines are formatted by pyarrow, a whole
block at a time; floats are written in the shortest form that reads back to the
same float64 (always with a '.' or an exponent, so a JSON reader sees a float).
The table is written without holding the plan, so its column widths are decided
before the last rows exist: i from the bound on the number of events, θ, α and ε
from their formats' largest values, and x, y from the first block together with
the curve's extent (:func:`extent`: an explicit or parametric curve is sampled
before planning; an implicit one is not — it would need its trace).  A later
value wider still pushes its row.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from concurrent.futures import Executor, ThreadPoolExecutor
from typing import Any, TextIO

import numpy as np

from planner import FIELDS, Curve, ImplicitCurve, Plan
from planner.events import DIRECTIONS, KINDS, StepKind

__all__ = ["Blocks", "extent", "summary", "write_csv", "write_jsonl", "write_table"]

Blocks = Plan | Iterable[Plan]


def extent(curve: Curve, n: int = 4097) -> tuple[float, float, float, float] | None:
    """(x min, x max, y min, y max) of a curve sampled at n points, 1 % wider; None for an
    implicit curve (only its trace would tell) or where the sample is not finite."""
    if isinstance(curve, ImplicitCurve):
        return None
    x, y = curve.sample(n)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return None
    (x0, x1), (y0, y1) = (float(x.min()), float(x.max())), (float(y.min()), float(y.max()))
    pad_x, pad_y = 0.01 * max(x1 - x0, abs(x0), abs(x1)), 0.01 * max(y1 - y0, abs(y0), abs(y1))
    return x0 - pad_x, x1 + pad_x, y0 - pad_y, y1 + pad_y


def _blocks(p: Blocks) -> Iterable[Plan]:
    return [p] if isinstance(p, Plan) else p


def _write_bytes(out: TextIO, data: Any) -> None:
    """Bytes to a text stream: straight to its buffer when it has one (stdout), then flush."""
    raw = getattr(out, "buffer", None)
    if raw is not None:
        out.flush()
        raw.write(data)
        raw.flush()
    else:
        out.write(bytes(data).decode())
        out.flush()


def _floats(values: np.ndarray) -> Any:
    """float64 → shortest round-trip text that a JSON reader takes for a float.

    pyarrow writes 0.0 as "0" and 120.0 as "120" (an integer to JSON): +0.0
    becomes "0.0", and the few other whole values take Python's repr.  Only
    the values that differ from the row before, and are not +0.0, are
    formatted; the others take their text (a plan repeats x, y and α from row
    to row, and θ, Δs and ε are 0 on half the rows).
    """
    import pyarrow as pa
    import pyarrow.compute as pc

    values = np.ascontiguousarray(values, dtype=np.float64)
    bits = values.view(np.int64)
    zero = bits == 0  # +0.0 only (-0.0 is formatted)
    fresh = np.empty(len(values), dtype=np.bool_)
    fresh[:1] = True
    np.not_equal(bits[1:], bits[:-1], out=fresh[1:])
    fresh &= ~zero
    picked = values[fresh]
    text = pc.cast(pa.array(picked), pa.string())
    whole = picked == np.trunc(picked)
    if whole.any():
        fixed = [repr(v) for v in picked[whole].tolist()]
        text = pc.replace_with_mask(text, pa.array(whole), pa.array(fixed, pa.string()))
    if len(picked) == len(values):
        return text
    table = pa.concat_arrays([pa.array(["0.0"], pa.string()), text])
    codes = np.cumsum(fresh, dtype=np.int32)
    codes[zero] = 0
    return table.take(pa.array(codes))


def _ints(values: np.ndarray) -> Any:
    import pyarrow as pa
    import pyarrow.compute as pc

    return pc.cast(pa.array(values), pa.string())


def _pick(names: list[str | None], codes: np.ndarray) -> Any:
    import pyarrow as pa

    return pa.array(names, pa.string()).take(pa.array(codes.astype(np.int32)))


def _write_rows(
    out: TextIO,
    pool: Executor,
    block: Plan,
    kinds: list[str | None],
    directions: list[str | None],
    separators: list[str],
    end: str,
) -> None:
    """One line per event: separators[k] before column k, ``end`` after the last (pyarrow)."""

    # The float columns are most of the work, and pyarrow formats without the GIL:
    # two threads format them side by side.
    floats = pool.map(_floats, [getattr(block, name) for name in FIELDS[4:]])
    cols = [
        _ints(block.seq),
        _pick(kinds, block.kind),
        _ints(block.actuator),
        _pick(directions, block.direction),
        *floats,
    ]
    _join_and_write(out, cols, separators, end)


def _join_and_write(out: TextIO, cols: list[Any], separators: list[str], end: str) -> None:
    """Rows of text columns: separators[k] before column k, ``end`` after the last."""
    import pyarrow.compute as pc

    pieces: list[Any] = []
    for sep, col in zip(separators, cols, strict=True):
        pieces += [sep, col] if sep else [col]
    joined = pc.binary_join_element_wise(*pieces, end, "")
    # The rows' bytes, back to back: the data buffer between the first and last offset.
    offsets = np.frombuffer(joined.buffers()[1], dtype=np.int32)
    start, stop = int(offsets[joined.offset]), int(offsets[joined.offset + len(joined)])
    _write_bytes(out, memoryview(joined.buffers()[2])[start:stop])


def write_jsonl(p: Blocks, out: TextIO) -> None:
    """One JSON object per event, with the contract's field names."""
    kinds: list[str | None] = [f'"{k}"' for k in KINDS]
    directions: list[str | None] = ["null" if d is None else f'"{d}"' for d in DIRECTIONS]
    keys = [("{" if i == 0 else ", ") + f'"{name}": ' for i, name in enumerate(FIELDS)]
    with ThreadPoolExecutor(2, thread_name_prefix="piezoviz-format") as pool:
        for block in _blocks(p):
            if len(block):
                _write_rows(out, pool, block, kinds, directions, keys, "}\n")


def write_csv(p: Blocks, out: TextIO) -> None:
    """A header row with the contract's field names, then one row per event."""
    out.write(",".join(FIELDS) + "\n")
    out.flush()
    directions: list[str | None] = ["" if d is None else d for d in DIRECTIONS]
    separators = ["", *([","] * (len(FIELDS) - 1))]
    with ThreadPoolExecutor(2, thread_name_prefix="piezoviz-format") as pool:
        for block in _blocks(p):
            if len(block):
                _write_rows(out, pool, block, list(KINDS), directions, separators, "\n")


class _Summary:
    """Totals over the blocks of a plan, for the table's last line."""

    def __init__(self) -> None:
        self.events = self.moves = self.rotations = 0
        self.turn = 0.0
        self.eps = 0.0
        self.last: Plan | None = None

    def add(self, p: Plan) -> None:
        self.events += len(p)
        self.moves += p.moves
        self.rotations += p.rotations
        self.turn += p.total_rotation_deg
        self.eps = max(self.eps, p.max_error)
        if len(p):
            self.last = p

    def line(self) -> str:
        x, y, alpha = self.last.final_pose() if self.last is not None else (0.0, 0.0, 0.0)
        return (
            f"{self.events} events: {self.rotations} turns, {self.moves} moves, "
            f"total turn {self.turn:.6g}°, "
            f"largest ε {self.eps:.6g}; final pose x = {x:.6g}, y = {y:.6g}, α = {alpha:.6g}°"
        )


def summary(p: Plan) -> str:
    s = _Summary()
    s.add(p)
    return s.line()


HEADER = ("i", "j", "rotation", "θmin °", "Δs / θ rad", "x", "y", "α °", "ε")
NAMES = ("0", "clockwise", "counterclockwise")
LISTED = 12  # a turn's j cell lists the actuators up to this c, else gives their range


def _every(actuators: int) -> str:
    """The j cell of a turn: every actuator, listed as the paper does ("1,2,3") up to
    :data:`LISTED`, else as a range (c = 10⁹ would make each row gigabytes)."""
    if actuators <= LISTED:
        return ",".join(str(j) for j in range(1, actuators + 1))
    return f"1..{actuators}"


def _cells(p: Plan, rows: np.ndarray) -> list[tuple[str, ...]]:
    """Some rows of the table as text, cell by cell (to size the columns)."""
    every = _every(p.actuators)
    out: list[tuple[str, ...]] = []
    for i in rows.tolist():
        e = p.event(i)
        cells: tuple[str, ...]
        if e.kind == "rotate":
            cells = (every, NAMES[p.direction[i]], f"{e.theta_deg:.6f}")
            cells += (f"{math.radians(e.theta_deg):.6f}",)
        elif e.kind == "move":
            cells = (str(e.actuator), "0", "0", f"{e.ds:.6g}")
        else:
            cells = ("0", "0", "0", "0")
        xs = (f"{e.x:.6f}", f"{e.y:.6f}", f"{e.alpha_deg:.4f}", f"{e.error:.3g}")
        out.append((str(e.seq + 1), *cells, *xs))
    return out


def _widths(
    p: Plan, extent: tuple[float, float, float, float] | None, max_events: int | None
) -> list[int]:
    """Column widths: those of the block's first rows and extreme values, widened to
    what later blocks can hold (see the module's docstring)."""
    probe = [np.arange(min(len(p), 4096))]
    for column in (p.theta_deg, p.ds, p.x, p.y, p.alpha_deg, p.error):
        probe.append(np.array([np.argmin(column), np.argmax(column)]))
    probe.append(np.array([len(p) - 1]))
    rows = _cells(p, np.unique(np.concatenate(probe)))
    w = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(HEADER)]
    if max_events is None:
        return w  # the whole plan is in this block
    w[0] = max(w[0], len(str(max_events)))
    w[2] = max(w[2], len(NAMES[2]))  # any later turn may be counterclockwise
    w[3] = max(w[3], len("360.000000"))  # θ < 360°
    w[4] = max(w[4], len(f"{2 * math.pi:.6f}"))  # θ in rad; a move's Δs is the block's
    w[7] = max(w[7], len("359.9999"))  # α in [0°, 360°)
    w[8] = max(w[8], len("1.23e-05"))  # ε, %.3g
    if extent is not None:
        x0, x1, y0, y1 = extent
        w[5] = max(w[5], *(len(f"{v:.6f}") for v in (x0, x1)))
        w[6] = max(w[6], *(len(f"{v:.6f}") for v in (y0, y1)))
    return w


def write_table(
    p: Blocks,
    out: TextIO,
    *,
    extent: tuple[float, float, float, float] | None = None,
    max_events: int = 10**8,
) -> None:
    """The paper's Table 1 columns (i, j, rotation direction, θ_min °, Δs or θ rad, x, y), α, ε.

    A whole :class:`Plan` is sized on itself; blocks are sized on the first one
    widened to ``max_events`` events, the formats' largest θ, α and ε and the
    curve's ``extent`` (:func:`extent`) if known; a later, wider value pushes
    its row.  Each distinct value is formatted once (:func:`_fixed`), the cells
    padded and joined by pyarrow.
    """
    import pyarrow as pa
    import pyarrow.compute as pc

    total = _Summary()
    w: list[int] = []
    for block in _blocks(p):
        if len(block) == 0:
            continue
        total.add(block)
        if not w:
            w = _widths(block, extent, None if isinstance(p, Plan) else max_events)
            out.write("  ".join(f"%{n}s" for n in w) % HEADER + "\n")
        rot = block.kind == StepKind.ROTATE
        rot_a = pa.array(rot)
        theta = block.theta_deg
        cells = [
            _ints(block.seq + 1),
            pc.if_else(rot_a, pa.scalar(_every(block.actuators)), _ints(block.actuator)),
            _pick(list(NAMES), np.where(rot, block.direction, 0)),
            _fixed(theta, "%.6f", rot, "0"),
            pc.if_else(
                rot_a, _fixed(np.radians(theta), "%.6f", rot), _fixed(block.ds, "%.6g", ~rot)
            ),
            _fixed(block.x, "%.6f"),
            _fixed(block.y, "%.6f"),
            _fixed(block.alpha_deg, "%.4f"),
            _fixed(block.error, "%.3g", ~rot, "0"),  # 0 on a turn: "%.3g" % 0.0
        ]
        padded = [pc.utf8_lpad(c, width=n, padding=" ") for c, n in zip(cells, w, strict=True)]
        _join_and_write(out, padded, ["", *(["  "] * (len(padded) - 1))], "\n")
    out.write(total.line() + "\n")


def _fixed(values: np.ndarray, spec: str, rows: np.ndarray | None = None, fill: str = "") -> Any:
    """``spec % v`` for the values of ``rows`` (a mask; all if None), ``fill`` elsewhere.

    Each value that differs from the one before it is formatted once (as :func:`_floats`).
    """
    import pyarrow as pa

    picked = np.ascontiguousarray(values if rows is None else values[rows], dtype=np.float64)
    bits = picked.view(np.int64)
    fresh = np.empty(len(picked), dtype=np.bool_)
    fresh[:1] = True
    np.not_equal(bits[1:], bits[:-1], out=fresh[1:])
    text = pa.array([spec % v for v in picked[fresh].tolist()], pa.string())
    if rows is None and len(text) == len(values):
        return text
    codes = np.cumsum(fresh, dtype=np.int32)  # 1-based: 0 is the fill
    if rows is None:
        return text.take(pa.array(codes - 1))
    every = np.zeros(len(values), dtype=np.int32)
    every[rows] = codes
    return pa.concat_arrays([pa.array([fill], pa.string()), text]).take(pa.array(every))
