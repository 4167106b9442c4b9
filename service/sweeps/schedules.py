"""Schedules: cron expressions that submit a sweep template (docs/service.md "Schedules").

The service fires due schedules every second. A firing is recorded once — the table
schedule_firings is unique per (schedule, fire time) — and the sweep is created in the
same transaction as that record, so with two service processes the second one's insert
fails and it creates nothing. A schedule missed while the service was down fires once on
start, for its latest due tick, not once per missed tick.
"""

import datetime as dt
import json
import re
import threading
import time
import zoneinfo

from croniter import CroniterBadDateError, croniter
from sqlalchemy import text
from pydantic import ValidationError
from sqlalchemy.exc import IntegrityError

from .. import queue

ACTOR = "scheduler"


MAX_YEARS_TO_NEXT = 5      # a cron that does not fire within this is refused
INTERVAL_SAMPLES = 500     # ticks looked at for the shortest interval


def check(cron, timezone, min_interval_s=None, now=None):
    """(field, message) pairs for a bad cron expression or time zone: not cron, with a
    random (R) or hashed (H) field, never firing (no tick within 5 years, e.g.
    `0 0 30 2 *`), firing faster than `min_interval_s` (WETDEM_MIN_SCHEDULE_INTERVAL_S),
    or an unknown zone."""
    zone, zone_errors = None, []
    if not isinstance(timezone, str) or len(timezone) > 64:
        zone_errors.append(("timezone", "must be an IANA time zone name of at most 64 "
                                        "characters"))
    else:
        try:
            zone = zoneinfo.ZoneInfo(timezone)
        except (zoneinfo.ZoneInfoNotFoundError, ValueError, TypeError, OSError):
            zone_errors.append(("timezone", f"unknown time zone {timezone!r} (an IANA name "
                                            f"such as UTC or Europe/Paris)"))
    return _cron_errors(cron, zone, min_interval_s, now) + zone_errors


FIELDS = ("minute", "hour", "day of month", "month", "day of week", "second", "year")
_NAMES = re.compile(r"JAN|FEB|MAR|APR|MAY|JUN|JUL|AUG|SEP|OCT|NOV|DEC|"
                    r"SUN|MON|TUE|WED|THU|FRI|SAT", re.IGNORECASE)


def _random_fields(cron):
    """(field name, value) of the fields with croniter's R (random) or H (hashed) values:
    each croniter picks its own, so the ticks would move at every computation (a
    schedule `* * * * * R` would fire seconds apart)."""
    if cron.lstrip().startswith("@"):
        return []
    return [(FIELDS[k] if k < len(FIELDS) else f"field {k + 1}", f)
            for k, f in enumerate(cron.split()) if re.search("[RH]", _NAMES.sub("", f),
                                                             re.IGNORECASE)]


def _cron_errors(cron, zone, min_interval_s, now):
    if isinstance(cron, str) and len(cron) <= 200:
        bad = _random_fields(cron)
        if bad:
            return [("cron", f"the {name} field {value!r} of {cron!r} is random (R) or "
                             f"hashed (H): give fixed values") for name, value in bad]
    if not isinstance(cron, str) or len(cron) > 200 or not croniter.is_valid(cron):
        shown = repr(cron[:200]) if isinstance(cron, str) else "this value"
        return [("cron", f"not a cron expression: {shown} (five fields, or six with "
                         f"seconds last)")]
    start = dt.datetime.fromtimestamp(time.time() if now is None else now,
                                      zone or dt.timezone.utc)
    try:
        it = croniter(cron, start, max_years_between_matches=MAX_YEARS_TO_NEXT)
        prev = it.get_next(float)
    except (CroniterBadDateError, ValueError, OverflowError):
        return [("cron", f"{cron!r} never fires (no tick within {MAX_YEARS_TO_NEXT} "
                         f"years)")]
    for _ in range(INTERVAL_SAMPLES if min_interval_s else 0):
        try:
            nxt = it.get_next(float)
        except (CroniterBadDateError, ValueError, OverflowError):
            break
        if nxt - prev < min_interval_s:
            return [("cron", f"{cron!r} has ticks {nxt - prev:g} s apart, closer than "
                             f"WETDEM_MIN_SCHEDULE_INTERVAL_S = {min_interval_s:g} s")]
        prev = nxt
    return []


def _at(t, timezone):
    return dt.datetime.fromtimestamp(t, zoneinfo.ZoneInfo(timezone))


def next_after(cron, timezone, t):
    """The first tick strictly after t [epoch s], in the schedule's time zone."""
    return croniter(cron, _at(t, timezone)).get_next(dt.datetime).timestamp()


def latest_due(cron, timezone, t):
    """The last tick at or before t."""
    nxt = next_after(cron, timezone, t - 1e-6)
    if nxt <= t:
        return nxt
    return croniter(cron, _at(t, timezone)).get_prev(dt.datetime).timestamp()


def create(conn, name, cron, timezone, sweep_body, enabled):
    sid = queue.new_id("c")
    now = time.time()
    conn.execute(text(
        "INSERT INTO schedules (id, name, cron, timezone, sweep_json, enabled, next_fire_at, "
        "last_fire_at, created_at, updated_at) VALUES (:id, :name, :cron, :tz, :sweep, :en, "
        ":next, NULL, :now, :now)"),
        {"id": sid, "name": name, "cron": cron, "tz": timezone,
         "sweep": json.dumps(sweep_body, sort_keys=True), "en": bool(enabled),
         "next": next_after(cron, timezone, now), "now": now})
    return sid


def update(conn, sid, changes):
    """Apply a PATCH (name, cron, timezone, sweep, enabled); recompute the next tick."""
    row = get(conn, sid)
    if row is None:
        return None
    merged = {**row, **{k: v for k, v in changes.items() if v is not None}}
    now = time.time()
    conn.execute(text(
        "UPDATE schedules SET name = :name, cron = :cron, timezone = :tz, sweep_json = :sweep, "
        "enabled = :en, next_fire_at = :next, updated_at = :now WHERE id = :id"),
        {"id": sid, "name": merged["name"], "cron": merged["cron"], "tz": merged["timezone"],
         "sweep": json.dumps(merged["sweep"], sort_keys=True), "en": bool(merged["enabled"]),
         "next": next_after(merged["cron"], merged["timezone"], now), "now": now})
    return get(conn, sid)


def delete(conn, sid):
    conn.execute(text("DELETE FROM schedule_firings WHERE schedule_id = :id"), {"id": sid})
    return conn.execute(text("DELETE FROM schedules WHERE id = :id RETURNING id"),
                        {"id": sid}).fetchone() is not None


def _row(r):
    d = dict(r._mapping)
    d["sweep"] = json.loads(d.pop("sweep_json"))
    d["enabled"] = bool(d["enabled"])
    return d


def get(conn, sid):
    r = conn.execute(text("SELECT id, name, cron, timezone, sweep_json, enabled, next_fire_at, "
                          "last_fire_at, created_at, updated_at FROM schedules WHERE id = :id"),
                     {"id": sid}).fetchone()
    return None if r is None else _row(r)


def list_all(conn):
    rows = conn.execute(text("SELECT id, name, cron, timezone, sweep_json, enabled, "
                             "next_fire_at, last_fire_at, created_at, updated_at "
                             "FROM schedules ORDER BY created_at DESC, id"))
    return [_row(r) for r in rows]


def firings(conn, sid, limit=100):
    rows = conn.execute(text("SELECT fire_time, fired_at, sweep_id, error FROM "
                             "schedule_firings WHERE schedule_id = :id "
                             "ORDER BY fire_time DESC LIMIT :lim"), {"id": sid, "lim": limit})
    return [dict(r._mapping) for r in rows]


def fire_due(db, settings, create_sweep_in, now=None, actor=ACTOR):
    """Fire every enabled schedule whose next tick has come. Returns the firings made
    here as (schedule id, fire time, sweep id or None)."""
    from ..contract.schemas import SweepIn
    from .budget_check import budget_of
    from .expansion import SweepError, expand

    now = time.time() if now is None else now
    with db.read() as conn:
        due = conn.execute(text(
            "SELECT id, name, cron, timezone, sweep_json FROM schedules "
            "WHERE enabled = :t AND next_fire_at <= :now"), {"t": True, "now": now}).fetchall()
    made = []
    for s in due:
        tick = latest_due(s.cron, s.timezone, now)
        following = next_after(s.cron, s.timezone, now)
        error, jobs, body = None, None, None
        try:
            body = SweepIn.model_validate(json.loads(s.sweep_json))
            jobs = expand(body.base, body.grid, body.zip, body.overrides,
                          max_jobs=settings.max_sweep_jobs,
                          max_particles=settings.max_particles,
                          budget=budget_of(settings),
                          max_spec_bytes=settings.max_sweep_spec_bytes)
        except (SweepError, ValidationError) as exc:  # a template stored by an older
            error = str(exc)[:2000]                   # version no longer validates
        try:
            with db.write() as conn:
                if jobs is not None:
                    error = _over_queue_limit(conn, s.id, len(jobs),
                                              settings.max_queued_per_schedule)
                    if error:
                        jobs = None
                conn.execute(text(
                    "INSERT INTO schedule_firings (schedule_id, fire_time, fired_at, error) "
                    "VALUES (:id, :tick, :now, :err)"),
                    {"id": s.id, "tick": tick, "now": time.time(), "err": error})
                sweep_id = None
                if jobs is not None:
                    sweep_id = create_sweep_in(conn, settings, body, jobs, schedule_id=s.id,
                                               actor=f"{actor} {s.id}")["id"]
                    conn.execute(text("UPDATE schedule_firings SET sweep_id = :sw "
                                      "WHERE schedule_id = :id AND fire_time = :tick"),
                                 {"sw": sweep_id, "id": s.id, "tick": tick})
                conn.execute(text("UPDATE schedules SET last_fire_at = :tick, "
                                  "next_fire_at = :next WHERE id = :id"),
                             {"tick": tick, "next": following, "id": s.id})
            made.append((s.id, tick, sweep_id))
        except IntegrityError:
            pass  # another service process fired this tick first
    return made


def _over_queue_limit(conn, sid, n_new, limit):
    """Why a firing is skipped: its schedule's queued jobs plus this sweep's would pass
    WETDEM_MAX_QUEUED_PER_SCHEDULE. None if it may fire."""
    queued = conn.execute(text(
        "SELECT COUNT(*) FROM jobs JOIN sweeps ON jobs.sweep_id = sweeps.id "
        "WHERE sweeps.schedule_id = :id AND jobs.state = 'queued'"), {"id": sid}).scalar()
    if queued + n_new > limit:
        return (f"skipped: {queued} jobs of this schedule's sweeps are still queued, and "
                f"this sweep's {n_new} more would pass WETDEM_MAX_QUEUED_PER_SCHEDULE = "
                f"{limit}")
    return None


class Scheduler(threading.Thread):
    """Fires due schedules about every second."""

    def __init__(self, db, settings, create_sweep_in, every=1.0):
        super().__init__(name="wetdem-scheduler", daemon=True)
        self.db, self.settings, self.create = db, settings, create_sweep_in
        self.every = every
        self.stop = threading.Event()

    def run(self):
        while not self.stop.wait(self.every):
            try:
                fire_due(self.db, self.settings, self.create)
            except Exception:  # keep firing later; a transient database error
                pass
