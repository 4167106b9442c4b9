"""Schedules: cron times, validation, and firing exactly once per tick with two service
processes on one database (SQLite and PostgreSQL), including after downtime."""

import datetime as dt
import json
import subprocess
import sys
import time

import pytest

from service.sweeps import schedules
from service_harness import ROOT, Service, tiny_spec

pytestmark = pytest.mark.integration

SWEEP = {"name": "nightly", "base": tiny_spec(1, count=20)}
FAST = {"WETDEM_MIN_SCHEDULE_INTERVAL_S": "1"}   # per-second schedules below


def test_cron_ticks_in_a_time_zone():
    # 03:00 in Paris on 2026-07-01 is 01:00 UTC (summer time)
    t = dt.datetime(2026, 7, 1, 0, 30, tzinfo=dt.timezone.utc).timestamp()
    nxt = schedules.next_after("0 3 * * *", "Europe/Paris", t)
    assert dt.datetime.fromtimestamp(nxt, dt.timezone.utc).hour == 1
    assert schedules.latest_due("0 3 * * *", "Europe/Paris", nxt) == nxt
    assert schedules.latest_due("0 3 * * *", "Europe/Paris", nxt + 5) == nxt
    assert schedules.next_after("* * * * * */2", "UTC", 100.5) == 102.0
    assert schedules.check("0 3 * * *", "UTC") == []
    assert [f for f, _ in schedules.check("61 * * * *", "Mars/Olympus")] == ["cron",
                                                                            "timezone"]


@pytest.fixture
def service(tmp_path, database_url):
    svc = Service(tmp_path, database_url=database_url).start()
    yield svc
    svc.stop()


def test_schedule_api_validates_and_edits(service):
    bad = service.post("/v1/schedules", {"name": "x", "cron": "every night",
                                         "timezone": "Nowhere/Land", "sweep": SWEEP})
    assert bad.status_code == 422
    locs = [d["loc"] for d in bad.json()["detail"]]
    assert ["body", "cron"] in locs and ["body", "timezone"] in locs
    worse = dict(SWEEP, base={**SWEEP["base"], "material": {"friction": -1}})
    r = service.post("/v1/schedules", {"name": "x", "cron": "0 3 * * *", "sweep": worse})
    assert r.status_code == 422
    assert any(d["loc"][:2] == ["body", "sweep"] and "friction" in d["loc"]
               for d in r.json()["detail"])
    assert service.get("/v1/schedules").json() == []
    ok = service.post("/v1/schedules", {"name": "nightly", "cron": "0 3 * * *",
                                        "timezone": "Europe/Paris", "sweep": SWEEP})
    assert ok.status_code == 201
    sched = ok.json()
    assert sched["id"].startswith("c") and sched["enabled"] and sched["firings"] == []
    paused = service.client.patch(f"/v1/schedules/{sched['id']}", json={"enabled": False})
    assert paused.status_code == 200 and paused.json()["enabled"] is False
    moved = service.client.patch(f"/v1/schedules/{sched['id']}", json={"cron": "30 4 * * *"})
    assert moved.json()["cron"] == "30 4 * * *"
    import zoneinfo

    nxt = dt.datetime.fromisoformat(moved.json()["next_fire_at"])  # ISO, UTC
    paris = nxt.astimezone(zoneinfo.ZoneInfo("Europe/Paris"))
    assert (paris.hour, paris.minute, paris.second) == (4, 30, 0)
    assert service.client.patch(f"/v1/schedules/{sched['id']}",
                                json={"cron": "nope"}).status_code == 422
    assert service.client.delete(f"/v1/schedules/{sched['id']}").status_code == 204
    assert service.get(f"/v1/schedules/{sched['id']}").status_code == 404


def _firings(svc, sid):
    return svc.get(f"/v1/schedules/{sid}").json()["firings"]


def test_two_service_processes_fire_each_tick_exactly_once(tmp_path, database_url):
    a = Service(tmp_path, env=FAST, database_url=database_url).start()
    b = Service(tmp_path, env=FAST, database_url=database_url).start()  # same data, database
    try:
        sid = a.post("/v1/schedules", {"name": "every-second", "cron": "* * * * * *",
                                       "sweep": SWEEP}).json()["id"]
        time.sleep(6.0)
        a.client.patch(f"/v1/schedules/{sid}", json={"enabled": False})
        time.sleep(0.5)
        fired = _firings(a, sid)
        times = [f["fire_time"] for f in fired]
        assert len(times) >= 4                       # it fired about every second …
        assert len(set(times)) == len(times)         # … each tick once
        sweeps = [s for s in a.get("/v1/sweeps").json()]
        assert len(sweeps) == len(fired)             # one sweep per firing, none twice
        assert {f["sweep_id"] for f in fired} == {s["id"] for s in sweeps}
        # both processes were firing: the events name the scheduler, and either could win
        jobs = a.get("/v1/jobs").json()
        assert len(jobs) == len(fired)
    finally:
        b.stop()
        a.stop()


def test_a_schedule_missed_while_down_fires_once_on_start(tmp_path, database_url):
    # Given a schedule due every 10 s whose service was down for a minute
    from service.routes.sweeps import create_sweep_in
    from service.db import Database
    from service.settings import Settings

    settings = Settings(data_dir=tmp_path, database_url=database_url)
    db = Database(settings.sqlalchemy_url)
    db.upgrade()
    try:
        with db.write() as conn:
            sid = schedules.create(conn, "every-10s", "* * * * * */10", "UTC", SWEEP, True)
            first = schedules.get(conn, sid)["next_fire_at"]
        later = first + 61.0  # six more ticks went by
        # When the service comes back: one firing, for the latest due tick
        made = schedules.fire_due(db, settings, create_sweep_in, now=later)
        assert [(m[0], m[1]) for m in made] == [(sid, first + 60.0)]
        # and again at the same moment (a second process, or the next poll): nothing
        assert schedules.fire_due(db, settings, create_sweep_in, now=later + 0.5) == []
        with db.read() as conn:
            row = schedules.get(conn, sid)
            fired = schedules.firings(conn, sid)
        assert row["last_fire_at"] == first + 60.0 and row["next_fire_at"] == first + 70.0
        assert len(fired) == 1 and fired[0]["sweep_id"] == made[0][2]
        # the next tick fires normally
        assert len(schedules.fire_due(db, settings, create_sweep_in, now=first + 70.0)) == 1
    finally:
        db.dispose()


def test_schedule_cli_add_ls_pause_resume_rm(service, tmp_path):
    f = tmp_path / "nightly.toml"
    f.write_text('name = "nightly"\n[base.specimen]\nradii_mm = [3, 2]\nfractions = [1, 1]\n'
                 'count = 20\nwidth_mm = 30\nseed = 1\n[base.protocol]\nwet_at_mpa = [0.1]\n'
                 'ramp_increment_mpa = 0.1\n')

    def wetdem(*args):
        return subprocess.run([sys.executable, "-m", "service.cli", *args, "--url",
                               service.url], cwd=ROOT, env=service.env, capture_output=True,
                              text=True, timeout=60)

    p = wetdem("schedule", "add", str(f), "--cron", "0 3 * * *", "--timezone", "UTC")
    assert p.returncode == 0, p.stderr
    sid = p.stdout.strip()
    assert sid.startswith("c")
    ls = wetdem("schedule", "ls", "--json")
    assert [s["id"] for s in json.loads(ls.stdout)] == [sid]
    assert wetdem("schedule", "pause", sid).returncode == 0
    assert service.get(f"/v1/schedules/{sid}").json()["enabled"] is False
    assert wetdem("schedule", "resume", sid).returncode == 0
    assert service.get(f"/v1/schedules/{sid}").json()["enabled"] is True
    bad = wetdem("schedule", "add", str(f), "--cron", "not a cron")
    assert bad.returncode == 2 and "cron" in bad.stderr
    assert wetdem("schedule", "rm", sid).returncode == 0
    assert wetdem("schedule", "rm", sid).returncode == 4


def test_a_cron_faster_than_the_minimum_interval_is_refused():
    assert schedules.check("* * * * *", "UTC", 60) == []          # once a minute: allowed
    assert schedules.check("0-5 3 * * *", "UTC", 60) == []
    for cron in ("* * * * * *", "* * * * * */30", "* * * * * 0,1", "*/2 * * * *"):
        (err,) = schedules.check(cron, "UTC", 180 if cron == "*/2 * * * *" else 60)
        assert err[0] == "cron" and "WETDEM_MIN_SCHEDULE_INTERVAL_S" in err[1], cron
    # the shortest gap is found even when the first ticks are far apart
    (err,) = schedules.check("0,1 3 * * *", "UTC", 3600, now=0.0)
    assert "60 s apart" in err[1]
    assert schedules.check("* * * * * *", "UTC", 1) == []        # as the tests above set it


def test_schedule_api_names_the_interval_setting_and_the_queue_limit(tmp_path):
    svc = Service(tmp_path, env={"WETDEM_MAX_QUEUED_PER_SCHEDULE": "3"}).start()
    try:
        r = svc.post("/v1/schedules", {"name": "x", "cron": "* * * * * */10", "sweep": SWEEP})
        assert r.status_code == 422
        assert "WETDEM_MIN_SCHEDULE_INTERVAL_S" in r.json()["detail"][0]["msg"]
        big = dict(SWEEP, grid={"specimen.seed": [1, 2, 3, 4]})
        r = svc.post("/v1/schedules", {"name": "x", "cron": "0 3 * * *", "sweep": big})
        assert r.status_code == 422
        (d,) = r.json()["detail"]
        assert d["loc"] == ["body", "sweep"] and "WETDEM_MAX_QUEUED_PER_SCHEDULE" in d["msg"]
        assert svc.get("/v1/schedules").json() == []
    finally:
        svc.stop()


def test_a_firing_past_the_queued_limit_is_skipped_and_logged(tmp_path):
    from service import queue
    from service.db import Database
    from service.routes.sweeps import create_sweep_in
    from service.settings import Settings

    settings = Settings(data_dir=tmp_path, max_queued_per_schedule=3)
    db = Database(settings.sqlalchemy_url)
    db.upgrade()
    two = dict(SWEEP, grid={"specimen.seed": [1, 2]})
    try:
        with db.write() as conn:
            sid = schedules.create(conn, "often", "* * * * * */10", "UTC", two, True)
            first = schedules.get(conn, sid)["next_fire_at"]
        made = schedules.fire_due(db, settings, create_sweep_in, now=first)
        assert made[0][2] is not None                        # 2 jobs queued
        # the next tick would make 4 queued jobs > 3: skipped, with the reason
        made = schedules.fire_due(db, settings, create_sweep_in, now=first + 10)
        assert made == [(sid, first + 10, None)]
        with db.read() as conn:
            fired = schedules.firings(conn, sid)
            assert len(queue.list_jobs(conn)) == 2
        assert fired[0]["sweep_id"] is None
        assert "WETDEM_MAX_QUEUED_PER_SCHEDULE = 3" in fired[0]["error"]
        assert "2 jobs of this schedule's sweeps are still queued" in fired[0]["error"]
        # once those jobs are no longer queued, it fires again
        with db.write() as conn:
            for j in queue.list_jobs(conn):
                queue.cancel(conn, j["id"], "test")
        made = schedules.fire_due(db, settings, create_sweep_in, now=first + 20)
        assert made[0][2] is not None
    finally:
        db.dispose()
