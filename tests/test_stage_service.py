"""The stage cache in the service, with real components (uvicorn, worker processes, a
SQLite file): a prefix shared by jobs that start together is computed once, a job
waiting (queued) for a stage is claimable again when the worker computing it is
SIGKILLed, a spec submitted
while its twin runs attaches to it, and a job's branches use the free slots."""

import copy
import json
import signal
import time

import pytest

import engine
from engine.io.spec import load_spec
from engine.protocol.stage_keys import stage_keys
from tests.service_harness import Service

SWEEP_SPEC = {
    "specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 60,
                 "width_mm": 40.0, "seed": 5},
    "protocol": {"wet_at_mpa": [0.2], "ramp_increment_mpa": 0.05,
                 "wetting": {"kind": "lubrication", "friction": 0.286},
                 "equilibrium": {"tolerance": 2e-3}},
}
FRICTIONS = [0.2, 0.4, 0.6]


@pytest.fixture
def service(tmp_path):
    svc = Service(tmp_path).start()
    yield svc
    svc.stop()


def timing(service, jid):
    return json.loads(service.get(f"/v1/jobs/{jid}/results").text)["timing"]


def sweep(service, frictions=FRICTIONS, base=SWEEP_SPEC):
    r = service.post("/v1/sweeps", {"name": "mu", "base": base,
                                    "grid": {"protocol.wetting.friction": frictions}})
    assert r.status_code == 201, r.text
    return r.json()["job_ids"]


def wait_all(service, ids, timeout=600):
    return [service.wait_job(j, timeout=timeout) for j in ids]


def prefix_keys(spec):
    """The keys of the stages every job of the sweep shares: specimen and ramp."""
    s = load_spec(spec)
    from engine.protocol.stages import plan

    return [k for k, st in zip(stage_keys(s), plan(s)) if st[0] in ("generate", "compress")]


def test_a_shared_prefix_is_computed_once_when_jobs_start_together(service):
    ids = sweep(service)
    service.start_worker(concurrency=1)
    service.start_worker(concurrency=1)
    jobs = wait_all(service, ids)
    assert [j["state"] for j in jobs] == ["succeeded"] * 3
    shared = prefix_keys(SWEEP_SPEC)
    times = [timing(service, j) for j in ids]
    # every prefix stage was computed by exactly one job and reused by the others
    for key in shared:
        assert sum(key not in t["reused_stages"] for t in times) == 1, key
    total = sum(t["steps"] for t in times)
    computed = sum(t["steps_computed"] for t in times)
    prefix = times[0]["steps"] - sum(
        w["steps"] for w in service.get(f"/v1/jobs/{ids[0]}/results").json()["wetting"])
    assert computed == total - 2 * prefix
    # the results are those of one uncached engine run
    spec = copy.deepcopy(SWEEP_SPEC)
    spec["protocol"]["wetting"]["friction"] = FRICTIONS[1]
    alone = engine.run(spec, service.data_dir / "alone.h5")
    got = service.get(f"/v1/jobs/{ids[1]}/results").json()
    got.pop("timing"), alone.pop("timing")
    assert got == alone
    assert any((service.data_dir / "stages").iterdir())


def test_a_waiter_is_claimable_again_when_its_holders_worker_is_killed(service):
    slow = copy.deepcopy(SWEEP_SPEC)
    slow["specimen"]["count"] = 90
    slow["specimen"]["width_mm"] = 50.0
    ids = sweep(service, frictions=[0.2, 0.4], base=slow)
    workers = [service.start_worker(concurrency=1) for _ in range(2)]
    deadline = time.time() + 180
    # one job gives its slot back to wait for a stage the other one computes
    while True:
        jobs = {j: service.get(f"/v1/jobs/{j}").json() for j in ids}
        waits = {j: [e for e in jobs[j]["events"] if e["event"] == "waiting_for_stage"]
                 for j in ids}
        waiting = [j for j in ids if waits[j]]
        if waiting:
            break
        assert time.time() < deadline and "succeeded" not in {
            j["state"] for j in jobs.values()}
        time.sleep(0.1)
    waiter = waiting[0]
    holder = next(j for j in ids if j != waiter)
    assert waits[waiter][0]["detail"]["job"] == holder
    pid = int(jobs[holder]["lease_owner"].rsplit(":", 1)[1])
    victim = next(w for w in workers if w.pid == pid)
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    done = wait_all(service, ids)
    assert [j["state"] for j in done] == ["succeeded"] * 2
    # the holder's lease (so its stage lease) ran out: it was requeued, and the waiter
    # became claimable then, not before
    ev = {j: service.get(f"/v1/jobs/{j}").json()["events"] for j in ids}
    requeued = [e["at"] for e in ev[holder] if e["event"] == "requeued"]
    ready = [e for e in ev[waiter] if e["event"] == "stage_ready"]
    assert requeued and ready
    assert ready[0]["detail"]["reason"] == "the holder's stage lease lapsed"
    assert ready[0]["at"] >= requeued[0]
    claims = [e["at"] for e in ev[waiter] if e["event"] == "claimed"]
    assert len(claims) >= 2 and claims[1] >= ready[0]["at"]


def test_a_twin_in_flight_attaches_and_the_job_uses_free_slots(service):
    spec = copy.deepcopy(SWEEP_SPEC)
    spec["protocol"]["wet_at_mpa"] = [0.1, 0.2]
    a = service.post("/v1/jobs", {"spec": spec}).json()
    b = service.post("/v1/jobs", {"spec": spec}).json()
    assert b["reused_from"] == a["id"] and b["state"] == "queued"
    c = service.post("/v1/jobs", {"spec": spec, "force": True}).json()
    assert c["reused_from"] is None
    service.post(f"/v1/jobs/{c['id']}/cancel")   # cancelling one leaves the others
    service.start_worker(concurrency=2)
    ja, jb = wait_all(service, [a["id"], b["id"]])
    assert ja["state"] == jb["state"] == "succeeded"
    assert jb["result_checksum"] == ja["result_checksum"] and jb["reused_from"] == a["id"]
    assert service.get(f"/v1/jobs/{c['id']}").json()["state"] == "cancelled"
    log = (service.data_dir / "worker-0.log").read_text()
    assert f"job {a['id']}: started (attempt 1" in log and "2 slots" in log
    alone = engine.run(spec, service.data_dir / "alone.h5")
    got = service.get(f"/v1/jobs/{a['id']}/results").json()
    got.pop("timing"), alone.pop("timing")
    assert got == alone
