"""Tiny jobs end to end on 2 real workers (bench/service_load.py --only-tiny): jobs/s,
and where each job's processor time goes — the service (and what it starts), the two
supervisors, the job processes — so that the ceiling the machine's cores put on the
rate is printed beside the rate: with C cores and T processor-seconds a job, at most
C / T jobs/s."""

import os
import time
from pathlib import Path

from fleet_load import load_average
from service_harness import children_of, tiny_spec

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid, reaped=True):
    """Processor seconds of `pid` (user + system), with those of its children it has
    waited for (reaped); 0 for a process gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    ticks = int(fields[11]) + int(fields[12])            # utime, stime
    if reaped:
        ticks += int(fields[13]) + int(fields[14])       # cutime, cstime
    return ticks / TICK


def worker_cpu(worker_pid):
    """(the supervisor's own, its job processes') processor seconds: the job processes
    are children of the fork server (or, spawned, of the supervisor), counted once
    reaped."""
    own = cpu_seconds(worker_pid, reaped=False)
    jobs = cpu_seconds(worker_pid) - own
    for pid in children_of(worker_pid):
        jobs += cpu_seconds(pid)
    return own, jobs


def throughput(svc, args, backend, start="forkserver", first_seed=20_001):
    """args.tiny_jobs tiny jobs, end to end (submission to the last result stored by the
    service) on two real workers (one slot each, their own data directories), their job
    processes forked from the warm fork server (worker/launch.py) or, start="spawn", each
    a fresh interpreter."""
    body = {"name": "tiny", "base": tiny_spec(1, count=12, tolerance=0.05),
            "grid": {"specimen.seed": list(range(first_seed, first_seed + args.tiny_jobs))}}
    env = {"WETDEM_WORKER_START": start}
    workers = [svc.start_worker(concurrency=1, env=env) for _ in range(2)]
    time.sleep(args.worker_warm_s)     # the workers' start (and fork server) not counted
    before = [cpu_seconds(svc.server.pid)] + [worker_cpu(w.pid) for w in workers]
    t0 = time.perf_counter()
    sweep = svc.post("/v1/sweeps", body, timeout=300).json()
    done = svc.wait_sweep(sweep["id"], timeout=24 * 3600)
    wall = time.perf_counter() - t0
    after = [cpu_seconds(svc.server.pid)] + [worker_cpu(w.pid) for w in workers]
    assert done["counts"]["succeeded"] == args.tiny_jobs, done["counts"]
    how = "" if start == "forkserver" else f" (job processes by {start}, as before)"
    print(f"[{backend}] {args.tiny_jobs} tiny jobs on 2 workers over HTTP{how}: "
          f"{wall:.1f} s, {args.tiny_jobs / wall:.2f} jobs/s end to end (target ≥ 5; "
          f"load average {load_average()})")
    n = args.tiny_jobs
    service = (after[0] - before[0]) / n
    sup = sum(a[0] - b[0] for a, b in zip(after[1:], before[1:])) / n
    jobs = sum(a[1] - b[1] for a, b in zip(after[1:], before[1:])) / n
    total = service + sup + jobs
    cores = os.cpu_count()
    print(f"[{backend}] processor time a job: service {1e3 * service:.0f} ms, supervisors "
          f"{1e3 * sup:.0f} ms, job processes {1e3 * jobs:.0f} ms; {1e3 * total:.0f} ms "
          f"in all, so at most {cores / total:.2f} jobs/s on this machine's {cores} cores")
    for w in workers:
        w.terminate()
    for w in workers:
        w.wait()
