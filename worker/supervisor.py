"""The supervisor: claims jobs over HTTP, runs each in a child process, heartbeats,
carries checkpoints and results to the service, ends children.

It speaks only to the service's /v1/worker/ routes (service/client/worker.py): no
database, no shared directory. Its own data directory holds the files of the jobs it
runs now (results/<job>-<claim>.h5, checkpoints/<job>-<claim>.ckpt); the service's
copies are the ones that count. A claimed job's checkpoint is downloaded before its child starts; each new
checkpoint the child writes is uploaded; the results file goes up with the finish. It
claims only jobs of its engine identity (engine.ENGINE_IDENTITY) and logs why it is idle;
a slot no job needs may recompute a stage another worker stored (worker/verify.py).

Between the child's progress reports it renews the lease; a heartbeat refused (the job
was cancelled, or the lease lost) ends the child (SIGTERM, then SIGKILL), and once the
child is gone the supervisor says so (release), which lets a retried job be claimed
again. SIGTERM to the supervisor ends the children, uploads their last checkpoints and
releases their jobs, so that another worker resumes them. `burst` drains the queue and
exits.

A service (or database) that does not answer does not end it: every call is retried
with capped exponential backoff, children keep computing, and a finished child's outcome
waits in its slot until the service takes it — or refuses it because the lease was lost
meanwhile, and then nothing recorded changes.
"""

import logging
import multiprocessing
import os
import signal
import socket
import time

from engine.identity import ENGINE_IDENTITY
from service.settings import Settings
from service.client.worker import (Busy, LeaseLost, ServiceDown, UnsafeCheckpoint,
                                   WorkerClient)

from .child import run_job
from .outcomes import Outcomes
from .slots import Slot, file_signature
from .stages import HttpStageStore, branch_width
from .verify import Verifier

log = logging.getLogger("wetdem.worker")
KILL_GRACE_S = 2.0
BACKOFF_FIRST_S = 0.25
BACKOFF_CAP_S = 10.0
IDLE_LOG_S = 60.0
IDLE_POLL_MAX_S = 2.0
DOWN = object()    # what a call returns when the service did not take it (retried later)
LOST = object()    # ... when the service said the lease is not the job's any more


class Supervisor(Outcomes):
    def __init__(self, settings: Settings, concurrency: int, burst: bool = False,
                 poll_seconds: float = 0.2, engine: str = ENGINE_IDENTITY):
        self.settings = settings
        self.concurrency = max(1, concurrency)
        self.burst = burst
        self.poll = poll_seconds
        self.engine = engine
        self.name = f"{socket.gethostname()}:{os.getpid()}"
        # without a worker token the service guards its worker routes like the rest (by
        # the API token, if it has one)
        self.client_token = settings.worker_token or settings.api_token
        # busy_wait_s=0: a 429 is waited out here, between heartbeats, not in the call
        self.client = WorkerClient(settings.url, self.client_token, self.name, engine,
                                   busy_wait_s=0.0)
        self.lease_seconds = settings.lease_seconds      # until the service says
        self.heartbeat_seconds = settings.heartbeat_seconds
        self.failures = 0
        self.retry_at = 0.0
        self.idle_said = (None, 0.0)
        self.idle_poll, self.next_claim = 0.0, 0.0
        self.slots: dict[str, Slot] = {}
        self.stopping = False
        self.ctx = multiprocessing.get_context("spawn")
        self.verifier = Verifier(self, DOWN, LOST)

    # -- life cycle
    def run(self):
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)
        for d in (self.settings.results_dir, self.settings.checkpoints_dir):
            d.mkdir(parents=True, exist_ok=True)
        log.info("worker %s: %d slots, engine %s, service %s", self.name, self.concurrency,
                 self.engine, self.settings.url)
        try:
            while not self.stopping:
                self._fill_slots()
                self._tend()
                # burst: done when nothing runs and a fresh claim finds nothing either
                if self.burst and not self.slots and not self.verifier.used() and \
                        self._fill_slots(force=True) == 0:
                    break
                time.sleep(self.poll)
        finally:
            self._shutdown()

    def _on_signal(self, signum, _frame):
        self.stopping = True

    def _shutdown(self):
        for slot in self.slots.values():
            if slot.final is None and slot.process is not None and slot.process.is_alive():
                self._end_child(slot, "worker stopping")
        # send what is pending, for at most a lease: past it, the service requeues the
        # jobs anyway
        deadline = time.monotonic() + self.lease_seconds
        while self.slots and time.monotonic() < deadline:
            self._tend()
            time.sleep(0.05 if self.slots else 0)
        for slot in self.slots.values():
            log.warning("job %s: the service did not take its outcome before the lease "
                        "ran out; it will requeue the job", slot.job_id)
        self.verifier.stop()
        self.client.close()

    # -- calls to the service, with retries
    def _call(self, what, fn):
        """fn() → its answer; DOWN (logged, retried later with backoff) if the service
        did not answer; LOST if it refused the lease."""
        if time.monotonic() < self.retry_at:
            return DOWN
        try:
            result = fn()
        except LeaseLost as exc:
            log.info("%s: lease lost (%s)", what, exc)
            result = LOST
        except Busy as exc:   # not a failure: the service asks to send again later
            delay = min(exc.retry_after, max(BACKOFF_FIRST_S, self.lease_seconds / 4))
            self.retry_at = time.monotonic() + delay
            log.info("%s: the service is busy (%s); again in %.2f s", what, exc, delay)
            return DOWN
        except (ServiceDown, OSError) as exc:
            self.failures += 1
            # capped at a quarter of the lease: after a restart the service waits one
            # lease before it takes over expired leases, so a heartbeat gets in first
            cap = min(BACKOFF_CAP_S, max(BACKOFF_FIRST_S, self.lease_seconds / 4))
            delay = min(cap, BACKOFF_FIRST_S * 2 ** min(self.failures - 1, 16))
            self.retry_at = time.monotonic() + delay
            log.warning("service unavailable during %s (%s); attempt %d, next in %.2f s",
                        what, str(exc).splitlines()[0][:300] if str(exc) else
                        type(exc).__name__, self.failures, delay)
            return DOWN
        if self.failures:
            log.warning("service reachable again after %d failed attempts", self.failures)
            self.failures = 0
        return result

    def _timing(self, answer):
        if isinstance(answer, dict):
            self.lease_seconds = float(answer.get("lease_seconds", self.lease_seconds))
            self.heartbeat_seconds = float(answer.get("heartbeat_seconds",
                                                      self.heartbeat_seconds))

    # -- claiming
    def _fill_slots(self, force=False):
        """The number of jobs claimed, or None if the service could not be reached. An
        idle worker asks less often (the poll interval doubling up to IDLE_POLL_MAX_S), so
        that hundreds of idle workers do not flood the service."""
        claimed = 0
        if not force and time.monotonic() < self.next_claim:
            return 0
        while self._used() < self.concurrency and not self.stopping:
            answer = self._call("claim", lambda: self.client.claim(long_poll=not (self.burst or self._used())))
            if answer is DOWN or answer is LOST:
                return None
            self._timing(answer)
            job = answer.get("job")
            if job is None:   # a free slot no job needs: verification work, if any
                claimed += self.verifier.claim(self.concurrency - self._used())
                self._idle(answer.get("idle") or "no queued job")
                self.idle_poll = min(IDLE_POLL_MAX_S, max(self.poll, 2 * self.idle_poll))
                self.next_claim = time.monotonic() + self.idle_poll
                break
            self.idle_said = (None, 0.0)
            self.idle_poll = 0.0
            self._add(job)
            claimed += 1
        return claimed

    def _idle(self, why):
        said, at = self.idle_said
        if why != said or time.monotonic() - at >= IDLE_LOG_S:
            log.info("idle: %s", why)
            self.idle_said = (why, time.monotonic())

    def _add(self, job):
        jid = job["id"]
        # named by the claim too: workers sharing a data directory (several Slurm tasks
        # started in one directory) never touch each other's files
        name = f"{jid}-{job['lease_token'][:8]}"
        out = str((self.settings.results_dir / f"{name}.h5").resolve())
        ckpt = str((self.settings.checkpoints_dir / f"{name}.ckpt").resolve())
        slot = Slot(jid, job["lease_token"], out, ckpt, job["attempts"], job["spec_json"],
                    checkpoint=job.get("checkpoint"),
                    width=branch_width(job, self.concurrency - self._used() - 1))
        if not job.get("force"):
            slot.stage_cache = HttpStageStore(self.settings.url, self.client_token, jid,
                                              job["lease_token"])
        self.slots[jid] = slot
        self._start(slot)

    def _start(self, slot):
        """Fetch the service's checkpoint (if any, and not here already), then start the
        child; called again by _tend while the service cannot be reached."""
        if slot.checkpoint is not None:
            got = self._call(f"job {slot.job_id}: checkpoint download",
                             lambda: self._download_checkpoint(slot))
            if got is DOWN:
                return
            if got is LOST:
                slot.final = ("drop", lambda: "lease lost before it started")
                return
            if isinstance(got, UnsafeCheckpoint):   # set aside: start from the beginning
                log.warning("job %s: %s", slot.job_id, got)
                slot.events.append(("checkpoint_unsafe", {"error": str(got)[:2000]}))
            else:
                log.info("job %s: resuming from the service's checkpoint (%s bytes, "
                         "sha256 %s)", slot.job_id, slot.checkpoint["bytes"],
                         (got or "-")[:16])
            slot.checkpoint = None
            slot.sent = file_signature(slot.ckpt_path)
        try:
            slot.pipe, child_end = self.ctx.Pipe(duplex=False)
            slot.process = self.ctx.Process(
                target=run_job, name=f"wetdem-job-{slot.job_id}",
                args=(slot.spec_json, slot.out_path, slot.ckpt_path, child_end,
                      os.getpid(), self.settings.worker_nice),
                kwargs={"stage_cache": slot.stage_cache, "branch_workers": slot.width,
                        "job_id": slot.job_id})
            slot.process.start()
            child_end.close()
        except OSError as exc:  # no process could be made: give the job back
            log.warning("job %s: cannot start its process: %s", slot.job_id, exc)
            slot.process = None
            slot.final = ("release", self._give_back(slot, f"cannot start a process: {exc}"))
            return
        slot.last_beat = time.monotonic()
        log.info("job %s: started (attempt %d, pid %d, %d slot%s)", slot.job_id,
                 slot.attempts, slot.process.pid, slot.width, "" if slot.width == 1 else "s")

    def _download_checkpoint(self, slot):
        try:
            return self.client.get_checkpoint(
                slot.job_id, slot.token, slot.ckpt_path,
                max_dataset_bytes=self.settings.max_dataset_bytes,
                max_total_bytes=self.settings.max_upload_bytes)
        except UnsafeCheckpoint as exc:
            return exc

    # -- tending the children
    def _tend(self):
        self.verifier.tend()
        for slot in list(self.slots.values()):
            if slot.final is None and slot.process is None:
                if self.stopping:
                    slot.final = ("release", self._give_back(slot, "worker stopping"))
                else:
                    self._start(slot)
                    if slot.process is None:
                        continue
            if slot.final is None:
                self._drain(slot)
                if slot.process.is_alive():
                    self._watch(slot)
                    continue
                slot.process.join()
                self._drain(slot)
                slot.final = self._outcome(slot)
            what, fn = slot.final
            said = self._call(f"job {slot.job_id}: {what}", fn)
            if said is DOWN:
                continue
            if said is LOST:
                said = f"{what} refused: the job is not ours any more; nothing changed"
            log.info("job %s: %s", slot.job_id, said)
            for path in (slot.out_path, slot.ckpt_path):
                if os.path.exists(path):
                    os.remove(path)
            del self.slots[slot.job_id]

    def _drain(self, slot):
        try:
            while slot.pipe.poll():
                msg = slot.pipe.recv()
                if msg[0] == "progress":
                    _, slot.progress, slot.phase, slot.message = msg
                elif msg[0] == "event":
                    slot.events.append((msg[1], msg[2]))
                else:
                    slot.outcome = msg
        except (EOFError, OSError):
            pass

    def _watch(self, slot):
        if time.monotonic() - slot.last_beat >= self.heartbeat_seconds:
            if self._beat(slot) is LOST:
                return
        if file_signature(slot.ckpt_path) not in (None, slot.sent):
            self._upload_checkpoint(slot)

    def _beat(self, slot):
        t0 = time.monotonic()
        pending = list(slot.events)
        ok = self._call(f"job {slot.job_id}: heartbeat", lambda: self.client.heartbeat(
            slot.job_id, slot.token, slot.progress, slot.phase, slot.message, pending))
        if ok is DOWN:
            return ok
        slot.last_beat = t0
        if ok is LOST:
            log.info("job %s: lease lost, cancelled or failed; ending its child", slot.job_id)
            self._end_child(slot, "lease lost")
            return ok
        del slot.events[:len(pending)]
        self._timing(ok)
        return ok

    def _upload_checkpoint(self, slot):
        sig = file_signature(slot.ckpt_path)
        if sig is None or sig == slot.sent:
            return True
        up = self._call(f"job {slot.job_id}: checkpoint upload",
                        lambda: self.client.put_checkpoint(slot.job_id, slot.token,
                                                           slot.ckpt_path))
        if up is DOWN:
            return False
        if up is LOST:
            if slot.final is None and slot.process is not None:
                self._end_child(slot, "lease lost")
            return True
        slot.sent = sig
        log.info("job %s: checkpoint uploaded (%d bytes)", slot.job_id, sig[1])
        return True

    def _end_child(self, slot, why):
        slot.ending = why
        if slot.process.is_alive():
            slot.process.terminate()
            slot.process.join(KILL_GRACE_S)
            if slot.process.is_alive():
                slot.process.kill()
                slot.process.join()

    def _used(self):   # slots: jobs with their parallel branches, verifications
        return sum(slot.width for slot in self.slots.values()) + self.verifier.used()
