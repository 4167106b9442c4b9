"""Pure ASGI middleware of the service, outermost first (docs/security.md):

- `Replica`: every answer carries `X-Wetdem-Replica: <replica id>` (WETDEM_REPLICA_ID,
  default host:pid), so that behind a reverse proxy one can tell which service process
  answered.
- `Forwarded`: only with WETDEM_FORWARDED_ALLOW_IPS set, and only for a peer it names,
  the client address and scheme come from X-Forwarded-For and X-Forwarded-Proto
  (uvicorn's ProxyHeadersMiddleware); otherwise no proxy header is believed (`wetdem
  serve` starts uvicorn with its own proxy-header handling off).
- `BodyLimit`: counts the bytes of the `http.request` messages as they arrive (chunked
  bodies included) and answers 413 as soon as the total passes the limit of the path's
  prefix, without reading the rest; a `Content-Length` over the limit is answered before
  anything is read.
- `Guard`: the Host check (no DNS rebinding on a tokenless bind), the worker token on
  /v1/worker/ (security.worker_gate), the token (bearer, or a session cookie that is
  signed, unexpired and not revoked in the database: service.http.sessions) and the Origin
  check of cookie-authenticated state-changing requests.
- `JsonGuard`: a JSON body (already bounded by BodyLimit) is checked by
  `service.http.jsonbody` — depth, non-finite numbers, lone surrogates — and refused with a
  422 naming the place before FastAPI parses it; an accepted body is replayed as is.
"""

from urllib.parse import quote

from starlette.concurrency import run_in_threadpool
from starlette.datastructures import Headers
from starlette.responses import JSONResponse, RedirectResponse

from . import jsonbody, security, sessions

BODY_METHODS = ("POST", "PUT", "PATCH", "DELETE")


class BodyTooLarge(Exception):
    pass


def _too_large(limit, size=None):
    got = f"request body of {size} bytes" if size is not None else "request body"
    return JSONResponse(status_code=413, headers={"Connection": "close"}, content={
        "detail": f"{got} is over the limit of {limit} bytes for this route"})


class BodyLimit:
    """`limits`: [(path prefix, bytes)], first match wins; else `default`."""

    def __init__(self, app, default, limits=()):
        self.app, self.default, self.limits = app, default, list(limits)

    def limit_for(self, path):
        for prefix, limit in self.limits:
            if path.startswith(prefix):
                return limit
        return self.default

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.limit_for(scope["path"])
        size = Headers(scope=scope).get("content-length")
        if size is not None:
            if not size.strip().isdigit():
                return await JSONResponse(status_code=400, content={
                    "detail": "Content-Length must be a number of bytes"})(scope, receive,
                                                                             send)
            if int(size) > limit:
                return await _too_large(limit, int(size))(scope, receive, send)
        total, over, started = 0, False, False

        async def limited_receive():
            nonlocal total, over
            if over:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                total += len(message.get("body", b""))
                if total > limit:
                    over = True
                    raise BodyTooLarge()
            return message

        async def tracking_send(message):
            nonlocal started
            if over and not started:
                return          # the app's own answer to the cut body: ours goes instead
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge:
            pass
        if over and not started:
            await _too_large(limit)(scope, receive, send)


class Replica:
    """Adds the X-Wetdem-Replica header to every HTTP answer."""

    def __init__(self, app, replica):
        self.app, self.header = app, (b"x-wetdem-replica", replica.encode("latin-1"))

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def tagged(message):
            if message["type"] == "http.response.start":
                message = {**message,
                           "headers": [*message.get("headers", ()), self.header]}
            await send(message)

        await self.app(scope, receive, tagged)


class Forwarded:
    """`trusted`: WETDEM_FORWARDED_ALLOW_IPS (None: pass requests on untouched)."""

    def __init__(self, app, trusted=None):
        if trusted:
            from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware

            app = ProxyHeadersMiddleware(app, trusted_hosts=trusted)
        self.app = app

    async def __call__(self, scope, receive, send):
        await self.app(scope, receive, send)


class Guard:
    """Host (tokenless), token, Origin; `settings` gives the token."""

    def __init__(self, app, settings):
        self.app, self.settings = app, settings

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = Headers(scope=scope)
        token = self.settings.api_token
        if not token and not security.host_is_loopback(headers.get("host")):
            return await JSONResponse(status_code=421, content={
                "detail": "this service has no API token and answers only requests for "
                          "127.0.0.1, localhost or [::1] (the Host header names "
                          "another host: DNS rebinding?)"})(scope, receive, send)
        gate = security.worker_gate(scope["path"], headers, self.settings.worker_token)
        if isinstance(gate, tuple):    # the worker token's routes, or its misuse
            return await JSONResponse(status_code=gate[0], content={"detail": gate[1]},
                                      headers={"WWW-Authenticate": "Bearer"})(
                scope, receive, send)
        if gate == "worker":
            return await self.app(scope, receive, send)
        auth = security.authenticate(scope["path"], headers, token)
        if auth == "cookie":            # signed and unexpired: is it still live?
            sid = security.session_id(security.session_cookie(headers))
            if not await run_in_threadpool(sessions.alive, scope["app"].state.db, sid):
                auth = None
        if auth is None:
            if scope["method"] == "GET" and "text/html" in headers.get("accept", ""):
                target = scope["path"]
                if scope.get("query_string"):
                    target += "?" + scope["query_string"].decode("latin-1")
                resp = RedirectResponse(f"/login?next={quote(target)}", status_code=303)
            else:
                resp = JSONResponse(status_code=401, headers={"WWW-Authenticate": "Bearer"},
                                    content={"detail": "this service needs its API token: "
                                                       "Authorization: Bearer <token>"})
            return await resp(scope, receive, send)
        if scope["method"] in BODY_METHODS:
            problem = security.origin_problem(scope, headers, auth)
            if problem:
                return await JSONResponse(status_code=403, content={"detail": problem})(
                    scope, receive, send)
        await self.app(scope, receive, send)


def _is_json(content_type):
    if not content_type:
        return False
    kind = content_type.split(";", 1)[0].strip().lower()
    return kind == "application/json" or (kind.startswith("application/")
                                          and kind.endswith("+json"))


class JsonGuard:
    """`max_bytes`: the most it buffers (the routes' limit; /v1/worker/ uploads may be
    larger under BodyLimit but are never buffered here as JSON)."""

    def __init__(self, app, max_depth, max_bytes):
        self.app, self.max_depth, self.max_bytes = app, max_depth, max_bytes

    async def __call__(self, scope, receive, send):
        if (scope["type"] != "http" or scope["method"] not in BODY_METHODS
                or not _is_json(Headers(scope=scope).get("content-type"))):
            return await self.app(scope, receive, send)
        chunks, more, total = [], True, 0
        while more:
            message = await receive()
            if message["type"] != "http.request":   # the client went away
                return
            chunks.append(message.get("body", b""))
            total += len(chunks[-1])
            if total > self.max_bytes:
                return await _too_large(self.max_bytes)(scope, receive, send)
            more = message.get("more_body", False)
        raw = b"".join(chunks)
        errors = jsonbody.problems(raw, self.max_depth) if raw else []
        if errors:
            return await JSONResponse(status_code=422, content={"detail": [
                {"loc": loc, "msg": msg, "type": "value_error"} for loc, msg in errors]})(
                scope, receive, send)
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": raw, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)
