"""Service load: accepting a 1,000-job sweep, GET /v1/jobs/{id} with no worker and with
two workers computing (their job processes niced: WETDEM_WORKER_NICE, default 10), and the
delay from submission to claim; then the worker protocol: 50 simulated workers
heartbeating every second over HTTP while 4 client threads read jobs (p50/p99 of both),
and the end-to-end throughput of 500 tiny jobs on 2 real workers (jobs/s). With
--replicas, only: GET /v1/jobs/{id} p50/p99 under the simulated workers with one service
replica, then two on one PostgreSQL database (workers and readers spread over them).

    python bench/service_load.py [--seconds 10] [--threads 4] [--claims 20]
                                 [--worker-nice N] [--backends sqlite postgresql]
                                 [--sim-workers 50] [--tiny-jobs 500] [--replicas]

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
    ap.add_argument("--sim-workers", type=int, default=50,
                    help="simulated workers heartbeating every second (0: skip)")
    ap.add_argument("--tiny-jobs", type=int, default=500,
                    help="tiny jobs run end to end on 2 workers (0: skip)")
    ap.add_argument("--skip-classic", action="store_true",
                    help="only the worker-protocol measurements")
    ap.add_argument("--backends", nargs="+", default=["sqlite", "postgresql"],
                    choices=["sqlite", "postgresql"])
    ap.add_argument("--replicas", action="store_true",
                    help="only: GET /v1/jobs/{id} with one service replica, then two, on "
                         "one PostgreSQL database, under --sim-workers simulated workers")
    args = ap.parse_args()
    if args.replicas:
        return replicas(args)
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
    if not args.skip_classic:
        svc = Service(Path(tmp) / "classic", env=env, database_url=database_url)
        svc.data_dir.mkdir()
        svc.start()
        try:
            run(svc, args, backend)
        finally:
            svc.stop()
    if database_url:   # a fresh database for the worker-protocol part
        from conftest import postgres_database

        with postgres_database() as url:
            worker_protocol(Path(tmp) / "protocol", url, backend, args)
    else:
        worker_protocol(Path(tmp) / "protocol", None, backend, args)


def worker_protocol(data, database_url, backend, args):
    data.mkdir()
    svc = Service(data, env={"WETDEM_LEASE_SECONDS": "20", "WETDEM_HEARTBEAT_SECONDS": "1"},
                  database_url=database_url).start()
    try:
        if args.sim_workers:
            heartbeats(svc, args, backend)
        if args.tiny_jobs:
            throughput(svc, args, backend)
    finally:
        svc.stop()


def heartbeats(svc, args, backend):
    """args.sim_workers workers, each holding one claimed job and heartbeating it every
    second over HTTP (its own connection), while args.threads clients read jobs."""
    from engine.identity import ENGINE_IDENTITY
    from service.client.worker import WorkerClient

    n = args.sim_workers
    body = {"name": "leases", "base": tiny_spec(1, count=20),
            "grid": {"specimen.seed": list(range(10_001, 10_001 + n))}}
    ids = svc.post("/v1/sweeps", body, timeout=300).json()["job_ids"]
    clients = [WorkerClient(svc.url, None, f"sim-{k}", ENGINE_IDENTITY) for k in range(n)]
    held = [c.claim()["job"] for c in clients]
    assert all(h is not None for h in held), "not every simulated worker got a job"
    beats, lock, stop = [], threading.Lock(), threading.Event()

    def beat(k):
        c, job, local = clients[k], held[k], []
        nxt = time.perf_counter() + k / n       # spread over the second
        while not stop.is_set():
            time.sleep(max(0.0, nxt - time.perf_counter()))
            t = time.perf_counter()
            c.heartbeat(job["id"], job["lease_token"], 0.5, "simulated", None)
            local.append(time.perf_counter() - t)
            nxt += 1.0
        with lock:
            beats.extend(local)

    threads = [threading.Thread(target=beat, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    time.sleep(2.0)
    reads, wall = hammer(svc, ids, args)
    stop.set()
    for t in threads:
        t.join()
    for c in clients:
        c.close()
    print(f"[{backend}] {n} simulated workers heartbeating every 1 s over HTTP, "
          f"{args.threads} client threads for {wall:.1f} s: GET /v1/jobs/{{id}} "
          f"{len(reads) / wall:.0f} requests/s, p50 {1e3 * statistics.median(reads):.1f} "
          f"ms, p99 {1e3 * percentile(reads, 99):.1f} ms; heartbeat ({len(beats)}) "
          f"p50 {1e3 * statistics.median(beats):.1f} ms, "
          f"p99 {1e3 * percentile(beats, 99):.1f} ms")
    svc.post(f"/v1/sweeps/{svc.get('/v1/sweeps').json()[0]['id']}/cancel")


def throughput(svc, args, backend):
    """args.tiny_jobs tiny jobs, end to end (submission to the last result stored by the
    service) on two real workers (one slot each, their own data directories)."""
    body = {"name": "tiny", "base": tiny_spec(1, count=12, tolerance=0.05),
            "grid": {"specimen.seed": list(range(20_001, 20_001 + args.tiny_jobs))}}
    t0 = time.perf_counter()
    sweep = svc.post("/v1/sweeps", body, timeout=300).json()
    workers = [svc.start_worker(concurrency=1), svc.start_worker(concurrency=1)]
    done = svc.wait_sweep(sweep["id"], timeout=24 * 3600)
    wall = time.perf_counter() - t0
    assert done["counts"]["succeeded"] == args.tiny_jobs, done["counts"]
    print(f"[{backend}] {args.tiny_jobs} tiny jobs on 2 workers over HTTP: {wall:.1f} s, "
          f"{args.tiny_jobs / wall:.2f} jobs/s end to end")
    for w in workers:
        w.terminate()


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


def replicas(args):
    """GET /v1/jobs/{id} p50/p99 (args.threads client threads, spread over the replicas)
    while args.sim_workers simulated workers heartbeat every second (spread likewise):
    one replica, then two on the same fresh PostgreSQL database and data directory."""
    from conftest import postgres_database
    from engine.identity import ENGINE_IDENTITY
    from service.client.worker import WorkerClient

    n = max(args.sim_workers, 1)
    for count in (1, 2):
        with tempfile.TemporaryDirectory() as tmp, postgres_database() as url:
            env = {"WETDEM_LEASE_SECONDS": "20", "WETDEM_HEARTBEAT_SECONDS": "1"}
            svcs = []
            try:
                for k in range(count):
                    svcs.append(Service(tmp, env={**env, "WETDEM_REPLICA_ID": f"r{k}"},
                                        database_url=url).start())
                body = {"name": "replicas", "base": tiny_spec(1, count=20),
                        "grid": {"specimen.seed": list(range(30_001, 30_001 + n))}}
                ids = svcs[0].post("/v1/sweeps", body, timeout=300).json()["job_ids"]
                clients = [WorkerClient(svcs[k % count].url, None, f"sim-{k}",
                                        ENGINE_IDENTITY) for k in range(n)]
                held = [c.claim()["job"] for c in clients]
                assert all(h is not None for h in held), "a simulated worker got no job"
                reads, beats, wall = _replica_load(svcs, ids, clients, held, args)
                for c in clients:
                    c.close()
            finally:
                for svc in svcs:
                    svc.stop()
        print(f"[PostgreSQL, {count} replica(s)] {n} simulated workers heartbeating every "
              f"1 s, {args.threads} client threads for {wall:.1f} s: GET /v1/jobs/{{id}} "
              f"{len(reads) / wall:.0f} requests/s, p50 {1e3 * statistics.median(reads):.1f}"
              f" ms, p99 {1e3 * percentile(reads, 99):.1f} ms; heartbeat p99 "
              f"{1e3 * percentile(beats, 99):.1f} ms")


def _replica_load(svcs, ids, clients, held, args):
    """Heartbeats of the simulated workers and reads of client thread k from replica
    k mod len(svcs), for args.seconds; (read latencies, heartbeat latencies, wall)."""
    beats, reads, lock, stop = [], [], threading.Lock(), threading.Event()
    n = len(clients)

    def beat(k):
        local, nxt = [], time.perf_counter() + k / n
        while not stop.is_set():
            time.sleep(max(0.0, nxt - time.perf_counter()))
            t = time.perf_counter()
            clients[k].heartbeat(held[k]["id"], held[k]["lease_token"], 0.5, "sim", None)
            local.append(time.perf_counter() - t)
            nxt += 1.0
        with lock:
            beats.extend(local)

    def read(k):
        local, end = [], time.perf_counter() + args.seconds
        with httpx.Client(base_url=svcs[k % len(svcs)].url, timeout=30) as c:
            i = k
            while time.perf_counter() < end:
                t = time.perf_counter()
                assert c.get(f"/v1/jobs/{ids[i % len(ids)]}").status_code == 200
                local.append(time.perf_counter() - t)
                i += args.threads
        with lock:
            reads.extend(local)

    beaters = [threading.Thread(target=beat, args=(k,)) for k in range(n)]
    for t in beaters:
        t.start()
    time.sleep(2.0)
    readers = [threading.Thread(target=read, args=(k,)) for k in range(args.threads)]
    t0 = time.perf_counter()
    for t in readers:
        t.start()
    for t in readers:
        t.join()
    wall = time.perf_counter() - t0
    stop.set()
    for t in beaters:
        t.join()
    return reads, beats, wall


if __name__ == "__main__":
    main()
