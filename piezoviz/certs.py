"""Certificates and zenoh configs for a secure bench network (mutual TLS and access control).

One certificate authority (CA) signs one certificate per role and bench: the
router's (a TLS server certificate for the hosts it is reached at), and for
each bench ``planner.<bench>``, ``board.<bench>`` and ``monitor.<bench>``,
plus ``monitor`` (every bench) and ``lab`` (hears every bench, puts only Stop: the
lab page, ``piezoviz lab``).  The certificate's common name is who the router's access control
sees: :func:`access_control` turns the bench list into zenoh's rules, default
deny.  :func:`write_bench_network` writes it all into one directory: the keys
(mode 0600), the certificates and a zenoh JSON5 config per role and bench whose
paths are relative to the config's own directory (piezoviz resolves them so;
see :mod:`transports.tls`).

The cryptography is the ``cryptography`` package's (ECDSA P-256 keys, SHA-256
signatures); the TLS and the rules are zenoh's.  Nothing here opens a wire.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from transports.protocol import (
    ANY_BENCH,
    BENCH_NAME,
    Role,
    Stream,
    bench_key,
    board_tokens,
    sent_by,
    stream_key,
)
from transports.tls import identity

CA_NAME: Final = "piezoviz bench CA"
ROUTER_NAME: Final = "router"
#: A monitor of every bench.
MONITOR_NAME: Final = identity(Role.MONITOR)
#: The lab page's certificate: hears every bench like ``monitor``, and may put a Stop.
LAB_NAME: Final = "lab"
DEFAULT_ROUTER_ENDPOINT: Final = "tls/127.0.0.1:7447"
DEFAULT_DAYS: Final = 365
_HOST: Final = re.compile(
    r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*"
)
_ENDPOINT: Final = re.compile(r"tls/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})")


class CertError(ValueError):
    """A bad request for certificates (bench name, endpoint, host, existing files)."""


def planner_name(bench: str) -> str:
    """The common name of bench ``bench``'s planner certificate."""
    return identity(Role.PLANNER, bench)


def board_name(bench: str) -> str:
    """The common name of bench ``bench``'s board certificate."""
    return identity(Role.BOARD, bench)


def monitor_name(bench: str) -> str:
    """The common name of a monitor of bench ``bench`` only (``monitor``: every bench)."""
    return identity(Role.MONITOR, bench)


def bench_names(bench: str) -> tuple[str, str, str]:
    """The certificates of one bench: its planner's, its board's and its monitor's."""
    return planner_name(bench), board_name(bench), monitor_name(bench)


@dataclass(frozen=True)
class Issued:
    """A certificate and its key on disk."""

    name: str
    certificate: Path
    key: Path


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(data)


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _san(hosts: Iterable[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host.strip("[]"))))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def _validity(not_before: dt.datetime | None, days: float) -> tuple[dt.datetime, dt.datetime]:
    start = not_before or dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)
    return start, start + dt.timedelta(days=days)


def make_ca(
    directory: Path, *, days: float = 10 * DEFAULT_DAYS, not_before: dt.datetime | None = None
) -> Issued:
    """A self-signed CA, ``ca.pem`` and ``ca.key`` in ``directory`` (keep ``ca.key`` secret)."""
    key = _key()
    start, end = _validity(not_before, days)
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(CA_NAME))
        .issuer_name(_name(CA_NAME))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    issued = Issued("ca", directory / "ca.pem", directory / "ca.key")
    _write_key(issued.key, key)
    issued.certificate.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return issued


def load_ca(ca: Issued) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """The CA's certificate and key, read back."""
    try:
        cert = x509.load_pem_x509_certificate(ca.certificate.read_bytes())
    except ValueError:
        raise CertError(f"{ca.certificate} is not a PEM certificate (a damaged CA?)") from None
    try:
        key = serialization.load_pem_private_key(ca.key.read_bytes(), password=None)
    except (ValueError, TypeError):
        raise CertError(f"{ca.key} is not an unencrypted PEM key (a damaged CA?)") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey) or key.public_key() != cert.public_key():
        raise CertError(f"{ca.key} is not the key of the CA {ca.certificate}")
    return cert, key


def issue(
    ca: Issued,
    directory: Path,
    common_name: str,
    *,
    hosts: Sequence[str] = (),
    days: float = DEFAULT_DAYS,
    not_before: dt.datetime | None = None,
) -> Issued:
    """A certificate for ``common_name`` signed by ``ca``: ``<name>.pem`` and ``<name>.key``.

    With ``hosts`` it is also a TLS server certificate for them (the router's);
    every certificate is a TLS client certificate (mutual TLS).
    """
    ca_cert, ca_key = load_ca(ca)
    key = _key()
    start, end = _validity(not_before, days)
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if hosts:
        usages.insert(0, ExtendedKeyUsageOID.SERVER_AUTH)
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(common_name))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
            critical=False,
        )
    )
    if hosts:
        builder = builder.add_extension(_san(hosts), critical=False)
    cert = builder.sign(ca_key, hashes.SHA256())
    issued = Issued(common_name, directory / f"{common_name}.pem", directory / f"{common_name}.key")
    _write_key(issued.key, key)
    issued.certificate.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return issued


# -- zenoh's access control ------------------------------------------------------------------


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": keys,
    }


def _watches(rule_id: str, bench: str) -> list[dict[str, Any]]:
    """The rules that let a role watch the board tokens of ``bench`` (and any below them:
    a board's id): subscribe to and query them, and be told of them."""
    token = [board_tokens(bench)]
    return [
        _rule(
            f"{rule_id}-watches",
            "ingress",
            ["declare_liveliness_subscriber", "liveliness_query"],
            token,
        ),
        _rule(f"{rule_id}-sees", "egress", ["liveliness_token", "reply"], token),
    ]


def _monitor(rule_id: str, bench: str) -> list[dict[str, Any]]:
    """A monitor's rules: hear everything of ``bench`` (``'*'``: of every bench)."""
    every = [f"{bench_key(bench)}/**"]
    run = [stream_key(bench, Stream.RUN)]
    return [
        _rule(f"{rule_id}-hears", "ingress", ["declare_subscriber"], every),
        _rule(f"{rule_id}-heard", "egress", ["put"], every),
        *_watches(rule_id, bench),
        # a run heard without its announcement: the monitor asks its planner for it
        _rule(f"{rule_id}-asks", "ingress", ["query"], run),
        _rule(f"{rule_id}-told", "egress", ["declare_queryable", "reply"], run),
    ]


def access_control(benches: Sequence[str]) -> dict[str, Any]:
    """zenoh's ``access_control`` section for ``benches``: default deny, then per bench

    - ``planner.<bench>`` puts steps, stops and run metadata on its bench's keys,
      hears its acks and telemetry and its board's liveliness;
    - ``board.<bench>`` hears those puts, and puts acks and telemetry (heartbeats
      travel on ``ack``) and holds its liveliness token, on its bench only, and
      sees the tokens of its bench (to refuse to start beside another board);
    - ``monitor.<bench>`` hears everything on its bench, ``monitor`` on every
      bench; neither puts anything, and either may ask a planner of its benches
      for its run's announcement (a query on ``run``, which the planner answers);
    - ``lab`` hears every bench as ``monitor`` does and puts Stops, on any bench, and
      nothing else (no step, no sync, no run announcement: it cannot move a robot).

    "Hears" is the router's egress (and the subscriber declaration that asks for
    it), "puts" its ingress: a put the rules do not allow is dropped by the
    router before it reaches anyone.  The side that puts is told of the
    subscribers on its own keys, a ``'*'`` monitor's (``piezo/*/ack``) too, so
    that it sends what they listen to.
    """

    def puts(role: Role, bench: str) -> list[str]:
        return [stream_key(bench, stream) for stream in sent_by(role)]

    every_c = puts(Role.PLANNER, ANY_BENCH)  # a '*' monitor's subscribers
    every_r = puts(Role.BOARD, ANY_BENCH)
    roles: list[tuple[str, list[dict[str, Any]]]] = []
    for bench in benches:
        commands = puts(Role.PLANNER, bench)
        reports = puts(Role.BOARD, bench)
        token = [board_tokens(bench)]  # the token, and any below it (a board's id)
        run = [stream_key(bench, Stream.RUN)]
        planner = [
            _rule(f"{bench}-planner-puts", "ingress", ["put"], commands),
            # the board's (and a '*' monitor's) subscriber of the commands: where they go
            _rule(f"{bench}-planner-routes", "egress", ["declare_subscriber"], commands + every_c),
            _rule(f"{bench}-planner-hears", "ingress", ["declare_subscriber"], reports),
            _rule(f"{bench}-planner-heard", "egress", ["put"], reports),
            *_watches(f"{bench}-planner", bench),
            # its announcement, said again to a monitor that asks for it
            _rule(f"{bench}-planner-answers", "ingress", ["declare_queryable", "reply"], run),
            _rule(f"{bench}-planner-asked", "egress", ["query"], run),
        ]
        board = [
            _rule(f"{bench}-board-puts", "ingress", ["put"], reports),
            _rule(f"{bench}-board-routes", "egress", ["declare_subscriber"], reports + every_r),
            _rule(f"{bench}-board-hears", "ingress", ["declare_subscriber"], commands),
            _rule(f"{bench}-board-heard", "egress", ["put"], commands),
            _rule(f"{bench}-board-alive", "ingress", ["liveliness_token"], token),
            # one board per bench: a board starting looks for another one's token
            *_watches(f"{bench}-board", bench),
        ]
        roles += [
            (planner_name(bench), planner),
            (board_name(bench), board),
            (monitor_name(bench), _monitor(f"{bench}-monitor", bench)),
        ]
    roles.append((MONITOR_NAME, _monitor(MONITOR_NAME, ANY_BENCH)))
    stops = [stream_key(ANY_BENCH, Stream.STOP)]
    lab = [
        *_monitor(LAB_NAME, ANY_BENCH),
        _rule(f"{LAB_NAME}-stops", "ingress", ["put"], stops),
        _rule(f"{LAB_NAME}-routes", "egress", ["declare_subscriber"], stops),  # the boards'
    ]
    roles.append((LAB_NAME, lab))
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [rule for _, its_rules in roles for rule in its_rules],
        "subjects": [{"id": name, "cert_common_names": [name]} for name, _ in roles],
        "policies": [
            {"id": f"{name}-policy", "rules": [r["id"] for r in its_rules], "subjects": [name]}
            for name, its_rules in roles
        ],
    }


# -- zenoh configs ---------------------------------------------------------------------------


def _config(mode: str, side: str, endpoint: str, files: dict[str, Any]) -> dict[str, Any]:
    """A TLS-only config (``side``: listen or connect, on ``endpoint``), scouting off."""
    return {
        "mode": mode,
        side: {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {
                    "root_ca_certificate": "ca.pem",
                    **files,
                    "enable_mtls": True,  # a client needs it too, to present its certificate
                    "close_link_on_expiration": True,
                },
            }
        },
    }


def router_config(
    benches: Sequence[str], *, endpoint: str = DEFAULT_ROUTER_ENDPOINT
) -> dict[str, Any]:
    """The router's zenoh config: mTLS only, on ``endpoint``, access control on, default deny."""
    files = {
        "listen_private_key": f"{ROUTER_NAME}.key",
        "listen_certificate": f"{ROUTER_NAME}.pem",
    }
    return _config("router", "listen", endpoint, files) | {
        "access_control": access_control(benches)
    }


def client_config(name: str, *, endpoint: str = DEFAULT_ROUTER_ENDPOINT) -> dict[str, Any]:
    """A client's zenoh config: connect to the router at ``endpoint`` as ``name``."""
    files = {
        "connect_private_key": f"{name}.key",
        "connect_certificate": f"{name}.pem",
        "verify_name_on_connect": True,
    }
    return _config("client", "connect", endpoint, files)


def _json5(config: dict[str, Any], what: str) -> str:
    header = (
        f"// piezoviz: {what}\n"
        "// Written by `piezoviz certs`; file paths are relative to this file's directory.\n"
    )
    return header + json.dumps(config, indent=2) + "\n"


def check_bench(bench: str) -> str:
    """A bench name as ``--bench`` takes it (no '*': a certificate is for one bench)."""
    if not BENCH_NAME.fullmatch(bench):
        raise CertError(f"bad bench name {bench!r}: use 1 to 64 letters, digits, '-' and '_'")
    return bench


def router_hosts(endpoint: str, extra: Sequence[str] = ()) -> list[str]:
    """The hosts the router's certificate is for: the endpoint's host, then ``extra``."""
    found = _ENDPOINT.fullmatch(endpoint)
    if found is None or int(found.group(2)) > 65535:
        raise CertError(
            f"bad router endpoint {endpoint!r}: use tls/HOST:PORT, e.g. tls/127.0.0.1:7447"
        )
    hosts = [found.group(1).strip("[]")]
    for host in extra:
        try:
            ipaddress.ip_address(host.strip("[]"))
        except ValueError:
            if not _HOST.fullmatch(host) or len(host) > 253:
                raise CertError(
                    f"bad --host {host!r}: use a host name (letters, digits, '-', dots) "
                    "or an IP address"
                ) from None
    hosts += [h for h in extra if h not in hosts]
    return hosts


def _check_kept(ca_cert: x509.Certificate, cert: Path, name: str, hosts: Sequence[str]) -> None:
    """Refuse a certificate already in the directory that this network cannot use.

    It must be a PEM certificate of this CA, for ``name``, with its own key beside
    it; the router's must be for every host it is reached at.  Kept as it is, it
    would only fail later, when a router or a client loads it.
    """
    redo = f"remove it and {cert.with_suffix('.key').name} to have it issued anew"
    try:
        kept = x509.load_pem_x509_certificate(cert.read_bytes())
        kept.verify_directly_issued_by(ca_cert)
    except (ValueError, TypeError, InvalidSignature):
        raise CertError(f"{cert} is not a certificate of this CA: {redo}") from None
    common = kept.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if [a.value for a in common] != [name]:
        raise CertError(f"{cert} is not {name}'s certificate: {redo}")
    try:
        key = serialization.load_pem_private_key(
            cert.with_suffix(".key").read_bytes(), password=None
        )
    except (ValueError, TypeError):
        raise CertError(
            f"{cert.with_suffix('.key')} is not an unencrypted PEM key: {redo}"
        ) from None
    if key.public_key() != kept.public_key():
        raise CertError(f"{cert.with_suffix('.key')} is not the key of {cert}: {redo}")
    if hosts:
        try:
            san = kept.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        except x509.ExtensionNotFound:
            san = x509.SubjectAlternativeName([])
        have = {str(v) for v in san.get_values_for_type(x509.IPAddress)}
        have |= set(san.get_values_for_type(x509.DNSName))
        missing = [h for h in hosts if h.strip("[]") not in have]
        if missing:
            raise CertError(f"{cert} is not for {', '.join(missing)}: {redo}")


@dataclass(frozen=True)
class BenchNetwork:
    """What :func:`write_bench_network` wrote (and kept)."""

    directory: Path
    benches: tuple[str, ...]
    written: tuple[Path, ...]
    kept: tuple[Path, ...]

    def config(self, name: str) -> Path:
        """The zenoh config of ``router``, ``monitor``, ``planner.A``, ``board.A``, ..."""
        return self.directory / f"{name}.json5"


def benches_in(directory: Path) -> list[str]:
    """The benches whose planner certificates are in ``directory``."""
    found = (p.name[len("planner.") : -len(".pem")] for p in directory.glob("planner.*.pem"))
    return sorted(b for b in found if BENCH_NAME.fullmatch(b))


def write_bench_network(
    directory: Path,
    benches: Sequence[str],
    *,
    endpoint: str = DEFAULT_ROUTER_ENDPOINT,
    hosts: Sequence[str] = (),
    days: float = DEFAULT_DAYS,
) -> BenchNetwork:
    """The CA, the certificates and the configs of a secure bench network in ``directory``.

    A CA already there is reused and a certificate already there is kept, so
    running it again with a new bench adds that bench; the configs are
    rewritten for every bench with a planner certificate in the directory.
    """
    for bench in benches:
        check_bench(bench)
    hosts = router_hosts(endpoint, hosts)
    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    kept: list[Path] = []
    ca = Issued("ca", directory / "ca.pem", directory / "ca.key")
    if ca.certificate.exists() != ca.key.exists():
        missing = ca.key if ca.certificate.exists() else ca.certificate
        raise CertError(f"{missing} is missing: a CA needs both ca.pem and ca.key")
    if ca.certificate.exists():
        ca_cert, _ = load_ca(ca)  # refuse a damaged CA before anything is signed with it
        kept.append(ca.certificate)
    else:
        make_ca(directory)
        ca_cert, _ = load_ca(ca)
        written.append(ca.certificate)
    names = [ROUTER_NAME, MONITOR_NAME, LAB_NAME]
    names += [n for b in benches for n in bench_names(b)]
    for name in names:
        cert = directory / f"{name}.pem"
        if cert.exists() and (directory / f"{name}.key").exists():
            _check_kept(ca_cert, cert, name, hosts if name == ROUTER_NAME else ())
            kept.append(cert)
            continue
        issue(ca, directory, name, hosts=hosts if name == ROUTER_NAME else (), days=days)
        written.append(cert)
    every = benches_in(directory)
    configs = {ROUTER_NAME: router_config(every, endpoint=endpoint)}
    configs |= {n: client_config(n, endpoint=endpoint) for n in [MONITOR_NAME, LAB_NAME]}
    configs |= {n: client_config(n, endpoint=endpoint) for b in every for n in bench_names(b)}
    for name, config in configs.items():
        path = directory / f"{name}.json5"
        what = f"the {name} of a secure bench network (benches {', '.join(every)})"
        path.write_text(_json5(config, what))
        written.append(path)
    return BenchNetwork(directory, tuple(every), tuple(written), tuple(kept))
