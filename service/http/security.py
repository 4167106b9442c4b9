"""Access control (docs/security.md): the pure checks; the session and login-limit
rows they rely on live in service/http/sessions.py.

The service binds to 127.0.0.1 by default; on any other address it refuses to start
without WETDEM_API_TOKEN. With a token set, every request but /healthz (and the login
form) needs it: `Authorization: Bearer <token>` for the API and the CLI, compared in
constant time, or — for the HTML pages and the page's own requests — a session cookie
(HttpOnly, SameSite=Strict) that the login form sets after checking the token. The cookie
is `<expires>.<session id>.<signature>`, signed with a key derived from the token; the
session id must also be live in the database (POST /logout revokes it).
"""

import hashlib
import hmac
import ipaddress
import secrets
import time

SESSION_COOKIE = "wetdem_session"
SESSION_SECONDS = 12 * 3600
OPEN_PATHS = ("/healthz", "/login", "/logout")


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


def make_session(token: str, now: float | None = None, sid: str | None = None) -> str:
    """A signed cookie value for session `sid` (a fresh random id if None)."""
    expires = int((now or time.time()) + SESSION_SECONDS)
    sid = sid or secrets.token_urlsafe(24)
    return f"{expires}.{sid}.{_sign(token, f'{expires}.{sid}')}"


def session_id(cookie: str | None) -> str | None:
    """The session id of a well-formed cookie value (its signature unchecked)."""
    parts = (cookie or "").split(".")
    return parts[1] if len(parts) == 3 and parts[1] else None


def session_ok(cookie: str | None, token: str, now: float | None = None) -> bool:
    """Signed with this token and not expired (whether it is revoked is the database's)."""
    parts = (cookie or "").split(".")
    if (len(parts) != 3 or not (parts[0].isascii() and parts[0].isdigit())
            or len(parts[0]) > 12 or not 0 < len(parts[1]) <= 64):
        return False
    expires, sid, sig = parts
    if int(expires) < (now or time.time()):
        return False
    return hmac.compare_digest(sig.encode(), _sign(token, f"{expires}.{sid}").encode())


def _cookie(headers, name):
    from starlette.requests import cookie_parser   # as request.cookies parses them

    return cookie_parser(headers.get("cookie", "")).get(name)


def session_cookie(headers) -> str | None:
    return _cookie(headers, SESSION_COOKIE)


def authenticate(path, headers, token: str | None):
    """How a request is let in: "none" (no token set), "bearer", "open" (/healthz,
    /login, /logout: the cookie grants nothing there), "cookie" (a signed, unexpired
    cookie: the caller still asks the database whether it was revoked), or None."""
    if not token:
        return "none"
    if token_ok(bearer(headers.get("authorization")), token):
        return "bearer"
    if path in OPEN_PATHS:
        return "open"
    if session_ok(_cookie(headers, SESSION_COOKIE), token):
        return "cookie"
    return None


def host_is_loopback(host: str | None) -> bool:
    """A Host header naming the loopback (127.0.0.1, localhost, [::1]; any port)."""
    if not host:
        return False
    host = host.strip().lower()
    if host.startswith("["):
        name = host[1:].split("]", 1)[0]
    else:
        name = host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    return name != "" and (name == "localhost" or is_loopback(name))


def own_origin(scope, headers) -> str:
    return f"{scope.get('scheme', 'http')}://{headers.get('host', '')}".lower()


def origin_problem(scope, headers, auth) -> str | None:
    """Why a state-changing request may not go on (CSRF), or None. A request let in by
    its session cookie must come from this site: Origin (or Referer without Origin)
    equal to the service's own origin. Without a token, a browser's request from another
    site (a foreign Origin or Referer) is refused too; the CLI sends neither."""
    if auth == "bearer":
        return None
    origin = headers.get("origin")
    source = origin
    if origin is None and headers.get("referer"):
        from urllib.parse import urlsplit

        parts = urlsplit(headers["referer"])
        source = f"{parts.scheme}://{parts.netloc}" if parts.scheme else "null"
    if source is None:
        if auth == "cookie":
            return ("a request signed in by the session cookie must carry an Origin (or "
                    "Referer) header of this site")
        return None
    if source.lower() != own_origin(scope, headers):
        return (f"cross-site request refused: Origin {source[:200]!r} is not this "
                f"service's origin")
    return None


WORKER_PREFIX = "/v1/worker/"


def worker_gate(path, headers, worker_token, api_token=None):
    """The worker token's rule, before the API token's: with WETDEM_WORKER_TOKEN set, the
    /v1/worker/ routes need it (the API token does not open them) and it opens nothing
    else. Returns None (go on to the API token check), "worker" (let in), or a
    (status, detail) refusal. Without a worker token the worker routes are guarded like
    the rest."""
    if not worker_token or path in OPEN_PATHS:
        return None
    given = bearer(headers.get("authorization"))
    if path.startswith(WORKER_PREFIX):
        if token_ok(given, worker_token):
            return "worker"
        return 401, ("the worker routes need the worker token: Authorization: Bearer "
                     "<WETDEM_WORKER_TOKEN>")
    if token_ok(given, worker_token):
        return 403, "the worker token may use only the /v1/worker/ routes"
    return None


def check_tokens(host: str, token: str | None, worker_token: str | None):
    """check_bind, and the worker token's rules: needed on a non-loopback bind, and not
    the API token (not even with other whitespace around it)."""
    check_bind(host, token)
    if not is_loopback(host) and not worker_token:
        raise InsecureBind(
            f"refusing to listen on {host}: set WETDEM_WORKER_TOKEN (the workers' token "
            f"for the /v1/worker/ routes) to serve workers beyond this machine, or bind "
            f"to 127.0.0.1")
    if worker_token and token and same_token(worker_token, token):
        raise InsecureBind("WETDEM_WORKER_TOKEN must differ from WETDEM_API_TOKEN (compared "
                           "without surrounding whitespace; the worker token opens only the "
                           "worker routes)")


def same_token(a: str, b: str) -> bool:
    """Equal once surrounding whitespace is stripped (so "t" and "t\\n" are one token)."""
    return hmac.compare_digest(a.strip().encode(), b.strip().encode())
