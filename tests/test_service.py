"""The batch service with real components: uvicorn on 127.0.0.1, worker processes and a
SQLite file in a temporary data directory."""

import concurrent.futures
import hashlib
import json
import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import t as t_dist

import engine
from service_harness import Service, children_of, medium_spec, scaled, tiny_spec, wait_for

pytestmark = pytest.mark.integration


def job_children(worker_pid):
    """The job processes of a worker: the children of its fork server (worker/launch.py),
    or its own spawned children (WETDEM_WORKER_START=spawn)."""
    out = []
    for pid in children_of(worker_pid):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd:
            out.append(pid)
        elif b"forkserver" in cmd:
            out.extend(children_of(pid))
    return out


def alive(pid):
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.fixture
def service(tmp_path, database_url):
    svc = Service(tmp_path, env={"WETDEM_MAX_SWEEP_JOBS": "40"},
                  database_url=database_url).start()
    yield svc
    svc.stop()


def test_sweep_runs_and_every_results_route_matches_the_hdf5_file(service):
    service.start_worker(concurrency=2)
    body = {"name": "small", "base": tiny_spec(1), "grid": {"specimen.seed": [1, 2]}}
    r = service.post("/v1/sweeps", body)
    assert r.status_code == 201, r.text
    sweep = r.json()
    assert sweep["id"].startswith("s") and len(sweep["job_ids"]) == 2
    assert all(j.startswith("j") for j in sweep["job_ids"])
    done = service.wait_sweep(sweep["id"])
    assert done["state"] == "succeeded" and done["counts"]["succeeded"] == 2
    assert done["progress"] == pytest.approx(1.0)
    jid = sweep["job_ids"][0]
    job = service.get(f"/v1/jobs/{jid}").json()
    assert job["params"] == {"specimen.seed": 1} and job["attempts"] == 1
    assert [e["event"] for e in job["events"]] == ["queued", "claimed", "succeeded"]
    # the HDF5 file, its checksum, and what the routes say about it
    h5 = service.get(f"/v1/jobs/{jid}/hdf5")
    assert h5.status_code == 200 and h5.headers["content-type"] == "application/x-hdf5"
    assert hashlib.sha256(h5.content).hexdigest() == job["result_checksum"]
    path = service.data_dir / "download.h5"
    path.write_bytes(h5.content)
    res = engine.io.results.load(path)
    summary = service.get(f"/v1/jobs/{jid}/results")
    assert summary.headers["content-type"] == "application/json"
    assert summary.json() == res.summary
    vr = service.get(f"/v1/jobs/{jid}/results/void-ratio").json()
    np.testing.assert_allclose(vr["compression"]["e"], res.curves["compression"]["e"])
    assert vr["wetting"][0]["e_after"] == res.summary["wetting"][0]["e_after"]
    sp = service.get(f"/v1/jobs/{jid}/results/stress-path").json()
    np.testing.assert_allclose(sp["compression"]["sigma_h_mpa"],
                               res.curves["compression"]["sigma_h_mpa"])
    k0 = service.get(f"/v1/jobs/{jid}/results/k0").json()
    assert k0["wetting"][0]["k0_after"] == res.summary["wetting"][0]["k0_after"]
    gsd = service.get(f"/v1/jobs/{jid}/results/gsd").json()
    np.testing.assert_allclose(gsd["initial"]["percent_finer_by_mass"],
                               res.analysis["initial"]["gsd"]["percent_finer_by_mass"])
    fr = service.get(f"/v1/jobs/{jid}/results/fractal").json()
    assert fr["0.100MPa_after"]["points"] == res.analysis["0.100MPa_after"]["fractal"][
        "points"].tolist()
    fab = service.get(f"/v1/jobs/{jid}/results/fabric").json()
    assert fab["0.100MPa_after"]["count"] == res.analysis["0.100MPa_after"]["fabric"][
        "count"].tolist()
    assert fab["0.100MPa_after"]["a_kn"] == pytest.approx(
        res.summary["wetting"][0]["fabric_fit_after"]["a_kn"])
    names = service.get(f"/v1/jobs/{jid}/plots").json()["plots"]
    assert "compression" in names
    png = service.get(f"/v1/jobs/{jid}/plots/compression.png")
    assert png.headers["content-type"] == "image/png" and png.content[:4] == b"\x89PNG"
    assert service.get(f"/v1/jobs/{jid}/plots/nonsense.png").status_code == 404
    # the sweep summary, as JSON, CSV and folded over seeds
    table = service.get(f"/v1/sweeps/{sweep['id']}/summary").json()
    assert [row["specimen.seed"] for row in table["rows"]] == [1, 2]
    assert table["rows"][0]["delta_e@0.1MPa"] == res.summary["wetting"][0]["delta_e"]
    csv = service.get(f"/v1/sweeps/{sweep['id']}/summary", params={"format": "csv"})
    assert csv.headers["content-type"].startswith("text/csv")
    assert len(csv.text.strip().splitlines()) == 3
    agg = service.get(f"/v1/sweeps/{sweep['id']}/summary",
                      params={"aggregate": "specimen.seed"}).json()["rows"]
    assert len(agg) == 1 and agg[0]["n_jobs"] == 2
    d = [row["delta_e@0.1MPa"] for row in table["rows"]]
    assert agg[0]["delta_e@0.1MPa:mean"] == pytest.approx(np.mean(d))
    assert agg[0]["delta_e@0.1MPa:std"] == pytest.approx(np.std(d, ddof=1))
    half = t_dist.ppf(0.975, 1) * np.std(d, ddof=1) / math.sqrt(2)  # the exact t quantile
    assert agg[0]["delta_e@0.1MPa:ci95_high"] == pytest.approx(np.mean(d) + half)
    assert service.get(f"/v1/sweeps/{sweep['id']}/summary",
                       params={"aggregate": "material.friction"}).status_code == 422
    # deleting the finished sweep removes its jobs and their files
    files = [Path(service.get(f"/v1/jobs/{j}").json()["result_checksum"] and
                  service.data_dir / "results" / f"{j}.h5") for j in sweep["job_ids"]]
    assert all(f.exists() for f in files)
    assert service.client.delete(f"/v1/sweeps/{sweep['id']}").status_code == 204
    assert service.get(f"/v1/sweeps/{sweep['id']}").status_code == 404
    assert service.get(f"/v1/jobs/{jid}").status_code == 404
    assert not any(f.exists() for f in files)
    assert service.get("/healthz").json()["status"] == "ok"
    assert service.get("/docs").status_code == 200


def test_many_tiny_jobs_two_workers_none_twice_none_lost(service):
    ids = [service.post("/v1/jobs", {"spec": tiny_spec(100 + k, count=20)}).json()["id"]
           for k in range(16)]
    service.start_worker(concurrency=1)
    service.start_worker(concurrency=1)
    for jid in ids:
        assert service.wait_job(jid, timeout=180)["state"] == "succeeded"
    owners = set()
    for jid in ids:
        events = [e for e in service.get(f"/v1/jobs/{jid}").json()["events"]]
        kinds = [e["event"] for e in events]
        assert kinds == ["queued", "claimed", "succeeded"], (jid, kinds)
        owners.add(events[1]["actor"])
    assert len(owners) == 2  # both workers took jobs
    assert len(service.get("/v1/jobs").json()) == 16


def test_killed_worker_job_is_requeued_resumed_and_equals_an_uninterrupted_run(service,
                                                                              tmp_path):
    spec = medium_spec(seed=7)
    jid = service.post("/v1/jobs", {"spec": spec}).json()["id"]
    victim = service.start_worker(concurrency=1)
    ckpt = service.data_dir / "checkpoints" / f"{jid}.ckpt"
    deadline = time.time() + scaled(120)
    while not (ckpt.exists() and service.get(f"/v1/jobs/{jid}").json()["progress"] > 0.3):
        assert time.time() < deadline, "the job never got going"
        time.sleep(0.1)
    children = job_children(victim.pid)
    assert children
    victim.send_signal(signal.SIGKILL)  # no release, no goodbye
    victim.wait()
    # the child dies with its supervisor (PR_SET_PDEATHSIG)
    wait_for(lambda: not any(alive(p) for p in children), 10, "a child outlived its worker")
    service.start_worker(concurrency=1)
    job = service.wait_job(jid, timeout=240)
    assert job["state"] == "succeeded" and job["attempts"] == 2
    kinds = [e["event"] for e in service.get(f"/v1/jobs/{jid}").json()["events"]]
    assert kinds[:2] == ["queued", "claimed"] and kinds[-1] == "succeeded"
    assert "requeued" in kinds or kinds.count("claimed") == 2
    resumed = service.get(f"/v1/jobs/{jid}/results").json()
    direct = engine.run(spec, tmp_path / "direct.h5")
    resumed.pop("timing"), direct.pop("timing")
    assert resumed == json.loads(json.dumps(direct))


def test_cancelling_a_running_job_ends_its_child_within_5_s(service):
    jid = service.post("/v1/jobs", {"spec": medium_spec(seed=8)}).json()["id"]
    worker = service.start_worker(concurrency=1)
    deadline = time.time() + scaled(60)
    while not job_children(worker.pid) or \
            service.get(f"/v1/jobs/{jid}").json()["state"] != "running":
        assert time.time() < deadline
        time.sleep(0.1)
    (child,) = job_children(worker.pid)
    t0 = time.time()
    r = service.post(f"/v1/jobs/{jid}/cancel")
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    while alive(child):
        assert time.time() - t0 < 5.0, "the child outlived the cancel by 5 s"
        time.sleep(0.05)
    assert service.get(f"/v1/jobs/{jid}").json()["state"] == "cancelled"
    assert worker.poll() is None  # the worker itself goes on
    assert service.post(f"/v1/jobs/{jid}/cancel").status_code == 409
    assert service.post(f"/v1/jobs/{jid}/retry").json()["state"] == "queued"


def test_resubmitted_spec_reuses_the_stored_result(service):
    service.start_worker(concurrency=1)
    first = service.post("/v1/jobs", {"spec": tiny_spec(5)}).json()
    assert service.wait_job(first["id"])["state"] == "succeeded"
    again = service.post("/v1/jobs", {"spec": tiny_spec(5)})
    assert again.status_code == 201
    again = again.json()
    assert again["state"] == "succeeded" and again["reused_from"] == first["id"]
    assert again["result_checksum"] == service.get(f"/v1/jobs/{first['id']}").json()[
        "result_checksum"]
    assert service.get(f"/v1/jobs/{again['id']}/results").json() == service.get(
        f"/v1/jobs/{first['id']}/results").json()
    forced = service.post("/v1/jobs", {"spec": tiny_spec(5), "force": True}).json()
    assert forced["state"] == "queued" and forced["reused_from"] is None


def _counts(service):
    return len(service.get("/v1/jobs").json()), len(service.get("/v1/sweeps").json())


@pytest.mark.parametrize("mutate, loc", [
    (lambda s: s["material"].update(frction=0.3), ["body", "spec", "material", "frction"]),
    (lambda s: s["specimen"].update(radii_mm=[3.0, -2.0]),
     ["body", "spec", "specimen", "radii_mm", "1"]),
    (lambda s: s["specimen"].update(width_mm="wide"), ["body", "spec", "specimen", "width_mm"]),
    (lambda s: s["specimen"].update(seed=float("nan")), ["body", "spec", "specimen", "seed"]),
    (lambda s: s["protocol"].update(ramp_increment_mpa=float("nan")),
     ["body", "spec", "protocol", "ramp_increment_mpa"]),
])
def test_bad_spec_gets_422_naming_the_field_and_nothing_is_stored(service, mutate, loc):
    before = _counts(service)
    spec = tiny_spec(1)
    spec.setdefault("material", {})
    mutate(spec)
    r = service.post("/v1/jobs", content=json.dumps({"spec": spec}),
                     headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert any(d["loc"] == loc for d in r.json()["detail"]), r.json()
    assert _counts(service) == before


def test_bad_sweeps_get_422_and_nothing_is_stored(service):
    before = _counts(service)
    base = tiny_spec(1)
    cases = [
        ({"name": "a", "base": base, "grid": {"material.friction": [0.3, -1.0]}},
         ["body", "grid", "material.friction", 1]),
        ({"name": "b", "base": base, "grid": {"specimen.seed": list(range(41))}},
         ["body"]),  # over the size limit of 40
        ({"name": "c", "base": base, "grid": {"specimen.seed": [1, 2]},
          "zip": {"specimen.seed": [3, 4]}}, ["body", "zip", "specimen.seed"]),
        ({"name": "d", "base": base, "zip": {"specimen.seed": [1, 2],
                                             "material.friction": [0.3]}},
         ["body", "zip"]),
        ({"name": "e", "base": base, "overrides": [{"specimen": {"count": "many"}}]},
         ["body", "overrides", 0, "specimen", "count"]),
    ]
    for body, loc in cases:
        r = service.post("/v1/sweeps", body)
        assert r.status_code == 422, (body["name"], r.text)
        assert any(d["loc"] == loc for d in r.json()["detail"]), (body["name"], r.json())
    big = service.post("/v1/jobs", content=b"{" + b" " * (9 * 1024 * 1024) + b"}",
                       headers={"content-type": "application/json"})
    assert big.status_code == 413
    assert _counts(service) == before
    assert service.get("/healthz").status_code == 200


def test_50_concurrent_submissions_are_all_stored(service):
    def submit(k):
        return service.post("/v1/jobs", {"spec": tiny_spec(1000 + k)}).status_code

    with concurrent.futures.ThreadPoolExecutor(50) as pool:
        codes = list(pool.map(submit, range(50)))
    assert codes == [201] * 50
    assert len(service.get("/v1/jobs", params={"state": "queued"}).json()) == 50
    log = "".join(p.read_text(errors="replace") for p in service.data_dir.glob("*.log"))
    assert "database is locked" not in log and "Traceback" not in log


def test_restarting_the_service_mid_sweep_loses_nothing(service):
    body = {"name": "restart", "base": tiny_spec(1, count=20),
            "grid": {"specimen.seed": list(range(300, 308))}}
    sweep = service.post("/v1/sweeps", body).json()
    service.start_worker(concurrency=2)
    deadline = time.time() + scaled(60)
    while service.get(f"/v1/sweeps/{sweep['id']}").json()["counts"]["succeeded"] < 2:
        assert time.time() < deadline
        time.sleep(0.2)
    service.stop_server()
    time.sleep(2.0)   # workers keep running and writing to the database meanwhile
    service.start()
    done = service.wait_sweep(sweep["id"], timeout=180)
    assert done["state"] == "succeeded" and done["counts"]["succeeded"] == 8
    jobs = service.get("/v1/jobs", params={"sweep": sweep["id"]}).json()
    assert sorted(j["params"]["specimen.seed"] for j in jobs) == list(range(300, 308))


def test_burst_worker_drains_the_queue_and_exits(service):
    ids = [service.post("/v1/jobs", {"spec": tiny_spec(700 + k, count=20)}).json()["id"]
           for k in range(3)]
    w = service.start_worker(concurrency=2, burst=True)
    assert w.wait(180) == 0
    assert [service.get(f"/v1/jobs/{j}").json()["state"] for j in ids] == ["succeeded"] * 3
