"""Who may talk to the GUI.

On the default address (127.0.0.1) only this machine can connect; the Host header must name the
loopback address (a web page cannot point its own host name at us: DNS rebinding). Any other
address (``--gui-host``) needs the token printed at start on every request: as ``?token=`` on the
first page load (which sets a same-site cookie), the cookie, or ``Authorization: Bearer``. The
live connection must also come from the page's own origin, on every address: another site open
in the same browser cannot command the vehicles.
"""

from __future__ import annotations

import hmac
import secrets
from http.cookies import SimpleCookie
from urllib.parse import parse_qs

DEFAULT_HOST = "127.0.0.1"
COOKIE = "hail_gui_token"


def new_token() -> str:
    return secrets.token_urlsafe(18)


def needs_token(host: str) -> bool:
    return host != DEFAULT_HOST


class Access:
    def __init__(self, host: str, port: int, token: str | None):
        self.host, self.port = host, port
        self.token = token
        if needs_token(host) and not token:
            raise ValueError(f"listening on {host} needs a token")

    def _headers(self, scope) -> dict[str, str]:
        return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", ())}

    def _token_of(self, scope, headers: dict[str, str]) -> str | None:
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if "token" in query:
            return query["token"][0]
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            return auth[7:].strip()
        cookie = SimpleCookie()
        try:
            cookie.load(headers.get("cookie", ""))
        except Exception:  # a malformed cookie header is no token
            return None
        return cookie[COOKIE].value if COOKIE in cookie else None

    def refusal(self, scope) -> str | None:
        """Why this HTTP request or WebSocket may not proceed, or None."""
        headers = self._headers(scope)
        host = headers.get("host", "")
        if not needs_token(self.host) and host not in (f"127.0.0.1:{self.port}", f"localhost:{self.port}"):
            return f"the GUI answers only to 127.0.0.1:{self.port}, not to host {host[:80]!r}"
        if self.token is not None:
            given = self._token_of(scope, headers)
            if given is None or not hmac.compare_digest(given.encode(), self.token.encode()):
                return "a valid token is required (the one printed when the GUI started)"
        if scope["type"] == "websocket":
            origin = headers.get("origin")
            if origin != f"http://{host}":
                return f"the live connection must come from the page's own origin, not {str(origin)[:80]!r}"
        return None
