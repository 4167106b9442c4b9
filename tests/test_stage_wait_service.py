"""Stage waits with real components (uvicorn, 1-slot worker processes, SQLite and
PostgreSQL): a job that needs a prefix another job computes gives its slot back (the
slot runs other work meanwhile), waits queued — its events say for what — and is claimed
again once the stage is stored, reusing it; the attempt is not counted."""

import copy
import json

import pytest

from tests.service_harness import Service, tiny_spec
from tests.test_stage_service import SWEEP_SPEC, prefix_keys


@pytest.fixture
def service(tmp_path, database_url):
    svc = Service(tmp_path, database_url=database_url).start()
    yield svc
    svc.stop()


def events(service, jid):
    return service.get(f"/v1/jobs/{jid}").json()["events"]


def test_a_waiter_gives_its_slot_back_and_reuses_the_stage_once_stored(service):
    spec = copy.deepcopy(SWEEP_SPEC)
    spec["specimen"]["count"] = 90
    spec["specimen"]["width_mm"] = 50.0
    r = service.post("/v1/sweeps", {"name": "mu", "base": spec,
                                    "grid": {"protocol.wetting.friction": [0.2, 0.4]}})
    ids = r.json()["job_ids"]
    other = service.post("/v1/jobs", {"spec": tiny_spec(7)}).json()["id"]
    service.start_worker(concurrency=1)
    service.start_worker(concurrency=1)
    jobs = [service.wait_job(j, timeout=300) for j in ids + [other]]
    assert [j["state"] for j in jobs] == ["succeeded"] * 3
    waits = {j: [e for e in events(service, j) if e["event"] == "waiting_for_stage"]
             for j in ids}
    (waiter,) = [j for j in ids if waits[j]]
    (holder,) = [j for j in ids if j != waiter]
    shared = prefix_keys(spec)
    detail = waits[waiter][0]["detail"]
    assert detail["job"] == holder and detail["key"] in shared
    assert detail["reason"] == f"waiting for stage {detail['key']} computed by job {holder}"
    ev = events(service, waiter)
    names = [e["event"] for e in ev]
    at = {n: [e["at"] for e in ev if e["event"] == n] for n in set(names)}
    # claimed, given back to wait (the attempt not counted), woken by the store, claimed
    assert names.count("claimed") == 2 and "stage_ready" in names
    assert at["released"][0] <= at["waiting_for_stage"][0] <= at["stage_ready"][0] \
        <= at["claimed"][1]
    assert [e["detail"]["attempt"] for e in ev if e["event"] == "claimed"] == [1, 1]
    assert service.get(f"/v1/jobs/{waiter}").json()["attempts"] == 1
    # the slot ran the other job meanwhile
    other_claimed = [e["at"] for e in events(service, other) if e["event"] == "claimed"]
    assert at["released"][0] <= other_claimed[0] <= at["claimed"][1]
    # the waiter took the whole shared prefix from the store: only its own stage computed
    t = {j: json.loads(service.get(f"/v1/jobs/{j}/results").text)["timing"] for j in ids}
    assert set(shared) <= set(t[waiter]["reused_stages"])
    assert not set(shared) & set(t[holder]["reused_stages"])
    assert 0 < t[waiter]["steps_computed"] < t[waiter]["steps"]
    assert t[holder]["steps_computed"] == t[holder]["steps"]
