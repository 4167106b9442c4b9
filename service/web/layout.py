"""What every page shares: formatting of values for the pages (each escaped) and the
page shell (head, navigation, footer, the 404 page)."""

import datetime as dt
import html
import json
import math
import re
from pathlib import Path

from fastapi.responses import HTMLResponse

from .. import reads

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"
TERMINAL = ("succeeded", "failed", "cancelled")
STATES = ("succeeded", "running", "queued", "failed", "cancelled")  # display order


# ------------------------------------------------------------------ formatting


def esc(v) -> str:
    return html.escape("" if v is None else str(v), quote=True)


def fmt(v, digits=4) -> str:
    """A value for a table cell (escaped): floats to `digits` significant digits, ints
    as they are, None/NaN as a dash, lists joined."""
    if v is None:
        return '<span class="na">—</span>'
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        s = f"{v:,}".replace(",", "\u202f") if abs(v) >= 10_000 else str(v)
        return s.replace("-", "−")
    if isinstance(v, float):
        if not math.isfinite(v):
            return '<span class="na">—</span>'
        s = f"{v:.{digits}g}"
        if "e" in s:
            mant, exp = s.split("e")
            s = f"{mant}×10<sup>{int(exp)}</sup>"
        return s.replace("-", "−")
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x, digits) for x in v)
    if isinstance(v, dict):
        return esc(json.dumps(v, sort_keys=True))
    return esc(v)


def when(t) -> str:
    """An epoch time or ISO string as `YYYY-MM-DD HH:MM:SS UTC` in a <time> element."""
    if t is None:
        return '<span class="na">—</span>'
    if isinstance(t, (int, float)):
        d = dt.datetime.fromtimestamp(t, dt.timezone.utc)
    else:
        d = dt.datetime.fromisoformat(str(t))
    return (f'<time datetime="{esc(d.isoformat())}">'
            f'{esc(d.strftime("%Y-%m-%d %H:%M:%S"))} UTC</time>')


def duration(s) -> str:
    if s is None:
        return ""
    s = int(round(s))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def badge(state) -> str:
    return f'<span class="badge s-{esc(state)}" data-f="state">{esc(state)}</span>'


def bar(progress, state) -> str:
    pct = max(0.0, min(1.0, float(progress or 0.0))) * 100
    return (f'<div class="progress" data-f="progress"><div class="bar s-{esc(state)}" '
            f'role="progressbar" aria-valuemin="0" aria-valuemax="100" '
            f'aria-valuenow="{pct:.0f}"><span style="width:{pct:.1f}%"></span></div>'
            f'<span class="pct" data-f="pct">{pct:.0f}%</span></div>')


def counts_text(counts, n_jobs) -> str:
    parts = [f"{counts[s]} {s}" for s in STATES if counts.get(s)]
    return f"{n_jobs} job{'s' if n_jobs != 1 else ''}" + "".join(" · " + p for p in parts)


def params_text(params) -> str:
    if not params:
        return '<span class="na">—</span>'
    return ", ".join(f"<code>{esc(k)}</code> = {fmt(v)}" for k, v in params.items())


def _mpa(tag) -> str:
    """'0.100MPa' or '0.1MPa' → '0.1 MPa'."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)MPa", tag)
    return f"{float(m.group(1)):g} MPa" if m else tag


# ------------------------------------------------------------------ the page shell


def _version():
    return reads.version()


def page(title, body, *, kind="", data=None, status=200, inline_css=False, crumbs=(),
         signed_in=False):
    """A whole HTML page. `inline_css` for the login form: /static needs the token;
    `signed_in` (a token is set) adds the sign-out button (POST /logout)."""
    v = esc(_version())
    if inline_css:
        head = f"<style>{(STATIC_DIR / 'app.css').read_text()}</style>"
        script = ""
    else:
        head = f'<link rel="stylesheet" href="/static/app.css?v={v}">'
        script = f'<script src="/static/app.js?v={v}" defer></script>'
    attrs = f' data-page="{esc(kind)}"' + "".join(
        f' data-{k}="{esc(val)}"' for k, val in (data or {}).items())
    nav = "".join(f' <span class="sep">/</span> {c}' for c in crumbs)
    logout = ('<form class="logout" method="post" action="/logout">'
              '<button type="submit">Sign out</button></form>' if signed_in else "")
    return HTMLResponse(status_code=status, content=f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{esc(title)} · wetdem</title>
<link rel="icon" href="data:,">
{head}
</head>
<body{attrs}>
<header class="top"><nav><a class="brand" href="/">wetdem</a>{nav}</nav>
<span id="live" class="live" aria-live="polite"></span>{logout}</header>
<main>
{body}
</main>
<footer>wetdem {v} · <a href="/docs">API documentation</a></footer>
{script}
</body>
</html>
""")


def not_found(what, ident, signed_in=False):
    body = (f'<h1>No {esc(what)} {esc(ident)}</h1>'
            f'<p>There is no {esc(what)} with the id <code>{esc(ident)}</code>; it may have '
            f'been deleted. <a href="/">Back to the sweeps and jobs</a>.</p>')
    return page(f"No {what} {ident}", body, kind="missing", status=404,
                signed_in=signed_in)
