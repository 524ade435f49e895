"""A secure bench network: mutual TLS and the router's access control, made by `piezoviz certs`.

Certificates are made once per session (ECDSA keys: milliseconds).  Every test
starts its own `piezoviz router --zenoh-config router.json5` on a free
``tls/127.0.0.1`` port and points the other processes at it with ``--connect``.
Each refusal is observed where it happens: the router's ``--log-denials`` line
for what its access control dropped, the board's executed counts for what
reached (or did not reach) the robot, the client's one-line error for a TLS
handshake the router refused.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import re
import shutil
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from plan_helpers import fig4_plan, table1_plan
from process_helpers import PIEZOVIZ, Proc, check_exactly_once, spawn
from viz_helpers import ENV

from piezoviz.certs import (
    CertError,
    Issued,
    access_control,
    board_name,
    issue,
    load_ca,
    make_ca,
    monitor_name,
    planner_name,
    router_config,
    write_bench_network,
)
from piezoviz.denials import Denial, ParseState, parse
from piezoviz.flow import plan_steps
from piezoviz.ports import free_port
from transports import tls
from transports.base import TransportError
from transports.codec import MessageCodec
from transports.messages import Ack, Steps
from transports.protocol import Role
from transports.zenoh import build_config, encoding

pytestmark = pytest.mark.slow

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "secure"
N = len(table1_plan())
__all__ = ["spawn"]  # the fixture: processes killed when a test ends


@dataclass(frozen=True)
class Network:
    directory: Path

    def config(self, name: str) -> Path:
        return self.directory / f"{name}.json5"


@pytest.fixture(scope="session")
def network(tmp_path_factory: pytest.TempPathFactory) -> Network:
    """Benches A and B, made as the README says: `piezoviz certs`."""
    directory = tmp_path_factory.mktemp("secure")
    done = subprocess.run(
        [*PIEZOVIZ, "certs", "--out", str(directory), "--bench", "A", "--bench", "B"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "benches A, B; the router: piezoviz router --zenoh-config" in done.stdout
    return Network(directory)


def start_router(
    spawn: Callable[[list[str]], Proc], config: Path, *, log_denials: bool = True
) -> tuple[Proc, str]:
    endpoint = f"tls/127.0.0.1:{free_port()}"
    flags = ["--log-denials"] if log_denials else []
    router = spawn(
        [*PIEZOVIZ, "router", "--zenoh-config", str(config), "--listen", endpoint, *flags]
    )
    router.wait_for_line("router listening on tls/")
    return router, endpoint


def as_client(network: Network, name: str, endpoint: str, bench: str = "A") -> list[str]:
    return ["--bench", bench, "--zenoh-config", str(network.config(name)), "--connect", endpoint]


def run_planner(args: list[str], timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*PIEZOVIZ, "run", "--board", "external", "--board-timeout", "10", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV,
        check=False,
    )


def session(network: Network, name: str, endpoint: str) -> zenoh.Session:
    """A raw zenoh session with ``name``'s certificate: a client that skips piezoviz's checks."""
    return zenoh.open(build_config(network.config(name), connect=[endpoint]))


def put_steps(s: zenoh.Session, bench: str, run: int, count: int = 3) -> None:
    """Put valid step commands on ``piezo/<bench>/step``, as a hostile client would."""
    msg = Steps(run, plan_steps(table1_plan())[:count])
    s.put(f"piezo/{bench}/step", MessageCodec().encode(msg), encoding=encoding())


def executed(board_out: str) -> dict[str, int]:
    """The board's summary: run id -> steps executed."""
    return {run: int(n) for run, n in re.findall(r"run (\S+): (\d+) executed", board_out)}


# -- the bench through the secure router -------------------------------------------------------


def test_planner_board_and_monitor_of_a_bench_run_through_the_secure_router(
    network: Network, spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    router, endpoint = start_router(spawn, network.config("router"))
    rrd = tmp_path / "monitor.rrd"
    every = as_client(network, "monitor", endpoint, bench="*")
    monitor = spawn([*PIEZOVIZ, "monitor", *every, "--save", str(rrd)])
    monitor.wait_for_line("monitoring bench '[*]'")
    board = spawn([*PIEZOVIZ, "board", *as_client(network, board_name("A"), endpoint)])
    config = network.config(board_name("A"))
    ready = f"board A ready on zenoh: client, config {config}, connecting to {endpoint}\n"
    assert board.wait_for_line("ready") == ready
    run = run_planner(as_client(network, planner_name("A"), endpoint))
    code, board_out, board_err = board.stop()
    assert code == 0, board_err
    check_exactly_once(run, board_out, N)
    code, monitor_out, monitor_err = monitor.stop()
    assert code == 0, monitor_err
    assert f"bench A: 1 run(s), {N} steps and {N} acks recorded" in monitor_out
    # Nothing of the legitimate run was refused, and the router stops cleanly.
    code, router_out, router_err = router.stop()
    assert code == 0, router_err
    assert "refused" not in router_out, router_out
    assert router_err == "router stopped\n"  # no zenoh log line on the terminal


def test_a_secure_router_killed_mid_run_comes_back_and_the_run_completes_once(
    network: Network, spawn: Callable[[list[str]], Proc]
) -> None:
    """kill -9 of the router: board and planner re-connect over TLS, with their certificates."""
    router, endpoint = start_router(spawn, network.config("router"))
    board = spawn(
        [*PIEZOVIZ, "board", *as_client(network, board_name("A"), endpoint), "--speed", "90", "20"]
    )
    board.wait_for_line("ready")
    acks = threading.Event()

    def on_ack(sample: zenoh.Sample) -> None:  # an Ack of a step, not a board's heartbeat
        if isinstance(MessageCodec().decode(sample.payload.to_bytes()), Ack):
            acks.set()

    with (
        session(network, "monitor", endpoint) as watcher,
        watcher.declare_subscriber("piezo/A/ack", on_ack),
    ):
        planner = spawn(
            [
                *PIEZOVIZ,
                "run",
                "--board",
                "external",
                "--board-timeout",
                "20",
                "--ds",
                "0.1",
                *as_client(network, planner_name("A"), endpoint),
            ]
        )
        assert acks.wait(30), "no ack before the kill"
    router.popen.kill()
    router.finish()
    planner.wait_for_line("board lost", stream="stderr", timeout=30)
    again = spawn(
        [*PIEZOVIZ, "router", "--zenoh-config", str(network.config("router")), "--listen", endpoint]
    )
    again.wait_for_line("router listening")
    code, out, err = planner.finish(120)
    assert code == 0, err
    n = len(fig4_plan())  # Table 1's parabola with Δs 0.1
    assert f"{n}/{n} events acknowledged" in out
    _, board_out, _ = board.stop()
    assert list(executed(board_out).values()) == [n], board_out


def test_a_monitor_records_but_its_steps_reach_no_board(
    network: Network, spawn: Callable[[list[str]], Proc]
) -> None:
    router, endpoint = start_router(spawn, network.config("router"))
    board = spawn([*PIEZOVIZ, "board", *as_client(network, board_name("A"), endpoint)])
    board.wait_for_line("ready")
    heard: list[Ack] = []
    got_ack = threading.Event()

    def on_ack(sample: zenoh.Sample) -> None:
        msg = MessageCodec().decode(sample.payload.to_bytes())
        if isinstance(msg, Ack):
            heard.append(msg)
            got_ack.set()

    with (
        session(network, "monitor", endpoint) as monitor,
        monitor.declare_subscriber("piezo/A/ack", on_ack),
    ):
        put_steps(monitor, "A", run=0x0BAD)
        router.wait_for_line(r"refused: Put \(ingress\) on piezo/A/step from monitor")
        # The control: the same put with bench A's planner certificate does move the
        # robot, and the monitor hears its ack (it may listen to everything).
        with session(network, planner_name("A"), endpoint) as planner:
            put_steps(planner, "A", run=0x0600D)
            assert got_ack.wait(20), "the planner's steps were not acknowledged"
    code, board_out, _ = board.stop()
    assert code == 0
    assert executed(board_out) == {"0x0000600d": 3}, board_out
    assert {a.run for a in heard} == {0x600D}


def test_the_lab_certificate_stops_a_bench_but_moves_no_robot(
    network: Network, spawn: Callable[[list[str]], Proc]
) -> None:
    """`piezoviz lab` with the lab certificate hears bench A and stops its board; the same
    certificate's steps and run announcements are dropped by the router."""
    import urllib.request

    router, endpoint = start_router(spawn, network.config("router"))
    board = spawn([*PIEZOVIZ, "board", *as_client(network, board_name("A"), endpoint)])
    board.wait_for_line("ready")
    lab = spawn([*PIEZOVIZ, "lab", "--zenoh-config", str(network.config("lab")), "--connect",
                 endpoint, "--no-views"])  # fmt: skip
    url = lab.wait_for_line("^lab page: ").split()[-1]

    def benches() -> list[str]:
        with urllib.request.urlopen(url + "api/benches", timeout=10) as got:
            return [r["bench"] for r in json.loads(got.read())["rows"]]

    deadline = time.monotonic() + 20
    while benches() != ["A"]:
        assert time.monotonic() < deadline, "the lab does not hear bench A"
        time.sleep(0.05)
    stop = urllib.request.Request(
        url + "api/stop/A", method="POST", headers={"X-Piezoviz-Lab": "stop"}
    )
    with urllib.request.urlopen(stop, timeout=30) as got:
        answer = json.loads(got.read())
    assert answer["ok"] is True, answer
    assert answer["text"].startswith("stopped: board 0x"), answer
    with session(network, "lab", endpoint) as poser:
        put_steps(poser, "A", run=0x1AB)
        router.wait_for_line(r"refused: Put \(ingress\) on piezo/A/step from lab")
    code, board_out, _ = board.stop()
    assert code == 0
    assert executed(board_out) == {}, board_out
    assert "stopped at step -1: a Stop" in board_out


def test_a_monitor_asks_its_benchs_planner_for_a_runs_announcement_and_no_other(
    network: Network, spawn: Callable[[list[str]], Proc]
) -> None:
    """A monitor that heard a run without its announcement asks the run's planner for it
    through the router: bench A's monitor is answered; bench B's may not ask bench A."""
    from piezoviz.runinfo import run_info
    from transports.messages import RunInfo
    from transports.zenoh import ZenohTransport

    router, endpoint = start_router(spawn, network.config("router"))
    info = run_info(table1_plan(), 0x0A11)

    def client(name: str, bench: str, role: Role) -> ZenohTransport:
        config = network.config(name)
        return ZenohTransport(bench, role, config_file=config, connect=[endpoint])

    with client(planner_name("A"), "A", Role.PLANNER) as planner:
        planner.send(info)  # before any monitor: nobody hears it
        with (
            client(monitor_name("A"), "A", Role.MONITOR) as ours,
            client(monitor_name("B"), "B", Role.MONITOR) as theirs,
        ):
            deadline = time.monotonic() + 20
            got = None
            while got is None:  # the planner's queryable reaches the router in a moment
                assert time.monotonic() < deadline, "bench A's monitor got no answer"
                assert ours.ask_announcement("A", info.run)
                got = ours.recv_from(0.2)
            assert got == ("A", info)
            assert theirs.ask_announcement("A", info.run)
            router.wait_for_line(r"refused: Query \(ingress\) on piezo/A/run from monitor\.B")
            assert not isinstance(theirs.recv(0.5), RunInfo)


def test_bench_b_planner_and_bench_a_board_cannot_command_bench_a(
    network: Network, spawn: Callable[[list[str]], Proc]
) -> None:
    router, endpoint = start_router(spawn, network.config("router"))
    board = spawn([*PIEZOVIZ, "board", *as_client(network, board_name("A"), endpoint)])
    board.wait_for_line("ready")
    with session(network, planner_name("B"), endpoint) as other_planner:
        put_steps(other_planner, "A", run=0xB)
        router.wait_for_line(r"refused: Put \(ingress\) on piezo/A/step from planner\.B")
    # A board certificate posing as a planner, on its own bench.
    with session(network, board_name("A"), endpoint) as poser:
        put_steps(poser, "A", run=0xA)
        router.wait_for_line(r"refused: Put \(ingress\) on piezo/A/step from board\.A")
    # The real planner still runs the whole path, and nothing else was executed.
    run = run_planner(as_client(network, planner_name("A"), endpoint))
    code, board_out, _ = board.stop()
    assert code == 0
    check_exactly_once(run, board_out, N)


def test_another_bench_board_cannot_pose_as_bench_a_board(
    network: Network, spawn: Callable[[list[str]], Proc]
) -> None:
    router, endpoint = start_router(spawn, network.config("router"))
    with session(network, board_name("B"), endpoint) as poser:
        token = poser.liveliness().declare_token("piezo/A/board")
        router.wait_for_line(
            r"refused: Liveliness Token \(ingress\) on piezo/A/board from board\.B"
        )
        ack = MessageCodec().encode(Ack(0xA, 0, 0.0, 0.0, 0.0))
        poser.put("piezo/A/ack", ack, encoding=encoding())
        router.wait_for_line(r"refused: Put \(ingress\) on piezo/A/ack from board\.B")
        # bench A's planner never sees a board: it gives up after its board timeout
        planner = as_client(network, planner_name("A"), endpoint)
        done = run_planner([*planner, "--board-timeout", "1"])
        token.undeclare()  # type: ignore[no-untyped-call]
    assert done.returncode == 1, done.stderr
    assert "no board on bench 'A'" in done.stderr


def test_a_bench_monitor_hears_its_bench_only(
    network: Network, spawn: Callable[[list[str]], Proc]
) -> None:
    router, endpoint = start_router(spawn, network.config("router"))
    board = spawn([*PIEZOVIZ, "board", *as_client(network, board_name("B"), endpoint, "B")])
    board.wait_for_line("ready")
    heard: list[str] = []
    with (
        session(network, monitor_name("A"), endpoint) as watcher,
        watcher.declare_subscriber("piezo/B/ack", lambda s: heard.append(str(s.key_expr))),
    ):
        router.wait_for_line(
            r"refused: Declare Subscriber \(ingress\) on piezo/B/ack from monitor\.A"
        )
        # bench B's planner runs; its acks never reach bench A's monitor
        run = run_planner(as_client(network, planner_name("B"), endpoint, "B"))
    assert run.returncode == 0, run.stderr
    assert heard == []


def test_the_commands_refuse_a_certificate_of_another_role_or_bench_at_once(
    network: Network, spawn: Callable[[list[str]], Proc]
) -> None:
    router, endpoint = start_router(spawn, network.config("router"))
    wrong = {
        "run": (planner_name("B"), "is bench B's planner (planner.B): the router refuses it"),
        "board": (planner_name("A"), "is a planner's (planner.A)"),
    }
    for command, (name, said) in wrong.items():
        argv = [*PIEZOVIZ, command, *as_client(network, name, endpoint)]
        if command == "run":
            argv += ["--board", "external"]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
        assert done.returncode == 1, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1, done.stderr
        assert said in lines[0]
        assert str(network.config(name).with_suffix(".pem")) in lines[0]
    router.stop()


# -- what fails, said in one line -------------------------------------------------------------


def one_line(done: subprocess.CompletedProcess[str], code: int) -> str:
    assert done.returncode == code, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert "zenoh::" not in done.stderr  # no Rust log lines
    assert "WARN" not in done.stderr
    return lines[0]


def test_a_client_without_a_certificate_cannot_connect(
    network: Network, spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    _, endpoint = start_router(spawn, network.config("router"))
    board = spawn([*PIEZOVIZ, "board", *as_client(network, board_name("A"), endpoint)])
    board.wait_for_line("ready")
    plain = ["--bench", "A", "--mode", "client", "--connect", endpoint]
    line = one_line(run_planner(plain), 1)
    assert f"the router at {endpoint} presented a certificate that the CA of this system" in line
    # the bench network's CA, but no certificate of its own
    ca_only = tmp_path / "ca-only.json5"
    tls_section = {"root_ca_certificate": str(network.directory / "ca.pem")}
    ca_only.write_text(json.dumps({"mode": "client", "transport": {"link": {"tls": tls_section}}}))
    line = one_line(run_planner([*plain, "--zenoh-config", str(ca_only)]), 1)
    assert f"the router at {endpoint} requires a client certificate (mutual TLS)" in line
    # plain TCP to the TLS port: no zenoh session either, and the line says it is TLS
    tcp = endpoint.replace("tls/", "tcp/")
    line = one_line(run_planner(["--bench", "A", "--mode", "client", "--connect", tcp]), 1)
    assert line == (
        f"piezoviz: transport error: cannot connect: {tcp} answers in TLS: it is a TLS "
        f"endpoint; connect to {endpoint} with a TLS config (--zenoh-config: `piezoviz certs` "
        "writes them)"
    )
    # a peer opens its session whatever its endpoints: no board is heard, and the line says why
    peer = ["--bench", "A", "--connect", tcp, "--board-timeout", "1"]
    done = run_planner(peer)
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines()[-1] == (
        f"piezoviz: no board on bench 'A' within 1 s (0/{N} events acknowledged); {tcp} "
        f"answers in TLS: it is a TLS endpoint; connect to {endpoint} with a TLS config "
        "(--zenoh-config: `piezoviz certs` writes them)"
    )
    # raw zenoh, no piezoviz in between: refused as well
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    with pytest.raises(zenoh.ZError):
        zenoh.open(config)
    _, board_out, _ = board.stop()
    assert executed(board_out) == {}, board_out


def test_a_tls_server_is_told_from_a_plain_tcp_one_by_its_answer_to_a_hello(
    network: Network,
) -> None:
    import socket
    import ssl

    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    context.load_cert_chain(network.directory / "router.pem", network.directory / "router.key")
    plain = socket.create_server(("127.0.0.1", 0))
    secure = socket.create_server(("127.0.0.1", 0))
    served = threading.Event()

    def serve_one(server: socket.socket, wrap: bool) -> None:
        server.settimeout(10)  # a probe that never comes ends the thread too
        try:
            conn, _ = server.accept()
        except TimeoutError:
            return
        with conn:
            if wrap:  # answers the hello (our probe does not finish the handshake)
                with contextlib.suppress(OSError), context.wrap_socket(conn, server_side=True):
                    pass
            else:  # reads and says nothing, as a zenoh TCP link waiting for its batch
                conn.recv(1024)
                served.wait(5)

    threads = [
        threading.Thread(target=serve_one, args=(plain, False), daemon=True),
        threading.Thread(target=serve_one, args=(secure, True), daemon=True),
    ]
    for t in threads:
        t.start()
    try:
        assert tls.speaks_tls("127.0.0.1", secure.getsockname()[1])
        assert not tls.speaks_tls("127.0.0.1", plain.getsockname()[1])
    finally:
        served.set()
        for t in threads:
            t.join(10)
        plain.close()
        secure.close()
    closed = free_port()
    assert not tls.speaks_tls("127.0.0.1", closed)  # nothing listens: not TLS either


def copy_network(network: Network, tmp_path: Path) -> Network:
    shutil.copytree(network.directory, tmp_path / "net")
    return Network(tmp_path / "net")


def test_a_missing_certificate_is_named_before_the_wire_opens(
    network: Network, tmp_path: Path
) -> None:
    copy = copy_network(network, tmp_path)
    (copy.directory / "planner.A.pem").unlink()
    line = one_line(
        run_planner(["--bench", "A", "--zenoh-config", str(copy.config("planner.A"))]), 2
    )
    assert "no such certificate file" in line
    assert str(copy.directory / "planner.A.pem") in line
    assert "transport/link/tls/connect_certificate" in line


def refused_by_router(
    network: Network, spawn: Callable[[list[str]], Proc], config_file: Path
) -> str:
    """Why the secure router refuses a raw zenoh client of ``config_file`` (no piezoviz checks)."""
    _, endpoint = start_router(spawn, network.config("router"))
    config = zenoh.Config.from_file(str(config_file))
    tls.resolve_paths(config, config_file.parent)
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    with pytest.raises(zenoh.ZError):
        zenoh.open(config)
    why = tls.explain_connect_failure(config)
    assert why is not None
    return why


def test_an_expired_certificate_is_named_and_the_router_refuses_it(
    network: Network, spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    copy = copy_network(network, tmp_path)
    ca = Issued("ca", copy.directory / "ca.pem", copy.directory / "ca.key")
    long_ago = dt.datetime.now(dt.UTC) - dt.timedelta(days=30)
    issue(ca, copy.directory, planner_name("A"), days=1, not_before=long_ago)
    line = one_line(
        run_planner(["--bench", "A", "--zenoh-config", str(copy.config("planner.A"))]), 2
    )
    assert f"certificate {copy.directory / 'planner.A.pem'} (planner.A) expired on" in line
    # past piezoviz's check, the router itself refuses it in the TLS handshake
    why = refused_by_router(network, spawn, copy.config("planner.A"))
    assert "refused the certificate" in why
    assert "expired" in why


def test_a_router_certificate_for_another_host_is_refused_by_its_clients(
    network: Network, spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    copy = copy_network(network, tmp_path)
    ca = Issued("ca", copy.directory / "ca.pem", copy.directory / "ca.key")
    issue(ca, copy.directory, "router", hosts=["bench-router.example"])
    _, endpoint = start_router(spawn, copy.config("router"))
    line = one_line(run_planner(as_client(network, planner_name("A"), endpoint)), 1)
    assert f"the router at {endpoint} presented a certificate for another host" in line
    assert "127.0.0.1" in line


def test_a_certificate_of_another_ca_is_named_and_refused_by_the_router(
    network: Network, spawn: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    stranger = tmp_path / "stranger"
    stranger.mkdir()
    issue(make_ca(stranger), stranger, planner_name("A"))
    copy = copy_network(network, tmp_path)
    for suffix in (".pem", ".key"):
        shutil.copy(stranger / f"planner.A{suffix}", copy.directory / f"planner.A{suffix}")
    line = one_line(
        run_planner(["--bench", "A", "--zenoh-config", str(copy.config("planner.A"))]), 2
    )
    assert "is not signed by the CA" in line
    why = refused_by_router(network, spawn, copy.config("planner.A"))
    assert "refused the certificate" in why


def test_a_key_that_is_not_the_certificates_is_named(network: Network, tmp_path: Path) -> None:
    copy = copy_network(network, tmp_path)
    shutil.copy(copy.directory / "board.A.key", copy.directory / "planner.A.key")
    with pytest.raises(TransportError, match=r"planner\.A\.key is not the key of certificate"):
        build_config(copy.config("planner.A"))


def test_every_bad_tls_file_is_one_line_naming_it(network: Network, tmp_path: Path) -> None:
    copy = copy_network(network, tmp_path)
    ca = Issued("ca", copy.directory / "ca.pem", copy.directory / "ca.key")
    config = copy.config(planner_name("A"))
    later = dt.datetime.now(dt.UTC) + dt.timedelta(days=3)
    issue(ca, copy.directory, planner_name("A"), not_before=later)
    with pytest.raises(TransportError, match=r"planner\.A\.pem \(planner\.A\) is not valid before"):
        build_config(config)
    (copy.directory / "planner.A.pem").write_text("not a certificate")
    with pytest.raises(TransportError, match=r"planner\.A\.pem is not a PEM certificate"):
        build_config(config)
    (copy.directory / "planner.A.key").unlink()
    issue(ca, copy.directory, planner_name("A"))
    (copy.directory / "planner.A.key").write_text("junk")
    with pytest.raises(TransportError, match=r"planner\.A\.key is not an unencrypted PEM"):
        build_config(config)
    text = config.read_text().replace('"connect_private_key": "planner.A.key",', "")
    config.write_text(text)
    with pytest.raises(TransportError, match="connect_certificate is set but connect_private_key"):
        build_config(config)


def test_a_chain_through_an_intermediate_ca_is_left_to_the_router(
    network: Network, tmp_path: Path
) -> None:
    """A leaf signed by an intermediate CA, with the intermediate in its file, passes the check."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    copy = copy_network(network, tmp_path)
    root = Issued("ca", copy.directory / "ca.pem", copy.directory / "ca.key")
    root_cert, root_key = load_ca(root)
    now = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=1)

    def signed(name: str, key: Any, issuer: Any, issuer_key: Any, *, ca: bool) -> Any:
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
        builder = (
            x509.CertificateBuilder()
            .subject_name(subject)
            .issuer_name(issuer)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(now + dt.timedelta(days=1))
            .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
        )
        return builder.sign(issuer_key, hashes.SHA256())

    middle_key, leaf_key = (
        ec.generate_private_key(ec.SECP256R1()),
        ec.generate_private_key(ec.SECP256R1()),
    )
    middle = signed("lab intermediate", middle_key, root_cert.subject, root_key, ca=True)
    leaf = signed("planner.A", leaf_key, middle.subject, middle_key, ca=False)
    pem = serialization.Encoding.PEM
    (copy.directory / "planner.A.pem").write_bytes(
        leaf.public_bytes(pem) + middle.public_bytes(pem)
    )
    (copy.directory / "planner.A.key").write_bytes(
        leaf_key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    build_config(copy.config(planner_name("A")))  # no TransportError
    (copy.directory / "planner.A.pem").write_bytes(leaf.public_bytes(pem))  # the leaf alone
    with pytest.raises(TransportError, match="is not signed by the CA"):
        build_config(copy.config(planner_name("A")))


# -- the generated files -----------------------------------------------------------------------


def test_the_example_configs_are_what_piezoviz_certs_writes(tmp_path: Path) -> None:
    write_bench_network(tmp_path, ["A", "B"])
    examples = sorted(p.name for p in EXAMPLES.glob("*.json5"))
    assert examples == sorted(p.name for p in tmp_path.glob("*.json5"))
    for name in examples:
        assert (EXAMPLES / name).read_text() == (tmp_path / name).read_text(), name
    assert not list(EXAMPLES.glob("*.key")), "no private key belongs in the repository"


def test_certs_adds_a_bench_and_keeps_what_is_there(tmp_path: Path) -> None:
    first = write_bench_network(tmp_path, ["A"])
    ca = (tmp_path / "ca.pem").read_bytes()
    planner_a = (tmp_path / "planner.A.pem").read_bytes()
    second = write_bench_network(tmp_path, ["C"])
    assert second.benches == ("A", "C")
    assert (tmp_path / "ca.pem").read_bytes() == ca
    assert (tmp_path / "planner.A.pem").read_bytes() == planner_a
    assert tmp_path / "planner.C.pem" in second.written
    assert first.benches == ("A",)
    rules = json.loads((tmp_path / "router.json5").read_text().split("\n", 2)[2])
    subjects = {s["id"] for s in rules["access_control"]["subjects"]}
    assert subjects == {
        *("planner.A", "board.A", "monitor.A"),
        *("planner.C", "board.C", "monitor.C"),
        "monitor",
        "lab",
    }
    assert oct((tmp_path / "ca.key").stat().st_mode & 0o777) == "0o600"


def test_certs_command_refuses_bad_input_in_one_line(tmp_path: Path) -> None:
    for bad in (["--bench", "a/b"], [], ["--bench", "A", "--router", "tcp/127.0.0.1:1"]):
        done = subprocess.run(
            [*PIEZOVIZ, "certs", "--out", str(tmp_path / "x"), *bad],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        one_line(done, 2)


def test_certs_refuses_to_keep_a_certificate_the_network_cannot_use(tmp_path: Path) -> None:
    """A rerun kept whatever lay under a certificate's name: junk, another CA's, another
    role's, a router's for other hosts; the router or a client failed only later."""
    net, other = tmp_path / "net", tmp_path / "other"
    write_bench_network(net, ["A"])
    write_bench_network(other, ["A"])
    cases: list[tuple[str, Callable[[], object], str]] = [
        ("board.A", lambda: (net / "board.A.pem").write_text("junk\n"), "of this CA"),
        ("board.A", lambda: _copy_pair(other, "board.A", net, "board.A"), "of this CA"),
        ("board.A", lambda: _copy_pair(net, "planner.A", net, "board.A"), "not board.A's"),
    ]
    for name, damage, message in cases:
        saved = {sfx: (net / f"{name}{sfx}").read_bytes() for sfx in (".pem", ".key")}
        damage()
        with pytest.raises(CertError, match=rf"{name}\.pem .*{message}.* issued anew"):
            write_bench_network(net, ["A"])
        for sfx, data in saved.items():
            (net / f"{name}{sfx}").write_bytes(data)
    with pytest.raises(CertError, match=r"router\.pem is not for 10\.0\.0\.5"):
        write_bench_network(net, ["A"], endpoint="tls/10.0.0.5:7447")
    write_bench_network(net, ["A"])  # restored: kept as before
    with pytest.raises(CertError, match="bad bench name 'aaaa"):  # 65: as every command
        write_bench_network(tmp_path / "long", ["a" * 65])
    for bad in ("a b", "", "-x", "a..b"):
        with pytest.raises(CertError, match="bad --host"):
            write_bench_network(tmp_path / "h", ["A"], hosts=[bad])
    write_bench_network(tmp_path / "h", ["A"], hosts=["lab-router.local", "10.0.0.5", "::1"])


def _copy_pair(src: Path, src_name: str, dst: Path, dst_name: str) -> None:
    for sfx in (".pem", ".key"):
        shutil.copyfile(src / f"{src_name}{sfx}", dst / f"{dst_name}{sfx}")


@settings(max_examples=examples(50), deadline=None)
@given(st.lists(st.from_regex(r"[A-Za-z0-9_-]{1,12}", fullmatch=True), min_size=1, max_size=6))
def test_every_rule_is_for_one_bench_or_for_listening(benches: list[str]) -> None:
    """What a subject may put is on its own bench only, and a monitor puts nothing; ids are
    unique and zenoh takes the router's config, whatever the bench names."""
    benches = list(dict.fromkeys(benches))
    acl = access_control(benches)
    for section in ("rules", "subjects", "policies"):
        ids = [entry["id"] for entry in acl[section]]
        assert len(ids) == len(set(ids)), section
    zenoh.Config.from_json5(json.dumps(router_config(benches)))
    rules = {r["id"]: r for r in acl["rules"]}
    assert acl["default_permission"] == "deny"
    for policy in acl["policies"]:
        (subject,) = policy["subjects"]
        for rule in (rules[r] for r in policy["rules"]):
            assert rule["permission"] == "allow"
            ingress_puts = rule["flows"] == ["ingress"] and "put" in rule["messages"]
            role, _, bench = subject.partition(".")
            if role == "lab" and ingress_puts:  # a Stop, on any bench, and nothing else
                assert rule["key_exprs"] == ["piezo/*/stop"], rule
            if role == "monitor":
                assert not ingress_puts
                assert "liveliness_token" not in rule["messages"] or rule["flows"] == ["egress"]
            if not bench:
                continue
            # only where others' subscribers are announced may a '*' monitor's show
            routes = rule["flows"] == ["egress"] and rule["messages"] == ["declare_subscriber"]
            mine = (f"piezo/{bench}/", "piezo/*/") if routes else (f"piezo/{bench}/",)
            assert all(k.startswith(mine) for k in rule["key_exprs"]), rule
            if ingress_puts:
                suffixes = {k.rsplit("/", 1)[1] for k in rule["key_exprs"]}
                assert suffixes == (
                    {"step", "stop", "run"} if role == "planner" else {"ack", "telemetry"}
                )


# -- the router's denial log, parsed -----------------------------------------------------------

ZID = "6a6174558181bca8aa48885922667758"
SUBJECT = f"Interface(lo)+CertCommonName(planner.B)+Transport(Tls)+{ZID}"
PREFIX = (
    "2026-12-15T16:09:20.023868Z TRACE rx-1 ThreadId(09) "
    + "zenoh::net::routing::interceptor::access_control: "
)


def test_denials_are_parsed_from_refusals_not_from_the_permission_cache() -> None:
    state = ParseState()
    caching = ["ACL (ingress): caching permissions for `piezo/A/step` ..."] + [
        f"{ZID} on {SUBJECT} is unauthorized to Query (ingress) on piezo/A/step"
    ] * 9
    assert [parse(PREFIX + line, state) for line in caching] == [None] * 10
    refused = f"Using cached result: {ZID} is unauthorized to Put (ingress) on piezo/A/step"
    assert parse("\x1b[2m" + PREFIX + refused, state) == Denial(
        "planner.B", ZID, "Put (ingress)", "piezo/A/step"
    )
    direct = f"{ZID} on {SUBJECT} is unauthorized to Put (ingress) on piezo/B/step"
    assert parse(PREFIX + direct, state) == Denial(
        "planner.B", ZID, "Put (ingress)", "piezo/B/step"
    )
    allowed = f"{ZID} on {SUBJECT} is authorized to Put (ingress) on piezo/B/step"
    assert parse(PREFIX + allowed, state) is None
    assert parse("router listening on tls/127.0.0.1:7447", state) is None
    egress = (
        f"Using cached result: {ZID} is unauthorized to Declare Subscriber (egress) on piezo/*/ack"
    )
    denial = parse(PREFIX + egress, state)
    assert (
        str(denial)
        == f"refused: Declare Subscriber (egress) on piezo/*/ack to planner.B (zid {ZID})"
    )
