"""The TLS side of a zenoh config: its files checked before zenoh opens them, failures explained.

zenoh does the TLS (``transport/link/tls``: mutual TLS with ``enable_mtls``)
and says little when it fails: "Unable to connect to any of [tls/...]".  Here:

- :func:`resolve_paths`: a config file's relative certificate paths are taken
  relative to the file's directory (zenoh would take them relative to the
  working directory), so a directory of configs and certificates can move;
- :func:`check_files`: every certificate and key the config names exists,
  parses, is within its validity period, is signed by the config's CA and
  matches its key — one line naming the file when not;
- :func:`explain_connect_failure`: after zenoh could not connect, a TLS
  handshake with Python's ``ssl`` and the same files tells why (nothing
  listens, the router's certificate is for another host or another CA or
  expired, the router refused ours);
- :func:`tls_behind_tcp`: a ``tcp/`` endpoint that answers in TLS is a TLS
  endpoint written with the wrong protocol (zenoh only says it could not
  connect, or a peer hears no one);
- :func:`check_identity`: a certificate named as ``piezoviz certs`` names them
  (``planner.A``, ``board.A``, ``monitor.A``, ``monitor``) is used for its own role and bench,
  so a wrong config fails at once instead of timing out on a router that drops
  everything it puts.  The router's access control is what enforces this; the
  check only saves a user the wait.

zenoh-python prints nothing of its own (Rust) log unless
``zenoh.init_log_from_env_or`` is called, which piezoviz never does except for
``piezoviz router --log-denials``.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import re
import socket
import ssl
from pathlib import Path
from typing import Any, Final

from transports.base import TransportError
from transports.protocol import Role

SECTION: Final = "transport/link/tls"
CA_KEY: Final = "root_ca_certificate"
#: The file settings of zenoh's TLS section: certificates and their keys.
CERTIFICATE_KEYS: Final = ("listen_certificate", "connect_certificate")
KEY_FOR: Final = {
    "listen_certificate": "listen_private_key",
    "connect_certificate": "connect_private_key",
}
FILE_KEYS: Final = (CA_KEY, *CERTIFICATE_KEYS, *KEY_FOR.values())
#: How long the diagnosis of a failed connection waits for a router's answer (s).
PROBE_TIMEOUT: Final = 2.0
#: How long :func:`speaks_tls` waits for an answer to its hello (s): a TLS server answers
#: at once, a zenoh TCP link waits for the rest of a batch that never comes.
HELLO_TIMEOUT: Final = 0.5
#: A common name of :func:`identity`'s: a role, and the bench it is for if one.
_NAMED: Final = re.compile(rf"({'|'.join(Role)})(?:\.([A-Za-z0-9_-]+))?")


def identity(role: Role, bench: str | None = None) -> str:
    """The certificate common name of ``role`` on ``bench`` (``planner.A``), or of a role on
    every bench (``monitor``): what the router's access control calls it."""
    return role.value if bench is None else f"{role}.{bench}"


def _get(config: Any, key: str) -> Any:
    return json.loads(config.get_json(f"{SECTION}/{key}"))


def tls_files(config: Any) -> dict[str, Path]:
    """The TLS files a zenoh config names, by setting."""
    found: dict[str, Path] = {}
    for key in FILE_KEYS:
        value = _get(config, key)
        if isinstance(value, str) and value:
            found[key] = Path(value)
    return found


def prepare(config: Any, config_file: Path) -> None:
    """What a config read from ``config_file`` needs: :func:`resolve_paths`, :func:`check_files`."""
    if tls_files(config):
        resolve_paths(config, config_file.parent)
        check_files(config, str(config_file))


def resolve_paths(config: Any, base: Path) -> None:
    """Make the config's relative TLS file paths relative to ``base`` (the file's directory)."""
    for key, path in tls_files(config).items():
        if not path.is_absolute():
            config.insert_json5(f"{SECTION}/{key}", json.dumps(str(base / path)))


def _where(key: str, source: str) -> str:
    return f"(transport/link/tls/{key} in {source})"


def _certificates(path: Path, key: str, source: str) -> list[Any]:
    from cryptography import x509

    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise TransportError(f"no such certificate file {path} {_where(key, source)}") from None
    except OSError as exc:
        raise TransportError(f"cannot read {path} {_where(key, source)}: {exc.strerror}") from None
    try:
        certs = x509.load_pem_x509_certificates(data)
    except ValueError:
        certs = []
    if not certs:
        raise TransportError(f"{path} is not a PEM certificate {_where(key, source)}")
    return certs


def common_name(cert: Any) -> str:
    """The certificate's subject common name ('' if it has none)."""
    from cryptography.x509.oid import NameOID

    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(names[0].value) if names else ""


def _check_dates(cert: Any, path: Path, now: dt.datetime) -> None:
    who = f"certificate {path} ({common_name(cert) or 'no common name'})"
    if now > cert.not_valid_after_utc:
        raise TransportError(
            f"{who} expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC; make a new one "
            "(`piezoviz certs`)"
        )
    if now < cert.not_valid_before_utc:
        raise TransportError(
            f"{who} is not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC "
            "(is this machine's clock right?)"
        )


def _issued_by_any(cert: Any, authorities: list[Any]) -> bool:
    from cryptography.exceptions import InvalidSignature

    for authority in authorities:
        try:
            cert.verify_directly_issued_by(authority)
        except (InvalidSignature, ValueError, TypeError):
            continue
        return True
    return False


def check_files(config: Any, source: str = "the zenoh config") -> None:
    """Refuse (TransportError, one line) a TLS file that zenoh would fail on, naming it."""
    from cryptography.hazmat.primitives import serialization

    files = tls_files(config)
    now = dt.datetime.now(dt.UTC)
    authorities = []
    if CA_KEY in files:
        authorities = _certificates(files[CA_KEY], CA_KEY, source)
        _check_dates(authorities[0], files[CA_KEY], now)
    for cert_key, key_key in KEY_FOR.items():
        if (cert_key in files) != (key_key in files):
            given, missing = (cert_key, key_key) if cert_key in files else (key_key, cert_key)
            raise TransportError(
                f"transport/link/tls/{given} is set but {missing} is not, in {source}: "
                "a certificate needs its key"
            )
        if cert_key not in files:
            continue
        path = files[cert_key]
        chain = _certificates(path, cert_key, source)
        cert = chain[0]
        _check_dates(cert, path, now)
        # A chain (leaf + intermediates) is left to the other side to judge.
        if authorities and len(chain) == 1 and not _issued_by_any(cert, authorities):
            raise TransportError(
                f"certificate {path} is not signed by the CA {files[CA_KEY]} "
                f"{_where(cert_key, source)}: the other side will refuse it"
            )
        key_path = files[key_key]
        try:
            key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        except FileNotFoundError:
            raise TransportError(f"no such key file {key_path} {_where(key_key, source)}") from None
        except (ValueError, TypeError, OSError):
            raise TransportError(
                f"{key_path} is not an unencrypted PEM private key {_where(key_key, source)}"
            ) from None
        if key.public_key() != cert.public_key():
            raise TransportError(f"key {key_path} is not the key of certificate {path}")


def connect_identity(config: Any) -> str | None:
    """The common name of the certificate a config connects with (None without one)."""
    path = tls_files(config).get("connect_certificate")
    if path is None or not path.is_file():
        return None
    return common_name(_certificates(path, "connect_certificate", "")[0])


def check_identity(config: Any, role: str, bench: str) -> None:
    """Refuse to be ``role`` on ``bench`` with another role's or bench's certificate.

    Only for the common names ``piezoviz certs`` gives (``planner.<bench>``,
    ``board.<bench>``, ``monitor.<bench>``, ``monitor``) and those three roles; any other name or
    role is the router's to judge.
    """
    name = connect_identity(config)
    found = _NAMED.fullmatch(name or "")
    if found is None or role not in tuple(Role):
        return
    cert = tls_files(config)["connect_certificate"]
    its_role, its_bench = Role(found.group(1)), found.group(2)
    if its_bench is None and its_role != Role.MONITOR:
        return  # not one of ours
    if its_role != role:
        raise TransportError(
            f"certificate {cert} is a {its_role}'s ({name}): the router refuses what a {role} "
            f"does with it; use a {role} config"
        )
    if its_bench is not None and its_bench != bench:
        raise TransportError(
            f"certificate {cert} is bench {its_bench}'s {role} ({name}): the router refuses it "
            f"on bench {bench}; use bench {bench}'s {role} config"
        )


# -- why a connection failed ----------------------------------------------------------------


def _connect_endpoints(config: Any, protocol: str) -> list[str]:
    endpoints = json.loads(config.get_json("connect/endpoints")) or []
    if isinstance(endpoints, dict):  # per-mode values
        endpoints = [e for v in endpoints.values() if v for e in v]
    return [e for e in endpoints if isinstance(e, str) and e.startswith(f"{protocol}/")]


def _tls_endpoints(config: Any) -> list[str]:
    return _connect_endpoints(config, "tls")


def _host_port(endpoint: str) -> tuple[str, int]:
    address = endpoint.partition("/")[2].split("?")[0].split("#")[0]
    host, _, port = address.rpartition(":")
    return host.strip("[]"), int(port)


def speaks_tls(host: str, port: int, timeout: float = HELLO_TIMEOUT) -> bool:
    """Whether what listens at ``host:port`` answers a TLS ClientHello in TLS.

    Its first bytes are then a TLS record (a handshake or an alert: ``0x16`` or
    ``0x15``, version ``0x03 ..``), whatever it thinks of our hello; zenoh's
    plain TCP links answer no such thing (they close the link).
    """
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname = False
    context.verify_mode = ssl.CERT_NONE
    outgoing = ssl.MemoryBIO()
    hello = context.wrap_bio(ssl.MemoryBIO(), outgoing, server_hostname=host or None)
    with contextlib.suppress(ssl.SSLWantReadError):  # it waits for the server: hello written
        hello.do_handshake()
    head = b""
    try:
        with socket.create_connection((host, port), timeout=timeout) as raw:
            raw.settimeout(timeout)
            raw.sendall(outgoing.read())
            while len(head) < 3 and (more := raw.recv(3 - len(head))):
                head += more
    except OSError:
        return False
    return len(head) == 3 and head[0] in (0x15, 0x16) and head[1] == 0x03


def tls_behind_tcp(config: Any) -> str | None:
    """The first ``tcp/`` endpoint the config connects to that answers in TLS, as a
    phrase that says what to do (None if there is none)."""
    for endpoint in _connect_endpoints(config, "tcp"):
        try:
            host, port = _host_port(endpoint)
        except ValueError:
            continue
        if speaks_tls(host, port):
            address = endpoint.partition("/")[2]
            return (
                f"{endpoint.split('#')[0]} answers in TLS: it is a TLS endpoint; connect to "
                f"tls/{address.split('#')[0]} with a TLS config (--zenoh-config: "
                "`piezoviz certs` writes them)"
            )
    return None


def explain_connect_failure(config: Any) -> str | None:
    """Why the config's first ``tls/`` endpoint refuses us, in one phrase (None if unknown)."""
    endpoints = _tls_endpoints(config)
    if not endpoints:
        return None
    endpoint = endpoints[0]
    try:
        host, port = _host_port(endpoint)
    except ValueError:
        return None
    files = tls_files(config)
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname = _get(config, "verify_name_on_connect") is not False
    cert = files.get("connect_certificate")
    try:
        if CA_KEY in files:
            context.load_verify_locations(cafile=str(files[CA_KEY]))
        else:
            context.load_default_certs()
        if cert is not None and _get(config, "enable_mtls") is True:
            context.load_cert_chain(str(cert), str(files["connect_private_key"]))
        else:
            cert = None
    except (ssl.SSLError, OSError, KeyError):
        return None  # files check_files would have refused: nothing to learn here
    try:
        with (
            socket.create_connection((host, port), timeout=PROBE_TIMEOUT) as raw,
            context.wrap_socket(raw, server_hostname=host) as tls,
        ):
            tls.settimeout(PROBE_TIMEOUT)
            tls.recv(1)  # TLS 1.3: the router judges our certificate after the handshake
    except ConnectionRefusedError:
        return f"nothing listens at {endpoint}; is its router up (`piezoviz router`)?"
    except ssl.SSLCertVerificationError as exc:
        return _router_certificate(endpoint, exc, files)
    except ssl.SSLError as exc:
        alert = (exc.reason or str(exc)).lower().replace("_", " ")
        if cert is None:
            return (
                f"the router at {endpoint} requires a client certificate (mutual TLS): set "
                "transport/link/tls connect_certificate, connect_private_key and enable_mtls "
                f"(`piezoviz certs` writes such configs); TLS alert: {alert}"
            )
        return f"the router at {endpoint} refused the certificate {cert} (TLS alert: {alert})"
    except (TimeoutError, OSError):
        return None
    return None


def _router_certificate(
    endpoint: str, exc: ssl.SSLCertVerificationError, files: dict[str, Path]
) -> str:
    why = str(exc.verify_message or exc)
    if "mismatch" in why.lower():
        return (
            f"the router at {endpoint} presented a certificate for another host "
            f"({why.rstrip('.')}; transport/link/tls/verify_name_on_connect)"
        )
    if "expired" in why.lower():
        return f"the router at {endpoint} presented an expired certificate"
    ca = files.get(CA_KEY)
    if ca is None:
        return (
            f"the router at {endpoint} presented a certificate that the CA of this system did "
            f"not sign ({why}): set transport/link/tls/root_ca_certificate to its CA"
        )
    return f"the router at {endpoint} presented a certificate that the CA {ca} did not sign ({why})"


def mutual_tls_only(config: Any) -> bool:
    """Whether a config reaches the bench only over mutual TLS with a certificate of its own
    (the links ``tls`` alone, ``enable_mtls`` and a ``connect_certificate``), as the configs
    of ``piezoviz certs`` do: the secure bench network."""
    protocols = json.loads(config.get_json("transport/link/protocols"))
    return (
        protocols == ["tls"]
        and _get(config, "enable_mtls") is True
        and "connect_certificate" in tls_files(config)
    )
