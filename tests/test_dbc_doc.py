"""``docs/protocol.md`` holds for the code: its tables are read back and compared.

Every table of the document that states a fact of the wire is marked with an
HTML comment (``<!-- table: frames -->``) and is compared, cell by cell, with
what this module renders from the code: frames and signals from
``transports/piezo.dbc`` (through cantools), value tables from the DBC and the
protocol's enums, messages from the msgspec structs, zenoh keys and timing
constants from the modules that define them.  ``python tests/test_dbc_doc.py``
prints the tables as they should be; ``--write`` puts them into the document.
"""

from __future__ import annotations

import re
import struct
import sys
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

import msgspec
import pytest
from transport_helpers import sample_steps

from piezoviz import board, conformance, driver, streaming
from piezoviz.board import serve
from piezoviz.board.state import MAGIC, RECORD
from piezoviz.conformance import CHECKS
from transports import can, canframes, protocol
from transports import messages as wire
from transports.canframes import load_database
from transports.loopback import LoopbackTransport
from transports.protocol import (
    NO_RUN,
    Direction,
    RejectCode,
    Role,
    Status,
    StepKind,
    can_values,
)

DOC: Final = Path(__file__).parent.parent / "docs" / "protocol.md"
_MARK: Final = re.compile(r"^<!-- (?P<what>table|codes): (?P<name>[a-z-]+) -->$")

Rows = list[list[str]]


def _num(value: float | None) -> str:
    """A number as the document writes it: integers plain, others in %g (1e-09 → 1e-9)."""
    assert value is not None, "a DBC signal without a range"
    if float(value).is_integer() and abs(value) < 1e15:
        return str(int(value))
    text = f"{value:.12g}"
    mantissa, e, exponent = text.partition("e")
    return f"{mantissa}e{int(exponent)}" if e else text


def frames() -> Rows:
    """Every DBC frame: name, id at node 0, sender, length, its comment."""
    return [
        [m.name, f"0x{m.frame_id:03X}", m.senders[0].lower(), str(m.length), m.comment or ""]
        for m in sorted(load_database().messages, key=lambda m: m.frame_id)
    ]


def signals() -> Rows:
    """Every DBC signal: frame, name, bits, type, scale, unit, range."""
    rows = []
    for m in sorted(load_database().messages, key=lambda m: m.frame_id):
        for s in sorted(m.signals, key=lambda s: s.start):
            kind = ("signed" if s.is_signed else "unsigned") + (", enumerated" if s.choices else "")
            rows.append(
                [
                    m.name,
                    s.name,
                    f"{s.start}..{s.start + s.length - 1}",
                    kind,
                    _num(s.scale),
                    s.unit or "",
                    f"{_num(s.minimum)} .. {_num(s.maximum)}",
                ]
            )
    return rows


def values() -> Rows:
    """Every DBC value table: frame.signal, raw value, name."""
    rows = []
    for m in sorted(load_database().messages, key=lambda m: m.frame_id):
        for s in sorted(m.signals, key=lambda s: s.start):
            for raw, name in (s.choices or {}).items():
                rows.append([f"{m.name}.{s.name}", str(raw), str(name)])
    return rows


def message_fields() -> Rows:
    """Every message: its msgpack tag and fields, in wire order."""
    rows = []
    for cls in typing.get_args(wire.Message):  # every message the wire knows, in its order
        info = msgspec.inspect.type_info(cls)
        assert isinstance(info, msgspec.inspect.StructType)
        fields = ", ".join(f.name for f in info.fields)
        rows.append([cls.__name__, str(info.tag), fields])
    info = msgspec.inspect.type_info(wire.Step)
    assert isinstance(info, msgspec.inspect.StructType)
    rows.append(["Step", "", ", ".join(f.name for f in info.fields)])
    return rows


def zenoh_keys() -> Rows:
    """The zenoh key of each stream, who puts it and the messages on it; the board's tokens."""
    rows = [
        [
            protocol.stream_key("<bench>", stream),
            protocol.SENDER[stream],
            ", ".join(cls.__name__ for cls, on in wire.STREAMS.items() if on == stream),
        ]
        for stream in protocol.HEARS[Role.MONITOR]
    ]
    token = protocol.board_token("<bench>")
    return [
        *rows,
        [token, Role.BOARD, "liveliness token: a board is up"],
        [
            f"{token}/<id>/<instance>",
            Role.BOARD,
            "liveliness token: its id and instance (hex), once it serves",
        ],
        [
            f"{token}/{protocol.STARTING}/<id>/<instance>",
            Role.BOARD,
            "liveliness token: a board claiming the bench",
        ],
    ]


def constants() -> Rows:
    """The numbers of the protocol and where the code defines them."""
    cfg = board.BoardConfig()
    table: list[tuple[str, Any, str]] = [
        ("heartbeat period", cfg.heartbeat_interval_s, "s"),
        ("board lost after (CAN, no board frame)", can.HEARTBEAT_TIMEOUT_S, "s"),
        ("lease", board.DEFAULT_LEASE_S, "s"),
        ("planner keep-alive after", streaming.KEEPALIVE_S, "s"),
        ("ack timeout", streaming.DEFAULT_ACK_TIMEOUT_S, "s"),
        ("resends in a row before giving up", streaming.DEFAULT_RESEND_LIMIT, ""),
        ("board timeout", streaming.DEFAULT_BOARD_TIMEOUT_S, "s"),
        ("planner rebinds after its board is silent", driver.BOARD_SILENT_S, "s"),
        ("a board listens for another before it serves", serve.CLAIM_WAIT_S, "s"),
        ("queued batches under one ack, at most (state file)", serve.BACKLOG_S, "s"),
        ("window", streaming.DEFAULT_WINDOW, "steps"),
        ("batch", streaming.DEFAULT_BATCH, "steps"),
        ("paced ack interval", cfg.ack_interval_s, "s"),
        ("telemetry interval", cfg.telemetry_interval_s, "s"),
        ("longest move", board.MAX_DS_MM, "mm"),
        ("largest turn", canframes.MAX_THETA, "°"),
        ("steps per BATCH frame", canframes.MAX_BATCH, "steps"),
        ("partial batch given up after", can.PARTIAL_TIMEOUT, "s"),
        ("no run", board.NO_RUN, "run id"),
    ]
    return [[name, _num(value), unit] for name, value, unit in table]


def state_file() -> Rows:
    """The board state file's fields: offset, bytes, type, name."""
    names = ["magic", "crc32", "run", "last", "x", "y", "alpha", "time", "board_id", "plan",
             "flags"]  # fmt: skip
    types = {"4s": "bytes", "I": "u32", "Q": "u64", "q": "i64", "d": "f64"}
    codes = re.findall(r"\d+s|[A-Za-z]", RECORD.format.lstrip("<"))
    rows, offset = [], 0
    for name, code in zip(names, codes, strict=True):
        size = struct.calcsize("<" + code)
        rows.append([str(offset), str(size), types[code], name])
        offset += size
    assert offset == RECORD.size
    return rows


TABLES: Final[dict[str, tuple[Callable[[], Rows], list[str]]]] = {
    "frames": (frames, ["frame", "id (node 0)", "sent by", "bytes", "what it says"]),
    "signals": (signals, ["frame", "signal", "bits", "type", "scale", "unit", "range"]),
    "values": (values, ["signal", "raw", "name"]),
    "messages": (message_fields, ["message", "msgpack tag", "fields, in order"]),
    "zenoh-keys": (zenoh_keys, ["key", "put by", "carries"]),
    "constants": (constants, ["what", "value", "unit"]),
    "state-file": (state_file, ["offset", "bytes", "type", "field"]),
}


def render(name: str) -> str:
    """The markdown of table ``name``, as the document should hold it."""
    make, header = TABLES[name]
    lines = [f"<!-- table: {name} -->", "| " + " | ".join(header) + " |"]
    lines.append("|" + "|".join("---" for _ in header) + "|")
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in make()]
    return "\n".join(lines)


def _cell(text: str) -> str:
    """A table cell: keys in backticks, ``|`` escaped."""
    if re.fullmatch(r"[\w./<>-]+", text) and "/" in text:
        return f"`{text}`"
    return text.replace("|", "\\|")


def doc_tables(text: str) -> dict[str, Rows]:
    """The marked tables of a markdown text: name -> rows (header and rule dropped)."""
    tables: dict[str, Rows] = {}
    lines = text.splitlines()
    for i, line in enumerate(lines):
        found = _MARK.match(line.strip())
        if found is None:
            continue
        rows = []
        for row in lines[i + 1 :]:
            if not row.startswith("|"):
                break
            cells = re.split(r"(?<!\\)\|", row.strip()[1:-1])
            rows.append([c.strip().strip("`").replace("\\|", "|") for c in cells])
        key = found["name"] if found["what"] == "table" else f"codes: {found['name']}"
        assert key not in tables, f"table {key} twice"
        tables[key] = rows[2:]
    return tables


@pytest.fixture(scope="module")
def document() -> dict[str, Rows]:
    return doc_tables(DOC.read_text(encoding="utf-8"))


@pytest.mark.parametrize("name", list(TABLES))
def test_the_documents_table_is_the_codes(name: str, document: dict[str, Rows]) -> None:
    assert name in document, f"docs/protocol.md has no table {name}; it should be:\n{render(name)}"
    want = [[c.strip("`") for c in row] for row in TABLES[name][0]()]
    assert document[name] == want, f"docs/protocol.md's table {name} should be:\n{render(name)}"


#: Hand-written tables whose first column must name exactly these, in this order.
CODES: Final[dict[str, Callable[[], list[str]]]] = {
    "reject": lambda: [c.value for c in RejectCode],
    "message": lambda: [m[0] for m in message_fields() if m[1]],
    "check": lambda: [name for name, _ in CHECKS],
    "example": lambda: [
        "`Sync(R, −1, start pose, plan=F)`",
        "`Steps(R, [0 start, 1 rotate, 2 move, …, 63])`",
        "`Steps(R, [64..127])` — lost on the wire",
        "`Steps(R, [128..191])`",
        "`Steps(R, [64..127])`, `Steps(R, [128..191])` (go-back-N)",
        "`Steps(R, [192..199])`",
        "`Steps(R, [])` (end of run)",
    ],
}


@pytest.mark.parametrize("name", list(CODES))
def test_the_documents_list_of_codes_is_the_codes(name: str, document: dict[str, Rows]) -> None:
    assert f"codes: {name}" in document
    got = [row[0].replace("`", "") for row in document[f"codes: {name}"]]
    assert got == [code.replace("`", "") for code in CODES[name]()]


def test_the_frames_of_each_message_are_the_encoders(document: dict[str, Rows]) -> None:
    """The frames each row names are those FrameEncoder sends for the message, in order."""
    samples: dict[str, wire.Message] = {
        "Steps": sample_steps(1, 0, 3),
        "Sync": wire.Sync(1, 2, 0.0, 0.0, 0.0, plan=5, resume=True),
        "Stop": wire.Stop(1),
        "Ack": wire.Ack(1, 2, 0.0, 0.0, 0.0, board=3),
        "Telemetry": wire.Telemetry(
            1, 2, 0.0, 0.0, 0.0, 0.0, 1, [1.0, 2.0, 3.0, 4.0], Status.MOVING, 0.5, 3
        ),
        "Reject": wire.Reject(1, 2, RejectCode.GAP, "", 3),
        "Heartbeat": wire.Heartbeat(Role.BOARD, Status.IDLE, 1, 2, 3, 4),
        "RunInfo": wire.RunInfo(1, 5, '{"events": 3}'),
    }
    names = {m.frame_id: m.name for m in load_database().messages}
    for message, frames_text in document["codes: message"]:
        sent = [names[i] for i, _ in canframes.FrameEncoder(0).encode(samples[message])]
        said = re.findall(r"\b[A-Z][A-Z_]{2,}\b", frames_text)
        assert set(said) == set(sent), message
        if message != "Steps":  # Steps says "one STEP per step", its pose after the start
            assert list(dict.fromkeys(said)) == list(dict.fromkeys(sent)), message


def test_the_example_run_is_what_the_board_answers(document: dict[str, Rows]) -> None:
    """The answers of the example run, read from the document, are the virtual board's."""
    run, plan = 0x5EED, 0xF1
    steps = conformance.probe_steps(conformance.Settings(), 0, 199)
    sent: list[list[wire.Message]] = [
        [wire.Sync(run, -1, 0.0, 0.0, 0.0, plan=plan)],
        [wire.Steps(run, steps[0:64])],
        [],  # lost
        [wire.Steps(run, steps[128:192])],
        [wire.Steps(run, steps[64:128]), wire.Steps(run, steps[128:192])],
        [wire.Steps(run, steps[192:200])],
        [wire.Steps(run, [])],
    ]
    rows = document["codes: example"]
    assert len(rows) == len(sent)
    answer = re.compile(r"(Ack|Reject)\(R, (−?\d+)(?:, ([a-z-]+)\))?")
    with (
        LoopbackTransport("example", "board", channel="doc") as board_end,
        LoopbackTransport("example", "planner", channel="doc") as planner,
    ):
        board_core = board.BoardCore(board_end)
        for (_, says), messages in zip(rows, sent, strict=True):
            for msg in messages:
                board_core.handle(msg)
            heard: list[tuple[str, int, str | None]] = []
            while (got := planner.recv(0.0)) is not None:
                if isinstance(got, wire.Ack):
                    heard.append(("Ack", got.seq, None))
                elif isinstance(got, wire.Reject):
                    heard.append(("Reject", got.seq, str(got.code)))
            said = [(k, int(seq.replace("−", "-")), code) for k, seq, code in answer.findall(says)]
            said = [(k, seq, code or None) for k, seq, code in said]
            assert heard == said, says
        assert board_core.last_seq == 199
        assert board_core.holder == NO_RUN  # released


def test_the_value_tables_are_the_protocols_enums() -> None:
    got: dict[str, dict[int, str]] = {}
    for signal, raw, name in values():
        got.setdefault(signal, {})[int(raw)] = name
    assert got["STEP.kind"] == {int(k): k.name.lower() for k in StepKind}
    assert got["STEP.direction"] == {int(d): d.name.lower() for d in Direction}
    assert got["REJECT.code"] == can_values(RejectCode)
    assert got["HEARTBEAT.status"] == can_values(Status)
    assert got["BOARD_HEADING.status"] == can_values(Status)
    assert got["HEARTBEAT.role"] == can_values(Role)


def test_the_conformance_kits_numbers_are_the_boards_and_the_planners() -> None:
    assert board.BoardConfig().heartbeat_interval_s == conformance.HEARTBEAT_PERIOD_S
    assert conformance.HEARTBEAT_LOST_S == can.HEARTBEAT_TIMEOUT_S


def test_the_documents_numbers_in_prose_are_the_codes() -> None:
    text = " ".join(DOC.read_text(encoding="utf-8").split())
    assert f"one record of {RECORD.size} bytes" in text
    assert f"CRC-32 of bytes 8..{RECORD.size - 1}" in text
    assert f"`magic` is `{MAGIC.decode()}`" in text
    assert f"mask `0x{canframes.FRAME_ID_MASK:03X}`" in text
    assert f"node`, 0..{canframes.MAX_NODE}" in text
    heartbeat = load_database().get_message_by_name("HEARTBEAT")
    longest = int(heartbeat.get_signal_by_name("seq").maximum or 0) + 1
    assert f"on CAN a run has at most {longest:,} steps" in text


def test_a_table_that_differs_is_caught() -> None:
    text = "\n".join(render(name) for name in TABLES).replace("0x200", "0x201")
    parsed = doc_tables(text)
    assert parsed["frames"] != frames()
    assert parsed["signals"] == [[c.strip("`") for c in row] for row in signals()]


def rewrite(text: str) -> str:
    """``text`` with every marked table replaced by the code's."""
    lines, out, skipping = text.splitlines(), [], False
    for line in lines:
        if skipping and line.startswith("|"):
            continue
        skipping = False
        found = _MARK.match(line.strip())
        if found is not None and found["what"] == "table" and found["name"] in TABLES:
            out.append(render(found["name"]))
            skipping = True
        else:
            out.append(line)
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:  # regenerate the tables of docs/protocol.md in place
        DOC.write_text(rewrite(DOC.read_text(encoding="utf-8")), encoding="utf-8")
    else:
        for table in TABLES:
            sys.stdout.write(render(table) + "\n\n")
