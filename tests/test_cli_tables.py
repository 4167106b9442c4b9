"""The CLI's rendering of progress and schedule times, in process."""

import sys

from service.cli.schedules import next_fire
from service.cli.tables import describe, pct, sweep_pct, sweep_progress


def _sweep(progress, **counts):
    base = {"queued": 0, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 0}
    return {"n_jobs": sum(counts.values()), "progress": progress, "counts": {**base, **counts}}


def test_sweep_progress_is_the_services_and_never_reads_100_before_the_end():
    # the service counts a job that ran to an end as 1, a cancelled one as 0
    assert sweep_progress(_sweep(0.75, succeeded=2, failed=1, cancelled=1)) == 0.75
    assert sweep_pct(_sweep(0.4, succeeded=2, cancelled=3)) == \
        "40% (2 of 5 jobs finished, 3 cancelled)"
    assert sweep_pct(_sweep(1.0, succeeded=4)) == "100%"
    cancelled = {**_sweep(0.4, succeeded=2, cancelled=3), "id": "s1", "state": "cancelled"}
    assert describe("sweep", cancelled) == "sweep s1 cancelled: 2/5 done (3 cancelled)"
    running = {**_sweep(0.996, succeeded=3, running=1), "eta_seconds": 41.6}
    assert sweep_pct(running) == "99%, about 42 s left"
    assert pct(0.996) == "99%" and pct(0.994) == "99%" and pct(1.0) == "100%"
    assert pct(0.5) == "50%"


def test_a_paused_schedule_has_no_next_time_and_times_are_in_its_zone():
    s = {"enabled": False, "timezone": "Europe/Paris", "next_fire_at": "2026-12-16T02:00:00+00:00"}
    assert next_fire(s) == "paused"
    s["enabled"] = True
    assert next_fire(s) == "2026-12-16T03:00:00+01:00"
    s.update(timezone="America/New_York", next_fire_at="2026-07-01T12:00:00+00:00")
    assert next_fire(s) == "2026-07-01T08:00:00-04:00"


def test_on_a_terminal_a_schedule_time_names_its_zone(monkeypatch):
    monkeypatch.setattr(sys.stdout, "isatty", lambda: True)
    s = {"enabled": True, "timezone": "Europe/Paris", "next_fire_at": "2026-12-16T02:00:00+00:00"}
    assert next_fire(s) == "2026-12-16 03:00:00 Europe/Paris"
