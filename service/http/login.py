"""The login form, POST /login (wrong tokens rate-limited per client address) and
POST /logout.

With WETDEM_API_TOKEN set, the pages redirect here; a right token opens a session
(service.http.sessions) and sets its cookie (HttpOnly, SameSite=Strict, 12 h;
service.http.security). The token is checked first, in constant time: the right one always
signs in, even from an address locked out by wrong ones; a wrong one is counted, and
past the limit answered 429. POST /logout revokes the session in the database (a copy
of the cookie no longer works on any service process) and clears the cookie. Without a
token both redirect home. The form body is at most 16 KiB
(service.http.middleware.BodyLimit).
"""

import math
from urllib.parse import parse_qs, urlsplit

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from starlette.concurrency import run_in_threadpool

from . import security, sessions
from ..web.layout import esc, page


def router(app, settings) -> APIRouter:
    r = APIRouter(include_in_schema=False)

    @r.get("/login", response_class=HTMLResponse)
    def login_form(next: str = "/"):
        if not settings.api_token:
            return RedirectResponse("/", status_code=303)
        return _login_page(safe_next(next))

    def refuse(nxt, wait):
        wait = math.ceil(wait)
        return _login_page(nxt, error=f"Too many wrong tokens from this address: try again "
                                      f"in {wait} s.", status=429,
                           headers={"Retry-After": str(wait)})

    @r.post("/login")
    async def login(request: Request):
        if not settings.api_token:
            return RedirectResponse("/", status_code=303)
        raw = await request.body()      # at most 16 KiB: service.http.middleware.BodyLimit
        try:
            form = parse_qs(raw.decode("utf-8", "replace"), keep_blank_values=True,
                            max_num_fields=20)
        except ValueError:
            return Response("malformed login form", status_code=400)
        given = (form.get("token") or [""])[0]
        nxt = safe_next((form.get("next") or ["/"])[0])
        db = request.app.state.db
        if given and security.token_ok(given, settings.api_token):
            cookie = security.make_session(settings.api_token)
            expires = int(cookie.split(".", 1)[0])
            await run_in_threadpool(sessions.create, db, security.session_id(cookie),
                                    expires)
            await run_in_threadpool(sessions.purge, db, settings.login_window_s)
            resp = RedirectResponse(nxt, status_code=303)
            resp.set_cookie(security.SESSION_COOKIE, cookie,
                            max_age=security.SESSION_SECONDS, path="/", httponly=True,
                            samesite="strict", secure=request.url.scheme == "https")
            return resp
        wait = await run_in_threadpool(
            sessions.count_failure, db, sessions.client_address(request),
            settings.login_max_failures, settings.login_window_s)
        await run_in_threadpool(sessions.purge, db, settings.login_window_s)
        if wait is not None:
            return refuse(nxt, wait)
        return _login_page(nxt, error="That is not the service's API token.", status=401)

    @r.post("/logout")
    async def logout(request: Request):
        """Revokes the session (if its cookie is this service's) and clears the cookie;
        back to the login form (or home without a token)."""
        cookie = request.cookies.get(security.SESSION_COOKIE)
        if settings.api_token and security.session_ok(cookie, settings.api_token):
            await run_in_threadpool(sessions.revoke, request.app.state.db,
                                    security.session_id(cookie))
        resp = RedirectResponse("/login" if settings.api_token else "/", status_code=303)
        resp.delete_cookie(security.SESSION_COOKIE, path="/", httponly=True,
                           samesite="strict", secure=request.url.scheme == "https")
        return resp

    return r


def safe_next(nxt) -> str:
    """`nxt` if it is a path on this site, else "/": never a URL to another host."""
    if (not nxt or not nxt.startswith("/") or nxt.startswith("//") or "\\" in nxt
            or any(ord(c) < 32 or ord(c) == 127 for c in nxt)):
        return "/"
    parts = urlsplit(nxt)
    if parts.scheme or parts.netloc or parts.path == "/login":
        return "/"
    return nxt


def _login_page(nxt, error=None, status=200, headers=None):
    err = f'<p class="error" role="alert">{esc(error)}</p>' if error else ""
    body = f"""
<section class="panel login">
<h1>Sign in</h1>
<p>This service needs its API token (<code>WETDEM_API_TOKEN</code>).</p>
{err}
<form method="post" action="/login">
<input type="hidden" name="next" value="{esc(nxt)}">
<label for="token">API token</label>
<input type="password" id="token" name="token" autocomplete="current-password" required
autofocus>
<button type="submit">Sign in</button>
</form>
</section>
"""
    resp = page("Sign in", body, kind="login", status=status, inline_css=True)
    resp.headers.update(headers or {})
    return resp
