"""Service load: accepting a 1,000-job sweep, GET /v1/jobs/{id} under load while two
workers run, and the delay from submission to claim.

    python bench/service_load.py [--seconds 10] [--threads 4] [--backends sqlite postgresql]

For each backend: a real uvicorn server on 127.0.0.1 with a temporary data directory
(SQLite in it, or a fresh database on the PostgreSQL server at WETDEM_TEST_POSTGRES_URL,
default postgresql+psycopg://wetdem:wetdem@127.0.0.1:5432/wetdem) and two worker
processes, all local; every request goes to loopback only.
"""

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import httpx  # noqa: E402

from service_harness import Service, tiny_spec  # noqa: E402


def percentile(values, q):
    values = sorted(values)
    k = min(len(values) - 1, max(0, int(round(q / 100 * (len(values) - 1)))))
    return values[k]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--threads", type=int, default=4)
    ap.add_argument("--backends", nargs="+", default=["sqlite", "postgresql"],
                    choices=["sqlite", "postgresql"])
    args = ap.parse_args()
    for backend in args.backends:
        with tempfile.TemporaryDirectory() as tmp:
            if backend == "sqlite":
                bench(tmp, None, "SQLite", args)
            else:
                from conftest import postgres_database

                with postgres_database() as url:
                    bench(tmp, url, "PostgreSQL", args)


def bench(tmp, database_url, backend, args):
    svc = Service(tmp, database_url=database_url).start()
    try:
        run(svc, args, backend)
    finally:
        svc.stop()


def run(svc, args, backend):
    body = {"name": "load", "base": tiny_spec(1, count=20),
            "grid": {"specimen.seed": list(range(1, 1001))}}
    t0 = time.perf_counter()
    r = svc.post("/v1/sweeps", body, timeout=300)
    accept = time.perf_counter() - t0
    assert r.status_code == 201, r.text
    sweep = r.json()
    ids = sweep["job_ids"]
    print(f"[{backend}] accept a 1,000-job sweep: {accept:.2f} s "
          f"({len(ids)} jobs validated and stored)")

    svc.start_worker(concurrency=1)
    svc.start_worker(concurrency=1)
    time.sleep(2.0)  # the workers are claiming and running jobs now
    latencies, stop = [], time.perf_counter() + args.seconds
    lock = threading.Lock()

    def hammer(k):
        local = []
        with httpx.Client(base_url=svc.url, timeout=30) as c:
            i = k
            while time.perf_counter() < stop:
                jid = ids[i % len(ids)]
                t = time.perf_counter()
                resp = c.get(f"/v1/jobs/{jid}")
                local.append(time.perf_counter() - t)
                assert resp.status_code == 200
                i += args.threads
        with lock:
            latencies.extend(local)

    threads = [threading.Thread(target=hammer, args=(k,)) for k in range(args.threads)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    done = svc.get(f"/v1/sweeps/{sweep['id']}").json()["counts"]
    print(f"[{backend}] GET /v1/jobs/{{id}} with two workers running, {args.threads} client "
          f"threads, {wall:.1f} s: {len(latencies) / wall:.0f} requests/s, "
          f"p50 {1e3 * statistics.median(latencies):.1f} ms, "
          f"p99 {1e3 * percentile(latencies, 99):.1f} ms "
          f"(jobs finished meanwhile: {done['succeeded']})")

    svc.post(f"/v1/sweeps/{sweep['id']}/cancel")
    time.sleep(3.0)  # let the workers drop their cancelled jobs and go idle
    delays = []
    for k in range(20):
        job = svc.post("/v1/jobs", {"spec": tiny_spec(5000 + k, count=20)}).json()
        while True:
            j = svc.get(f"/v1/jobs/{job['id']}").json()
            if j["started_at"]:
                break
            time.sleep(0.01)
        from datetime import datetime

        delays.append(datetime.fromisoformat(j["started_at"]).timestamp()
                      - datetime.fromisoformat(j["created_at"]).timestamp())
        svc.wait_job(job["id"], timeout=60)
    print(f"[{backend}] submission to claim, idle workers (poll 0.2 s): "
          f"median {1e3 * statistics.median(delays):.0f} ms, "
          f"max {1e3 * max(delays):.0f} ms over {len(delays)} jobs")


if __name__ == "__main__":
    main()
