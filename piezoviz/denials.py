"""What a zenoh router's access control refused, one line per refusal, from zenoh's own trace.

zenoh drops a message its access-control rules do not allow and tells no one
but its trace log (target ``zenoh::net::routing::interceptor::access_control``).
:class:`DenialLog` turns that log on for this process, reads it from the pipe
that stands in for file descriptor 1 (where zenoh's Rust logger writes), and
reports each refused (who, message, key expression) once::

    refused: Put (ingress) on piezo/A/step from planner.B (zid 6a61…)

Everything else zenoh logs is dropped; Python's own ``sys.stdout`` is moved to
a copy of the original descriptor, so the process prints as before.  The trace
costs the router throughput (it formats a line per routed message): turn it on
to audit a network, not for speed (see ``benchmarks/bench_secure.py``).

:func:`parse` is pure and is what the tests feed.  zenoh computes, the first
time it sees a key from a peer, the permissions of every message type at once
and logs them all; those lines say what *would* be refused, so they are read
only for the peer's name, and a refusal is reported when a message is refused.
"""

from __future__ import annotations

import os
import re
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final, TextIO

TARGET: Final = "zenoh::net::routing::interceptor::access_control"
#: The ``RUST_LOG`` filter that makes zenoh log its access-control decisions and nothing else.
FILTER: Final = f"off,{TARGET}=trace"
#: How many permissions zenoh computes (and logs) per key when it caches them.
CACHED_PERMISSIONS: Final = 9

_ANSI: Final = re.compile(r"\x1b\[[0-9;]*m")
_LINE: Final = re.compile(r"^\S+\s+[A-Z]+\s+(?:.*?\s)?ThreadId\((\d+)\)\s+(\S+): (.*)$")
_CACHING: Final = re.compile(r"ACL \((?:ingress|egress)\): caching permissions for `(.*)`")
_DECISION: Final = re.compile(r"^(\S+) on (\S+) is (un)?authorized to (.+) on (\S+)$")
_CACHED: Final = re.compile(r"^Using cached result: (\S+) is unauthorized to (.+) on (\S+)$")
_NO_SUBJECT: Final = re.compile(r"^(\S+) did not match any configured ACL subject")
_NAME: Final = re.compile(r"(?:CertCommonName|Username)\(([^)]*)\)")


@dataclass(frozen=True)
class Denial:
    """One refusal: who (a certificate's common name, a user, or a zid), what, on which key."""

    who: str
    zid: str
    action: str
    key: str

    def __str__(self) -> str:
        if not self.action:
            return (
                f"refused: zid {self.zid} matches no subject of the access control; "
                "everything it does is refused"
            )
        side = "to" if "(egress)" in self.action else "from"
        return f"refused: {self.action} on {self.key} {side} {self.who} (zid {self.zid})"


@dataclass
class ParseState:
    """What :func:`parse` remembers between lines: names of peers, caches being computed."""

    names: dict[str, str] = field(default_factory=dict)
    caching: dict[str, int] = field(default_factory=dict)  # thread -> permission lines to skip


def _name(subject: str, zid: str) -> str:
    found = _NAME.search(subject)
    return found.group(1) if found else zid


def parse(line: str, state: ParseState) -> Denial | None:
    """The refusal one line of zenoh's trace reports, if it reports one."""
    found = _LINE.match(_ANSI.sub("", line).rstrip("\n"))
    if found is None or found.group(2) != TARGET:
        return None
    thread, text = found.group(1), found.group(3)
    if _CACHING.match(text):
        state.caching[thread] = CACHED_PERMISSIONS
        return None
    decision = _DECISION.match(text)
    if decision is not None:
        zid, subject, refused, action, key = decision.groups()
        state.names[zid] = _name(subject, zid)
        if state.caching.get(thread, 0) > 0:
            state.caching[thread] -= 1
            return None
        return Denial(state.names[zid], zid, action, key) if refused else None
    cached = _CACHED.match(text)
    if cached is not None:
        zid, action, key = cached.groups()
        return Denial(state.names.get(zid, zid), zid, action, key)
    nobody = _NO_SUBJECT.match(text)
    if nobody is not None:
        return Denial(nobody.group(1), nobody.group(1), "", "")
    return None


class DenialLog:
    """zenoh's access-control trace turned into :class:`Denial` reports (see the module doc).

    :meth:`start` must run before the first zenoh session opens (zenoh sets its
    logger up once per process); ``report`` is called from a reader thread, once
    per distinct refusal.
    """

    def __init__(self, report: Callable[[Denial], None]) -> None:
        self._report = report
        self._seen: set[Denial] = set()
        self._thread: threading.Thread | None = None
        self._out: TextIO | None = None

    def start(self) -> None:
        import zenoh

        saved = os.dup(1)
        read, write = os.pipe()
        sys.stdout.flush()
        os.dup2(write, 1)
        os.close(write)
        self._out = sys.stdout = open(saved, "w", buffering=1, encoding="utf-8")  # noqa: SIM115
        os.environ["RUST_LOG"] = FILTER
        zenoh.try_init_log_from_env()  # type: ignore[no-untyped-call]
        self._thread = threading.Thread(
            target=self._read, args=(read,), name="zenoh-acl-log", daemon=True
        )
        self._thread.start()

    def _read(self, fd: int) -> None:
        state = ParseState()
        with open(fd, encoding="utf-8", errors="replace") as log:
            for line in log:
                denial = parse(line, state)
                if denial is not None and denial not in self._seen:
                    self._seen.add(denial)
                    self._report(denial)
