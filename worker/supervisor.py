"""The supervisor: claims jobs, runs each in a child process, heartbeats, ends children.

Between the child's progress reports it renews the lease and writes progress and phase;
a heartbeat that fails (the job was cancelled, or the lease lost) ends the child
(SIGTERM, then SIGKILL). SIGTERM to the supervisor releases its jobs so that another
worker resumes them from their checkpoints. `burst` drains the queue and exits.
"""

import hashlib
import logging
import multiprocessing
import os
import signal
import socket
import time
from dataclasses import dataclass, field

from service import queue
from service.db import Database
from service.settings import Settings

from .child import run_job

log = logging.getLogger("wetdem.worker")
KILL_GRACE_S = 2.0


@dataclass
class Slot:
    job_id: str
    token: str
    process: multiprocessing.Process
    pipe: object
    out_path: str
    progress: float = 0.0
    phase: str | None = None
    message: str | None = None
    outcome: tuple | None = None
    last_beat: float = field(default_factory=time.time)
    ending: str | None = None   # why the supervisor is ending the child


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
        self.db = Database(settings.sqlalchemy_url)
        self.slots: dict[str, Slot] = {}
        self.stopping = False
        self.ctx = multiprocessing.get_context("spawn")

    # -- life cycle
    def run(self):
        self.settings.ensure_dirs()
        self.db.upgrade()
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)
        from sqlalchemy.engine import make_url

        log.info("worker %s: %d slots on %s", self.name, self.concurrency,
                 make_url(self.settings.sqlalchemy_url).render_as_string(hide_password=True))
        try:
            while not self.stopping:
                self._fill_slots()
                self._tend()
                # burst: done when nothing runs and a fresh claim finds nothing either
                if self.burst and not self.slots and not self._fill_slots():
                    break
                time.sleep(self.poll)
        finally:
            self._shutdown()

    def _on_signal(self, signum, _frame):
        self.stopping = True

    def _shutdown(self):
        for slot in list(self.slots.values()):
            self._end_child(slot, "worker stopping")
            with self.db.write() as conn:
                queue.release(conn, slot.job_id, slot.token, self.name)
        self.slots.clear()
        self.db.dispose()

    # -- claiming
    def _fill_slots(self):
        claimed = 0
        while len(self.slots) < self.concurrency and not self.stopping:
            with self.db.write() as conn:
                job = queue.claim(conn, self.name, self.settings.lease_seconds)
            if job is None:
                break
            self._start(job)
            claimed += 1
        return claimed

    def _start(self, job):
        out = str((self.settings.results_dir / f"{job['id']}.h5").resolve())
        ckpt = str((self.settings.checkpoints_dir / f"{job['id']}.ckpt").resolve())
        parent_end, child_end = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=run_job, name=f"wetdem-job-{job['id']}",
                                args=(job["spec_json"], out, ckpt, child_end, os.getpid()))
        proc.start()
        child_end.close()
        self.slots[job["id"]] = Slot(job["id"], job["lease_token"], proc, parent_end, out)
        log.info("job %s: started (attempt %d, pid %d)", job["id"], job["attempts"], proc.pid)

    # -- tending the children
    def _tend(self):
        now = time.time()
        for slot in list(self.slots.values()):
            self._drain(slot)
            if slot.process.is_alive():
                if now - slot.last_beat >= self.settings.heartbeat_seconds:
                    self._beat(slot)
                continue
            slot.process.join()
            self._drain(slot)
            self._conclude(slot)
            del self.slots[slot.job_id]

    def _drain(self, slot):
        try:
            while slot.pipe.poll():
                msg = slot.pipe.recv()
                if msg[0] == "progress":
                    _, slot.progress, slot.phase, slot.message = msg
                else:
                    slot.outcome = msg
        except (EOFError, OSError):
            pass

    def _beat(self, slot):
        with self.db.write() as conn:
            ok = queue.heartbeat(conn, slot.job_id, slot.token, self.settings.lease_seconds,
                                 slot.progress, slot.phase, slot.message)
        slot.last_beat = time.time()
        if not ok:
            log.info("job %s: lease lost or cancelled; ending its child", slot.job_id)
            self._end_child(slot, "lease lost")

    def _end_child(self, slot, why):
        slot.ending = why
        if slot.process.is_alive():
            slot.process.terminate()
            slot.process.join(KILL_GRACE_S)
            if slot.process.is_alive():
                slot.process.kill()
                slot.process.join()

    def _conclude(self, slot):
        if slot.ending is not None:
            return  # cancelled or lease lost: another party owns the job now
        kind = slot.outcome[0] if slot.outcome else None
        with self.db.write() as conn:
            if kind is None and self.stopping:
                # the child died with us (a SIGTERM to the whole process group, as a
                # batch system sends): give the job back rather than fail it
                queue.release(conn, slot.job_id, slot.token, self.name, "worker stopping")
                return
            if kind == "done":
                checksum = sha256_file(slot.out_path)
                queue.finish(conn, slot.job_id, slot.token, self.name, slot.out_path,
                             checksum, slot.outcome[1])
                log.info("job %s: succeeded", slot.job_id)
            else:
                error = slot.outcome[1] if kind == "error" else \
                    f"the job's process died with exit code {slot.process.exitcode}"
                queue.fail(conn, slot.job_id, slot.token, self.name, error)
                log.info("job %s: failed: %s", slot.job_id, error.splitlines()[0])
