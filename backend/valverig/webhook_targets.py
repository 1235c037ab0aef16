"""Where webhooks may be sent (setting ``VALVERIG_WEBHOOK_ALLOWED_HOSTS``): a request the
service makes on an admin's behalf must not reach into the lab network unless somebody
allowed that host, so the default allows none.

An entry is a host name (``ci.example.com``: that name, exactly), an IP address or a
network (``10.1.0.0/16``: any address in it, whether the URL names it or a host name
resolves to it — every address the name resolves to must be inside).
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from urllib.parse import urlsplit

Network = ipaddress.IPv4Network | ipaddress.IPv6Network


@dataclass(frozen=True)
class AllowedHosts:
    names: frozenset[str]
    networks: tuple[Network, ...]


def _norm(host: str) -> str:
    return host.strip().lower().rstrip(".")


def parse_allowed(entries: Iterable[str]) -> AllowedHosts:
    """The setting's entries; ValueError naming an entry that is neither a host name nor
    an address or network."""
    names: set[str] = set()
    nets: list[Network] = []
    for raw in entries:
        e = _norm(raw)
        if not e:
            continue
        try:
            nets.append(ipaddress.ip_network(e, strict=False))
            continue
        except ValueError:
            pass
        if "/" in e or ":" in e or any(c.isspace() for c in e) or e == "*" or "*" in e:
            raise ValueError(f"{raw!r} is neither a host name nor an IP address or network "
                             "(wildcards are refused: list the hosts)")
        names.add(e)
    return AllowedHosts(frozenset(names), tuple(nets))


def _resolve(host: str, port: int) -> list[str]:
    return sorted({str(info[4][0]) for info in socket.getaddrinfo(host, port,
                                                                 type=socket.SOCK_STREAM)})


def check_url(url: str, allowed: AllowedHosts, *,
              resolve: Callable[[str, int], list[str]] = _resolve) -> str | None:
    """Why ``url`` may not receive webhooks (None: it may). ``resolve`` looks a host name
    up (only when a network, not the name itself, would allow it)."""
    try:
        parts = urlsplit(url)
        port = parts.port or (443 if parts.scheme == "https" else 80)
    except ValueError as err:
        return f"not a valid URL: {err}"
    if parts.scheme not in ("http", "https"):
        return "only http:// and https:// URLs receive webhooks"
    if parts.username is not None or parts.password is not None:
        return "a webhook URL carries no user name or password (the signature authenticates)"
    host = _norm(parts.hostname or "")
    if not host:
        return "the URL names no host"
    if not allowed.names and not allowed.networks:
        return ("no webhook host is allowed on this service (setting "
                "VALVERIG_WEBHOOK_ALLOWED_HOSTS)")
    try:
        addresses = [str(ipaddress.ip_address(host))]
    except ValueError:
        if host in allowed.names:
            return None
        try:
            addresses = resolve(host, port)
        except OSError as err:
            return f"host {host!r} is not allowed and does not resolve ({err})"
    if addresses and all(any(ipaddress.ip_address(a) in n for n in allowed.networks)
                         for a in addresses):
        return None
    return (f"host {host!r} is not among the allowed webhook hosts (setting "
            "VALVERIG_WEBHOOK_ALLOWED_HOSTS)")
