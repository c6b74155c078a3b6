"""Lab addresses: ``udp://HOST:PORT`` (or ``local``), resolved, and whether one is loopback."""

from __future__ import annotations

import ipaddress
import socket
from typing import NamedTuple

from ...errors import VbcsError
from ...errors import LabLinkError

__all__ = ["SiteUrl", "parse_site_url", "resolve", "is_loopback"]


class SiteUrl(NamedTuple):
    scheme: str  # "udp" (or "local")
    host: str
    port: int

    def __str__(self) -> str:
        if self.scheme == "local":
            return "local"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


def parse_site_url(url: str) -> SiteUrl:
    """``"udp://HOST:PORT"`` (IPv6 as ``udp://[::1]:PORT``) or ``"local"``.

    >>> parse_site_url("udp://127.0.0.1:9100")
    SiteUrl(scheme='udp', host='127.0.0.1', port=9100)
    >>> str(parse_site_url("udp://[::1]:9100"))
    'udp://[::1]:9100'
    """
    text = str(url).strip()
    if text == "local":
        return SiteUrl("local", "", 0)
    scheme, sep, rest = text.partition("://")
    hint = f"bad site address {text!r}: expected udp://HOST:PORT (e.g. udp://127.0.0.1:9100) or local"
    if not sep or scheme.lower() != "udp":
        if sep and scheme.lower() == "tcp":
            hint += " (tcp is not supported: a real-time loop needs datagrams, see docs/protocol.md)"
        raise VbcsError(hint)
    rest = rest.rstrip("/")
    if rest.startswith("["):
        host, sep, port = rest[1:].partition("]:")
    else:
        host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise VbcsError(hint)
    return SiteUrl("udp", host, int(port))


def resolve(url: SiteUrl):
    """(family, sockaddr) of a udp address; LabLinkError if the host does not resolve."""
    try:
        family, _, _, _, addr = socket.getaddrinfo(url.host, url.port, type=socket.SOCK_DGRAM)[0]
    except socket.gaierror as e:
        raise LabLinkError(f"{url}: cannot resolve host {url.host!r}: {e.strerror}") from None
    return family, addr


def is_loopback(sockaddr) -> bool:
    """Whether a resolved socket address is a loopback one (127.0.0.0/8, ::1)."""
    try:
        return ipaddress.ip_address(str(sockaddr[0]).split("%")[0]).is_loopback
    except ValueError:
        return False
