"""/v1/schedules: cron schedules that submit a sweep template."""

from fastapi import APIRouter, HTTPException
from fastapi.responses import Response
from pydantic import ValidationError

from ..sweeps import schedules
from ..contract.schemas import ScheduleIn, SchedulePatch, SweepIn, iso
from ..sweeps.budget_check import budget_of
from ..sweeps.expansion import SweepError, expand
from .common import db_of, unprocessable


def _schedule_out(conn, row):
    fired = schedules.firings(conn, row["id"], limit=20)
    return {**row, "next_fire_at": iso(row["next_fire_at"]),
            "last_fire_at": iso(row["last_fire_at"]), "created_at": iso(row["created_at"]),
            "updated_at": iso(row["updated_at"]),
            "firings": [{"fire_time": iso(f["fire_time"]), "sweep_id": f["sweep_id"],
                         "error": f["error"]} for f in fired]}


def _check_schedule(settings, cron, timezone, sweep):
    errors = [(["body", field], msg) for field, msg in
              schedules.check(cron, timezone, settings.min_schedule_interval_s)]
    if sweep is not None:
        try:
            body = SweepIn(**sweep)
            jobs = expand(body.base, body.grid, body.zip, body.overrides,
                          max_jobs=settings.max_sweep_jobs,
                          max_particles=settings.max_particles,
                          budget=budget_of(settings),
                          max_spec_bytes=settings.max_sweep_spec_bytes)
            if len(jobs) > settings.max_queued_per_schedule:
                errors.append((["body", "sweep"], f"the sweep has {len(jobs)} jobs, more "
                               f"than WETDEM_MAX_QUEUED_PER_SCHEDULE = "
                               f"{settings.max_queued_per_schedule}: it could never fire"))
        except SweepError as exc:
            errors += [(["body", "sweep"] + list(loc)[1:], m) for loc, m in exc.errors]
        except ValidationError as exc:
            errors += [(["body", "sweep"] + list(e["loc"]), e["msg"]) for e in exc.errors()]
    if errors:
        raise unprocessable(errors)


def router(app, settings):
    r = APIRouter(prefix="/v1/schedules", tags=["schedules"])

    @r.post("", status_code=201)
    def add_schedule(body: ScheduleIn):
        _check_schedule(settings, body.cron, body.timezone, body.sweep)
        with db_of(app).write() as conn:
            sid = schedules.create(conn, body.name, body.cron, body.timezone, body.sweep,
                                   body.enabled)
            return _schedule_out(conn, schedules.get(conn, sid))

    @r.get("")
    def list_schedules():
        with db_of(app).read() as conn:
            return [_schedule_out(conn, row) for row in schedules.list_all(conn)]

    @r.get("/{schedule_id}")
    def show_schedule(schedule_id: str):
        with db_of(app).read() as conn:
            row = schedules.get(conn, schedule_id)
            if row is None:
                raise HTTPException(404, f"no schedule {schedule_id}")
            return _schedule_out(conn, row)

    @r.patch("/{schedule_id}")
    def edit_schedule(schedule_id: str, body: SchedulePatch):
        with db_of(app).read() as conn:
            row = schedules.get(conn, schedule_id)
        if row is None:
            raise HTTPException(404, f"no schedule {schedule_id}")
        _check_schedule(settings, row["cron"] if body.cron is None else body.cron,
                        row["timezone"] if body.timezone is None else body.timezone,
                        body.sweep)
        with db_of(app).write() as conn:
            row = schedules.update(conn, schedule_id, body.model_dump())
            return _schedule_out(conn, row)

    @r.delete("/{schedule_id}", status_code=204)
    def remove_schedule(schedule_id: str):
        with db_of(app).write() as conn:
            if not schedules.delete(conn, schedule_id):
                raise HTTPException(404, f"no schedule {schedule_id}")
        return Response(status_code=204)

    return r
