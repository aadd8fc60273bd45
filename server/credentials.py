"""Short-lived credentials derived from the server's token: a dashboard login session, an upload-only pass and a
download-only pass (recordings).

The token itself never reaches a browser. A credential is
``purpose.expiry.nonce.signature``, signed with HMAC-SHA256 under a key
derived from the token and the purpose, so an upload pass cannot be used as
a session and neither can be used as the token. Anyone who holds the token
(the API and the dashboard's process) can issue and check them; nothing is
stored.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets
import time

#: Name of the dashboard's login cookie (HttpOnly, SameSite=Strict).
SESSION_COOKIE = "cpgbot_session"
SESSION_S = 12 * 3600.0
UPLOAD_S = 3600.0
#: Header in which the dashboard's page sends its upload pass.
UPLOAD_HEADER = "X-Upload-Credential"
DOWNLOAD_S = 3600.0
#: Query parameter of a recording's download link that carries its pass: a link cannot set a header. The pass
#: opens ``GET /api/recordings/{name}`` alone, for an hour, as a pre-signed URL does.
DOWNLOAD_QUERY = "pass"


def _signature(token: str, payload: str) -> str:
    key = hmac.new(token.encode(), b"cpgbot-credential", hashlib.sha256).digest()
    digest = hmac.new(key, payload.encode(), hashlib.sha256).digest()
    return base64.urlsafe_b64encode(digest).decode().rstrip("=")


def issue(token: str, purpose: str, lifetime_s: float, now: float | None = None) -> str:
    """A credential for ``purpose`` ("session", "upload", "download") valid ``lifetime_s`` seconds from ``now``."""
    expiry = int((time.time() if now is None else now) + lifetime_s)
    payload = f"{purpose}.{expiry}.{secrets.token_urlsafe(9)}"
    return f"{payload}.{_signature(token, payload)}"


def valid(token: str | None, purpose: str, credential: str | None, now: float | None = None) -> bool:
    """True when ``credential`` was issued under ``token`` for ``purpose`` and has not expired."""
    if not token or not credential or credential.count(".") != 3:
        return False
    payload, signature = credential.rsplit(".", 1)
    kind, expiry, _nonce = payload.split(".")
    if not hmac.compare_digest(signature.encode(), _signature(token, payload).encode()):
        return False
    return kind == purpose and expiry.isdigit() and int(expiry) >= (time.time() if now is None else now)


def cookie_value(cookie_header: str | None, name: str = SESSION_COOKIE) -> str | None:
    """The value of cookie ``name`` in a ``Cookie`` header, if any."""
    for part in (cookie_header or "").split(";"):
        key, _, value = part.strip().partition("=")
        if key == name:
            return value
    return None
