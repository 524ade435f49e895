"""Who may open the lab page, and where it listens: loopback unless the network is secure.

The page stops robots.  It binds 127.0.0.1 unless told; it refuses any other
address unless the bench network is the secure one (mutual TLS: the configs of
``piezoviz certs``) and the page itself asks for a password or a client
certificate, over TLS (a password sent in clear on a network is anyone's).
:class:`PageAccess` holds the choice and checks it (:meth:`PageAccess.check`);
:meth:`PageAccess.ssl_context` is the page's TLS.
"""

from __future__ import annotations

import hmac
import ipaddress
import ssl
from base64 import b64decode
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from piezoviz.errors import UsageError
from piezoviz.ports import LOOPBACK

__all__ = ["PageAccess", "is_loopback", "read_password"]

#: The realm a browser names when it asks for the page's password.
REALM: Final = "piezoviz lab"


def is_loopback(host: str) -> bool:
    """Whether ``host`` is this machine only (127.0.0.0/8, ::1 or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: whatever it resolves to, it may be a network's


def read_password(path: Path) -> str:
    """The page's password: the first line of ``path`` (a usage error if there is none)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise UsageError(f"piezoviz lab: cannot read the password file {path}: {why}") from None
    lines = text.splitlines()
    password = lines[0].strip() if lines else ""
    if not password:
        raise UsageError(
            f"piezoviz lab: the password file {path} has no password on its first line"
        )
    return password


@dataclass(frozen=True)
class PageAccess:
    """Where the page listens and what it asks of a visitor.

    ``certificate``/``key``: the page's own TLS server certificate (https);
    ``client_ca``: a visitor must present a certificate signed by it;
    ``password``: a visitor must give it (HTTP basic authentication, any user name).
    """

    host: str = LOOPBACK
    port: int = 0
    password: str | None = None
    certificate: Path | None = None
    key: Path | None = None
    client_ca: Path | None = None

    @property
    def tls(self) -> bool:
        return self.certificate is not None

    @property
    def scheme(self) -> str:
        return "https" if self.tls else "http"

    def check(self, *, secure_network: bool) -> None:
        """Refuse (:class:`~piezoviz.errors.UsageError`, saying why) a page that would be open
        to a network it should not be, or TLS files that do not go together."""
        if (self.certificate is None) != (self.key is None):
            raise UsageError("piezoviz lab: --web-cert and --web-key go together")
        if self.client_ca is not None and not self.tls:
            raise UsageError(
                "piezoviz lab: --client-ca asks for a certificate over TLS: give the page's own "
                "with --web-cert and --web-key"
            )
        if is_loopback(self.host):
            return
        where = f"--bind {self.host} is not loopback"
        if not secure_network:
            raise UsageError(
                f"piezoviz lab: {where}: the page stops robots, and is served beyond this "
                "machine only on the secure bench network (--zenoh-config lab.json5 of "
                "`piezoviz certs`)"
            )
        if self.password is None and self.client_ca is None:
            raise UsageError(
                f"piezoviz lab: {where}: the page must ask for a password (--password-file) "
                "or a client certificate (--client-ca)"
            )
        if not self.tls:
            raise UsageError(
                f"piezoviz lab: {where}: serve it over TLS (--web-cert, --web-key), or its "
                "password travels in clear"
            )

    def ssl_context(self) -> ssl.SSLContext | None:
        """The page's TLS (None: plain http); a usage error naming a file that will not do."""
        if self.certificate is None or self.key is None:
            return None
        context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        context.minimum_version = ssl.TLSVersion.TLSv1_2
        try:
            context.load_cert_chain(str(self.certificate), str(self.key))
        except (ssl.SSLError, OSError) as exc:
            raise UsageError(
                f"piezoviz lab: cannot use --web-cert {self.certificate} with --web-key "
                f"{self.key}: {getattr(exc, 'strerror', None) or exc}"
            ) from None
        if self.client_ca is not None:
            try:
                context.load_verify_locations(cafile=str(self.client_ca))
            except (ssl.SSLError, OSError) as exc:
                raise UsageError(
                    f"piezoviz lab: cannot use --client-ca {self.client_ca}: "
                    f"{getattr(exc, 'strerror', None) or exc}"
                ) from None
            context.verify_mode = ssl.CERT_REQUIRED
        return context

    def admits(self, authorization: str | None) -> bool:
        """Whether an ``Authorization`` header gives the password (True when none is asked)."""
        if self.password is None:
            return True
        if authorization is None or not authorization.startswith("Basic "):
            return False
        try:
            _user, _, given = b64decode(authorization[6:], validate=True).decode().partition(":")
        except (ValueError, UnicodeDecodeError):
            return False
        return hmac.compare_digest(given.encode(), self.password.encode())
