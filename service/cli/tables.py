"""How results look: tables on a terminal (rich), tab-separated lines when piped; the
number, time and progress formats; the one-line descriptions of jobs and sweeps."""

import json
import sys

import typer

HEADLINE = ("delta_e", "e_after", "k0_after", "fractal_B")  # sweep table columns


def number(v):
    """The one number format of the CLI: 4 significant digits, never fixed decimals
    (−7.126e−08 stays −7.126e-08, −0.00571 stays −0.00571)."""
    return f"{v:.4g}"


def cell(v):
    if v is None or v == "":
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return number(v)
    if isinstance(v, (list, tuple)):
        return ";".join(cell(x) for x in v)
    if isinstance(v, dict):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def width():
    """The terminal's width in characters (COLUMNS, else the terminal's, else 100)."""
    import shutil

    return shutil.get_terminal_size((100, 24)).columns


GAP = 2  # spaces between columns


def layout(columns, cells, limit, keep=(), prefer=()):
    """How a table fits `limit` characters without cutting a cell: ("table", the
    indices of the columns shown, the names left out) or ("records", all, []). The
    first column and the `keep` columns (Δe) are never left out; if they alone do not
    fit, one record per row (one field per line). The `prefer` columns are added before
    the others while they fit."""
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]

    def total(idx):
        return sum(widths[i] for i in idx) + GAP * max(len(idx) - 1, 0)

    every = list(range(len(columns)))
    if total(every) <= limit:
        return "table", every, []
    shown = [i for i in every if i == 0 or columns[i] in keep]
    if total(shown) > limit:
        return "records", every, []
    order = [i for i in every if columns[i] in prefer] + every
    for i in order:
        if i not in shown and total(shown + [i]) <= limit:
            shown.append(i)
    shown.sort()
    return "table", shown, [columns[i] for i in every if i not in shown]


def keep_delta_e(columns):
    return [c for c in columns if c.startswith(("delta_e", "Δe"))]


def table(columns, rows, title=None, keep=None, prefer=(), ids=()):
    """A table on a terminal that never cuts a cell: all columns if they fit, else the
    columns that fit (the identifying `ids` — the varied parameters, σv — and Δe always
    among them) and a line naming those left out, else one record per row; short
    headers with units (service/cli/headers.py). Tab-separated lines (header first,
    every column, the real names) when piped."""
    cells = [[cell(v).replace("\t", " ").replace("\n", " ") for v in r] for r in rows]
    if not sys.stdout.isatty():
        typer.echo("\t".join(columns))
        for r in cells:
            typer.echo("\t".join(r))
        return
    from .headers import display

    keep = set(keep_delta_e(columns) if keep is None else keep) | set(ids)
    heads = display(columns)
    by_head = dict(zip(heads, columns))
    limit = width()
    how, shown, left = layout(heads, cells, limit,
                              [h for h, c in zip(heads, columns) if c in keep],
                              [h for h, c in zip(heads, columns) if c in prefer])
    left = [by_head.get(h, h) for h in left]
    columns = heads
    if title:
        typer.echo(title)
    if how == "records":
        kw = max(len(c) for c in columns)
        for k, r in enumerate(cells):
            if k:
                typer.echo("")
            for c, v in zip(columns, r):
                typer.echo(f"{c:<{kw}}  {v}")
        return
    numeric = [bool(rows) and all(isinstance(r[i], (int, float)) and not isinstance(
        r[i], bool) for r in rows if r[i] is not None) for i in range(len(columns))]
    widths = {i: max([len(columns[i])] + [len(r[i]) for r in cells]) for i in shown}

    def line(values):
        return (" " * GAP).join(v.rjust(widths[i]) if numeric[i] else v.ljust(widths[i])
                                for i, v in zip(shown, values)).rstrip()

    typer.echo(line([columns[i] for i in shown]))
    typer.echo(line(["-" * widths[i] for i in shown]))
    for r in cells:
        typer.echo(line([r[i] for i in shown]))
    if left:
        import textwrap

        typer.echo(textwrap.fill(
            f"({len(left)} column{'s' if len(left) != 1 else ''} left out to fit {limit} "
            f"characters: {', '.join(left)}; widen the terminal, or use --json or --csv)",
            width=max(limit, 20), break_long_words=False, break_on_hyphens=False))


def fields(pairs, title=None):
    """Key-value lines of the fields that have a value: aligned on a terminal,
    tab-separated when piped."""
    pairs = [(k, cell(v)) for k, v in pairs if v is not None and v != ""]
    if not sys.stdout.isatty():
        for k, v in pairs:
            typer.echo(f"{k}\t{v}")
        return
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    console = Console()
    if title:
        console.print(Text(title, style="bold"))
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="dim", no_wrap=True)
    grid.add_column(overflow="fold")
    for k, v in pairs:
        grid.add_row(k, Text(v))
    console.print(grid)


def when(iso):
    """ISO time as local time on a terminal, as is when piped."""
    if not iso or not sys.stdout.isatty():
        return iso
    import datetime as dt

    return dt.datetime.fromisoformat(iso).astimezone().strftime("%Y-%m-%d %H:%M:%S")


def when_in(iso, timezone):
    """ISO time in the given IANA zone: 'YYYY-MM-DD HH:MM:SS Zone' on a terminal, ISO
    with the zone's offset when piped (the zone itself is in its own column)."""
    if not iso:
        return iso
    import datetime as dt
    import zoneinfo

    try:
        t = dt.datetime.fromisoformat(iso).astimezone(zoneinfo.ZoneInfo(timezone))
    except (zoneinfo.ZoneInfoNotFoundError, ValueError, TypeError):
        return iso
    return t.isoformat() if not sys.stdout.isatty() else \
        f"{t:%Y-%m-%d %H:%M:%S} {timezone}"


def pct(fraction):
    """A percentage that reads 100% only when it is (99.6 % shows 99%)."""
    v = 100 * (fraction or 0)
    return f"{v:.0f}%" if v >= 100 or v < 99.5 else "99%"


SUMMARY_COLUMNS = ("sigma_v_mpa", "kind", "e_before", "e_after", "delta_e", "k0_before",
                   "k0_after", "n_particles_before", "n_particles_after", "fractal_B",
                   "k0_eq10_after")


def print_summary(summary):
    """A run's summary: a row per wetting stress, on the sweep tables' formatter (4
    significant digits, σv and Δe always shown, no line past the terminal), under a
    line of totals on a terminal."""
    rows = []
    for w in summary["wetting"]:
        b = None if w.get("kind") == "lubrication" else (w.get("fractal_after") or {}).get("B")
        rows.append([w.get("sigma_v_mpa"), w.get("kind"), w.get("e_before"), w.get("e_after"),
                     w.get("delta_e"), w.get("k0_before"), w.get("k0_after"),
                     w.get("n_particles_before"), w.get("n_particles_after"), b,
                     w.get("k0_eq10_after")])
    timing = summary.get("timing") or {}
    title = (f"spec {str(summary.get('spec_hash', ''))[:12]}  steps {timing.get('steps')}  "
             f"wall {timing.get('wall_seconds', 0.0):.1f} s")
    table(list(SUMMARY_COLUMNS), rows, title=title, ids=["sigma_v_mpa"])
    for warning in summary.get("warnings") or []:
        typer.echo(f"warning: {warning}", err=True)


def sweep_table(summary):
    rows = summary["rows"]
    cols = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    plain = [k for k in cols if "@" not in k]
    aggregated = any(k.endswith(":mean") for k in cols)
    if aggregated:
        means = [k for k in cols if k.endswith(":mean") and k.split("@")[0] in HEADLINE]
        heads = [k.removesuffix(":mean") for k in means]

        def mean_ci(r, k):
            mean, lo, hi = r.get(k + ":mean"), r.get(k + ":ci95_low"), r.get(k + ":ci95_high")
            if mean is None:
                return None
            return number(mean) if lo is None else f"{number(mean)} ± {number((hi - lo) / 2)}"

        table(plain + [f"{k} (± 95% CI)" for k in heads],
              [[r.get(k) for k in plain] + [mean_ci(r, k) for k in heads] for r in rows],
              keep=[f"{k} (± 95% CI)" for k in heads if k.startswith("delta_e")],
              ids=_varied(plain), prefer=plain, title=f"sweep {summary['sweep_id']}: mean ± 95 % CI half-width over the "
                    f"folded replicates")
        return
    heads = [k for k in cols if "@" in k and k.split("@")[0] in HEADLINE]
    table(plain + heads, [[r.get(k) for k in plain + heads] for r in rows],
          ids=_varied(plain), prefer=[k for k in plain if k not in ("state", "error")],
          title=f"sweep {summary['sweep_id']}")


def _varied(columns):
    """The identifying columns of a sweep table: its varied parameters."""
    return [c for c in columns if "." in c or c == "override"]


def tidy_table(rows, sweep_id, aggregate=None):
    """The long format of a sweep: one row per (job, wetting stress); aggregated, one
    row per (other parameters, σv) with each metric as mean ± 95 % CI half-width."""
    cols = list(dict.fromkeys(k for r in rows for k in r))
    if not aggregate:
        ids = cols[2:cols.index("sigma_v_mpa") + 1] if "sigma_v_mpa" in cols else []
        table(cols, [[r.get(k) for k in cols] for r in rows], ids=ids,
              title=f"sweep {sweep_id}: one row per job and wetting stress")
        return
    metrics = [k.removesuffix("_mean") for k in cols if k.endswith("_mean")]
    stats = {f"{m}_{s}" for m in metrics for s in ("mean", "std", "n", "ci95_low",
                                                  "ci95_high")}
    plain = [k for k in cols if k not in stats]

    def mean_ci(r, m):
        mean, hi = r.get(f"{m}_mean"), r.get(f"{m}_ci95_high")
        if mean is None:
            return None
        return number(mean) if hi is None else f"{number(mean)} ± {number(hi - mean)}"

    table(plain + [f"{m} (± 95% CI)" for m in metrics],
          [[r.get(k) for k in plain] + [mean_ci(r, m) for m in metrics] for r in rows],
          keep=[f"{m} (± 95% CI)" for m in metrics if m.startswith("delta_e")],
          ids=_varied(plain) + [k for k in plain if k == "sigma_v_mpa"],
          prefer=[k for k in plain if k not in (aggregate, "converged")],
          title=f"sweep {sweep_id}: mean ± 95 % CI half-width over {aggregate}")


def show_job(job, n_events=10):
    eta = job.get("eta_seconds")
    fields([
        ("id", job["id"]), ("state", job["state"]), ("progress", pct(job["progress"])),
        ("phase", job["phase"]), ("message", job["message"]),
        ("eta", None if eta is None else f"{eta:.0f} s"),
        ("attempts", f"{job['attempts']}/{job['max_attempts']}"),
        ("priority", job["priority"]), ("sweep", job["sweep_id"]),
        ("params", job["params"] or None), ("spec_hash", job["spec_hash"]),
        ("engine_version", job["engine_version"]), ("reused_from", job["reused_from"]),
        ("result_checksum", job["result_checksum"]), ("worker", job["lease_owner"]),
        ("created", when(job["created_at"])), ("started", when(job["started_at"])),
        ("finished", when(job["finished_at"])), ("heartbeat", when(job["heartbeat_at"])),
    ], title=f"job {job['id']}")
    events = job.get("events") or []
    if events:
        recent = events[-n_events:]
        title = "events" if len(recent) == len(events) else \
            f"events (last {len(recent)} of {len(events)})"
        if sys.stdout.isatty():
            typer.echo()
        table(["at", "actor", "event", "detail"],
              [(when(e["at"]), e["actor"], e["event"], e.get("detail")) for e in recent],
              title=title)
    if job.get("error"):
        typer.echo("\nerror:")
        typer.echo(job["error"].rstrip())


def show_sweep(sweep, jobs):
    counts = sweep["counts"]
    fields([
        ("id", sweep["id"]), ("name", sweep["name"]), ("state", sweep["state"]),
        ("progress", sweep_pct(sweep)), ("jobs", sweep["n_jobs"]),
        ("counts", ", ".join(f"{n} {s}" for s, n in counts.items() if n) or None),
        ("varied", ", ".join(sweep["varied"]) or None), ("cancelled", sweep["cancelled"]),
        ("created", when(sweep["created_at"])),
    ], title=f"sweep {sweep['id']}")
    if jobs:
        if sys.stdout.isatty():
            typer.echo()
        varied = sweep["varied"]
        table(["id", "state", "progress", *varied, "attempts"],
              [(j["id"], j["state"], pct(j["progress"]),
                *(j["params"].get(p) for p in varied), f"{j['attempts']}/{j['max_attempts']}")
               for j in jobs], title="jobs")


def sweep_pct(s):
    """The sweep's progress; with cancelled jobs, of what ran."""
    text = pct(sweep_progress(s))
    if s.get("eta_seconds") is not None and not sweep_done(s):
        text += f", about {s['eta_seconds']:.0f} s left"
    c = s["counts"]
    if c.get("cancelled", 0):
        ran = c.get("succeeded", 0) + c.get("failed", 0)
        text += f" ({ran} of {s['n_jobs']} jobs finished, {c['cancelled']} cancelled)"
    return text


def sweep_progress(s):
    """The fraction of a sweep's work done, as the service counts it: a job that ran to
    an end counts 1, a cancelled one 0."""
    return min(max(float(s["progress"] or 0.0), 0.0), 1.0)


def sweep_done(s):
    return s["counts"].get("queued", 0) + s["counts"].get("running", 0) == 0


def sweep_ok(s):
    return not s["counts"].get("failed", 0) and not s["counts"].get("cancelled", 0)


def describe(kind, obj):
    if kind == "sweep":
        n = obj["counts"]
        done = n.get("succeeded", 0) + n.get("failed", 0)  # cancelled jobs did not run
        text = f"sweep {obj['id']} {obj['state']}: {done}/{obj['n_jobs']} done"
        extra = [f"{n[s]} {s}" for s in ("running", "failed", "cancelled") if n.get(s)]
        return text + (f" ({', '.join(extra)})" if extra else "")
    text = f"job {obj['id']} {obj['state']}"
    if obj["state"] == "running" and obj.get("phase"):
        text += f" · {obj['phase']}"
    return text


def phase_key(kind, obj):
    """What must change for a new log line (when stderr is not a terminal)."""
    if kind == "sweep":
        return tuple(sorted(obj["counts"].items()))
    return obj["state"], obj.get("phase")
