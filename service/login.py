"""The login form, POST /login (rate-limited per client address) and POST /logout.

With WETDEM_API_TOKEN set, the pages redirect here; a right token sets the session cookie
(HttpOnly, SameSite=Strict, 12 h; service.security), POST /logout clears it. Without a
token both redirect home. The form body is at most 16 KiB (service.middleware.BodyLimit).
"""

import math
from urllib.parse import parse_qs, urlsplit

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from . import security
from .web.layout import esc, page


def router(app, settings) -> APIRouter:
    r = APIRouter(include_in_schema=False)

    @r.get("/login", response_class=HTMLResponse)
    def login_form(next: str = "/"):
        if not settings.api_token:
            return RedirectResponse("/", status_code=303)
        return _login_page(safe_next(next))

    limiter = security.LoginLimiter(settings.login_max_failures, settings.login_window_s)

    @r.post("/login")
    async def login(request: Request):
        if not settings.api_token:
            return RedirectResponse("/", status_code=303)
        addr = request.client.host if request.client else "?"
        wait = limiter.retry_after(addr)
        if wait is not None:
            return _login_page("/", error=f"Too many wrong tokens from this address: try "
                                          f"again in {math.ceil(wait)} s.", status=429,
                               headers={"Retry-After": str(math.ceil(wait))})
        raw = await request.body()      # at most 16 KiB: service.middleware.BodyLimit
        try:
            form = parse_qs(raw.decode("utf-8", "replace"), keep_blank_values=True,
                            max_num_fields=20)
        except ValueError:
            return Response("malformed login form", status_code=400)
        given = (form.get("token") or [""])[0]
        nxt = safe_next((form.get("next") or ["/"])[0])
        if not given or not security.token_ok(given, settings.api_token):
            limiter.failed(addr)
            return _login_page(nxt, error="That is not the service's API token.", status=401)
        resp = RedirectResponse(nxt, status_code=303)
        resp.set_cookie(security.SESSION_COOKIE, security.make_session(settings.api_token),
                        max_age=security.SESSION_SECONDS, path="/", httponly=True,
                        samesite="strict", secure=request.url.scheme == "https")
        return resp

    @r.post("/logout")
    def logout(request: Request):
        """Clears the session cookie; back to the login form (or home without a token)."""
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
