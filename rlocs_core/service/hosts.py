"""Loopback names: without a token the service answers only requests addressed to this
machine by a loopback name, and refuses to listen on any other address.

Why: with no token, a web page in the user's browser could otherwise read the service by
DNS rebinding (its own name resolving to 127.0.0.1: the browser sends ``Host: evil.example``)
and post uploads to it cross-site (its ``Origin`` is not a loopback one). A bearer token is
no ambient credential, so a browser never adds it for another site: with a token, Host and
Origin are not checked.
"""

from __future__ import annotations

import ipaddress
from urllib.parse import urlsplit

from rlocs_core.errors import InputError

LOCALHOST = "localhost"


def is_loopback(hostname: str | None) -> bool:
    """``localhost`` or a loopback IP address (127.0.0.0/8, ::1), without port or brackets."""
    if not hostname:
        return False
    if hostname.lower().rstrip(".") == LOCALHOST:
        return True
    try:
        return ipaddress.ip_address(hostname.strip("[]")).is_loopback
    except ValueError:
        return False


def authority_host(authority: str) -> str | None:
    """The host name of a ``Host`` header (``name:port``, ``[::1]:8000``), or None when it
    does not parse."""
    try:
        return urlsplit(f"//{authority}").hostname
    except ValueError:
        return None


def origin_host(origin: str) -> str | None:
    """The host name of an ``Origin`` header (``http://127.0.0.1:8000``); None for
    ``null`` or anything that is not a URL with a host."""
    try:
        return urlsplit(origin).hostname
    except ValueError:
        return None


def require_token_off_loopback(host: str, token: str | None) -> None:
    """Refuse to listen on a non-loopback address without a token: anyone who can reach
    the port would use the service, and read its map."""
    if token is None and not is_loopback(host):
        raise InputError(f"--host {host} is not a loopback address and no --token-file is "
                         "given: anyone who can reach the port could use the service; give "
                         "--token-file FILE (docs/service.md#authentication) or listen on "
                         "127.0.0.1")
