"""Result uploads under load (bench/service_load.py --uploads): simulated workers (worker
client threads, the service's own protocol) claim jobs of a sweep and finish each with
the same honest results file (a tiny job's, padded to ~1 MB) as fast as they can for --seconds, while --threads client
threads read GET /v1/jobs/{id}; sustained upload rate (MB/s of results files recorded)
and the read p50/p99, for the results in the data directory and in S3-compatible object
storage (the server at WETDEM_TEST_S3_ENDPOINT, e.g. moto's), with one service replica
and with two on one PostgreSQL database (workers and readers spread over them)."""

import json
import secrets
import statistics
import tempfile
import threading
import time

import httpx

from service_harness import Service, tiny_spec

JOBS_PER_WORKER = 10
PAD_BYTES = 1024 ** 2        # each results file: a tiny job's, padded to ~1 MB
WARMUP_S = 3.0               # claims and the first uploads start: not counted


def honest_file(tmp):
    import engine

    import h5py
    import numpy as np

    out = f"{tmp}/honest.h5"
    summary = engine.run(tiny_spec(7), out)
    with h5py.File(out, "a") as f:     # a bigger file: the rate is bandwidth, not calls
        f["bench_padding"] = np.random.default_rng(0).integers(
            0, 255, PAD_BYTES, dtype=np.uint8)
    return out, json.dumps(summary)


def percentile(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))] if s else float("nan")


def storage_env(kind):
    if kind == "local":
        return {}
    import os

    import boto3

    url = os.environ.get("WETDEM_TEST_S3_ENDPOINT", "http://127.0.0.1:5000")
    creds = {"AWS_ACCESS_KEY_ID": "bench", "AWS_SECRET_ACCESS_KEY": "bench-secret",
             "AWS_DEFAULT_REGION": "us-east-1"}
    bucket = "wetdem-bench-" + secrets.token_hex(4)
    boto3.client("s3", endpoint_url=url, region_name="us-east-1",
                 aws_access_key_id="bench",
                 aws_secret_access_key="bench-secret").create_bucket(Bucket=bucket)
    return {"WETDEM_STORAGE_URL": f"s3://{bucket}/bench", "AWS_ENDPOINT_URL": url, **creds}


def load(svcs, honest, args):
    """(MB/s recorded, finishes, read latencies, wall) of args.sim_workers simulated
    workers finishing jobs on replica k mod len(svcs) while readers GET jobs."""
    from engine.identity import ENGINE_IDENTITY
    from service.client.worker import WorkerClient

    n = max(args.sim_workers, 1)
    body = {"name": "uploads", "base": tiny_spec(1, count=20),
            "grid": {"specimen.seed": list(range(40_001, 40_001 + n * JOBS_PER_WORKER))}}
    ids = svcs[0].post("/v1/sweeps", body, timeout=300).json()["job_ids"]
    path, summary = honest
    size = len(open(path, "rb").read())
    done, errors, reads = [0], [], []
    lock, stop = threading.Lock(), threading.Event()

    def work(k):
        c = WorkerClient(svcs[k % len(svcs)].url, None, f"sim-{k}", ENGINE_IDENTITY,
                         busy_wait_s=60.0)
        try:
            while not stop.is_set():
                job = c.claim()["job"]
                if job is None:
                    break
                c.finish(job["id"], job["lease_token"], summary, path)
                with lock:
                    done[0] += 1
        except Exception as exc:  # noqa: BLE001 - counted, printed
            errors.append(repr(exc)[:200])
        finally:
            c.close()

    def read(k):
        local = []
        with httpx.Client(base_url=svcs[k % len(svcs)].url, timeout=60) as c:
            i = k
            while not stop.is_set():
                t = time.perf_counter()
                assert c.get(f"/v1/jobs/{ids[i % len(ids)]}").status_code == 200
                local.append(time.perf_counter() - t)
                i += args.threads
        with lock:
            reads.extend(local)

    workers = [threading.Thread(target=work, args=(k,)) for k in range(n)]
    readers = [threading.Thread(target=read, args=(k,)) for k in range(args.threads)]
    for t in workers:
        t.start()
    time.sleep(WARMUP_S)
    with lock:
        t0, first = time.perf_counter(), done[0]
    for t in readers:
        t.start()
    time.sleep(args.seconds)
    stop.set()
    with lock:
        finished, wall = done[0] - first, time.perf_counter() - t0
    for t in workers + readers:
        t.join()
    if errors:
        print(f"  {len(errors)} simulated worker(s) stopped on an error, e.g. {errors[0]}")
    return finished * size / wall / 1e6, finished, reads, wall, size


def uploads(args):
    from conftest import postgres_database

    with tempfile.TemporaryDirectory() as keep:
        honest = honest_file(keep)
        for kind in ("local", "s3"):
            for count in (1, 2):
                with tempfile.TemporaryDirectory() as tmp, postgres_database() as url:
                    # every simulated worker may upload at once (the limit per token
                    # is WETDEM_MAX_CONCURRENT_UPLOADS): the rate is the service's
                    env = {"WETDEM_LEASE_SECONDS": "60", "WETDEM_HEARTBEAT_SECONDS": "1",
                           "WETDEM_MAX_CONCURRENT_UPLOADS": str(args.sim_workers + 8),
                           **storage_env(kind)}
                    svcs = []
                    try:
                        for k in range(count):
                            svcs.append(Service(tmp, env={**env, "WETDEM_REPLICA_ID":
                                                          f"r{k}"},
                                                database_url=url).start())
                        rate, n, reads, wall, size = load(svcs, honest, args)
                    finally:
                        for svc in svcs:
                            svc.stop()
                where = "data directory" if kind == "local" else "object storage (moto)"
                print(f"[PostgreSQL, {count} replica(s), {where}] {args.sim_workers} "
                      f"simulated workers finishing jobs ({size / 1e6:.1f} MB results "
                      f"file each) for {wall:.1f} s after {WARMUP_S:.0f} s: {n} uploads, {rate:.1f} MB/s; "
                      f"GET /v1/jobs/{{id}} ({args.threads} threads) p50 "
                      f"{1e3 * statistics.median(reads):.1f} ms, p99 "
                      f"{1e3 * percentile(reads, 99):.1f} ms", flush=True)
