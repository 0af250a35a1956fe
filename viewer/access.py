"""Who may open the viewer's WebSocket: the user's own page, as in Jupyter.

Every scene, instruction and label travels over viser's WebSocket, and a browser lets any web
page open a WebSocket to 127.0.0.1. So a connection is served only when it carries the random
token of the printed URL and, when it comes from a browser, an Origin of the served address;
any other is closed (code 1008) before a message goes either way. viser's stock page connects
to the address in its `?websocket=` parameter, so the token rides there.
"""

from __future__ import annotations

import hmac
import secrets
from urllib.parse import parse_qs, urlsplit

import viser

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
ANY_ADDRESS = ("0.0.0.0", "::", "")


class AccessError(RuntimeError):
    pass


def new_token() -> str:
    return secrets.token_urlsafe(24)


class ConnectionGuard:
    """Decides on each WebSocket handshake request; `attach` makes viser ask it."""

    def __init__(self, host: str, port: int, token: str | None):
        self.host, self.port, self.token = host, port, token

    def page_url(self) -> str:
        host = "127.0.0.1" if self.host in ANY_ADDRESS + ("localhost",) else self.host
        base = f"http://{host}:{self.port}/"
        if self.token is None:
            return base
        return f"{base}?websocket=ws://{host}:{self.port}/?token={self.token}"

    def refusal(self, path: str, headers) -> str | None:
        """Why a handshake with this path and these headers is refused, or None to serve it."""
        origin = headers.get("Origin")
        if origin is not None and not self._origin_ok(origin, headers.get("Host", "")):
            return f"origin {origin} is not this viewer's page"
        if self.token is not None:
            given = parse_qs(urlsplit(path).query).get("token", [""])[0]
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return "missing or wrong token: open the URL tdu-viewer printed"
        return None

    def _origin_ok(self, origin: str, host_header: str) -> bool:
        parts = urlsplit(origin)
        if parts.scheme not in ("http", "https") or parts.port != self.port:
            return False
        name = parts.hostname or ""
        netloc = f"[{name}]" if ":" in name else name
        if netloc in LOOPBACK_NAMES or name == self.host:
            return True
        # bound to every address: the page is on whichever address the user typed, which the
        # browser sends as Host too (a rebinding page cannot know the token)
        return self.host in ANY_ADDRESS and parts.netloc == host_header

    def attach(self, server: viser.ViserServer) -> None:
        websock = server._websock_server
        if not hasattr(websock, "_live_connections"):
            raise AccessError(f"viser {viser.__version__} does not expose its connections; "
                              f"tdu-viewer needs viser 1.1")

        async def check(client) -> None:
            connection = websock._live_connections.get(client.client_id)
            if connection is None:
                return
            reason = self.refusal(connection.request.path, connection.request.headers)
            if reason is not None:
                await connection.close(1008, reason)

        websock.on_client_connect(check)
