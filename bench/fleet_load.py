"""The fleet figures of bench/service_load.py (--only-fleet): GET /healthz p50/p99 while
a worker uploads a 1 GiB checkpoint (target p99 ≤ 100 ms), and the load that 500 idle
workers long-polling the claim (wait_s 30) plus 500 workers heartbeating every 5 s put
on the service and on the database (requests/s at the service; at PostgreSQL,
transactions/s from pg_stat_database; SQLite has no counter outside the service's
process, so its figure is the HTTP request rate the service turns into reads and
writes). Every figure is printed with the machine's load average: the machine is shared.
"""

import asyncio
import hashlib
import os
import statistics
import threading
import time

import httpx


def load_average():
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def percentile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q / 100 * (len(values) - 1))))]


def healthz_during_upload(svc, backend, gib=1.0):
    """A claimed job's checkpoint PUT of `gib` GiB (zeros: the service hashes, writes and
    fsyncs all of it, then refuses it as no checkpoint) while /healthz is asked every
    20 ms from another connection."""
    from engine.identity import ENGINE_IDENTITY
    from service.client.worker import WorkerClient
    from service_harness import tiny_spec

    jid = svc.post("/v1/jobs", {"spec": tiny_spec(77)}).json()["id"]
    worker = WorkerClient(svc.url, None, "bench-upload", ENGINE_IDENTITY)
    job = worker.claim()["job"]
    assert job["id"] == jid
    size = int(gib * 1024 ** 3)
    block = b"\0" * (1 << 20)
    digest = hashlib.sha256()
    for _ in range(size // len(block)):
        digest.update(block)

    def body():
        for _ in range(size // len(block)):
            yield block

    done, lat, answer = threading.Event(), [], {}

    def upload():
        t = time.perf_counter()
        with httpx.Client(base_url=svc.url, timeout=600) as c:
            r = c.put(f"/v1/worker/jobs/{jid}/checkpoint", content=body(),
                      headers={"x-wetdem-lease": job["lease_token"],
                               "x-wetdem-sha256": digest.hexdigest(),
                               "content-length": str(size),
                               "content-type": "application/octet-stream"})
        answer["status"], answer["s"] = r.status_code, time.perf_counter() - t
        done.set()

    up = threading.Thread(target=upload)
    with httpx.Client(base_url=svc.url, timeout=60) as c:
        up.start()
        while not done.is_set():
            t = time.perf_counter()
            assert c.get("/healthz").status_code == 200
            lat.append(time.perf_counter() - t)
            time.sleep(0.02)
    up.join()
    worker.close()
    svc.post(f"/v1/jobs/{jid}/cancel")
    print(f"[{backend}] GET /healthz during a {gib:g} GiB checkpoint upload "
          f"({answer['s']:.1f} s, answered {answer['status']}): p50 "
          f"{1e3 * statistics.median(lat):.1f} ms, p99 {1e3 * percentile(lat, 99):.1f} ms, "
          f"max {1e3 * max(lat):.1f} ms over {len(lat)} requests (target p99 ≤ 100 ms; "
          f"load average {load_average()})")


def _pg_transactions(url):
    from sqlalchemy import create_engine, text

    eng = create_engine(url)
    with eng.connect() as conn:
        n = conn.execute(text("SELECT xact_commit + xact_rollback FROM pg_stat_database "
                              "WHERE datname = current_database()")).scalar()
    eng.dispose()
    return int(n)


GROUP = 25


async def _fleet(url, engine, jobs, idle, beat_s, seconds):
    """`idle` long-poll claims (every job held: each waits its 30 s out, then asks
    again) and one heartbeat every `beat_s` per held job; the HTTP requests sent."""
    # a client per GROUP simulated workers, as workers have their own: one pool of a
    # thousand connections costs the bench more per request than the service spends
    clients = [httpx.AsyncClient(base_url=url, timeout=120,
                                 limits=httpx.Limits(max_connections=GROUP + 2))
               for _ in range((idle + len(jobs)) // GROUP + 1)]
    sent = {"claims": 0, "beats": 0, "taken": 0, "errors": 0}
    stop = time.perf_counter() + seconds
    try:
        async def claimer(k):
            while time.perf_counter() < stop:
                try:
                    r = await clients[k // GROUP].post("/v1/worker/claim", json={
                        "worker": f"idle-{k}", "engine": engine, "wait_s": 30})
                except httpx.TransportError:    # counted; a worker would ask again
                    sent["errors"] += 1
                    await asyncio.sleep(1.0)
                    continue
                assert r.status_code == 200, r.text
                sent["claims"] += 1
                sent["taken"] += r.json()["job"] is not None   # a held lease lapsed

        async def beater(k, job):
            await asyncio.sleep(beat_s * k / len(jobs))   # spread over the period
            nxt = time.perf_counter()
            while time.perf_counter() < stop:
                try:
                    r = await clients[(idle + k) // GROUP].post(
                        f"/v1/worker/jobs/{job['id']}/heartbeat",
                        headers={"x-wetdem-lease": job["lease_token"]},
                        json={"worker": f"beat-{k}", "progress": 0.5})
                    assert r.status_code == 200, r.text
                    sent["beats"] += 1
                except httpx.TransportError:
                    sent["errors"] += 1
                nxt += beat_s
                await asyncio.sleep(max(0.0, nxt - time.perf_counter()))

        tasks = [claimer(k) for k in range(idle)] + [beater(k, j) for k, j in
                                                        enumerate(jobs)]
        await asyncio.wait_for(asyncio.gather(*tasks), seconds + 150)
    finally:
        for c in clients:
            await c.aclose()
    return sent


def idle_fleet(svc, backend, database_url, idle=500, beating=500, beat_s=5.0,
               seconds=60.0):
    """The service's and the database's request rate under the fleet."""
    from engine.identity import ENGINE_IDENTITY
    from service.client.worker import WorkerClient
    from service_harness import tiny_spec

    body = {"name": "fleet", "base": tiny_spec(1, count=20),
            "grid": {"specimen.seed": list(range(30_001, 30_001 + beating))}}
    svc.post("/v1/sweeps", body, timeout=600)
    claimer = WorkerClient(svc.url, None, "bench-fleet", ENGINE_IDENTITY)
    jobs = [claimer.claim()["job"] for _ in range(beating)]
    claimer.close()
    assert all(jobs), "not every simulated worker got a job"
    before = _pg_transactions(database_url) if database_url else None
    t0 = time.perf_counter()
    sent = asyncio.run(_fleet(svc.url, ENGINE_IDENTITY, jobs, idle, beat_s, seconds))
    wall = time.perf_counter() - t0
    db = ""
    if database_url:
        tx = _pg_transactions(database_url) - before
        db = f"; at the database {tx / wall:.0f} transactions/s"
    total = sent["claims"] + sent["beats"]
    print(f"[{backend}] {idle} idle workers long-polling (wait_s 30) + {beating} "
          f"heartbeating every {beat_s:g} s, {wall:.0f} s: at the service "
          f"{total / wall:.0f} requests/s ({sent['beats'] / wall:.0f} heartbeats/s, "
          f"{sent['claims'] / wall:.1f} claims/s, {sent['taken']} answered with a job, {sent['errors']} connection errors){db or '; at the database: the same (SQLite: no counter outside the process)'} "
          f"(load average {load_average()})")
