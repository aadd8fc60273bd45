"""The API's own docs pages (/docs, /redoc) as they must be on a robot that is often offline.

Their scripts and styles come from the package (fastapi-offline), but
ReDoc's bundle still draws its vendor's logo from cdn.redoc.ly: offline a
request that fails, online a call home whenever someone reads the docs.
This middleware gives those two pages a Content-Security-Policy that lets
images come from the robot itself alone, so the browser never asks.
"""

from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

DOCS_PATHS = ("/docs", "/redoc")
#: Images from the page's own origin or inline; scripts, styles and workers as the pages had them.
DOCS_POLICY = b"img-src 'self' data:"


class DocsImagePolicy:
    """ASGI middleware: the docs pages' responses carry ``DOCS_POLICY``; every other response is untouched."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"] not in DOCS_PATHS:
            await self.app(scope, receive, send)
            return

        async def with_policy(message: Message) -> None:
            if message["type"] == "http.response.start":
                message = {
                    **message,
                    "headers": [*message.get("headers", []), (b"content-security-policy", DOCS_POLICY)],
                }
            await send(message)

        await self.app(scope, receive, with_policy)
