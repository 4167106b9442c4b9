"""Access control (design.md "Security").

The service binds to 127.0.0.1 by default; on any other address it refuses to start
without WETDEM_API_TOKEN. With a token set, every request but /healthz (and the login
form) needs it: `Authorization: Bearer <token>` for the API and the CLI, compared in
constant time, or — for the HTML pages and the page's own requests — a session cookie
(HttpOnly, SameSite=Strict) that the login form sets after checking the token.
"""

import hashlib
import hmac
import ipaddress
import time

SESSION_COOKIE = "wetdem_session"
SESSION_SECONDS = 12 * 3600
OPEN_PATHS = ("/healthz", "/login")


class InsecureBind(SystemExit):
    pass


def is_loopback(host: str) -> bool:
    if host in ("localhost",):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(host: str, token: str | None):
    """Refuse a non-loopback bind without a token (raises InsecureBind)."""
    if not is_loopback(host) and not token:
        raise InsecureBind(
            f"refusing to listen on {host}: set WETDEM_API_TOKEN to serve beyond this "
            f"machine (every request will then need it), or bind to 127.0.0.1")


def token_ok(given: str | None, token: str) -> bool:
    return given is not None and hmac.compare_digest(given.encode(), token.encode())


def bearer(header: str | None) -> str | None:
    if header and header.lower().startswith("bearer "):
        return header[7:].strip()
    return None


def _sign(token: str, payload: str) -> str:
    key = hashlib.sha256(b"wetdem-session:" + token.encode()).digest()
    return hmac.new(key, payload.encode(), hashlib.sha256).hexdigest()


def make_session(token: str, now: float | None = None) -> str:
    expires = int((now or time.time()) + SESSION_SECONDS)
    return f"{expires}.{_sign(token, str(expires))}"


def session_ok(cookie: str | None, token: str, now: float | None = None) -> bool:
    if not cookie or "." not in cookie:
        return False
    expires, sig = cookie.split(".", 1)
    if not expires.isdigit() or int(expires) < (now or time.time()):
        return False
    return hmac.compare_digest(sig, _sign(token, expires))


def authorized(request, token: str | None) -> bool:
    if not token:
        return True
    path = request.url.path
    if path in OPEN_PATHS:
        return True
    if token_ok(bearer(request.headers.get("authorization")), token):
        return True
    return session_ok(request.cookies.get(SESSION_COOKIE), token)
