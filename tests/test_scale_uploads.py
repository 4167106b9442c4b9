"""A large upload saved while the service keeps answering: the writing, hashing and fsync
of an upload run off the event loop (service/http/uploads.py). Real uvicorn on a slow disk
(tests/slow_disk_uvicorn.py: every fsync takes 2 s), SQLite and PostgreSQL."""

import hashlib
import threading
import time

import pytest

from service_harness import ROOT, Service
from untrusted_helpers import AUTH, WORKER_TOKEN, claimed_job

FSYNC_DELAY_S = 2.0


class SlowDiskService(Service):
    server_module = "slow_disk_uvicorn"


@pytest.fixture
def slow_service(tmp_path, database_url):
    svc = SlowDiskService(tmp_path, env={
        "WETDEM_WORKER_TOKEN": WORKER_TOKEN, "WETDEM_LEASE_SECONDS": "120",
        "WETDEM_TEST_FSYNC_DELAY_S": str(FSYNC_DELAY_S),
        "PYTHONPATH": f"{ROOT / 'tests'}:{ROOT}"}, database_url=database_url)
    # the database's own writes do not fsync through Python: only the upload is slow
    yield svc.start()
    svc.stop()


def test_healthz_answers_promptly_while_a_large_upload_is_saved(slow_service):
    svc = slow_service
    jid, lease = claimed_job(svc)
    body = bytes(range(256)) * (64 * 1024 * 4)          # 64 MiB
    latencies, stop = [], threading.Event()

    def probe():
        while not stop.is_set():
            t = time.perf_counter()
            r = svc.client.get("/healthz")
            latencies.append((time.perf_counter() - t, r.status_code))
            time.sleep(0.02)

    th = threading.Thread(target=probe)
    th.start()
    try:
        t0 = time.perf_counter()
        r = svc.client.put(f"/v1/worker/jobs/{jid}/checkpoint", content=body,
                           headers={**AUTH, "x-wetdem-lease": lease,
                                    "x-wetdem-sha256": hashlib.sha256(body).hexdigest()})
        upload_s = time.perf_counter() - t0
        time.sleep(0.2)
    finally:
        stop.set()
        th.join()
    # the body was saved whole (its SHA-256 matched) and then refused as no checkpoint
    assert r.status_code == 422, r.text
    assert "checkpoint" in r.text
    assert upload_s >= FSYNC_DELAY_S          # the slow fsync was on the upload's path
    assert len(latencies) >= 20
    assert all(code == 200 for _, code in latencies)
    worst = max(t for t, _ in latencies)
    assert worst < 0.5, f"/healthz took {worst:.2f} s during the upload"
    assert not list((svc.data_dir / "checkpoints").glob(".*.tmp"))
