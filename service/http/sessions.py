"""Login sessions and the login limiter, in the database (tables login_sessions and
login_failures), so that several service processes on one database agree.

- A session is a random id in the signed cookie (service.http.security); the database keeps
  the SHA-256 of it, its expiry and its revocation. Every request let in by a cookie
  asks `alive`; POST /logout calls `revoke`, after which no process accepts the cookie.
- The limiter counts wrong tokens per client address with one atomic upsert: the count
  and the decision are one statement, so concurrent wrong logins cannot all pass. At
  most `max_failures` per window (which starts at the address's first failure and
  lasts `window` seconds) are answered 401; the rest 429 until the window ends. Only
  failures are counted or refused: the right token is checked first and always passes.
"""

import hashlib
import time

from sqlalchemy import text

ADDRESS_CHARS = 100     # the column's width (a forwarded address is a header's text)
PURGE_EVERY_S = 60.0

_last_purge = 0.0


def _hash(sid: str) -> str:
    return hashlib.sha256(sid.encode("utf-8", "surrogateescape")).hexdigest()


def create(db, sid: str, expires_at: float, now: float | None = None):
    now = time.time() if now is None else now
    with db.write() as conn:
        conn.execute(text("INSERT INTO login_sessions (id_hash, created_at, expires_at) "
                          "VALUES (:h, :now, :exp)"),
                     {"h": _hash(sid), "now": now, "exp": float(expires_at)})


def alive(db, sid: str, now: float | None = None) -> bool:
    """Is this session stored, unexpired and not revoked? (False if the database fails.)"""
    now = time.time() if now is None else now
    try:
        with db.read() as conn:
            return conn.execute(text(
                "SELECT 1 FROM login_sessions WHERE id_hash = :h AND revoked_at IS NULL "
                "AND expires_at > :now"), {"h": _hash(sid), "now": now}).first() is not None
    except Exception:   # refuse rather than let a cookie in unchecked
        return False


def revoke(db, sid: str, now: float | None = None) -> bool:
    """Revoke a session everywhere; whether it was live."""
    now = time.time() if now is None else now
    with db.write() as conn:
        return conn.execute(text(
            "UPDATE login_sessions SET revoked_at = :now WHERE id_hash = :h "
            "AND revoked_at IS NULL"), {"h": _hash(sid), "now": now}).rowcount == 1


def client_address(request) -> str:
    """The client's address as the limiter keys it: the TCP peer, or the proxy's
    X-Forwarded-For client when WETDEM_FORWARDED_ALLOW_IPS trusts that peer
    (service.http.middleware.Forwarded)."""
    host = request.client.host if request.client else ""
    return (host or "?")[:ADDRESS_CHARS]


def count_failure(db, address: str, max_failures: int, window: float,
                  now: float | None = None) -> float | None:
    """Record one wrong token from `address`: None if it is within the limit (answer
    401), else the seconds until the address's window ends (answer 429)."""
    now = time.time() if now is None else now
    with db.write() as conn:
        failures, start = conn.execute(text(
            "INSERT INTO login_failures (address, window_start, failures) "
            "VALUES (:a, :now, 1) ON CONFLICT (address) DO UPDATE SET "
            "failures = CASE WHEN login_failures.window_start <= :lapsed THEN 1 "
            "ELSE login_failures.failures + 1 END, "
            "window_start = CASE WHEN login_failures.window_start <= :lapsed THEN :now "
            "ELSE login_failures.window_start END "
            "RETURNING failures, window_start"),
            {"a": address[:ADDRESS_CHARS], "now": now, "lapsed": now - window}).one()
    if failures <= max_failures:
        return None
    return max(start + window - now, 0.001)


def purge(db, window: float, now: float | None = None, force: bool = False):
    """Drop lapsed windows and expired sessions, at most once a minute per process,
    in a transaction of its own (a failure here changes nothing else)."""
    global _last_purge
    now = time.time() if now is None else now
    if not force and now - _last_purge < PURGE_EVERY_S:
        return
    _last_purge = now
    try:
        with db.write() as conn:
            conn.execute(text("DELETE FROM login_failures WHERE window_start <= :lapsed"),
                         {"lapsed": now - window})
            conn.execute(text("DELETE FROM login_sessions WHERE expires_at <= :now"),
                         {"now": now})
    except Exception:   # two processes purging at once; the next purge catches up
        pass
