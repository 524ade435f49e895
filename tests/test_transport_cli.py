"""Bad transport options on the command line: one clear line, exit code 2, no traceback.

Over every command that talks to a bench (``board``, ``run``, ``router``, ``monitor``):
a zenoh config that is missing or not JSON5, endpoints that are not ``proto/host:port``,
a capture file of unknown format, a bit rate that is not a number, bench names with
``/`` or ``*``.  In-process through :func:`piezoviz.cli.main` (fast), and once per
command as a real ``python -m piezoviz`` process.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from piezoviz.cli import main

COMMANDS = ("board", "run", "router", "monitor")
BENCH_COMMANDS = ("board", "run", "monitor")  # the router has no bench, no CAN
#: name -> (arguments, what the message says, commands it applies to)
CASES: dict[str, tuple[list[str], str, tuple[str, ...]]] = {
    "config-missing": (["--zenoh-config", "{tmp}/missing.json5"], "no such zenoh config", COMMANDS),
    "config-not-json5": (
        ["--zenoh-config", "{tmp}/bad.json5"],
        "not a valid zenoh JSON5",
        COMMANDS,
    ),
    "listen-no-protocol": (["--listen", "127.0.0.1:7447"], "bad zenoh endpoint", COMMANDS),
    "listen-port-too-big": (["--listen", "tcp/127.0.0.1:99999"], "port 0..65535", COMMANDS),
    "connect-no-port": (["--connect", "tcp/localhost"], "needs HOST:PORT", COMMANDS),
    "connect-unknown-protocol": (["--connect", "http/127.0.0.1:80"], "protocol of", COMMANDS),
    "connect-empty-address": (["--connect", "tcp/"], "bad zenoh endpoint", COMMANDS),
    "can-log-suffix": (
        ["--can-log", "{tmp}/run.xyz"],
        "capture format",
        BENCH_COMMANDS,
    ),
    "can-bitrate-word": (["--can-bitrate", "fast"], "bit rate", BENCH_COMMANDS),
    "can-bitrate-zero": (["--can-bitrate", "0"], "bit rate", BENCH_COMMANDS),
    "can-send-timeout": (["--can-send-timeout", "-1"], "seconds", BENCH_COMMANDS),
    "bench-slash": (["--bench", "lab/1"], "bad bench name", BENCH_COMMANDS),
    "bench-star-in-name": (["--bench", "lab*"], "bad bench name", BENCH_COMMANDS),
    "bench-leading-dash": (["--bench=-x"], "bad bench name", BENCH_COMMANDS),
    "bench-every-not-monitor": (["--bench", "*"], "only a monitor", ("board", "run")),
}


def _cases() -> list[tuple[str, str]]:
    return [(cmd, name) for name, (_, _, cmds) in CASES.items() for cmd in cmds]


def _argv(command: str, name: str, tmp: Path) -> list[str]:
    (tmp / "bad.json5").write_text("{ mode: 'peer', listen: [ }")
    args = [a.format(tmp=tmp) for a in CASES[name][0]]
    extra = ["--save", str(tmp / "m.rrd")] if command == "monitor" else []
    return [command, *args, *extra]


@pytest.mark.parametrize(("command", "name"), _cases())
def test_a_bad_transport_option_is_one_line_and_exit_2(
    command: str, name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(_argv(command, name, tmp_path))
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert CASES[name][1] in lines[0]
    assert lines[0].startswith("piezoviz")
    assert "Traceback" not in out + err


def test_good_endpoints_pass() -> None:
    from piezoviz.options.transport import _endpoint

    for ok in ("tcp/127.0.0.1:7447", "tcp/[::1]:0", "udp/localhost:9000", "tcp/h:1#iface=lo",
               "unixsock-stream//tmp/zenoh.sock", "quic/127.0.0.1:7447?prio=1"):  # fmt: skip
        assert _endpoint(ok) == ok


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS)
def test_a_bad_endpoint_fails_a_real_process_with_one_line(command: str, tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "piezoviz", *_argv(command, "connect-no-port", tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "needs HOST:PORT" in done.stderr


# -- the default rendezvous ----------------------------------------------------------
def _endpoints(*argv: str) -> argparse.Namespace:
    """The zenoh endpoints the options resolve to (``zenoh_listen``, ``zenoh_connect``), and
    the wire settings (``wire``)."""
    from piezoviz.options.transport import add_transport_arguments, wire_from_args
    from piezoviz.wiring import ZenohWire

    parser = argparse.ArgumentParser()
    add_transport_arguments(parser)
    wire = wire_from_args(parser.parse_args(list(argv)))
    assert isinstance(wire.resolved, ZenohWire)
    listen, connect = list(wire.resolved.listen), list(wire.resolved.connect)
    return argparse.Namespace(zenoh_listen=listen, zenoh_connect=connect, wire=wire)


def transport_options(endpoints: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments the zenoh backend is opened with."""
    from piezoviz.wiring import backend_options

    return backend_options(endpoints.wire.resolved)[1]


def test_with_no_endpoint_a_peer_meets_the_others_at_the_rendezvous(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("PIEZOVIZ_RENDEZVOUS", raising=False)
    args = _endpoints()
    assert args.zenoh_connect == ["tcp/127.0.0.1:7447"]
    meet, own = args.zenoh_listen
    assert meet == "tcp/127.0.0.1:7447#exit_on_failure=false"  # the first peer takes it
    assert re.fullmatch(r"tcp/127\.0\.0\.1:\d+", own)
    assert own != "tcp/127.0.0.1:0"  # a port the ready line can name
    assert _endpoints("--mode", "client").zenoh_connect == ["tcp/127.0.0.1:7447"]
    assert _endpoints("--mode", "client").zenoh_listen == []
    monkeypatch.setenv("PIEZOVIZ_RENDEZVOUS", "tcp/127.0.0.1:7500")
    assert _endpoints().zenoh_connect == ["tcp/127.0.0.1:7500"]


def test_an_endpoint_given_replaces_the_rendezvous(tmp_path: Path) -> None:
    args = _endpoints("--connect", "tcp/127.0.0.1:9000")
    assert args.zenoh_connect == ["tcp/127.0.0.1:9000"]
    (own,) = args.zenoh_listen
    assert own.startswith("tcp/127.0.0.1:")
    assert own != "tcp/127.0.0.1:9000"
    args = _endpoints("--listen", "tcp/127.0.0.1:9001")
    assert (args.zenoh_listen, args.zenoh_connect) == (["tcp/127.0.0.1:9001"], [])
    config = tmp_path / "z.json5"
    config.write_text("{ mode: 'peer' }")
    options = transport_options(_endpoints("--zenoh-config", str(config)))
    assert (options["listen"], options["connect"]) == ((), ())  # the file says


def test_the_endpoints_are_resolved_once() -> None:
    args = _endpoints()
    first = list(args.zenoh_listen)
    assert list(transport_options(args)["listen"]) == first


def test_a_bad_rendezvous_variable_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("PIEZOVIZ_RENDEZVOUS", "localhost:7447")
    assert main(["stop", "--timeout", "0.1"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("piezoviz: $PIEZOVIZ_RENDEZVOUS: bad zenoh endpoint 'localhost:7447'")
