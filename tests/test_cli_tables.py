"""The CLI's rendering of progress and schedule times, in process."""

import sys

from service.cli.schedules import next_fire
from service.cli.tables import describe, sweep_pct, sweep_progress


def _sweep(progress, **counts):
    base = {"queued": 0, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 0}
    return {"n_jobs": sum(counts.values()), "progress": progress, "counts": {**base, **counts}}


def test_sweep_progress_counts_cancelled_jobs_as_not_done():
    # the service counts each finished job as 1, cancelled ones too
    assert sweep_progress(_sweep(1.0, succeeded=2, failed=1, cancelled=1)) == 0.75
    assert sweep_pct(_sweep(1.0, succeeded=2, cancelled=3)) == \
        "40% (2 of 5 jobs finished, 3 cancelled)"
    assert sweep_pct(_sweep(1.0, succeeded=4)) == "100%"
    cancelled = {**_sweep(1.0, succeeded=2, cancelled=3), "id": "s1", "state": "cancelled"}
    assert describe("sweep", cancelled) == "sweep s1 cancelled: 2/5 done (3 cancelled)"
    # still running: 1 done + 0.5 of a running one + 1 cancelled, of 4
    assert sweep_progress(_sweep(2.5 / 4, succeeded=1, running=1, queued=1, cancelled=1)) \
        == 1.5 / 4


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
