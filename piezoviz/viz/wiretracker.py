"""A monitor's rebuilding of a run from the wire: the steps heard against those executed.

A monitor hears the planner's steps and the board's acks on different keys: a
step may come after its ack, twice, or never.  A :class:`WireTracker` holds
its :class:`~piezoviz.viz.recorder.Recorder`'s account of them, and has the
recorder log what it decides:

* **the steps heard**: resends counted (:meth:`WireTracker.take`); without the plan,
  the wire's steps are what the recorder records;
* **gaps**: executed steps never heard, counted (``metrics/missed``) once
  :data:`GAP_GRACE` is over, since a step may still arrive after its ack;
* **the plan planned again**: a monitor's wire steps matched against it; at
  the first that differs, the recorder records the wire's steps instead (and a plan
  that is not the one announced is a warning, :meth:`WireTracker.check_plan`);
* **the look-ahead**: steps heard and not executed yet wait, at most
  :data:`MAX_AHEAD`; beyond, the oldest go to the step record undrawn (spilled);
* **steps let go** by a recorder behind on the wire (its backlog bounded by
  :data:`~piezoviz.viz.recorder.MAX_BACKLOG_BYTES`): once executed, a gap;
* **behind**: executed steps too far behind to draw
  (:data:`~piezoviz.viz.recorder.MAX_LAG`), in the step record only.

Each loss is a warning, at most every :data:`GAP_WARN_EVERY` s (and at the end).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt

from piezoviz.viz import scene
from piezoviz.viz.columns import STEP_FIELDS, wire_plan
from piezoviz.viz.planwindow import PlanWindow
from piezoviz.viz.scene import FloatArray
from planner.events import Plan, StepKind

if TYPE_CHECKING:
    from piezoviz.viz.recorder import Recorder

#: Rows per ``send_columns`` call of live steps (bounds the temporaries of a backlog).
LIVE_BLOCK_ROWS: Final = 16_384
#: Steps ahead of execution a monitor keeps at most (a planner's window is 4,096; 72 bytes
#: a step: 4.5 MiB); beyond, the oldest go to the step record undrawn, with a warning (a
#: monitor that hears the acks far behind the steps, or not at all).
MAX_AHEAD: Final = 65_536
#: How far a wire step may be from the plan planned again (mm, °) and still be its step:
#: the CAN frames' resolution is 1e-6.
PLAN_MATCH: Final = 1e-5
#: Seconds a monitor waits for a step it has not heard after its ack before calling it a
#: gap: steps and acks travel on different keys, and either may arrive first.
GAP_GRACE: Final = 1.0
#: Seconds between two warnings of gaps (those in between are summed into the next).
GAP_WARN_EVERY: Final = 1.0


class WireTracker:
    """The wire's steps of one recorder: those ahead, the ranges open to late steps, and
    the losses not warned of yet.  Called by ``recorder`` only, in its batches."""

    def __init__(self, recorder: Recorder) -> None:
        self.rec = recorder
        self.ahead: list[FloatArray] = []  # fresh wire steps not executed yet (no plan)
        self.ahead_rows = 0
        #: Executed ranges still open to late steps: [deadline, lo, hi, seqs heard so far].
        self.pending: list[tuple[float, int, int, list[npt.NDArray[np.int64]]]] = []
        self._holes: list[tuple[int, int]] = []  # the first gaps not warned of yet
        self._gap_runs = self._gap_steps = self._gap_last = 0  # and how many, up to where
        self._gap_warned_at = -float("inf")
        self._behind_new = 0
        self._behind_warned_at = -float("inf")
        self._let_go_new = (0, 2**63, -1)  # not warned of yet: (steps, first, last)
        self._let_go_warned_at = -float("inf")
        self._spilled: list[npt.NDArray[np.int64]] = []  # their seqs, until acknowledged

    def forget(self) -> None:
        """Forget the steps not executed yet and the gaps not yet decided (a recorder of
        the same run takes over)."""
        self.ahead, self.ahead_rows, self._spilled = [], 0, []
        self.pending = []

    def report_let_go(self, batches: list[tuple[int, int, int]], *, final: bool = False) -> None:
        """Wire steps let go unread: counted, and a warning at most every
        :data:`GAP_WARN_EVERY` s (a gap: those the board executes are counted as not heard,
        and drawn from its reports)."""
        rec = self.rec
        count = sum(n for _, _, n in batches)
        rec.counts.add(let_go=count)
        new = self._let_go_new
        if batches:
            first, last = min(a for a, _, _ in batches), max(b for _, b, _ in batches)
            new = (new[0] + count, min(new[1], first), max(new[2], last))
        now = time.monotonic()
        if new[0] and (final or now - self._let_go_warned_at >= GAP_WARN_EVERY):
            self._let_go_warned_at = now
            rec._warn(
                f"the monitor fell behind: let go {new[0]:,} step(s) heard on the wire "
                f"(#{new[1]}-#{new[2]}; {rec.let_go:,} in all) rather than hold them"
            )
            new = (0, 2**63, -1)
        self._let_go_new = new

    def take(self, batches: list[FloatArray]) -> None:
        """Steps seen on the wire (a batch's): resends counted and recorded; without the
        plan (or once the plan planned again differs from them), kept until executed.

        Fresh steps (beyond every seq seen before them) go to the ``plan/``
        series at once and wait ahead until an ack covers them.
        """
        rec = self.rec
        rows = np.concatenate(batches) if len(batches) > 1 else batches[0]
        if not len(rows):
            return
        seq = rows[:, 0].astype(np.int64)
        # A step is new if its seq is beyond every seq seen before it; the rest are resends.
        fresh = rec.counts.see(seq)
        if not fresh.all():
            rec._log_count(scene.RESENDS, [rec._now_step()], [float(rec.counts.resent)])
            rec._log_resent_steps(seq[~fresh])
        if isinstance(rec._plan, PlanWindow) and self.differs_from_plan(rows, rec._plan):
            rec._plan = None  # wire steps from now on
        if rec._plan is not None:
            return
        if self.hold(rows, seq):
            rec._ahead_dirty = True
        if fresh.any():
            keep = rows[fresh]
            for lo in range(0, len(keep), LIVE_BLOCK_ROWS):
                part = keep[lo : lo + LIVE_BLOCK_ROWS]
                rec._log_plan_series(part[:, 0].astype(np.int64), wire_plan(part, rec.actuators))

    def differs_from_plan(self, rows: FloatArray, window: PlanWindow) -> bool:
        """Wire steps against the plan planned again: at the first that differs (kind,
        actuator, or the planned pose, where the wire carries it, beyond its resolution),
        say so and say True: the recorder records the wire's steps from then on (those
        heard before and not yet executed are a gap)."""
        seq = rows[:, 0].astype(np.int64)
        ok = (seq >= window.released) & (seq < len(window))
        if not ok.any():
            return False
        rows, seq = rows[ok], seq[ok]
        lo, hi = int(seq.min()), int(seq.max()) + 1
        kind, actuator, x, y, alpha = window.columns(
            lo, hi, "kind", "actuator", "x", "y", "alpha_deg"
        )
        at = seq - lo
        with np.errstate(invalid="ignore"):  # a wire without a value (CAN's turns): NaN
            near = [
                np.isnan(wire) | (np.abs(d) <= PLAN_MATCH)
                for wire, d in (
                    (rows[:, 6], x[at] - rows[:, 6]),
                    (rows[:, 7], y[at] - rows[:, 7]),
                    (rows[:, 8], (alpha[at] - rows[:, 8] + 180.0) % 360.0 - 180.0),
                )
            ]
        same = (kind[at] == rows[:, 1]) & (actuator[at] == rows[:, 2]) & near[0] & near[1] & near[2]
        if same.all():
            return False
        first = int(seq[np.argmin(same)])
        self.rec._warn(
            f"the run's plan, planned again by this monitor, differs from the wire's steps at "
            f"#{first}: recording the wire's steps from here"
        )
        return True

    def check_plan(self, window: PlanWindow) -> None:
        """Once ``window`` (the plan planned again) is pulled whole: a warning if it is not
        the plan the run announced."""
        if window.verified is False:
            why = window.problem or "its fingerprint is another"
            self.rec._warn(
                f"the run's plan, planned again by this monitor, is not the plan announced "
                f"({why}): ε and the planned path of this recording are not the run's"
            )

    def hold(self, rows: FloatArray, seq: npt.NDArray[np.int64]) -> bool:
        """Wire steps of a recorder without the plan: logged if heard after their ack, else
        kept ahead until an ack covers them; whether any wait ahead."""
        late = seq <= self.rec._acked
        if late.any():
            self._log_late(rows[late])
        # Not executed yet: wait ahead.
        waiting = rows[~late]
        if not len(waiting):
            return False
        self.ahead.append(waiting)
        self.ahead_rows += len(waiting)
        self._bound_ahead()
        return True

    def _log_late(self, rows: FloatArray) -> None:
        """Steps heard after their ack (another key, another queue): logged if still missing."""
        seq = rows[:, 0].astype(np.int64)
        take = np.zeros(len(rows), dtype=bool)
        for _deadline, lo, hi, heard in self.pending:
            inside = (seq >= lo) & (seq <= hi) & ~take
            if inside.any():
                known = np.concatenate(heard) if heard else np.empty(0, dtype=np.int64)
                new = inside & ~np.isin(seq, known)
                take |= new
                heard.append(seq[new])
        if take.any():
            self._log_wire_executed(rows[take])

    def _bound_ahead(self) -> None:
        """Keep at most :data:`MAX_AHEAD` steps ahead: past it, the lowest go to the step
        record now, down to half of it (recorded, not drawn: their acks come too late to
        draw them), with a warning."""
        if self.ahead_rows <= MAX_AHEAD:
            return
        rec = self.rec
        rows = np.concatenate(self.ahead)
        _, first = np.unique(rows[:, 0].astype(np.int64), return_index=True)
        rows = rows[first]  # one row per seq, in order
        spill = rows[: max(len(rows) - MAX_AHEAD // 2, 0)]  # down to half: not every batch
        keep = rows[len(spill) :]
        self.ahead, self.ahead_rows = [keep], len(keep)
        if not len(spill):
            return
        seq = spill[:, 0].astype(np.int64)
        rec._log_record(seq, wire_plan(spill, rec.actuators), np.full(len(seq), rec._last_time))
        rec._logged(len(seq))
        self._spilled.append(seq)
        if not rec.spilled:
            rec._warn(
                f"this monitor hears the board's acks more than {MAX_AHEAD:,} steps after "
                "the planner's steps: steps that far ahead go to the step record without "
                "their scene (counted at the end)"
            )
        rec.counts.add(spilled=len(seq))

    def executed(self, lo: int, top: int) -> None:
        """The board executed ``lo..top`` (a recorder without the plan): those heard are
        logged; whether the others were heard is decided after :data:`GAP_GRACE`."""
        done: FloatArray = np.empty((0, STEP_FIELDS))
        if self.ahead:
            ahead = np.concatenate(self.ahead) if len(self.ahead) > 1 else self.ahead[0]
            at = ahead[:, 0].astype(np.int64)
            later = at > top
            self.ahead = [ahead[later]] if later.any() else []
            self.ahead_rows = int(np.count_nonzero(later))
            done = ahead[~later & (at >= lo)]
        heard = [self._log_wire_executed(done)]
        if self._spilled:  # recorded ahead of their acks: heard, not a gap
            spilled = np.concatenate(self._spilled)
            heard.append(spilled[(spilled >= lo) & (spilled <= top)])
            later_spilled = spilled[spilled > top]
            self._spilled = [later_spilled] if len(later_spilled) else []
        # Whether a step of lo..top was never heard is known only after a grace period.
        self.pending.append((time.monotonic() + GAP_GRACE, lo, top, heard))

    def log_behind(self, seq: npt.NDArray[np.int64], rows: Plan) -> None:
        """Executed steps the recorder is too far behind to draw: to the step record only
        (a review counts them), counted in ``behind``, with a warning."""
        rec = self.rec
        rec._log_record(seq, rows, rec._executed_times(rows))
        rec.counts.add(behind=len(seq))
        rec._logged(len(seq))
        self._behind_new += len(seq)
        self._warn_behind()

    def _warn_behind(self, *, final: bool = False) -> None:
        now = time.monotonic()
        if self._behind_new and (final or now - self._behind_warned_at >= GAP_WARN_EVERY):
            self._behind_warned_at = now
            self.rec._warn(
                f"the monitor fell behind: {self._behind_new:,} executed step(s) recorded "
                f"without their scene ({self.rec.behind:,} in all); they are in the step record"
            )
            self._behind_new = 0

    def _record_unexecuted(self) -> None:
        """At the end: steps heard but never acknowledged go to the step record (not drawn),
        so that a review counts every step heard, with one note saying how many."""
        if not self.ahead:
            return
        rec = self.rec
        rows = np.concatenate(self.ahead)
        self.ahead, self.ahead_rows = [], 0
        _, first = np.unique(rows[:, 0].astype(np.int64), return_index=True)
        rows = rows[first]
        seq = rows[:, 0].astype(np.int64)
        plan = wire_plan(rows, rec.actuators)
        rec._log_record(seq, plan, np.full(len(seq), rec._last_time))
        rec._logged(len(seq))
        with rec._lock:
            rec._live.add_text(
                (
                    int(seq[0]),
                    rec._last_time,
                    "WARN",
                    f"{len(seq):,} step(s) heard but not acknowledged when the recording ended "
                    f"(#{seq[0]}-#{seq[-1]}): in the step record, not drawn",
                )
            )

    def _log_wire_executed(self, rows: FloatArray) -> npt.NDArray[np.int64]:
        """Log executed wire steps, one per seq, in order; returns their seqs."""
        rec = self.rec
        _, first = np.unique(rows[:, 0].astype(np.int64), return_index=True)
        rows = rows[first]
        for start in range(0, len(rows), LIVE_BLOCK_ROWS):
            part = rows[start : start + LIVE_BLOCK_ROWS]
            plan = wire_plan(part, rec.actuators)
            seq = part[:, 0].astype(np.int64)
            rec._log_steps(seq, plan, rec._executed_times(plan), pose=False)
        return rows[:, 0].astype(np.int64)

    def check_gaps(self, *, final: bool = False) -> None:
        """Count the executed steps never heard, once their grace period is over; warn at
        most every :data:`GAP_WARN_EVERY` s (and at the end) of the gaps since the last."""
        rec = self.rec
        now = time.monotonic()
        holes: list[tuple[int, int]] = []
        while self.pending and (final or self.pending[0][0] <= now):
            _deadline, lo, hi, heard = self.pending.pop(0)
            # Every executed step not heard counts, those before the first heard too: the
            # recording lacks them whether they were let go or ran before this monitor.
            seqs = np.unique(np.concatenate(heard)) if heard else np.empty(0, dtype=np.int64)
            holes += scene.missing_runs(seqs, lo, hi)
        if holes:
            count = sum(b - a + 1 for a, b in holes)
            rec.counts.add(missed=count)
            rec._log_count(scene.MISSED, [holes[-1][1]], [float(rec.missed)])
            # What the next warning says: the first few gaps, how many, and the last.
            self._holes = (self._holes + holes)[:4]
            self._gap_runs += len(holes)
            self._gap_steps += count
            self._gap_last = holes[-1][1]
        if self._gap_runs and (final or now - self._gap_warned_at >= GAP_WARN_EVERY):
            self._gap_warned_at = now
            spans = ", ".join(f"#{a}" if a == b else f"#{a}-#{b}" for a, b in self._holes)
            more = f" and {self._gap_runs - 4} more" if self._gap_runs > 4 else ""
            run = f"run 0x{rec.run_id:08x}" if rec.run_id else "the run"
            rec._warn(
                f"gap: {self._gap_steps:,} step(s) of {run} executed but not heard by this "
                f"monitor ({spans}{more}; {rec.missed:,} in all); the robot is drawn from the "
                "board's reports",
                seq=self._gap_last,
            )
            self._holes, self._gap_runs, self._gap_steps = [], 0, 0

    def ahead_path(self) -> tuple[FloatArray, FloatArray]:
        """The moves heard ahead of execution (x, y), one per seq, in order."""
        if not self.ahead:
            return np.empty(0), np.empty(0)
        ahead = np.concatenate(self.ahead) if len(self.ahead) > 1 else self.ahead[0]
        # One row per seq, in order (a planner going back resends what is ahead).
        _, first = np.unique(ahead[:, 0].astype(np.int64), return_index=True)
        ahead = ahead[first]
        self.ahead, self.ahead_rows = [ahead], len(ahead)
        ahead = ahead[ahead[:, 1] != StepKind.ROTATE]
        return ahead[:, 6], ahead[:, 7]

    def finish(self) -> None:
        """At the end: the last warnings, and the steps heard ahead in the step record."""
        self._warn_behind(final=True)
        self.report_let_go([], final=True)
        self.check_gaps(final=True)
        self._record_unexecuted()
        if self.rec.spilled:
            self.rec._warn(
                f"{self.rec.spilled:,} step(s) recorded without their scene (heard more than "
                f"{MAX_AHEAD:,} steps before their acks)"
            )
