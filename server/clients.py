"""Who is using the server: the addresses that made an HTTP request lately, for the status's ``clients``."""

from __future__ import annotations

import threading
import time

from starlette.types import ASGIApp, Receive, Scope, Send

#: An address counts as a client for this long (s) after its last request.
WINDOW_S = 10.0
#: At most this many addresses are remembered: a LAN neighbour cycling through source addresses cannot grow it.
MAX_PEERS = 1024


class PeerLog:
    """Each peer's (host address's) time of its last request, on ``time.monotonic()``."""

    def __init__(self, window_s: float = WINDOW_S, max_peers: int = MAX_PEERS) -> None:
        self.window_s = window_s
        self.max_peers = max_peers
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()

    def seen(self, host: str) -> None:
        now = time.monotonic()
        with self._lock:
            self._last.pop(host, None)  # re-inserted last: the dict stays in order of last request
            self._last[host] = now
            while len(self._last) > self.max_peers:
                del self._last[next(iter(self._last))]

    def recent(self) -> int:
        """How many peers made a request within the window."""
        since = time.monotonic() - self.window_s
        with self._lock:
            return sum(1 for t in self._last.values() if t >= since)


class CountPeers:
    """ASGI middleware: note the peer of every HTTP request that reaches the app (after the guard's checks)."""

    def __init__(self, app: ASGIApp, log: PeerLog) -> None:
        self.app = app
        self.log = log

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope.get("client"):
            self.log.seen(scope["client"][0])
        await self.app(scope, receive, send)
