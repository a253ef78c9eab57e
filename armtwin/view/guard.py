"""Only the view's own page may connect: the origin check of the live view's server.

A browser lets any web page open a WebSocket to any address, ``ws://127.0.0.1:PORT`` included,
and says which page asked in the ``Origin`` header. viser accepts every WebSocket, so without a
check any page the operator opens could watch the twin and, in ``armtwin view``, move it. The
view's server therefore refuses (HTTP 403, before any data is exchanged)

- a WebSocket whose ``Origin`` is missing, not ``http(s)://`` or not the address the request was
  sent to (its ``Host``): only a page the view served itself connects, whichever address the
  operator opened it by (127.0.0.1, localhost, a LAN address, an SSH tunnel's local port);
- any request whose ``Host`` is a name other than ``localhost``, this machine's name or the name
  the view was told to listen on (an IP address is always fine): a page on an attacker's domain
  that re-resolves to this machine (DNS rebinding) has an ``Origin`` equal to its ``Host``, and
  is refused by its name.

viser offers no hook for this, so :func:`start_viser` hands viser's WebSocket server a request
filter while it starts (viser 1.x calls ``websockets.asyncio.server.serve`` from its start-up):
the view refuses to start when the filter could not be installed, never serves unguarded.
"""

from __future__ import annotations

import http
import ipaddress
import socket
import sys
import threading
from urllib.parse import urlsplit

from armtwin.errors import ArmtwinError

_START_LOCK = threading.Lock()


def _split_host(value: str) -> tuple[str, int | None] | None:
    """``host[:port]`` (IPv6 in brackets) -> (lower-case host, port or None); None if malformed."""
    value = value.strip()
    if not value or any(c.isspace() or c in "/?#@\\" for c in value):
        return None
    try:
        parts = urlsplit("//" + value)
        host, port = parts.hostname, parts.port
    except ValueError:
        return None
    return (host, port) if host else None


def _is_address(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


class OriginGuard:
    """The rule (see the module docstring) for a server listening on ``host``."""

    def __init__(self, host: str):
        names = {"localhost"}
        for name in (host, socket.gethostname(), socket.getfqdn()):
            if name and not _is_address(name):
                names.add(name.lower().rstrip("."))
        self.names = frozenset(names)
        self.refused = 0
        self._told: set[str] = set()
        self._lock = threading.Lock()

    def refusal(self, headers) -> str | None:
        """Why a request with these headers is refused, or None when it may proceed."""
        host_header = headers.get("Host")
        where = _split_host(host_header) if host_header else None
        if where is None:
            return f"a request without a valid Host header ({host_header!r})"
        name = where[0].rstrip(".")
        if not (_is_address(name) or name in self.names or name.endswith(".localhost")):
            return (f"a request for host {where[0]!r}, which is not a name of this machine (open the view by its "
                    "address, by localhost or by the name given to --host)")
        if (headers.get("Upgrade") or "").lower() != "websocket":
            return None
        origin = headers.get("Origin")
        if not origin:
            return "a WebSocket without an Origin (only the view's own page may connect)"
        try:
            parts = urlsplit(origin)
            scheme, o_host, o_port = parts.scheme.lower(), parts.hostname, parts.port
        except ValueError:
            return f"a WebSocket from the malformed origin {origin!r}"
        if scheme not in ("http", "https") or not o_host:
            return f"a WebSocket from {origin!r}, which is not the view's own page"
        default = 443 if scheme == "https" else 80
        if (o_host.rstrip("."), o_port or default) != (name, where[1] or default):
            return f"a WebSocket from {origin!r}, which is not the view's own page ({host_header})"
        return None

    def note(self, reason: str) -> None:
        """Count a refusal; tell the operator once per kind of refusal."""
        with self._lock:
            self.refused += 1
            first = reason not in self._told
            self._told.add(reason)
        if first:
            print(f"armtwin: warning: the view refused {reason}", file=sys.stderr)

    def wrap(self, inner):
        """A websockets ``process_request`` that applies the rule before ``inner`` (viser's)."""

        def process_request(connection, request):
            reason = self.refusal(request.headers)
            if reason is not None:
                self.note(reason)
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"armtwin view: refused {reason}\n")
            return inner(connection, request) if inner is not None else None

        return process_request


def start_viser(viser, host: str, port: int):
    """``viser.ViserServer(host, port)`` whose WebSocket server applies an :class:`OriginGuard`;
    returns (server, guard). Raises ArmtwinError if viser started its server another way."""
    import websockets.asyncio.server as ws_server

    guard = OriginGuard(host)
    installed = []
    original = ws_server.serve

    def serve(handler, *args, **kwargs):
        if str(getattr(handler, "__module__", "")).startswith("viser."):
            kwargs["process_request"] = guard.wrap(kwargs.get("process_request"))
            installed.append(True)
        return original(handler, *args, **kwargs)

    with _START_LOCK:      # the stand-in is only there while viser starts its server
        ws_server.serve = serve
        try:
            server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            ws_server.serve = original
    if not installed:
        server.stop()
        raise ArmtwinError(f"cannot guard the view against other web pages: viser {viser.__version__} starts its "
                           "server in a way armtwin does not know; expected viser 1.x (the view is not served "
                           "unguarded)")
    return server, guard
