"""What the route modules share: the 422 shape, the actor name, the database, the
figure caches' writes."""

from fastapi import HTTPException

from ..db import Database
from ..http.uploads import temp_beside

ACTOR = "api"


def unprocessable(errors):
    """422 in FastAPI's shape: detail = [{loc, msg, type}]."""
    return HTTPException(status_code=422, detail=[
        {"loc": list(loc), "msg": msg, "type": "value_error"} for loc, msg in errors])


def spec_errors(exc, prefix):
    return [(prefix + (p.split(".") if p else []), m) for p, m in exc.errors]


def db_of(app) -> Database:
    return app.state.db


def store_cached(path, data: bytes):
    """Write a cache file whole or not at all (concurrent renders of it race harmlessly)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_beside(path)
    tmp.write_bytes(data)
    tmp.replace(path)
