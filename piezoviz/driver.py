"""The board side of a planner's session on a bench: the one driver of a board.

A :class:`BoardLink` is what a planner knows of the board it drives, and how it
talks to it, for the open loop (:mod:`piezoviz.streaming`), the closed loop
(:mod:`piezoviz.closedloop`), ``piezoviz stop`` and the conformance kit
(:mod:`piezoviz.conformance`):

* **The binding.**  The first board that answers the session's run (an ack or
  a reject of it) binds it; what another board says is counted
  (:attr:`BoardLink.foreign`) and ignored, until the bound one has been silent
  for :data:`BOARD_SILENT_S` (a crashed board restarted without its state file
  has a new id): then the run binds to the one that talks.
* **Waiting for a board.**  Where the transport can tell (zenoh liveliness,
  CAN heartbeats), :meth:`BoardLink.wait_for_board` waits for one, at most the
  board timeout; :meth:`BoardLink.lost` asks every :data:`LIVENESS_CHECK_S`
  whether it is still up, :meth:`BoardLink.silent` whether it has said nothing
  for the board timeout.
* **What the board says of the run.**  Its heartbeats' status
  (:meth:`BoardLink.run_status`: stopped, fault, ...), which run holds a board
  that refused this one as ``busy`` (:meth:`BoardLink.holder`), and the
  handshake of a resume (:meth:`BoardLink.expect_handshake`): the board says
  ``stopped`` before the ack of the resume, so that a resuming planner takes no
  ack of the planner before it for its own (:meth:`BoardLink.takes_ack`), and a
  ``held`` refusal heard after its resume was taken is another planner's
  (:meth:`BoardLink.refused_here`).
* **The Stop.**  :meth:`BoardLink.stop` sends a Stop and waits for the board's
  ``stopped`` heartbeat and the ack of its last executed step, sending it again
  every :data:`STOP_RESEND_S` (a Stop is idempotent); a board in a long step
  says how long it has left (its telemetry's ``eta_s``) and the wait grows by
  that much; a board that answers ``fault`` is said at once
  (:class:`BoardInFaultError`).  :func:`stop_board` is a Stop of whatever run.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from piezoviz.runresult import BenchError
from piezoviz.unheard import no_board_hint
from transports.base import Transport, TransportError
from transports.messages import (
    Ack,
    Heartbeat,
    Message,
    Reject,
    RunInfo,
    Steps,
    Stop,
    Sync,
    Telemetry,
)
from transports.protocol import NO_RUN, RejectCode, Role, Status

__all__ = [
    "BOARD_SILENT_S",
    "LIVENESS_CHECK_S",
    "START_QUIET_S",
    "STEP_END_GRACE_S",
    "STOP_ANSWER_S",
    "STOP_RESEND_S",
    "STOP_TIMEOUT_S",
    "BoardInFaultError",
    "BoardLink",
    "Stopped",
    "describe_stop",
    "stop_board",
]

#: The board a run is bound to, silent this long while another board talks, is taken as
#: replaced (a crashed board restarted without its state file has a new id) (s).
BOARD_SILENT_S: Final = 0.5
#: How often a planner waiting for a board asks the transport whether one is up (s).
LIVENESS_CHECK_S: Final = 0.1
#: A wait for a board at the start of a session is said once it has lasted this long (s):
#: discovery takes a few ms and is not news.
START_QUIET_S: Final = 0.5
#: How long a wait for a board blocks in one receive (s): its liveliness is asked between.
POLL_S: Final = 0.01
#: A Stop not answered yet is sent again this often (s): a Stop is idempotent.
STOP_RESEND_S: Final = 0.5
#: How long a planner that ends its run with a Stop (failed, interrupted) waits for the
#: board's answer before it exits (s): the board halts whether or not it arrives.
STOP_ANSWER_S: Final = 0.5
#: How long ``piezoviz stop`` waits for its board's answer unless told (s).
STOP_TIMEOUT_S: Final = 5.0
#: How long past a long step's announced end the board has to say it stopped (s).
STEP_END_GRACE_S: Final = 2.0
#: The board sends the ack of its last step before its ``stopped`` heartbeat; how long a
#: Stop that heard the heartbeat first waits for the ack (s).
LATE_ACK_S: Final = 0.2
#: How long a run refused as ``busy`` listens for the board's word of the run that holds
#: it (CAN's refusals carry no detail) (s).
HOLDER_WAIT_S: Final = 0.5


class BoardInFaultError(BenchError):
    """The board answered a Stop with ``fault``: it executes nothing more (nor stops)."""


@dataclass(frozen=True, slots=True)
class Stopped:
    """A board's answer to a Stop: its ``stopped`` heartbeat, and the ack of its last
    executed step (None if the ack did not come)."""

    heartbeat: Heartbeat
    ack: Ack | None


def describe_stop(heartbeat: Heartbeat, ack: Ack | None) -> str:
    """Where a board stopped, in one line: ``board 0x..., run 0x... at step N, pose x=...``."""
    where = "no run" if heartbeat.run == NO_RUN else f"run {heartbeat.run:#010x}"
    pose = "" if ack is None else f", pose x={ack.x:.6f} y={ack.y:.6f} α={ack.alpha_deg:.6f}°"
    return f"board {heartbeat.board:#010x}, {where} at step {heartbeat.seq}{pose}"


class BoardLink:
    """The board side of one session on ``transport``'s bench (a planner endpoint).

    ``run``: the session's run (:data:`~transports.protocol.NO_RUN`: none, as for
    ``piezoviz stop``); ``board_timeout`` (s): the longest wait for a board, and
    the longest silence of one; ``note``: called with a line when the binding
    changes; ``bind``: whether the session binds to one board (the conformance
    kit hears every board: one board id per bench is one of its checks).
    """

    def __init__(
        self,
        transport: Transport,
        run: int = NO_RUN,
        *,
        board_timeout: float = STOP_TIMEOUT_S,
        note: Callable[[str], None] | None = None,
        bind: bool = True,
    ) -> None:
        self.transport, self.run, self.board_timeout = transport, run, board_timeout
        self.note = note or (lambda _text: None)
        self.bind = bind
        now = time.monotonic()
        self.board_id = 0  # the board this session is bound to (0: none yet)
        self.foreign = 0  # messages of another board on the bench, ignored
        self.heard_at = now  # when the board side last said anything
        self.bound_heard_at = now  # when the bound board last said anything
        self.alive_checked = now  # when the transport was last asked whether a board is up
        self.other_run = NO_RUN  # the last other run the board was heard in
        self.pauses = 0  # waits for a board to appear (at the start) or to come back
        self.accepted = False  # the board acknowledged something of this run to us
        self.handshake = False  # our resume waits for its handshake (see expect_handshake)
        self.handshake_heard = False

    # -- the binding ---------------------------------------------------------------------
    def unbind(self) -> None:
        """Bind to whichever board answers next (the bound one is gone)."""
        self.board_id = 0

    def admit(self, msg: Message, now: float) -> bool:
        """Whether ``msg`` is from the bound board (or binds it); notes who holds the board
        and when the board side last spoke."""
        if isinstance(msg, Steps | Sync | Stop | RunInfo):  # a planner's: not the board's
            return True
        if self.bind and msg.board and not self._bound(msg, now):
            return False
        if isinstance(msg, Ack | Telemetry | Heartbeat) and msg.run not in (NO_RUN, self.run):
            self.other_run = msg.run
        self.heard_at = now
        return True

    def _bound(self, msg: Ack | Reject | Telemetry | Heartbeat, now: float) -> bool:
        if not self.board_id and isinstance(msg, Ack | Reject) and msg.run == self.run:
            self.board_id = msg.board  # bound to the board that answered first
        elif self.board_id and msg.board != self.board_id:
            if now - self.bound_heard_at < BOARD_SILENT_S:
                self.foreign += 1
                if self.foreign == 1:
                    self.note(
                        f"another board ({msg.board:#010x}) is on bench {self.transport.bench}: "
                        f"ignoring it, this run is bound to board {self.board_id:#010x}"
                    )
                return False
            self.note(
                f"board {self.board_id:#010x} silent for {BOARD_SILENT_S:g} s: this run is "
                f"now bound to board {msg.board:#010x}"
            )
            self.board_id = msg.board if isinstance(msg, Ack | Reject) else 0
        if msg.board == self.board_id:
            self.bound_heard_at = now
        return True

    # -- is a board there ----------------------------------------------------------------
    def heard(self, now: float) -> None:
        """Count the board's silence from ``now`` (the planner itself stalled meanwhile)."""
        self.heard_at = max(self.heard_at, now)

    def silent(self, now: float) -> bool:
        """The board side has said nothing for the board timeout."""
        return now - self.heard_at >= self.board_timeout

    def lost(self, now: float) -> bool:
        """The transport says no board is up (asked at most every :data:`LIVENESS_CHECK_S`)."""
        if now - self.alive_checked < LIVENESS_CHECK_S:
            return False
        self.alive_checked = now
        return self.transport.peer_alive() is False

    def wait_for_board(
        self,
        why: str,
        *,
        quiet_s: float = 0.0,
        timeout: float | None = None,
        on_message: Callable[[Message], None] | None = None,
    ) -> bool:
        """Wait until the transport sees a board (if it can tell), at most ``timeout`` s
        (the board timeout); what is heard meanwhile goes to ``on_message``.  False when
        none came in time.

        Says so (``note``) once the wait has lasted ``quiet_s`` s: discovery at the
        start takes a few ms and is not news; a lost board is.
        """
        if self.transport.peer_alive() is not False:
            return True
        self.pauses += 1
        timeout = self.board_timeout if timeout is None else timeout
        start = time.monotonic()
        said = False
        while self.transport.peer_alive() is False:
            now = time.monotonic()
            if not said and now - start >= quiet_s:
                said = True
                self.note(
                    f"{why}: waiting up to {timeout:g} s for a board on {self.transport.bench!r}"
                )
            if now >= start + timeout:
                return False
            msg = self.transport.recv(POLL_S)
            if msg is not None and on_message is not None:
                on_message(msg)
        if said:
            self.note(f"board on {self.transport.bench!r} is up")
        return True

    def no_board(self, timeout: float, progress: str = "") -> str:
        """Why a session waited in vain for a board for ``timeout`` s."""
        within = f"within {timeout:g} s" + (f" ({progress})" if progress else "")
        return (
            f"no board on bench {self.transport.bench!r} {within}; {no_board_hint(self.transport)}"
        )

    # -- what the board says of the run ----------------------------------------------------
    def run_status(self, msg: Heartbeat) -> Status | None:
        """The status of this session's run in ``msg`` (None: it speaks of another run);
        a ``stopped`` before the board took anything of ours is our resume's handshake."""
        if msg.run != self.run:
            return None
        if msg.status == Status.STOPPED and not self.accepted:
            self.handshake_heard = self.handshake
        return msg.status

    def expect_handshake(self) -> None:
        """This session resumes its run (a Sync with ``resume``): the board says
        ``stopped`` before the resume's ack, and no ack before that is ours."""
        self.handshake = True

    def takes_ack(self, msg: Ack) -> bool:
        """Whether an ack of the run is this session's: not before its resume's handshake
        (one of the planner before it, still on its way)."""
        if self.handshake and not self.handshake_heard and not self.accepted:
            return False
        self.accepted = True
        return True

    def refused_here(self, msg: Reject) -> bool:
        """Whether a refusal of the run answers this session: a ``held`` heard after our
        resume was taken refuses another planner's resume of our run."""
        return msg.code != RejectCode.HELD or (self.handshake and not self.accepted)

    def holder(self) -> int:
        """The run that holds the board that refused this one as ``busy`` (0: not heard):
        the last other run heard, else the one the board's next word names."""
        other = self.other_run
        deadline = time.monotonic() + HOLDER_WAIT_S
        while not other and (remaining := deadline - time.monotonic()) > 0:
            heard = self.transport.recv(remaining)
            if isinstance(heard, Heartbeat | Ack | Telemetry) and heard.run != self.run:
                other = heard.run
        return other

    def busy(self) -> str:
        """Why a run refused as ``busy`` cannot go: the bench, and the run that holds it."""
        other = self.holder()
        holder = f"run {other:#010x}" if other else "another run"
        return (
            f"bench {self.transport.bench} is busy: {holder} is in progress; wait for it or stop it"
        )

    # -- the Stop --------------------------------------------------------------------------
    def stop(
        self,
        timeout: float,
        on_wait: Callable[[Telemetry], None] | None = None,
        *,
        wait_out_step: bool = True,
        on_message: Callable[[Message], None] | None = None,
    ) -> Stopped:
        """Send a Stop of this session's run (of whatever run the board is in, for
        :data:`~transports.protocol.NO_RUN`) and wait for the board's ``stopped`` heartbeat.

        Returns it with the ack of its last executed step.  A board in a long step says
        how long it has left (its telemetry's ``eta_s``): ``on_wait`` is called with the
        first such telemetry after the Stop went, and, ``wait_out_step``, the wait grows
        to :data:`STEP_END_GRACE_S` past the step's end.  ``on_message`` is called with
        every message of the bound board heard meanwhile.  Raises
        :class:`~piezoviz.runresult.BenchError` when no board answers in time, and
        :class:`BoardInFaultError` when the board says ``fault`` instead (a state file it
        cannot save: it has stopped executing, and will never say ``stopped``).  The Stop
        goes at once when the board has taken this session's run, else once the transport
        does not say that no board is up; again every :data:`STOP_RESEND_S` while
        unanswered.
        """
        deadline = time.monotonic() + timeout
        ack: Ack | None = None
        sent_at = -1.0
        said = False
        while (now := time.monotonic()) < deadline:
            if now - sent_at >= STOP_RESEND_S and (
                self.accepted or self.transport.peer_alive() is not False
            ):
                self.transport.send(Stop(self.run))
                sent_at = now
            msg = self.transport.recv(min(LIVENESS_CHECK_S, deadline - now))
            if msg is None or not self.admit(msg, time.monotonic()) or sent_at < 0:
                continue
            if on_message is not None:
                on_message(msg)
            if isinstance(msg, Telemetry) and msg.eta_s > 0 and self._answers(msg):
                if wait_out_step:
                    deadline = max(deadline, time.monotonic() + msg.eta_s + STEP_END_GRACE_S)
                if not said and on_wait is not None:
                    on_wait(msg)
                said = True
            elif isinstance(msg, Ack) and self._answers(msg):
                ack = msg
            elif isinstance(msg, Heartbeat) and msg.role == Role.BOARD and self._answers(msg):
                if msg.status == Status.FAULT:
                    raise BoardInFaultError(
                        f"the board {msg.board:#010x} of bench {self.transport.bench!r} is in "
                        f"fault after step {msg.seq}: it executes nothing more (see its own "
                        "output for why)"
                    )
                if msg.status == Status.STOPPED:
                    return self._late_ack(msg, ack, on_message)
        if said and wait_out_step:
            raise BenchError(
                f"the board of bench {self.transport.bench!r} announced the end of its step in "
                f"progress but did not say it stopped within {STEP_END_GRACE_S:g} s of it"
            )
        raise BenchError(
            f"no board on bench {self.transport.bench!r} answered a Stop within {timeout:g} s; "
            f"{no_board_hint(self.transport)}"
        )

    def _answers(self, msg: Ack | Telemetry | Heartbeat) -> bool:
        """Whether ``msg`` speaks of the run our Stop stops (any, for a Stop of no run)."""
        return self.run in (NO_RUN, msg.run)

    def _late_ack(
        self,
        heartbeat: Heartbeat,
        ack: Ack | None,
        on_message: Callable[[Message], None] | None,
    ) -> Stopped:
        """The ack goes before the heartbeat, but may travel apart: wait a moment for it."""
        if ack is not None and ack.run != heartbeat.run:
            ack = None
        end = time.monotonic() + LATE_ACK_S
        while ack is None and (left := end - time.monotonic()) > 0:
            late = self.transport.recv(left)
            if late is not None and on_message is not None:
                on_message(late)
            if isinstance(late, Ack) and late.run == heartbeat.run:
                ack = late
        return Stopped(heartbeat, ack)

    def stop_run(self, on_message: Callable[[Message], None] | None = None) -> None:
        """End this session's run with a Stop (failed, interrupted), waiting
        :data:`STOP_ANSWER_S` at most for the answer, and say where the board stopped.

        Best effort: the board halts at its next step boundary whether or not its answer
        arrives here, and a run the board is still executing a long step of is not waited
        for (said instead).
        """
        bench = self.transport.bench

        def waits(tel: Telemetry) -> None:
            self.note(
                f"the board of bench {bench} is stopping after the step in progress, "
                f"{tel.eta_s:.1f} s"
            )

        try:
            answer = self.stop(STOP_ANSWER_S, waits, wait_out_step=False, on_message=on_message)
        except BoardInFaultError as exc:
            self.note(str(exc))
        except (BenchError, TransportError):
            self.note(f"sent Stop to bench {bench} (no answer within {STOP_ANSWER_S:g} s)")
        else:
            self.note(f"stopped the board of bench {bench} at step {answer.heartbeat.seq}")

    def send_stop(self) -> None:
        """Send a Stop of this session's run, not waiting (best effort): any board still in
        the run halts."""
        with contextlib.suppress(TransportError):
            self.transport.send(Stop(self.run))


def stop_board(
    transport: Transport, timeout: float, on_wait: Callable[[Telemetry], None] | None = None
) -> tuple[Heartbeat, Ack | None]:
    """Stop the board of ``transport``'s bench (whatever run it is in) and wait for its
    answer: its ``stopped`` heartbeat and the ack of its last executed step (None if the
    ack did not come).  See :meth:`BoardLink.stop`."""
    stopped = BoardLink(transport).stop(timeout, on_wait)
    return stopped.heartbeat, stopped.ack
