"""The decision of `wetdem slurm autoscale`, a pure function of the work waiting (the
service's GET /v1/worker/queue) and of the autoscaler's own tasks as squeue lists them.

The fleet is `min_workers` floor tasks (`--no-burst` workers, always there) and burst
tasks (`--burst` workers, which exit when the queue has nothing for them), each task one
worker running `cpus_per_task` jobs at once. Wanted: enough tasks for the queued jobs,
the running ones (as many as its running tasks can hold) and the waiting stage
verifications; at least the floor, at most `max_workers`. Missing floor tasks and burst tasks are submitted; pending tasks beyond
the wanted number are cancelled (the newest first); running burst tasks are left to end
by themselves (cancelling a busy worker would hand its job back), unless the fleet is
over `max_workers` (a restart with a lower maximum) or over the floor.
"""

from dataclasses import asdict, dataclass, field

PENDING = ("PENDING", "REQUEUED", "REQUEUE_HOLD", "RESV_DEL_HOLD")


@dataclass
class Decision:
    engine: str
    queued: int
    running: int
    held: int             # of those, as many as its running tasks can hold
    verifications: int
    needed: int           # tasks the work would fill
    wanted: int           # needed, within [min_workers, max_workers]
    active: dict          # {"floor": n, "burst": n, "pending": n} of this autoscaler
    submit_floor: int = 0
    submit_burst: int = 0
    cancel: list = field(default_factory=list)   # task IDs (12_3)
    why: str = ""

    def as_json(self):
        return asdict(self)

    def action(self):
        """One line: what it does ("nothing" if nothing)."""
        parts = []
        if self.submit_floor:
            parts.append(f"submit {self.submit_floor} floor task(s)")
        if self.submit_burst:
            parts.append(f"submit {self.submit_burst} burst task(s)")
        if self.cancel:
            parts.append(f"cancel {len(self.cancel)} task(s) ({', '.join(self.cancel)})")
        return "; ".join(parts) or "nothing"


def _newest_first(rows):
    """Pending ones before running ones, each newest (highest job number) first."""
    def key(r):
        raw = r.get("raw_job_id") or "0"
        return (r["state"] not in PENDING, -(int(raw) if raw.isdigit() else 0))
    return sorted(rows, key=key)


def decide(work, tasks, *, cpus_per_task, max_workers, min_workers=0):
    """work: the service's {"engine", "queued", "running", "verifications"}; tasks: this
    autoscaler's active tasks, each {"job_id", "raw_job_id", "state", "role"}."""
    queued, running = int(work["queued"]), int(work["running"])
    checks = int(work.get("verifications") or 0)
    pending = sum(t["state"] in PENDING for t in tasks)
    # running jobs count as far as its running tasks can hold them: jobs of workers it
    # did not start (a local `wetdem up`) ask for no task that would find nothing to do
    held = min(running, (len(tasks) - pending) * cpus_per_task)
    needed = -(-(queued + held + checks) // cpus_per_task)
    wanted = min(max_workers, max(min_workers, needed))
    floor = [t for t in tasks if t["role"] == "floor"]
    burst = [t for t in tasks if t["role"] == "burst"]
    d = Decision(engine=work["engine"], queued=queued, running=running, held=held,
                 verifications=checks, needed=needed, wanted=wanted,
                 active={"floor": len(floor), "burst": len(burst), "pending": pending})
    # the floor: exactly min_workers
    d.submit_floor = max(min_workers - len(floor), 0)
    d.cancel += [t["job_id"] for t in _newest_first(floor)[:max(len(floor) - min_workers, 0)]]
    # burst: the rest of the wanted number; pending ones beyond it go
    want_burst = max(wanted - min_workers, 0)
    d.submit_burst = max(want_burst - len(burst), 0)
    spare = [t for t in _newest_first(burst) if t["state"] in PENDING]
    d.cancel += [t["job_id"] for t in spare[:max(len(burst) - want_burst, 0)]]
    # never over max_workers: running burst tasks too, if it must
    kept = [t for t in burst if t["job_id"] not in d.cancel]
    over = min_workers + len(kept) + d.submit_burst - max_workers
    if over > 0:
        d.cancel += [t["job_id"] for t in _newest_first(kept)[:over]]
    d.why = reason(d, cpus_per_task, min_workers, max_workers)
    return d


def reason(d, cpus_per_task, min_workers, max_workers):
    """Why, in one sentence (also the submitted tasks' Slurm comment)."""
    checks = f" + {d.verifications} verification(s)" if d.verifications else ""
    have = d.active["floor"] + d.active["burst"]
    held = f" ({d.held} on its tasks)" if d.held != d.running else ""
    return (f"{d.queued} queued + {d.running} running job(s){held}{checks} of engine "
            f"{d.engine}, {cpus_per_task} at once per task: {d.needed} task(s) needed, "
            f"{d.wanted} wanted (min {min_workers}, max {max_workers}); {have} active "
            f"({d.active['pending']} pending)")
