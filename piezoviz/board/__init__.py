"""The virtual driver board: executes step commands on a simulated robot and reports.

A :class:`VirtualBoard` owns one transport endpoint (role ``board``): it
receives :class:`~transports.messages.Steps` and :class:`~transports.messages.Sync`,
executes each step on a simulated rotating piezorobot and answers with
cumulative acks, telemetry, heartbeats and, for what it cannot do, rejects.
The package's modules are its jobs:

* :mod:`~piezoviz.board.physics` — the robot: drive, sector voltages, pose, time;
* :mod:`~piezoviz.board.config` — how a board behaves (:class:`BoardConfig`);
* :mod:`~piezoviz.board.state` — the state file that survives a crash;
* :mod:`~piezoviz.board.lease` — which run holds the board (a pure state machine);
* :mod:`~piezoviz.board.reports` — what a board is, and what it says of it (acks, heartbeats,
  telemetry, refusals);
* :mod:`~piezoviz.board.batch` — executing a batch, at once or paced step by step;
* :mod:`~piezoviz.board.core` — what the board does with each message;
* :mod:`~piezoviz.board.serve` — its loop and thread.
"""

from __future__ import annotations

from piezoviz.board.config import DEFAULT_LEASE_S, BoardConfig
from piezoviz.board.core import BoardCore
from piezoviz.board.lease import Lease, Verdict
from piezoviz.board.physics import (
    MAX_DS_MM,
    Drive,
    NoiseModel,
    Pose,
    motion,
    sector_drive,
    sector_voltages,
    step_problem,
    wrap_deg,
)
from piezoviz.board.reports import BoardFaultError, RunCounts
from piezoviz.board.serve import VirtualBoard
from piezoviz.board.state import (
    RECORD,
    SavedState,
    StateFile,
    StateFileError,
    StateFileLockedError,
    StateLock,
    read_state,
)
from piezoviz.pace import step_duration_s
from transports.protocol import NO_RUN, RejectCode

#: Why a board refuses something (``Reject.code``).
REJECT_CODES = tuple(RejectCode)
#: The size of a state file (bytes).
RECORD_SIZE = RECORD.size

__all__ = [
    "DEFAULT_LEASE_S",
    "MAX_DS_MM",
    "NO_RUN",
    "RECORD_SIZE",
    "REJECT_CODES",
    "BoardConfig",
    "BoardCore",
    "BoardFaultError",
    "Drive",
    "Lease",
    "NoiseModel",
    "Pose",
    "RunCounts",
    "SavedState",
    "StateFile",
    "StateFileError",
    "StateFileLockedError",
    "StateLock",
    "Verdict",
    "VirtualBoard",
    "motion",
    "read_state",
    "sector_drive",
    "sector_voltages",
    "step_duration_s",
    "step_problem",
    "wrap_deg",
]
