"""Service load: accepting a 1,000-job sweep, GET /v1/jobs/{id} with no worker and with
two workers computing (their job processes niced: WETDEM_WORKER_NICE, default 10), and the
delay from submission to claim.

    python bench/service_load.py [--seconds 10] [--threads 4] [--claims 20]
                                 [--worker-nice N] [--backends sqlite postgresql]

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

from service_harness import Service, children_of, tiny_spec  # noqa: E402


def hammer(svc, ids, args):
    """GET /v1/jobs/{id} from args.threads client threads for args.seconds: the
    latencies [s] and the wall time."""
    latencies, stop = [], time.perf_counter() + args.seconds
    lock = threading.Lock()

    def client(k):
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

    threads = [threading.Thread(target=client, args=(k,)) for k in range(args.threads)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return latencies, time.perf_counter() - t0


def job_processes(worker_pid):
    """A worker's job processes (multiprocessing spawn children)."""
    out = []
    for pid in children_of(worker_pid):
        try:
            if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes():
                out.append(pid)
        except OSError:
            pass
    return out


def percentile(values, q):
    values = sorted(values)
    k = min(len(values) - 1, max(0, int(round(q / 100 * (len(values) - 1)))))
    return values[k]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--threads", type=int, default=4)
    ap.add_argument("--claims", type=int, default=20, help="jobs timed from submission "
                                                           "to claim")
    ap.add_argument("--worker-nice", type=int, default=None,
                    help="WETDEM_WORKER_NICE for the workers (default: the setting's 10)")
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
    env = {} if args.worker_nice is None else {"WETDEM_WORKER_NICE": str(args.worker_nice)}
    svc = Service(tmp, env=env, database_url=database_url).start()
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

    idle, wall = hammer(svc, ids, args)
    print(f"[{backend}] GET /v1/jobs/{{id}} with no worker, {args.threads} client threads, "
          f"{wall:.1f} s: {len(idle) / wall:.0f} requests/s, "
          f"p50 {1e3 * statistics.median(idle):.1f} ms, "
          f"p99 {1e3 * percentile(idle, 99):.1f} ms")

    workers = [svc.start_worker(concurrency=1), svc.start_worker(concurrency=1)]
    deadline = time.time() + 60
    while sum(len(job_processes(w.pid)) for w in workers) < 2:
        assert time.time() < deadline, "the workers never started their jobs"
        time.sleep(0.1)
    time.sleep(1.0)  # the job processes are computing now
    busy, wall = hammer(svc, ids, args)
    done = svc.get(f"/v1/sweeps/{sweep['id']}").json()["counts"]
    ratio = percentile(busy, 99) / percentile(idle, 99)
    print(f"[{backend}] GET /v1/jobs/{{id}} with two workers computing, {args.threads} "
          f"client threads, {wall:.1f} s: {len(busy) / wall:.0f} requests/s, "
          f"p50 {1e3 * statistics.median(busy):.1f} ms, "
          f"p99 {1e3 * percentile(busy, 99):.1f} ms = {ratio:.2f}x idle "
          f"(target: within 2x; jobs finished meanwhile: {done['succeeded']})")

    svc.post(f"/v1/sweeps/{sweep['id']}/cancel")
    time.sleep(3.0)  # let the workers drop their cancelled jobs and go idle
    delays = []
    for k in range(args.claims):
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
