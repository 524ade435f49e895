"""Two recordings side by side, run by run: the same bench first, else the same plan.

``review A --compare B`` reads A as the *first* recording and B as the
*second*; every difference is second − first.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

from piezoviz.viz.summary import SUMMARY_KEYS, RecordingSummary, RunSummary
from piezoviz.viz.summary_text import LABELS, fmt, grid


def difference(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """b − a for the numeric summary keys (poses component-wise); None where either is missing."""
    out: dict[str, Any] = {}
    for key in SUMMARY_KEYS:
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out[key] = {k: vb[k] - va[k] for k in va if k in vb}
        elif isinstance(va, (int, float)) and isinstance(vb, (int, float)):
            out[key] = vb - va
        else:
            out[key] = None
    return out


#: Properties that say where or how a run was recorded, not which plan it ran.
_NOT_THE_PLAN: Final = frozenset({"transport", "piezoviz_version", "prefix", "events"})


def plan_key(properties: dict[str, Any]) -> tuple[Any, ...] | None:
    """What identifies a run's plan: its fingerprint if recorded, else the plan's inputs."""
    for name in ("fingerprint", "plan_fingerprint"):
        if properties.get(name):
            return (name, properties[name])
    inputs = tuple(sorted((k, str(v)) for k, v in properties.items() if k not in _NOT_THE_PLAN))
    return inputs or None


@dataclass(frozen=True)
class Pair:
    """A run of the first recording and its counterpart in the second (None: none)."""

    first: RunSummary | None
    second: RunSummary | None
    first_properties: dict[str, Any]
    second_properties: dict[str, Any]
    matched_by: str  # "name", "plan" or "" (unmatched)


def align(a: RecordingSummary, b: RecordingSummary) -> list[Pair]:
    """Pair the runs of ``a`` and ``b``: the same bench and rank among its runs first
    (by name), then the same plan (fingerprint, else the plan's inputs); the rest alone."""
    props_a = {r.name: bench.properties for bench in a.benches for r in bench.runs}
    props_b = {r.name: bench.properties for bench in b.benches for r in bench.runs}

    def ranked(s: RecordingSummary) -> dict[tuple[str, int], RunSummary]:
        return {(bench.prefix, i): r for bench in s.benches for i, r in enumerate(bench.runs)}

    ra, rb = ranked(a), ranked(b)
    pairs: list[Pair] = []
    left = list(ra.values())
    right = list(rb.values())
    for key, run in ra.items():
        other = rb.get(key)
        if other is not None:
            pairs.append(Pair(run, other, props_a[run.name], props_b[other.name], "name"))
            left.remove(run)
            right.remove(other)
    for run in list(left):
        wanted = plan_key(props_a[run.name])
        other = next(
            (o for o in right if wanted is not None and plan_key(props_b[o.name]) == wanted), None
        )
        if other is not None:
            pairs.append(Pair(run, other, props_a[run.name], props_b[other.name], "plan"))
            left.remove(run)
            right.remove(other)
    pairs += [Pair(r, None, props_a[r.name], {}, "") for r in left]
    pairs += [Pair(None, r, {}, props_b[r.name], "") for r in right]
    return pairs


def compare_dict(a: RecordingSummary, b: RecordingSummary) -> dict[str, Any]:
    """The JSON form of a comparison: both summaries, their totals' difference and each pair."""
    return {
        "first": a.as_dict(),
        "second": b.as_dict(),
        "difference": difference(a.total(), b.total()),
        "pairs": [
            {
                "first": p.first.name if p.first else None,
                "second": p.second.name if p.second else None,
                "matched_by": p.matched_by or None,
                "difference": difference(p.first.as_dict(), p.second.as_dict())
                if p.first and p.second
                else None,
            }
            for p in align(a, b)
        ],
    }


def format_compare(a: RecordingSummary, b: RecordingSummary) -> str:
    """Two recordings run by run: each pair's properties and figures side by side, with
    the difference (second − first), then the totals."""
    lines = [f"first  {a.path}" + ("  (TRUNCATED)" if a.truncated else "")]
    lines.append(f"second {b.path}" + ("  (TRUNCATED)" if b.truncated else ""))
    pairs = align(a, b)
    if not pairs:
        lines.append("no runs in either recording")
        return "\n".join(lines)
    for p in pairs:
        lines.append("")
        na = p.first.name if p.first else "—"
        nb = p.second.name if p.second else "—"
        how = f"matched by {p.matched_by}" if p.matched_by else "no counterpart"
        lines.append(f"[{na}  vs  {nb}]  ({how})")
        rows = []
        for key in sorted(set(p.first_properties) | set(p.second_properties)):
            va, vb = p.first_properties.get(key), p.second_properties.get(key)
            same = va == vb or p.first is None or p.second is None
            rows.append([key, fmt(va), fmt(vb), "" if same else "differs"])
        da = p.first.as_dict() if p.first else {}
        db = p.second.as_dict() if p.second else {}
        diff = difference(da, db)
        rows += [
            [label, fmt(da.get(key)), fmt(db.get(key)), fmt(diff.get(key))]
            for key, label in LABELS.items()
        ]
        lines.extend(grid(["", "first", "second", "difference"], rows))
    ta, tb = a.total(), b.total()
    diff = difference(ta, tb)
    lines.append("")
    lines.append(f"[all runs: {len(a.runs)} vs {len(b.runs)}]")
    rows = [
        [label, fmt(ta.get(key)), fmt(tb.get(key)), fmt(diff.get(key))]
        for key, label in LABELS.items()
        if key != "final_pose"
    ]
    lines.extend(grid(["", "first", "second", "difference"], rows))
    return "\n".join(lines)
