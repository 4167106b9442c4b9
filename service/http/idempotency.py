"""Idempotency-Key for POST /v1/jobs and POST /v1/sweeps (table idempotency_keys).

The first answer to a (route, key) is stored for `idempotency_seconds` (24 h) in the same
transaction that stores the job or sweep, so a crash leaves both or neither. The same key
with the same body gets that answer again (same status and JSON) and stores nothing; with
another body, a 422 naming the header. Two racing requests with one key: the unique
constraint fails the second's transaction whole, which then answers with the first's.
"""

import hashlib
import json
import re
import time

from fastapi import HTTPException
from fastapi.encoders import jsonable_encoder
from fastapi.responses import JSONResponse
from sqlalchemy import text
from sqlalchemy.exc import IntegrityError

HEADER = "Idempotency-Key"
MAX_KEY = 200
_KEY = re.compile(r"[\x21-\x7e]+")        # visible ASCII, no spaces


def _unprocessable(msg):
    return HTTPException(422, detail=[{"loc": ["header", HEADER], "msg": msg,
                                       "type": "value_error"}])


def check_key(key):
    if key is None:
        return None
    if not 1 <= len(key) <= MAX_KEY or not _KEY.fullmatch(key):
        raise _unprocessable(f"must be 1 to {MAX_KEY} visible ASCII characters "
                             f"(a UUID, say)")
    return key


def body_hash(model) -> str:
    payload = json.dumps(model.model_dump(mode="json"), sort_keys=True,
                         separators=(",", ":"))
    return hashlib.sha256(payload.encode()).hexdigest()


def lookup(conn, route, key, since):
    return conn.execute(text(
        "SELECT body_hash, response_status, response_json FROM idempotency_keys "
        "WHERE route = :r AND key = :k AND created_at >= :since"),
        {"r": route, "k": key, "since": since}).fetchone()


def remember(conn, route, key, digest, status, content, since, now=None):
    """Store the answer; an expired row of the same key (created before `since`, not
    purged yet) makes way. A live one makes the INSERT fail (IntegrityError)."""
    now = time.time() if now is None else now
    conn.execute(text("DELETE FROM idempotency_keys WHERE route = :r AND key = :k "
                      "AND created_at < :since"), {"r": route, "k": key, "since": since})
    conn.execute(text(
        "INSERT INTO idempotency_keys (route, key, body_hash, response_status, "
        "response_json, created_at) VALUES (:r, :k, :h, :s, :j, :t)"),
        {"r": route, "k": key, "h": digest, "s": status, "j": json.dumps(content),
         "t": now})


def purge(conn, before):
    """Delete the keys stored before `before` (the sweeper calls this)."""
    return conn.execute(text("DELETE FROM idempotency_keys WHERE created_at < :t"),
                        {"t": before}).rowcount


def _replay(prev, digest):
    if prev.body_hash != digest:
        raise _unprocessable("this key was already used with a different request body; "
                             "use a new key for a new request")
    return JSONResponse(status_code=prev.response_status,
                        content=json.loads(prev.response_json),
                        headers={"Idempotent-Replayed": "true"})


def run_once(db, route, key, digest, ttl, create, status=201):
    """`create(conn)` → the response content, stored with the key (if any) in the same
    write transaction. Returns a JSONResponse."""
    if key is None:
        with db.write() as conn:
            return JSONResponse(status_code=status, content=jsonable_encoder(create(conn)))
    since = time.time() - ttl
    try:
        with db.write() as conn:
            prev = lookup(conn, route, key, since)
            if prev is not None:
                return _replay(prev, digest)
            content = jsonable_encoder(create(conn))
            remember(conn, route, key, digest, status, content, since)
        return JSONResponse(status_code=status, content=content)
    except IntegrityError:
        with db.read() as conn:
            prev = lookup(conn, route, key, since)
        if prev is None:
            raise
        return _replay(prev, digest)
