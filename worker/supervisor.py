"""The supervisor: claims jobs, runs each in a child process, heartbeats, ends children.

Between the child's progress reports it renews the lease and writes progress and phase;
a heartbeat that fails (the job was cancelled, or the lease lost) ends the child
(SIGTERM, then SIGKILL), and once the child is gone the supervisor says so
(queue.child_ended), which lets a retried job be claimed again. SIGTERM to the supervisor
releases its jobs so that another worker resumes them from their checkpoints. `burst`
drains the queue and exits.

Database and disk errors do not end it: every database call is one transaction that, on
an error, is logged and retried with capped exponential backoff; a child's outcome waits
in its slot until it is written. A child whose lease lapsed while the database could not
be reached is ended (another worker may take its job). Every sweeper interval any worker
also fails the jobs past `job_wall_seconds` (queue.fail_overtime).
"""

import hashlib
import logging
import multiprocessing
import os
import signal
import socket
import time
from dataclasses import dataclass, field

from sqlalchemy.exc import SQLAlchemyError

from service import queue
from service.db import Database
from service.settings import Settings

from .child import run_job
from .stages import JobStageStore

log = logging.getLogger("wetdem.worker")
KILL_GRACE_S = 2.0
BACKOFF_FIRST_S = 0.25
DB_DOWN = object()  # what a database call returns when it failed (and will be retried)


@dataclass
class Slot:
    job_id: str
    token: str
    out_path: str
    lease_until: float            # monotonic time until which the lease surely holds
    process: multiprocessing.Process | None = None
    pipe: object = None
    progress: float = 0.0
    phase: str | None = None
    message: str | None = None
    outcome: tuple | None = None
    last_beat: float = field(default_factory=time.monotonic)
    ending: str | None = None     # why the supervisor is ending the child
    events: list = field(default_factory=list)  # the child's notes not yet written
    final: tuple | None = None    # (what, fn(conn)): the write once the child is gone
    width: int = 1                # slots it uses: 1 + its parallel branches


def sha256_file(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class Supervisor:
    def __init__(self, settings: Settings, concurrency: int, burst: bool = False,
                 poll_seconds: float = 0.2):
        self.settings = settings
        self.concurrency = max(1, concurrency)
        self.burst = burst
        self.poll = poll_seconds
        self.name = f"{socket.gethostname()}:{os.getpid()}"
        lease = settings.lease_seconds
        # a wait for the SQLite lock stays well inside the lease: meanwhile the loop
        # cannot end children
        self.db = Database(settings.sqlalchemy_url, busy_timeout_s=min(60.0, lease / 4))
        self.backoff_cap = min(30.0, max(1.0, lease / 4))
        self.failures = 0
        self.retry_at = 0.0
        self.next_overtime = 0.0
        self.slots: dict[str, Slot] = {}
        self.stopping = False
        self.ctx = multiprocessing.get_context("spawn")

    # -- life cycle
    def run(self):
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)
        if not self._start_up():
            return
        from sqlalchemy.engine import make_url

        log.info("worker %s: %d slots on %s", self.name, self.concurrency,
                 make_url(self.settings.sqlalchemy_url).render_as_string(hide_password=True))
        try:
            while not self.stopping:
                self._fill_slots()
                self._tend()
                self._overtime()
                # burst: done when nothing runs and a fresh claim finds nothing either
                if self.burst and not self.slots and self._fill_slots() == 0:
                    break
                time.sleep(self.poll)
        finally:
            self._shutdown()

    def _start_up(self):
        while not self.stopping:
            try:
                self.settings.ensure_dirs()
                self.db.upgrade()
                return True
            except (SQLAlchemyError, OSError) as exc:
                self._down("start-up", exc)
                while not self.stopping and time.monotonic() < self.retry_at:
                    time.sleep(0.05)
        return False

    def _on_signal(self, signum, _frame):
        self.stopping = True

    def _shutdown(self):
        for slot in self.slots.values():
            if slot.final is None and slot.process.is_alive():
                self._end_child(slot, "worker stopping")
        # write what is pending; a job whose lease lapsed meanwhile is no longer ours
        # (the service's sweeper requeues it)
        while self.slots:
            self._tend()
            now = time.monotonic()
            for slot in list(self.slots.values()):
                if now >= slot.lease_until:
                    log.warning("job %s: its lease lapsed before its outcome could be "
                                "written; leaving it to the sweeper", slot.job_id)
                    del self.slots[slot.job_id]
            time.sleep(0.05 if self.slots else 0)
        self.db.dispose()

    # -- the database, with retries
    def _db(self, what, fn, read=False):
        """fn(conn) in one write (or read) transaction; DB_DOWN (logged, retried later) on
        an error."""
        if time.monotonic() < self.retry_at:
            return DB_DOWN
        try:
            with (self.db.read() if read else self.db.write()) as conn:
                result = fn(conn)
        except (SQLAlchemyError, OSError) as exc:
            self._down(what, exc)
            return DB_DOWN
        if self.failures:
            log.warning("database reachable again after %d failed attempts", self.failures)
            self.failures = 0
        return result

    def _down(self, what, exc):
        self.failures += 1
        delay = min(self.backoff_cap, BACKOFF_FIRST_S * 2 ** min(self.failures - 1, 16))
        self.retry_at = time.monotonic() + delay
        reason = (str(exc).splitlines() or [""])[0][:300]
        log.warning("database error during %s (%s: %s); attempt %d, next in %.2f s", what,
                    type(exc).__name__, reason, self.failures, delay)
        try:
            self.db.engine.dispose()  # pooled connections may be broken
        except Exception:  # noqa: BLE001 - best effort
            pass

    def _job_write(self, slot, what, fn):
        """fn(conn) for a slot's job, after the child's pending notes (its events)."""
        pending = list(slot.events)

        def tx(conn):
            for name, detail, at in pending:
                queue.record_event(conn, slot.job_id, slot.token, self.name, name, detail,
                                   at)
            return fn(conn)

        result = self._db(f"job {slot.job_id}: {what}", tx)
        if result is not DB_DOWN:
            del slot.events[:len(pending)]
        return result

    # -- claiming
    def _fill_slots(self):
        """The number of jobs claimed, or None if the database could not be reached."""
        claimed = 0
        while self._used() < self.concurrency and not self.stopping:
            t0 = time.monotonic()
            job = self._db("claim", lambda c: queue.claim(c, self.name,
                                                          self.settings.lease_seconds))
            if job is DB_DOWN:
                return None
            if job is None:
                break
            self._start(job, t0 + self.settings.lease_seconds)
            claimed += 1
        return claimed

    def _start(self, job, lease_until):
        out = str((self.settings.results_dir / f"{job['id']}.h5").resolve())
        ckpt = str((self.settings.checkpoints_dir / f"{job['id']}.ckpt").resolve())
        store, width = self._stage_store(job), self._width(job)
        slot = Slot(job["id"], job["lease_token"], out, lease_until, width=width)
        self.slots[job["id"]] = slot
        try:
            slot.pipe, child_end = self.ctx.Pipe(duplex=False)
            slot.process = self.ctx.Process(
                target=run_job, name=f"wetdem-job-{job['id']}",
                args=(job["spec_json"], out, ckpt, child_end, os.getpid(),
                      self.settings.worker_nice),
                kwargs={"stage_cache": store, "branch_workers": width})
            slot.process.start()
            child_end.close()
        except OSError as exc:  # no process could be made: give the job back
            log.warning("job %s: cannot start its process: %s", job["id"], exc)
            slot.final = ("release", self._give_back(slot, f"cannot start a process: {exc}"))
            return
        log.info("job %s: started (attempt %d, pid %d, %d slot%s)", job["id"],
                 job["attempts"], slot.process.pid, width, "" if width == 1 else "s")

    # -- tending the children
    def _tend(self):
        for slot in list(self.slots.values()):
            if slot.final is None:
                self._drain(slot)
                if slot.process.is_alive():
                    self._watch(slot)
                    continue
                slot.process.join()
                self._drain(slot)
                slot.final = self._outcome(slot)
            what, fn = slot.final
            said = self._job_write(slot, what, fn)
            if said is not DB_DOWN:
                log.info("job %s: %s", slot.job_id, said)
                del self.slots[slot.job_id]

    def _drain(self, slot):
        try:
            while slot.pipe.poll():
                msg = slot.pipe.recv()
                if msg[0] == "progress":
                    _, slot.progress, slot.phase, slot.message = msg
                elif msg[0] == "event":
                    slot.events.append(msg[1:])
                else:
                    slot.outcome = msg
        except (EOFError, OSError):
            pass

    def _watch(self, slot):
        now = time.monotonic()
        if now >= slot.lease_until:
            log.warning("job %s: no heartbeat could be written for the whole lease; ending "
                        "its child (another worker may take the job)", slot.job_id)
            self._end_child(slot, "lease lapsed")
        elif now - slot.last_beat >= self.settings.heartbeat_seconds:
            self._beat(slot)

    def _beat(self, slot):
        t0 = time.monotonic()
        ok = self._job_write(slot, "heartbeat", lambda c: queue.heartbeat(
            c, slot.job_id, slot.token, self.settings.lease_seconds, slot.progress,
            slot.phase, slot.message))
        if ok is DB_DOWN:
            return
        slot.last_beat = t0
        if ok:
            slot.lease_until = t0 + self.settings.lease_seconds
        else:
            log.info("job %s: lease lost, cancelled or failed; ending its child", slot.job_id)
            self._end_child(slot, "lease lost")

    def _end_child(self, slot, why):
        slot.ending = why
        if slot.process.is_alive():
            slot.process.terminate()
            slot.process.join(KILL_GRACE_S)
            if slot.process.is_alive():
                slot.process.kill()
                slot.process.join()

    def _overtime(self):
        now = time.monotonic()
        if now < self.next_overtime:
            return
        self.next_overtime = now + self.settings.sweeper_seconds
        limit = self.settings.job_wall_seconds
        over = self._db("wall-time check", lambda c: queue.overtime_jobs(c, limit),
                        read=True)
        if over is DB_DOWN or not over:
            return
        failed = self._db("wall-time limit",
                          lambda c: queue.fail_overtime(c, limit, self.name))
        if failed is not DB_DOWN and failed:
            log.warning("jobs %s: past job_wall_seconds = %g s; failed", failed, limit)

    # -- outcomes: each (what, fn(conn) -> what to log), written by _tend until the
    # database takes it
    def _give_back(self, slot, why):
        def fn(conn):
            back = queue.release(conn, slot.job_id, slot.token, self.name, why)  # ours
            queue.child_ended(conn, slot.job_id, slot.token, self.name, why)  # taken
            return f"child ended ({why}); " + ("released" if back else "not ours any more")
        return fn

    def _outcome(self, slot):
        kind = slot.outcome[0] if slot.outcome else None
        if slot.ending is not None or (kind is None and self.stopping):
            # cancelled, lease lost or lapsed, or the child died with us (a SIGTERM to
            # the whole process group, as a batch system sends): give the job back
            return "release", self._give_back(slot, slot.ending or "worker stopping")
        if kind == "done":
            try:
                checksum = sha256_file(slot.out_path)
            except OSError as exc:
                return self._failure(slot, f"the results file cannot be read: {exc}")
            summary = slot.outcome[1]

            def fn(conn):
                ok = queue.finish(conn, slot.job_id, slot.token, self.name, slot.out_path,
                                  checksum, summary)
                queue.child_ended(conn, slot.job_id, slot.token, self.name, "finished")
                queue.settle_attached(conn, actor=self.name)
                return "succeeded" if ok else "finished, but the job was not ours any more"
            return "finish", fn
        error = slot.outcome[1] if kind == "error" else \
            f"the job's process died with exit code {slot.process.exitcode}"
        return self._failure(slot, error)

    def _failure(self, slot, error):
        def fn(conn):
            ok = queue.fail(conn, slot.job_id, slot.token, self.name, error)
            queue.settle_attached(conn, actor=self.name)
            queue.child_ended(conn, slot.job_id, slot.token, self.name, "failed")
            return ("failed: " if ok else "failed, but not ours any more: ") + \
                (error.splitlines() or [""])[0]
        return "fail", fn

    # -- the stage cache and parallel branches
    def _used(self):
        return sum(slot.width for slot in self.slots.values())

    def _stage_store(self, job):
        """The job's view of the stage cache (worker/stages.py); None for force jobs (and
        while the database cannot say whether the job is one)."""
        force = self._db("force", lambda c: queue.job_force(c, job["id"]), read=True)
        if force is DB_DOWN or force:
            return None
        return JobStageStore(self.settings.stages_dir.resolve(),
                             self.settings.stage_cache_bytes, self.settings.sqlalchemy_url,
                             job["id"], job["lease_token"])

    def _width(self, job):
        """Slots for the job: one, plus the free ones for its parallel branches (at most
        one per wetting stress and the reference curve) when no other job waits."""
        free = self.concurrency - self._used() - 1
        if free <= 0:
            return 1
        waiting = self._db("claimable", queue.claimable, read=True)
        if waiting is DB_DOWN or waiting:
            return 1
        from engine.spec import load_spec

        p = load_spec(job["spec_json"]).protocol
        return 1 + min(free, len(p.wet_at_mpa) + int(p.reference_curve))
