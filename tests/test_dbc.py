"""``piezoviz dbc``: the DBC with one bench's node in its frame ids.

The acceptance test captures a CAN run of bench ``lab7`` (``piezoviz run
--can-log``), writes ``piezoviz dbc --bench lab7`` and decodes the capture with
``python -m cantools decode`` and no mask: every frame decodes, and the steps,
batches, acks and poses it shows are the plan's.  The base DBC without a mask
decodes none of them (so the test depends on the ids).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import zlib
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
from cli_helpers import assert_usage_error
from transport_helpers import sample_steps

from piezoviz.cli import main
from piezoviz.dbc import base_dbc, node_dbc
from planner import ExplicitCurve, plan
from transports.canframes import FrameDecoder, FrameEncoder, load_database, node_of
from transports.messages import Ack, Heartbeat, Message, Reject, RunInfo, Stop, Sync, Telemetry
from transports.protocol import RejectCode, Role, Status

LAB7 = ["--curve", "x**2", "--x0", "-2", "--x-end", "2", "--alpha", "120", "--ds", "1",
        "--actuators", "3", "--direction", "1"]  # fmt: skip
#: ``(ts) channel ID#DATA R|T :: NAME(sig: value unit, ...)`` (cantools decode -s)
_LINE = re.compile(r"^\(\S+\) \S+ (?P<id>[0-9A-F]+)#[0-9A-F]* [RT] :: (?P<rest>.*)$")
_MSG = re.compile(r"^(?P<name>[A-Z_]+)\((?P<signals>.*)\)$")


def decode_with_cantools(dbc: Path, capture: Path) -> list[tuple[int, str]]:
    """``python -m cantools decode -s DBC < CAPTURE``: (frame id, decoded text) per frame."""
    with capture.open("rb") as stdin:
        out = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", "-s", str(dbc)],
            stdin=stdin,
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        ).stdout
    frames = []
    for line in out.splitlines():
        found = _LINE.match(line)
        assert found is not None, line
        frames.append((int(found["id"], 16), found["rest"]))
    return frames


def signals(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME(a: 1, b: ccw, c: 2.5 mm)`` → ("NAME", {"a": 1, "b": "ccw", "c": 2.5})."""
    found = _MSG.match(text)
    assert found is not None, text
    values: dict[str, Any] = {}
    for item in found["signals"].split(", "):
        name, _, value = item.partition(": ")
        word = value.split(" ")[0]
        try:
            values[name] = int(word)
        except ValueError:
            try:
                values[name] = float(word)
            except ValueError:
                values[name] = word
    return found["name"], values


@pytest.mark.slow
def test_a_capture_of_lab7_decodes_without_a_mask(tmp_path: Path) -> None:
    capture, dbc = tmp_path / "lab7.log", tmp_path / "lab7.dbc"
    argv = ["run", "--transport", "can", "--bench", "lab7", "--can-log", str(capture), *LAB7]
    assert main(argv) == 0
    assert main(["dbc", "--bench", "lab7", "--output", str(dbc)]) == 0
    node = node_of("lab7")
    assert node == 7

    frames = decode_with_cantools(dbc, capture)
    assert frames, "an empty capture"
    undecoded = [text for _, text in frames if text.startswith("Unknown frame id")]
    assert not undecoded
    assert {frame_id & 0x3F for frame_id, _ in frames} == {node}
    decoded = [signals(text) for _, text in frames]

    p = plan(ExplicitCurve("x**2", x0=-2, x_end=2), alpha_deg=120, ds=1, actuators=3, direction=1)
    steps = [v for name, v in decoded if name == "STEP"]
    assert [s["seq"] for s in steps] == list(range(len(p)))
    for event, step in zip(p, steps, strict=True):
        assert step["kind"] == event.kind
        assert step["direction"] == (event.direction or "none")
        assert step["actuator"] == event.actuator
        value = {"start": 0.0, "rotate": event.theta_deg, "move": event.ds}[event.kind]
        assert step["value"] == pytest.approx(value, abs=1e-9)
    batches = [v for name, v in decoded if name == "BATCH"]
    assert sum(b["count"] for b in batches) == len(p)
    assert batches[-1]["count"] == 0  # the planner releases the board after its last ack
    run_ids = {b["run"] for b in batches}
    assert len(run_ids) == 1
    acks = [v for name, v in decoded if name == "ACK"]
    assert acks
    assert acks[-1] == {"run": run_ids.pop(), "seq": len(p) - 1}
    start_pose = next(v for name, v in decoded if name == "PLAN_POSE")
    assert (start_pose["x"], start_pose["y"]) == (p[0].x, p[0].y)
    last_pose = [v for name, v in decoded if name == "BOARD_POSE"][-1]
    x, y, alpha = p.final_pose()
    assert math.hypot(last_pose["x"] - x, last_pose["y"] - y) < 1e-5
    last_heading = [v for name, v in decoded if name == "BOARD_HEADING"][-1]
    assert last_heading["alpha"] == pytest.approx(alpha, abs=1e-6)
    assert {v["role"] for name, v in decoded if name == "HEARTBEAT"} == {"board"}

    # The DBC of node 0 without a mask knows none of lab7's frames.
    base = tmp_path / "piezo.dbc"
    base.write_text(base_dbc(), encoding="utf-8")
    assert all(
        text.startswith("Unknown frame id") for _, text in decode_with_cantools(base, capture)
    )


def test_an_asc_capture_of_lab7_decodes_by_whole_ids(tmp_path: Path) -> None:
    """Vector's .asc, read by python-can, decoded by the node's DBC with no mask."""
    capture = tmp_path / "lab7.asc"
    argv = ["run", "--transport", "can", "--bench", "lab7", "--can-log", str(capture), *LAB7]
    assert main(argv) == 0
    db = cantools.database.load_string(node_dbc(7, "lab7"), database_format="dbc")
    assert isinstance(db, cantools.database.can.Database)
    with can.LogReader(str(capture)) as reader:
        frames = list(reader)
    names = [db.get_message_by_frame_id(f.arbitration_id).name for f in frames]
    assert names.count("STEP") == 19
    steps = [
        db.get_message_by_frame_id(f.arbitration_id).decode(bytes(f.data))
        for f, name in zip(frames, names, strict=True)
        if name == "STEP"
    ]
    assert [s["seq"] for s in steps if isinstance(s, dict)] == list(range(19))
    assert names[-2:] == ["BATCH", "BATCH_END"]  # the release
    # Each BATCH_END carries zlib's CRC-32 of its batch's payloads, BATCH's included.
    ends = [i for i, name in enumerate(names) if name == "BATCH_END"]
    begins = [i for i, name in enumerate(names) if name == "BATCH"]
    assert len(begins) == len(ends) > 1
    for begin, end in zip(begins, ends, strict=True):
        payloads = b"".join(bytes(f.data) for f in frames[begin:end])
        assert set(names[begin + 1 : end]) <= {"STEP", "PLAN_POSE", "PLAN_HEADING"}
        check = db.get_message_by_name("BATCH_END").decode(bytes(frames[end].data))
        assert isinstance(check, dict)
        assert check["crc"] == zlib.crc32(payloads)


@pytest.mark.parametrize("node", [0, 1, 7, 42, 63])
def test_node_dbc_decodes_every_frame_of_its_node_as_the_transport_does(node: int) -> None:
    ours = cantools.database.load_string(node_dbc(node), database_format="dbc")
    assert isinstance(ours, cantools.database.can.Database)
    base = load_database()
    assert sorted(m.frame_id for m in ours.messages) == sorted(
        m.frame_id | node for m in base.messages
    )
    messages: list[Message] = [
        sample_steps(0x1234, 0, 8),
        Sync(7, 41, 1.5, -2.25, 33.0, plan=0x0123_4567_89AB_CDEF, resume=True),
        Stop(7),
        Ack(7, 41, 1.5, -2.25, 33.0, board=0xBEEF),
        Telemetry(7, 41, 12.5, 1.5, -2.25, 33.0, 2, [0.0, 100.0, 0.0], Status.MOVING, 1.5, 0xBEEF),
        Reject(7, 42, RejectCode.GAP, "", board=0xBEEF),
        Heartbeat(Role.BOARD, Status.STOPPED, 7, 41, board=0xBEEF, plan=0x0123_4567_89AB_CDEF),
        RunInfo(7, 0x0123_4567_89AB_CDEF, '{"curve": "y = x**2", "events": 19}'),
    ]
    encoder, decoder = FrameEncoder(node), FrameDecoder(node)
    names = set()
    for msg in messages:
        for frame_id, data in encoder.encode(msg):
            assert frame_id & 0x3F == node
            mine = ours.get_message_by_frame_id(frame_id)
            names.add(mine.name)
            assert mine.name == base.get_message_by_frame_id(frame_id & 0x7C0).name
            assert mine.decode(data) == base.decode_message(frame_id & 0x7C0, data)
            decoder.feed(frame_id, data)
    assert names == {m.name for m in base.messages}
    assert decoder.rejected == 0


def test_only_the_ids_and_the_file_comment_differ_from_piezo_dbc() -> None:
    ids = re.compile(r"\b(BO_|CM_ BO_|CM_ SG_|VAL_) \d+")
    text = node_dbc(63, "rig63")
    base_lines, lines = base_dbc().splitlines(), text.splitlines()
    assert len(lines) == len(base_lines)
    different = [
        (a, b)
        for a, b in zip(base_lines, lines, strict=True)
        if ids.sub(r"\1 N", a) != ids.sub(r"\1 N", b)
    ]
    assert len(different) == 1  # the database comment, which names the node
    assert different[0][1].startswith('CM_ "')
    assert "node 63 (bench rig63)" in different[0][1]
    assert "BO_ 1983 HEARTBEAT" in text  # 0x780 | 63


def test_dbc_to_stdout_and_to_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dbc", "--can-node", "0x2a"]) == 0
    assert capsys.readouterr().out == node_dbc(42)
    out = tmp_path / "rig.dbc"
    assert main(["dbc", "--bench", "rig", "-o", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == node_dbc(node_of("rig"), "rig")
    assert f"node {node_of('rig')}" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["dbc"],
        ["dbc", "--bench", "a/b"],
        ["dbc", "--bench", "*"],
        ["dbc", "--can-node", "64"],
        ["dbc", "--can-node", "-1"],
        ["dbc", "--can-node", "seven"],
        ["dbc", "--bench", "lab7", "--can-node", "7"],
        ["dbc", "--can-node", "7", "--output", "/nonexistent-dir/x.dbc"],
    ],
    ids=" ".join,
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert_usage_error(argv, capsys)
