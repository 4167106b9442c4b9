"""Service load: accepting a 1,000-job sweep, GET /v1/jobs/{id} with no worker and with
two workers computing (their job processes niced: WETDEM_WORKER_NICE, default 10), and the
delay from submission to claim; then the worker protocol: 50 simulated workers
heartbeating every second over HTTP while 4 client threads read jobs (p50/p99 of both),
and the end-to-end throughput of 500 tiny jobs on 2 real workers (jobs/s); first, the
claim latency p50/p99 with 100,000 finished + 10,000 queued jobs (--only-claims: that
alone; the tidy routes of a 10,000-job sweep are bench/sweep_results.py's). With
--replicas, only: GET /v1/jobs/{id} p50/p99 under the simulated workers with one service
replica, then two on one PostgreSQL database (workers and readers spread over them).
With --only-fleet, only: /healthz p50/p99 during a 1 GiB checkpoint upload and the
request rate of 500 idle long-polling + 500 heartbeating workers (bench/fleet_load.py).
With --only-tiny, only the tiny-job throughput (--worker-start forkserver spawn: with
the job processes forked from the warm fork server, and as before, each spawned).
With --uploads, only: result uploads (MB/s) and GET /v1/jobs/{id} p99 with the simulated
workers finishing jobs, data directory vs object storage, one replica vs two
(bench/upload_load.py).

    python bench/service_load.py [--seconds 10] [--threads 4] [--claims 20]
                                 [--worker-nice N] [--backends sqlite postgresql]
                                 [--sim-workers 50] [--tiny-jobs 500]
                                 [--claim-finished 100000] [--claim-queued 10000]
                                 [--claim-samples 300] [--only-claims] [--replicas]
                                 [--uploads]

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
sys.path.insert(0, str(ROOT / "bench"))

import httpx  # noqa: E402

from service_harness import Service, children_of, tiny_spec  # noqa: E402
from fleet_load import load_average  # noqa: E402
from tiny_jobs import throughput  # noqa: E402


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
    ap.add_argument("--worker-start", nargs="+", default=["forkserver"],
                    choices=["forkserver", "spawn"],
                    help="how the tiny jobs' processes start (both: before and after)")
    ap.add_argument("--worker-warm-s", type=float, default=5.0,
                    help="seconds the workers get to start before the tiny jobs")
    ap.add_argument("--only-fleet", action="store_true",
                    help="only /healthz during a 1 GiB checkpoint upload and the request "
                         "rate of 500 idle + 500 heartbeating workers (bench/fleet_load.py)")
    ap.add_argument("--fleet-seconds", type=float, default=60.0)
    ap.add_argument("--upload-gib", type=float, default=1.0)
    ap.add_argument("--only-tiny", action="store_true",
                    help="only the tiny-job throughput on 2 workers")
    ap.add_argument("--skip-classic", action="store_true",
                    help="only the worker-protocol measurements")
    ap.add_argument("--only-claims", action="store_true",
                    help="only the claim latency at scale")
    ap.add_argument("--claim-finished", type=int, default=100_000,
                    help="finished jobs in the table for the claim latency (0: skip)")
    ap.add_argument("--claim-queued", type=int, default=10_000)
    ap.add_argument("--claim-samples", type=int, default=300)
    ap.add_argument("--backends", nargs="+", default=["sqlite", "postgresql"],
                    choices=["sqlite", "postgresql"])
    ap.add_argument("--replicas", action="store_true",
                    help="only: GET /v1/jobs/{id} with one service replica, then two, on "
                         "one PostgreSQL database, under --sim-workers simulated workers")
    ap.add_argument("--uploads", action="store_true",
                    help="only: result uploads (MB/s) and GET /v1/jobs/{id} p99 under "
                         "--sim-workers simulated workers finishing jobs, data directory "
                         "vs object storage (WETDEM_TEST_S3_ENDPOINT), one replica vs "
                         "two (bench/upload_load.py)")
    args = ap.parse_args()
    if args.replicas:
        return replicas(args)
    if args.uploads:
        from upload_load import uploads

        return uploads(args)
    for backend in args.backends:
        with tempfile.TemporaryDirectory() as tmp:
            if backend == "sqlite":
                bench(tmp, None, "SQLite", args)
            else:
                from conftest import postgres_database

                with postgres_database() as url:
                    bench(tmp, url, "PostgreSQL", args)


def bench(tmp, database_url, backend, args):
    if args.only_fleet:
        return fleet(Path(tmp) / "fleet", database_url, backend, args)
    if args.claim_finished and not args.only_tiny:
        claim_scale(Path(tmp) / "claims", database_url, backend, args)
    if args.only_claims:
        return
    env = {} if args.worker_nice is None else {"WETDEM_WORKER_NICE": str(args.worker_nice)}
    if args.only_tiny:
        args.skip_classic, args.sim_workers = True, 0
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


def fleet(data, database_url, backend, args):
    import fleet_load

    data.mkdir()
    svc = Service(data, env={"WETDEM_LEASE_SECONDS": "600", "WETDEM_HEARTBEAT_SECONDS": "5",
                             "WETDEM_MAX_SWEEP_JOBS": "1000"},
                  database_url=database_url).start()
    try:
        if args.upload_gib:
            fleet_load.healthz_during_upload(svc, backend, args.upload_gib)
        fleet_load.idle_fleet(svc, backend, database_url, seconds=args.fleet_seconds)
    finally:
        svc.stop()


def fill_queue(url, finished, queued):
    """`finished` succeeded and `queued` queued jobs (priorities 0–4), inserted by one
    statement each (ids f…, q…), as a long-lived service's table holds them."""
    import engine
    from sqlalchemy import text

    from service import queue
    from service.db import Database

    db = Database(url)
    pg = db.url.startswith("postgresql")
    with db.write() as conn:
        queue.store_experiments(conn, [("bench", "{}")])
        for prefix, n, state in (("f", finished, "succeeded"), ("q", queued, "queued")):
            series = ("SELECT n FROM generate_series(1, :n) AS g(n)" if pg else
                      "WITH RECURSIVE g(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM g "
                      "WHERE n < :n) SELECT n FROM g")
            params = "CAST('{}' AS JSON)" if pg else "'{}'"
            conn.execute(text(
                "INSERT INTO jobs (id, spec_hash, engine_version, state, priority, attempts, "
                "max_attempts, progress, params, seq, created_at, finished_at, force, "
                "events_dropped, suspect) "
                f"SELECT '{prefix}' || s.n, 'bench', :v, :st, s.n % 5, 0, 3, 0.0, {params}, "
                f"s.n, s.n, NULL, :f, 0, :f FROM ({series}) s"),
                {"n": n, "v": engine.ENGINE_IDENTITY, "st": state, "f": False})
    with db.write() as conn:
        conn.exec_driver_sql("ANALYZE" if not pg else "ANALYZE jobs")
    db.dispose()


def claim_scale(data, database_url, backend, args):
    """POST /v1/worker/claim latency with --claim-finished finished and --claim-queued
    queued jobs (target ≤ 10 ms p50), and an idle claim (an engine no job needs)."""
    import engine

    data.mkdir()
    if database_url:
        from conftest import postgres_database

        ctx = postgres_database()
        database_url = ctx.__enter__()
    svc = Service(data, env={"WETDEM_LEASE_SECONDS": "600"},
                  database_url=database_url).start()
    try:
        url = database_url or f"sqlite:///{(data / 'wetdem.db').resolve()}"
        t0 = time.perf_counter()
        fill_queue(url, args.claim_finished, args.claim_queued)
        fill = time.perf_counter() - t0
        busy, idle = [], []
        with httpx.Client(base_url=svc.url, timeout=60) as c:
            for k in range(args.claim_samples):
                t = time.perf_counter()
                r = c.post("/v1/worker/claim", json={"worker": f"b{k}",
                                                     "engine": engine.ENGINE_IDENTITY})
                busy.append(time.perf_counter() - t)
                assert r.json()["job"] is not None, r.text
            for k in range(min(50, args.claim_samples)):
                t = time.perf_counter()
                r = c.post("/v1/worker/claim", json={"worker": "idle", "engine": "none"})
                idle.append(time.perf_counter() - t)
                assert r.json()["job"] is None
        print(f"[{backend}] claim with {args.claim_finished:,} finished + "
              f"{args.claim_queued:,} queued jobs (filled in {fill:.1f} s): "
              f"p50 {1e3 * statistics.median(busy):.1f} ms, p99 "
              f"{1e3 * percentile(busy, 99):.1f} ms over {len(busy)} claims "
              f"(target p50 ≤ 10 ms); an idle claim (no job for its engine): "
              f"p50 {1e3 * statistics.median(idle):.1f} ms")
    finally:
        svc.stop()
        if database_url:
            ctx.__exit__(None, None, None)


def worker_protocol(data, database_url, backend, args):
    data.mkdir()
    svc = Service(data, env={"WETDEM_LEASE_SECONDS": "20", "WETDEM_HEARTBEAT_SECONDS": "1"},
                  database_url=database_url).start()
    try:
        if args.sim_workers:
            heartbeats(svc, args, backend)
        for k, start in enumerate(args.worker_start if args.tiny_jobs else ()):
            throughput(svc, args, backend, start, first_seed=20_001 + k * args.tiny_jobs)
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
