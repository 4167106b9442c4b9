"""Stage provenance and verification by redundancy, with real components (uvicorn, worker
processes, SQLite and PostgreSQL), attacked by a fake worker speaking the protocol by
hand from another loopback address (127.0.0.2: the service binds 127.0.0.1 and sees the
source address, so the verifier rule "another name AND another client address" is the
real one; the two real workers of a test share 127.0.0.1 and so never verify each
other).

The forged-stage attack: a worker holding a job's lease stores a state under a stage key
of a spec nobody has run, for the next honest job to take. Refused: a key outside the
caller's plan, a PUT without the stage lease, a second blob for a stored key, a blob
labelled with another key or engine, one with an external dataset (at PUT, and on the
worker that downloads such a blob). Caught: a forged specimen that passes all of that
(a real specimen of another seed) is recomputed by a real worker at
WETDEM_VERIFY_FRACTION=1, evicted, the job that used it marked suspect, and retry reruns
it to the honest result. A checkpoint of another job or spec is refused at upload, and
one of another spec on the service's disk is set aside and the job restarts."""

import hashlib
import json
import socket
import subprocess
import sys
import time

import h5py
import httpx
import numpy as np
import pytest
import sqlalchemy as sa

import engine
from engine.identity import ENGINE_IDENTITY
from engine.io.spec import load_spec, spec_hash
from engine.protocol.stage_cache import MAGIC, encode
from engine.protocol.stage_keys import stage_keys
from engine.io.state_io import save_atomic
from service.client.worker import WorkerClient
from service_harness import ROOT, Service, tiny_spec, wait_for

TOKEN = "worker-secret-" + "z" * 20
FORGER_ADDR = "127.0.0.2"


def without_timing(summary):
    return {k: v for k, v in json.loads(json.dumps(summary)).items() if k != "timing"}


@pytest.fixture
def service(tmp_path, database_url):
    svc = Service(tmp_path, env={"WETDEM_WORKER_TOKEN": TOKEN,
                                 "WETDEM_VERIFY_FRACTION": "1"},
                  database_url=database_url).start()
    svc.database_url = database_url
    yield svc
    svc.stop()


class FakeWorker:
    """The protocol by hand, from another loopback address."""

    def __init__(self, svc, name="forger", addr=FORGER_ADDR):
        self.name = name
        self.http = httpx.Client(base_url=svc.url, timeout=30.0,
                                 headers={"authorization": f"Bearer {TOKEN}"},
                                 transport=httpx.HTTPTransport(local_address=addr))

    def claim(self):
        r = self.http.post("/v1/worker/claim", json={"worker": self.name,
                                                     "engine": ENGINE_IDENTITY})
        assert r.status_code == 200, r.text
        return r.json()["job"]

    def lease(self, job, keys):
        return self.http.post(f"/v1/worker/jobs/{job['id']}/stage-leases",
                              headers={"x-wetdem-lease": job["lease_token"]},
                              json={"keys": keys})

    def put(self, job, key, data, lease=None):
        return self.http.put(f"/v1/worker/stages/{key}", content=data, headers={
            "x-wetdem-job": job["id"], "x-wetdem-lease": lease or job["lease_token"],
            "x-wetdem-sha256": hashlib.sha256(data).hexdigest(),
            "content-type": "application/octet-stream"})

    def get(self, job, key):
        return self.http.get(f"/v1/worker/stages/{key}", headers={
            "x-wetdem-job": job["id"], "x-wetdem-lease": job["lease_token"]})

    def release(self, job):
        r = self.http.post(f"/v1/worker/jobs/{job['id']}/release",
                           headers={"x-wetdem-lease": job["lease_token"]},
                           json={"worker": self.name, "reason": "done forging"})
        assert r.status_code == 200, r.text

    def put_checkpoint(self, job, path):
        data = path.read_bytes()
        return self.http.put(f"/v1/worker/jobs/{job['id']}/checkpoint", content=data,
                             headers={"x-wetdem-lease": job["lease_token"],
                                      "x-wetdem-sha256": hashlib.sha256(data).hexdigest()})


def external_blob(tmp_path, key, secret):
    path = tmp_path / f"evil-{key[:8]}.h5"
    with h5py.File(path, "w") as f:
        f.attrs["wetdem_stage"] = json.dumps({"key": key, "engine": ENGINE_IDENTITY})
        f.attrs["json"] = json.dumps({"records": {"steps": 0}})
        f.create_group("scene").create_dataset("x", shape=(9,), dtype="u1",
                                               external=[(str(secret), 0, 9)])
    return path.read_bytes()


def stage_files(svc):
    return sorted(p.name for p in (svc.data_dir / "stages").iterdir())


def submit(svc, spec):
    r = svc.post("/v1/jobs", {"spec": spec})
    assert r.status_code == 201, r.text
    return r.json()["id"]


# ---------------------------------------------------------------- the protocol by hand


def test_a_stage_is_stored_only_under_the_callers_own_leased_key_and_only_once(
        service, tmp_path):
    spec, nobody = tiny_spec(seed=11), tiny_spec(seed=12)
    jid = submit(service, spec)
    fake = FakeWorker(service)
    job = fake.claim()
    assert job["id"] == jid
    keys, alien = stage_keys(load_spec(spec)), stage_keys(load_spec(nobody))[0]
    tree = {"records": {"steps": 0}, "scene": {"x": np.zeros(3)}}

    # a key of a spec nobody runs: not in the caller's plan
    r = fake.put(job, alien, encode(tree, alien, ENGINE_IDENTITY))
    assert r.status_code == 403 and "not a cached stage of job" in r.text
    assert fake.lease(job, [keys[0], alien]).status_code == 403
    # its own key, but without the stage lease
    r = fake.put(job, keys[0], encode(tree, keys[0], ENGINE_IDENTITY))
    assert r.status_code == 409 and "does not hold the stage lease" in r.text
    # the lease and the job are checked before the body is read: the answer comes while
    # 100 MB are still announced and not one byte of them was sent
    with socket.create_connection(("127.0.0.1", service.port), timeout=10) as s:
        s.sendall((f"PUT /v1/worker/stages/{keys[0]} HTTP/1.1\r\n"
                   f"Host: 127.0.0.1:{service.port}\r\nAuthorization: Bearer {TOKEN}\r\n"
                   f"X-Wetdem-Job: {jid}\r\nX-Wetdem-Lease: {job['lease_token']}\r\n"
                   f"X-Wetdem-Sha256: {'0' * 64}\r\nContent-Length: 100000000\r\n"
                   f"Content-Type: application/octet-stream\r\n\r\n").encode())
        assert s.recv(65536).startswith(b"HTTP/1.1 409")
    assert stage_files(service) == []
    assert fake.lease(job, [keys[0]]).json() == {"held": {}}

    # labelled with another key or engine, not HDF5, an external dataset: 422
    secret = tmp_path / "secret"
    secret.write_bytes(b"TOPSECRET")
    for blob, why in [(encode(tree, keys[1], ENGINE_IDENTITY), f"not '{keys[0]}'"),
                      (encode(tree, keys[0], "0.0.0+other"), "not '" + ENGINE_IDENTITY),
                      (b"not an HDF5 file", "not a readable HDF5 file"),
                      (external_blob(tmp_path, keys[0], secret),
                       "/scene/x: a dataset with external storage")]:
        r = fake.put(job, keys[0], blob)
        assert r.status_code == 422 and why in r.text, r.text
        assert "TOPSECRET" not in r.text
    assert stage_files(service) == []
    assert service.get(f"/v1/stages/{keys[0]}").status_code == 404

    # the first entry: stored with its provenance, queued for verification
    first = encode(tree, keys[0], ENGINE_IDENTITY)
    assert fake.put(job, keys[0], first).status_code == 204
    view = service.get(f"/v1/stages/{keys[0]}").json()
    entry = view["entry"]
    assert (entry["job_id"], entry["worker"], entry["client_addr"], entry["engine"],
            entry["status"], entry["sha256"]) == (
        jid, "forger", FORGER_ADDR, ENGINE_IDENTITY, "unverified",
        hashlib.sha256(first).hexdigest())
    assert [(v["state"], v["producer_addr"]) for v in view["verifications"]] == \
        [("queued", FORGER_ADDR)]
    # the same bytes again: a no-op; other bytes: 409, the first entry stays
    assert fake.put(job, keys[0], first).status_code == 204
    assert service.get(f"/v1/stages/{keys[0]}").json() == view
    second = encode({"records": {"steps": 1}, "scene": {"x": np.ones(3)}}, keys[0],
                    ENGINE_IDENTITY)
    r = fake.put(job, keys[0], second)
    assert r.status_code == 409 and "the first entry stays" in r.text
    assert fake.get(job, keys[0]).content == first
    assert service.get(f"/v1/stages/{keys[0]}").json() == view
    # another lease, a key with a trailing newline
    assert fake.put(job, keys[0], first, lease="x" * 32).status_code == 409
    assert fake.put(job, keys[0] + "%0A", first).status_code == 422   # key + "\\n"
    assert stage_files(service) == [keys[0]]
    # the service served the stage to the job and says so
    used = service.get(f"/v1/jobs/{jid}/stages").json()
    assert {(s["key"], s["role"], s["status"]) for s in used["stages"]} == \
        {(keys[0], "used", "unverified"), (keys[0], "stored", "unverified")}
    assert used["suspect"] is False

    # a checkpoint of another job, or of another spec, is refused at upload
    ck = tmp_path / "c.ckpt"
    h = spec_hash(load_spec(spec))
    for tree, field in [({"spec": "{}", "spec_hash": h, "job": "jother"}, "job"),
                        ({"spec": "{}", "spec_hash": "0" * 64, "job": jid}, "spec_hash"),
                        ({"spec": "{}", "spec_hash": h}, "job")]:
        save_atomic(ck, tree)
        r = fake.put_checkpoint(job, ck)
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["loc"] == ["body", "checkpoint", field]
    assert not (service.data_dir / "checkpoints" / f"{jid}.ckpt").exists()
    save_atomic(ck, {"spec": "{}", "spec_hash": h, "job": jid})
    assert fake.put_checkpoint(job, ck).status_code == 204
    fake.release(job)


def test_the_worker_package_imports_only_engine_the_client_and_the_settings():
    code = ("import sys, worker.verify, worker.supervisor\n"
            "print(','.join(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('service', 'sqlalchemy', 'fastapi', 'uvicorn', 'psycopg'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    loaded = set(filter(None, out.stdout.strip().split(",")))
    assert "service.client.verify" in loaded
    assert not [m for m in loaded if m not in ("service", "service.settings")
                and not m.startswith("service.client")]


# ---------------------------------------------------------------- real workers


def plant_entry(svc, key, blob, job_id, spec):
    """A stage file and its entry put straight onto the service's disk and database (as
    a stage stored before the service checked uploads would be)."""
    (svc.data_dir / "stages" / key).write_bytes(
        MAGIC + hashlib.sha256(blob).digest() + blob)
    url = svc.database_url or f"sqlite:///{svc.data_dir / 'wetdem.db'}"
    eng = sa.create_engine(url)
    with eng.begin() as conn:
        conn.execute(sa.text(
            "INSERT INTO stage_entries (key, sha256, size, job_id, spec_hash, worker, "
            "client_addr, engine, stored_at, status) VALUES (:k, :s, :n, :j, :h, 'old', "
            "'10.0.0.9', :e, 0, 'unverified')"),
            {"k": key, "s": hashlib.sha256(blob).hexdigest(), "n": len(blob), "j": job_id,
             "h": spec_hash(load_spec(spec)), "e": ENGINE_IDENTITY})
    eng.dispose()


def test_a_worker_refuses_a_downloaded_blob_with_an_external_dataset(service, tmp_path):
    spec = tiny_spec(seed=13)
    jid = submit(service, spec)
    key = stage_keys(load_spec(spec))[0]
    secret = tmp_path / "secret"
    secret.write_bytes(b"TOPSECRET")
    plant_entry(service, key, external_blob(tmp_path, key, secret), "jold", spec)
    service.start_worker(concurrency=1)
    job = service.wait_job(jid, timeout=180)
    assert job["state"] == "succeeded", job["error"]
    refused = [e for e in service.get(f"/v1/jobs/{jid}").json()["events"]
               if e["event"] == "stage_refused"]
    assert len(refused) == 1 and refused[0]["detail"]["key"] == key
    assert "/scene/x: a dataset with external storage" in refused[0]["detail"]["error"]
    got = service.get(f"/v1/jobs/{jid}/results").json()
    assert key not in got["timing"]["reused_stages"]
    assert got["timing"]["steps_computed"] == got["timing"]["steps"]
    assert without_timing(got) == without_timing(engine.run(spec, tmp_path / "d.h5"))


def test_a_forged_stage_is_caught_by_verification_and_retry_reruns_the_job(
        service, tmp_path):
    from engine.protocol.stage_runner import compute_stage
    from service.client import verify as vclient
    from worker.verify import recompute

    spec = tiny_spec(seed=21)
    keys = stage_keys(load_spec(spec))
    honest = engine.run(spec, tmp_path / "honest.h5")
    # the forgery passes every check of the PUT: a real specimen (of another seed)
    # labelled with this spec's key, stored under the lease of a job of this spec
    forged = encode(compute_stage(load_spec(tiny_spec(seed=22)), 0, None), keys[0],
                    ENGINE_IDENTITY)
    jid = submit(service, spec)
    fake = FakeWorker(service)
    job = fake.claim()
    assert fake.lease(job, keys).status_code == 200
    assert fake.put(job, keys[0], forged).status_code == 204
    fake.release(job)

    # an honest worker takes the forged specimen at once; a second one, free, verifies it
    service.start_worker(concurrency=1)
    wait_for(lambda: any(s["key"] == keys[0] and s["role"] == "used" for s in
                         service.get(f"/v1/jobs/{jid}/stages").json()["stages"]),
             120, "the job never took the forged stage")
    service.start_worker(concurrency=1)
    got = wait_for(lambda: (lambda j: j if j["state"] == "succeeded" and j["suspect"]
                            else None)(service.get(f"/v1/jobs/{jid}").json()),
                   240, "the forged stage was never caught")
    # the forgery had taken effect
    res = service.get(f"/v1/jobs/{jid}/results").json()
    assert keys[0] in res["timing"]["reused_stages"]
    assert without_timing(res) != without_timing(honest)
    # the event names the producing worker and says what a disagreement means
    (ev,) = [e for e in got["events"] if e["event"] == "suspect"]
    d = ev["detail"]
    assert d["key"] == keys[0] and d["role"] == "used it"
    assert d["producer"] == {"job": jid, "worker": "forger", "address": FORGER_ADDR}
    assert "determinism defect" in d["reason"] and "first difference at" in d["difference"]
    assert d["verifier"] != "forger" and ev["actor"] == d["verifier"]
    # the entry is evicted, and so is what the suspect job stored on top of it
    view = service.get(f"/v1/stages/{keys[0]}").json()
    assert view["entry"]["status"] == "mismatch"
    assert [v["verdict"] for v in view["verifications"]] == ["mismatch"]
    assert keys[0] not in stage_files(service)
    stages = service.get(f"/v1/jobs/{jid}/stages").json()["stages"]
    assert {s["status"] for s in stages if s["key"] == keys[0]} == {"mismatch"}
    assert {s["status"] for s in stages if s["key"] != keys[0]} <= {"evicted"}
    assert not set(keys[1:]) & set(stage_files(service))
    metrics = service.get("/metrics").text
    assert "wetdem_stage_mismatches_total 1.0" in metrics
    assert "wetdem_jobs_suspect 1.0" in metrics
    page = service.get(f"/jobs/{jid}").text
    assert 'data-f="suspect"' in page and "Retry reruns it" in page
    # a new job of the same spec does not reuse the suspect result
    twin = service.post("/v1/jobs", {"spec": spec}).json()
    assert twin["reused_from"] is None
    service.post(f"/v1/jobs/{twin['id']}/cancel")

    # retry: the stages evicted are computed again, the result is the honest one
    r = service.post(f"/v1/jobs/{jid}/retry")
    assert r.status_code == 200 and r.json()["state"] == "queued"
    assert r.json()["suspect"] is False
    again = service.wait_job(jid, timeout=180)
    assert again["state"] == "succeeded" and again["suspect"] is False
    res = service.get(f"/v1/jobs/{jid}/results").json()
    assert without_timing(res) == without_timing(honest)
    assert service.post(f"/v1/jobs/{jid}/retry").status_code == 409  # not suspect now

    # the honest entries came from 127.0.0.1, where both real workers are: they wait
    # for a verifier elsewhere
    time.sleep(2.0)
    entry = service.get(f"/v1/stages/{keys[0]}").json()   # computed again, honestly
    assert entry["entry"]["status"] == "unverified"
    assert entry["entry"]["client_addr"] == "127.0.0.1"
    assert entry["entry"]["sha256"] != hashlib.sha256(forged).hexdigest()
    assert entry["verifications"][-1]["state"] == "queued"
    # ... which the real verification code, run from 127.0.0.2, finds bitwise equal
    client = WorkerClient(service.url, TOKEN, "verifier-b", ENGINE_IDENTITY,
                          transport=httpx.HTTPTransport(local_address=FORGER_ADDR))
    task = vclient.claim(client)["task"]
    assert task is not None and task["key"] in keys
    verdict, detail = recompute(client, task, str(tmp_path))
    assert verdict == "match", detail
    vclient.result(client, task["id"], task["lease_token"], verdict, detail)
    checked = service.get(f"/v1/stages/{task['key']}").json()["entry"]
    assert (checked["status"], checked["verified_by"]) == ("verified", "verifier-b")
    assert service.get(f"/v1/jobs/{jid}").json()["suspect"] is False
    client.close()


def test_a_checkpoint_of_another_spec_is_set_aside_and_the_job_restarts(service, tmp_path):
    from engine.protocol.stages import Interrupted

    spec, other = tiny_spec(seed=31), tiny_spec(seed=32)
    jid = submit(service, spec)
    ckpt = service.data_dir / "checkpoints" / f"{jid}.ckpt"

    def stop(fraction, phase, message):
        if ckpt.exists():
            raise Interrupted("stop")

    with pytest.raises(Interrupted):   # a valid checkpoint, of another spec
        engine.run(other, tmp_path / "x.h5", progress=stop, checkpoint=str(ckpt),
                   job_id=jid)
    theirs = ckpt.read_bytes()
    service.start_worker(concurrency=1)
    job = service.wait_job(jid, timeout=180)
    assert job["state"] == "succeeded" and job["attempts"] == 1, job["error"]
    (aside,) = (service.worker_dir(0) / "checkpoints").glob(f"{jid}-*.ckpt.other-spec")
    assert aside.read_bytes() == theirs
    ev = [e for e in job["events"] if e["event"] == "checkpoint_other_spec"]
    assert len(ev) == 1 and "another spec" in ev[0]["detail"]["error"]
    got = service.get(f"/v1/jobs/{jid}/results").json()
    assert without_timing(got) == without_timing(engine.run(spec, tmp_path / "d.h5"))
