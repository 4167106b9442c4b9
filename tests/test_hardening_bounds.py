"""Issue 17, item 10 (the bounds), each with its reproduction against a real service:
heartbeat events (100 events of 75 kB each were stored whole), cron fields with R or H
(`* * * * * R` passed the minimum interval and fired seconds apart), /metrics series
per worker name (2,000 names → 680 kB), on SQLite and PostgreSQL."""

import json
import re
import threading
import time

import pytest

from engine.identity import ENGINE_IDENTITY
from service.sweeps import schedules
from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def service(tmp_path_factory, module_database_url):
    svc = Service(tmp_path_factory.mktemp("bounds"),
                  database_url=module_database_url).start()
    yield svc
    svc.stop()


def claim(svc, worker="probe", engine=ENGINE_IDENTITY):
    return svc.post("/v1/worker/claim", {"worker": worker, "engine": engine}).json()["job"]


def beat(svc, job, events):
    return svc.post(f"/v1/worker/jobs/{job['id']}/heartbeat",
                    {"worker": "probe", "progress": 0.1, "events": events},
                    headers={"x-wetdem-lease": job["lease_token"]})


# ---------------------------------------------------------------- heartbeat events


def test_heartbeat_events_are_bounded_and_the_rest_counted(service):
    jid = service.post("/v1/jobs", {"spec": tiny_spec(101)}).json()["id"]
    job = claim(service)
    assert job["id"] == jid
    # Given a heartbeat of 100 events with 75 kB of detail each
    big = {"blob": "x" * 75_000}
    r = beat(service, job, [{"event": "note", "detail": big} for _ in range(100)])
    assert r.status_code == 200, r.text      # the lease is renewed all the same
    view = service.get(f"/v1/jobs/{jid}").json()
    notes = [e for e in view["events"] if e["event"] == "note"]
    # Then 50 are kept, each detail cut to its head with a marker, 50 counted
    assert len(notes) == 50 and view["events_dropped"] == 50
    for e in notes:
        assert len(json.dumps(e["detail"])) <= 4096
        assert e["detail"]["truncated"] is True and e["detail"]["bytes"] > 75_000
        assert e["detail"]["head"].startswith('{"blob": "xxx')
    # a small detail is kept as it is
    assert beat(service, job, [{"event": "small", "detail": {"k": 1}}]).status_code == 200
    view = service.get(f"/v1/jobs/{jid}").json()
    assert [e["detail"] for e in view["events"] if e["event"] == "small"] == [{"k": 1}]
    # When the job's events pass 1,000: the rest are counted, not kept
    sent = 101
    while sent < 1300:
        assert beat(service, job, [{"event": "more", "detail": {"n": sent + k}}
                                   for k in range(50)]).status_code == 200
        sent += 50
    view = service.get(f"/v1/jobs/{jid}").json()
    kept = [e for e in view["events"] if e["event"] in ("note", "small", "more")]
    assert len(view["events"]) == 1000
    assert view["events_dropped"] == sent - len(kept) > 300
    # a lifecycle event still lands past the cap
    assert service.post(f"/v1/jobs/{jid}/cancel").status_code == 200
    assert service.get(f"/v1/jobs/{jid}").json()["events"][-1]["event"] == "cancelled"
    # And the page says how many were dropped and shows no detail past 4 KiB
    page = service.get(f"/jobs/{jid}").text
    assert f"{view['events_dropped']} more not kept" in page
    assert "x" * 4097 not in page and len(page) < 1_000_000


# ---------------------------------------------------------------- cron R and H


@pytest.mark.parametrize("cron, field", [
    ("* * * * * R", "second"), ("R 3 * * *", "minute"), ("0 H * * *", "hour"),
    ("0 3 r * *", "day of month"), ("0 3 * * h", "day of week"),
    ("0 3 * * * 0 R", "year"), ("H(0-29) 3 * * *", "minute"),
])
def test_random_and_hashed_cron_fields_are_refused(service, cron, field):
    sweep = {"name": "n", "base": tiny_spec(1)}
    r = service.post("/v1/schedules", {"name": "x", "cron": cron, "sweep": sweep})
    assert r.status_code == 422, r.text
    (d,) = r.json()["detail"]
    assert d["loc"] == ["body", "cron"] and f"the {field} field" in d["msg"]
    assert "random (R) or hashed (H)" in d["msg"]
    assert service.get("/v1/schedules").json() == []
    # and a schedule cannot be edited into one
    ok = service.post("/v1/schedules", {"name": "x", "cron": "0 3 * * *", "sweep": sweep})
    assert ok.status_code == 201, ok.text
    sid = ok.json()["id"]
    r = service.client.patch(f"/v1/schedules/{sid}", json={"cron": cron})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "cron"]
    assert service.get(f"/v1/schedules/{sid}").json()["cron"] == "0 3 * * *"
    assert service.client.delete(f"/v1/schedules/{sid}").status_code == 204


def test_month_and_day_names_are_not_taken_for_r_or_h():
    # MAR, APR, FRI, THU hold an R or an H; @hourly an h
    for cron in ("0 3 * MAR,APR FRI", "0 3 * * THU", "0 3 * mar thu", "@hourly"):
        assert schedules.check(cron, "UTC", 60) == [], cron


# ---------------------------------------------------------------- /metrics


def test_metrics_label_only_the_200_most_recent_workers(tmp_path, database_url):
    svc = Service(tmp_path, database_url=database_url,
                  env={"WETDEM_LEASE_SECONDS": "600"}).start()
    try:
        # Given 2,000 idle workers of 50 made-up engine identities ...
        names = [f"worker-{k:04d}-{'z' * 60}" for k in range(2000)]

        def run(chunk):
            for k in chunk:
                assert svc.client.post("/v1/worker/claim", json={
                    "worker": names[k], "engine": f"engine-{k % 50}"}).status_code == 200

        threads = [threading.Thread(target=run, args=(range(t, 2000, 8),))
                   for t in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        # ... and 250 workers each running a job
        r = svc.post("/v1/sweeps", {"name": "many", "base": tiny_spec(1),
                                    "grid": {"specimen.seed": list(range(250))}})
        assert r.status_code == 201, r.text
        for k in range(250):
            assert claim(svc, worker=f"runner-{k:03d}")["id"]
        text = svc.get("/metrics").text
        # Then the answer is bounded: 200 named series per family, the rest as "other"
        last = [ln for ln in text.splitlines()
                if ln.startswith("wetdem_worker_last_seen_seconds{")]
        assert len(last) <= 201 and any('worker="other"' in ln for ln in last)
        assert len({re.search(r'engine="([^"]*)"', ln).group(1) for ln in last}) <= 21
        seen = [ln for ln in text.splitlines() if ln.startswith("wetdem_workers_seen{")]
        assert len(seen) <= 21
        assert sum(float(ln.rsplit(" ", 1)[1]) for ln in seen) == 2250
        # the 250 runners are the most recent: all named, the idle ones folded
        assert all(f'worker="runner-{k:03d}"' in text for k in range(50, 250))
        folded = float(re.search(r"^wetdem_workers_folded (\S+)$", text, re.M).group(1))
        assert folded == 2250 - 200
        beats = [ln for ln in text.splitlines()
                 if ln.startswith("wetdem_worker_running_jobs{")]
        assert len(beats) == 201
        assert sum(float(ln.rsplit(" ", 1)[1]) for ln in beats) == 250
        assert 'wetdem_worker_running_jobs{worker="other"} 50.0' in text
        assert len(text) < 100_000, len(text)
    finally:
        svc.stop()


def test_the_most_recent_claim_is_labelled_even_after_many(tmp_path):
    from service.routes.worker import WorkersSeen

    seen = WorkersSeen()
    for k in range(WorkersSeen.MAX_TRACKED + 500):
        seen.heard(f"w{k}", "e")
    seen.heard("w3", "e", idle="no queued job")       # heard again: the most recent
    recent = seen.recent()
    assert len(recent) == WorkersSeen.MAX_TRACKED
    assert recent[0][0] == "w3" and recent[0][3] == "no queued job"
    assert [r[0] for r in recent[1:3]] == [f"w{WorkersSeen.MAX_TRACKED + 499}",
                                           f"w{WorkersSeen.MAX_TRACKED + 498}"]


# ---------------------------------------------------------------- file modes


class Modes(threading.Thread):
    """Samples the mode of every file and folder the service writes under its data
    directory (not the harness's own logs and worker directories) until stopped."""

    def __init__(self, root):
        super().__init__(daemon=True)
        self.root, self.modes, self.stop = root, {}, threading.Event()

    def sample(self):
        import os

        for top, dirs, files in os.walk(self.root):
            rel = os.path.relpath(top, self.root)
            if rel == ".":
                dirs[:] = [d for d in dirs if not d.startswith("worker-")]
                files = [f for f in files if not f.startswith(("server-", "worker-"))]
            for name in [*dirs, *files]:
                path = os.path.join(top, name)
                try:
                    self.modes[os.path.relpath(path, self.root)] = os.lstat(path).st_mode
                except OSError:
                    pass          # gone meanwhile (a temporary upload, a checkpoint)

    def run(self):
        while not self.stop.is_set():
            self.sample()
            time.sleep(0.02)


def test_the_data_directory_is_private_whether_or_not_it_existed(tmp_path):
    import os
    import stat

    from service_harness import medium_spec
    from test_service_exports import fetch

    # Given a data directory made earlier with the usual umask 022: folders 0755, an
    # (empty) SQLite database 0644, and a service started with umask 022
    data = tmp_path / "data"
    for d in (data, data / "results"):
        d.mkdir()
        os.chmod(d, 0o755)
    (data / "wetdem.db").touch()
    os.chmod(data / "wetdem.db", 0o644)
    old = os.umask(0o022)
    try:
        svc = Service(data).start()
    finally:
        os.umask(old)
    watch = Modes(data)
    try:
        # When a job runs (checkpoints, stage states, results uploaded) and its figures,
        # an export and a movie are made
        spec = medium_spec(3, checkpoint_every_s=0.2)
        spec["output"] = {"snapshot_every_checks": 5, "snapshot_stages": ["wet"]}
        jid = svc.post("/v1/jobs", {"spec": spec}).json()["id"]
        watch.start()
        svc.start_worker()
        assert svc.wait_job(jid, timeout=300)["state"] == "succeeded"
        name = svc.get(f"/v1/jobs/{jid}/plots").json()["plots"][0]
        assert svc.get(f"/v1/jobs/{jid}/plots/{name}.png").status_code == 200
        fetch(svc, f"/v1/jobs/{jid}/export", {"format": "vtk"})
        fetch(svc, f"/v1/jobs/{jid}/movie.gif", {"sigma": 0.2})
    finally:
        watch.stop.set()
        watch.join()
        svc.stop()
    watch.sample()
    modes = watch.modes
    # Then every folder is 0700 and every file 0600, the database's WAL files too
    for kind in ("checkpoints/", "results/", "stages/", "plots/", "exports/", "movies/"):
        assert any(p.startswith(kind) and stat.S_ISREG(m) for p, m in modes.items()), kind
    assert {"wetdem.db", "wetdem.db-wal", "wetdem.db-shm"} <= set(modes)
    assert any(p.startswith("checkpoints/") and p.endswith(".ckpt") for p in modes)
    wrong = {p: oct(stat.S_IMODE(m)) for p, m in modes.items()
             if stat.S_IMODE(m) != (0o700 if stat.S_ISDIR(m) else 0o600)}
    assert not wrong, wrong
    assert stat.S_IMODE(os.stat(data).st_mode) == 0o700
