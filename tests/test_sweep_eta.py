"""A sweep's state, progress share and ETA as the service computes them
(service/contract/schemas.py), from its jobs' states and the engine's own ETAs."""

import pytest

from service.contract.schemas import engine_eta, job_out, sweep_eta, sweep_state

NOW = 1_000_000.0


def test_the_engine_eta_is_rebased_to_the_time_of_the_answer():
    # the worker reported 4 s ago: "about 100 s left" then is 96 s now
    assert engine_eta("wet 0.4 MPa: σv 0.400 MPa · about 100 s left", NOW - 4, NOW) == (
        "wet 0.4 MPa: σv 0.400 MPa", 96.0)
    assert engine_eta("compiling kernels", NOW, NOW) == ("compiling kernels", None)
    assert engine_eta("x · about 3 s left", NOW - 10, NOW)[1] == 0.0


def _job(state, message, heartbeat_at=NOW - 2.0):
    return {"id": "j1", "state": state, "sweep_id": None, "spec_hash": "h",
            "engine_version": "v", "priority": 0, "progress": 0.4, "phase": "wet 0.4 MPa",
            "message": message, "attempts": 1, "max_attempts": 3, "error": None,
            "params": {}, "seq": 0, "reused_from": None, "result_checksum": None,
            "lease_owner": "w", "created_at": NOW - 60, "started_at": NOW - 50,
            "finished_at": None, "heartbeat_at": heartbeat_at}


def test_a_job_has_one_eta_in_its_message_and_eta_seconds():
    out = job_out(_job("running", "wet 0.4 MPa: starting · about 352 s left"), NOW)
    assert out["eta_seconds"] == 350.0
    assert out["message"] == "wet 0.4 MPa: starting · about 350 s left"
    # no engine estimate yet: no ETA at all (not one made up from the elapsed time)
    out = job_out(_job("running", "compiling kernels"), NOW)
    assert out["eta_seconds"] is None and out["message"] == "compiling kernels"
    assert job_out(_job("succeeded", None), NOW)["eta_seconds"] is None


def test_a_cancelled_sweep_says_cancelled_even_with_a_failed_job():
    counts = {"queued": 0, "running": 0, "succeeded": 2, "failed": 1, "cancelled": 3}
    assert sweep_state(counts, cancelled=True) == "cancelled"
    assert sweep_state(counts, cancelled=False) == "failed"
    assert sweep_state({**counts, "running": 1}, cancelled=True) == "running"


def test_the_sweep_eta_shares_the_queued_work_among_the_running_jobs():
    counts = {"queued": 4, "running": 2, "succeeded": 2}
    running = [("a · about 30 s left", NOW, NOW - 70), ("b · about 60 s left", NOW, NOW - 40)]
    # two running (30 s and 60 s left) and four queued at the 100 s the finished took,
    # two at a time: (30 + 60 + 4 × 100) / 2
    assert sweep_eta(counts, running, [90.0, 110.0], NOW) == pytest.approx(245.0)
    # nothing finished yet: a job takes what the running ones take (elapsed + left)
    assert sweep_eta(counts, running, [], NOW) == pytest.approx((90 + 400) / 2)
    # the last job running: its own ETA
    assert sweep_eta({"running": 1}, running[1:], [], NOW) == 60.0
    # a running job without an estimate yet: no sweep ETA
    assert sweep_eta(counts, [("compiling kernels", NOW, NOW)], [], NOW) is None


@pytest.mark.integration
def test_a_cancelled_sweep_reports_the_share_of_jobs_that_ran(tmp_path, database_url):
    from service_harness import Service, medium_spec, wait_for

    svc = Service(tmp_path, database_url=database_url).start()
    try:
        body = {"name": "three", "base": medium_spec(5),
                "grid": {"specimen.seed": [5, 6, 7]}}
        sid = svc.post("/v1/sweeps", body).json()["id"]
        svc.start_worker(concurrency=1)

        def running_with_eta():
            jobs = svc.get("/v1/jobs", params={"sweep": sid}).json()
            return next((j for j in jobs if j["state"] == "running"
                         and j["eta_seconds"] is not None), None)

        job = wait_for(running_with_eta, 120, "no running job with an ETA")
        # one ETA: the message ends with the same number as eta_seconds
        assert job["message"].endswith(f"about {job['eta_seconds']:.0f} s left")
        sweep = svc.get(f"/v1/sweeps/{sid}").json()
        assert sweep["state"] == "running" and sweep["eta_seconds"] is not None
        assert sweep["eta_seconds"] >= job["eta_seconds"]
        assert sweep["progress"] < 1.0
        wait_for(lambda: svc.get(f"/v1/sweeps/{sid}").json()["counts"]["succeeded"] >= 1,
                 240, "no job of the sweep finished")
        assert svc.post(f"/v1/sweeps/{sid}/cancel").status_code == 200
        done = svc.wait_sweep(sid, timeout=120)
        c = done["counts"]
        assert done["state"] == "cancelled" and c["cancelled"] >= 1
        assert done["progress"] == pytest.approx((c["succeeded"] + c["failed"]) / 3)
        assert done["progress"] < 1.0 and done["eta_seconds"] is None
    finally:
        svc.stop()
