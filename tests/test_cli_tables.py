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


def test_off_a_terminal_wait_prints_a_line_at_least_every_30_s(monkeypatch, capsys):
    from service.cli import progress

    clock = [1000.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: clock[0])
    with progress.Watch() as watch:
        assert not watch.live
        for _ in range(3):                     # the same state: one line …
            watch.update("k", "job j1 running · wet 0.4 MPa", 0.42, eta=120.4)
            clock[0] += 10.0
        watch.update("k", "job j1 running · wet 0.4 MPa", 0.42, eta=90.0)   # … 30 s on
        clock[0] += 1.0
        watch.update("k", "job j1 failed", 0.42, ended="failed")
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["[    0.0 s  42.0 %] job j1 running · wet 0.4 MPa · about 120 s left",
                     "[   30.0 s  42.0 %] job j1 running · wet 0.4 MPa · about 90 s left",
                     "[   31.0 s failed] job j1 failed"]


def test_a_local_run_prints_each_phase_and_otherwise_every_interval(monkeypatch, capsys):
    from service.cli import progress

    clock = [0.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: clock[0])
    cb = progress.progress_printer(every=30.0)
    for t, phase in [(0, "specimen"), (5, "specimen"), (29, "specimen"), (31, "specimen"),
                     (32, "compress 0.1 MPa"), (33, "done")]:
        clock[0] = float(t)
        cb(t / 40, phase, "m")
    phases = [line.split("] ")[1] for line in capsys.readouterr().err.splitlines()]
    assert phases == ["specimen: m", "specimen: m", "compress 0.1 MPa: m", "done: m"]
