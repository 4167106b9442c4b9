"""The supervisor: claims jobs over HTTP, runs each in a child process, heartbeats,
carries checkpoints and results to the service, ends children.

It speaks only to the service's /v1/worker/ routes (service/client/worker.py): no
database, no shared directory. Its own data directory holds the files of the jobs it
runs now (results/<job>-<claim>.h5, checkpoints/<job>-<claim>.ckpt); the service's
copies are the ones that count. A claimed job's checkpoint is downloaded before its child starts; each new
checkpoint the child writes is uploaded; the results file goes up with the finish. It
claims only jobs of its engine identity (engine.ENGINE_IDENTITY) and logs why it is idle;
job processes are forked from a fork server that has the engine and its compiled kernels
loaded (worker/launch.py);
a slot no job needs may recompute a stage another worker stored (worker/verify.py).

Its loop claims, starts and watches the children; the leases are renewed by a thread of
their own (worker/heartbeats.py), from the claim until the service has taken the job's
outcome, and every transfer (checkpoint download and upload, the final call with the
results file) runs on a transfer thread (worker/transfers.py), so that neither a slow
upload nor a slow claim delays a heartbeat. A heartbeat refused (the job was cancelled,
or the lease lost) ends the child (SIGTERM, then SIGKILL), and once the child is gone the
supervisor says so (release), which lets a retried job be claimed again. How each kind
of end is told to the service: worker/outcomes.py. SIGTERM to the supervisor ends the children (each writes a checkpoint first,
worker/child.py), uploads their last checkpoints and releases their jobs, so that
another worker resumes them. `burst` drains the queue and exits once no queued job and
no job whose lease is lapsing (a dead worker's, to be requeued) remains.

A service (or database) that does not answer does not end it: every call is retried
with capped exponential backoff (worker/calls.py; a 429 after its Retry-After),
children keep computing, and a finished child's outcome
waits in its slot until the service takes it — or refuses it because the lease was lost
meanwhile, and then nothing recorded changes.
"""

import logging
import os
import signal
import socket
import threading
import time

from engine.identity import ENGINE_IDENTITY
from service.settings import Settings
from service.client.worker import Refused, UnsafeCheckpoint, WorkerClient

from .calls import DOWN, LOST, Caller
from .child import run_job
from .heartbeats import Heartbeats
from .launch import job_context, start_server
from .outcomes import Outcomes
from .slots import Slot, file_signature
from .stages import HttpStageStore, branch_width
from .transfers import Transfers
from .verify import Verifier
from .wake import Wake

log = logging.getLogger("wetdem.worker")
KILL_GRACE_S = 2.0     # a child ended by the supervisor (cancelled, lease lost) ...
STOP_GRACE_S = 20.0    # ... or stopping with it: time to write its checkpoint
SHUTDOWN_S = 60.0      # a stopping worker sends what is pending for at most this long
IDLE_LOG_S = 60.0
IDLE_POLL_MAX_S = 2.0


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
        # the loop's own client (claims, verification); busy_wait_s=0: never blocks on 429
        self.client = WorkerClient(settings.url, self.client_token, self.name, engine,
                                   busy_wait_s=0.0)
        self.lease_seconds = settings.lease_seconds      # until the service says
        self.heartbeat_seconds = settings.heartbeat_seconds
        self.checkpoint_upload_s = settings.checkpoint_upload_s
        self._call = Caller(lambda: self.lease_seconds)  # the loop's backoff
        self.idle_said = (None, 0.0)
        self.idle_poll, self.next_claim = 0.0, 0.0
        self.lapsing = 0          # the last idle claim's jobs with a lapsing lease
        self.slots: dict[str, Slot] = {}
        self.lock = threading.Lock()      # over `slots`, read by the heartbeat thread
        self.stopping = False
        self.ctx = job_context()     # job processes forked from a warm fork server
        self.verifier = Verifier(self, DOWN, LOST)
        self.wake = Wake()        # the loop's pause, ended by a child's exit or a transfer

    # -- life cycle
    def run(self):
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)
        for d in (self.settings.results_dir, self.settings.checkpoints_dir):
            d.mkdir(parents=True, exist_ok=True)
        log.info("worker %s: %d slots, engine %s, service %s", self.name, self.concurrency,
                 self.engine, self.settings.url)
        self.heartbeats = Heartbeats(self)
        self.heartbeats.start()
        start_server(self.ctx)        # its warm-up overlaps the first claim
        self.transfers = Transfers(self, self.concurrency, on_done=self.wake.nudge)
        try:
            while not self.stopping:
                self._fill_slots()
                used = self._used()
                self._tend()
                if self.burst and self._drained():
                    break
                if self._used() >= used:     # no slot freed: nothing to claim yet
                    self.wake.pause(self.poll, self._running_sentinels())
        finally:
            self._shutdown()

    def _running_sentinels(self):
        return [slot.process.sentinel for slot in self.held_slots()
                if slot.final is None and slot.process is not None]

    def _drained(self):
        """Burst: nothing runs here, and a fresh claim finds no job, nor a job whose
        lease is lapsing (a dead worker's: it is requeued once the lease is out)."""
        if self.slots or self.verifier.used():
            return False
        self.lapsing = None
        return self._fill_slots(force=True) == 0 and not self.lapsing

    def _on_signal(self, signum, _frame):
        self.stopping = True

    def _shutdown(self):
        for slot in list(self.slots.values()):
            if slot.final is None and slot.process is not None and slot.process.is_alive():
                self._end_child(slot, "worker stopping", STOP_GRACE_S)
        # send what is pending; the heartbeats keep the leases meanwhile
        deadline = time.monotonic() + max(self.lease_seconds, SHUTDOWN_S)
        while self.slots and time.monotonic() < deadline:
            self._tend()
            time.sleep(0.05 if self.slots else 0)
        for slot in self.slots.values():
            log.warning("job %s: the service did not take its outcome in time; it will "
                        "requeue the job once its lease runs out", slot.job_id)
        self.heartbeats.stop()
        self.transfers.stop()
        self.verifier.stop()
        self.client.close()

    def held_slots(self):
        with self.lock:
            return list(self.slots.values())

    def _timing(self, answer):
        if isinstance(answer, dict):
            self.lease_seconds = float(answer.get("lease_seconds", self.lease_seconds))
            self.heartbeat_seconds = float(answer.get("heartbeat_seconds",
                                                      self.heartbeat_seconds))
            self.checkpoint_upload_s = float(answer.get("checkpoint_upload_s",
                                                        self.checkpoint_upload_s))

    # -- claiming
    def _fill_slots(self, force=False):
        """The number of jobs claimed, or None if the service could not be reached. An
        idle worker asks less often (the poll interval doubling up to IDLE_POLL_MAX_S), so
        that hundreds of idle workers do not flood the service."""
        claimed = 0
        if not force and time.monotonic() < self.next_claim:
            return 0
        while self._used() < self.concurrency and not self.stopping:
            answer = self._call("claim", lambda: self.client.claim(
                long_poll=not (self.burst or self._used())))
            if not isinstance(answer, dict):
                return None
            self._timing(answer)
            job = answer.get("job")
            if job is None:   # a free slot no job needs: verification work, if any
                self.lapsing = answer.get("lapsing", 0)
                claimed += self.verifier.claim(self.concurrency - self._used())
                why = answer.get("idle") or "no queued job"
                if self.burst and self.lapsing:
                    why += (f"; waiting for {self.lapsing} job(s) whose lease is lapsing "
                            f"(a stopped worker's), queued again once it is out")
                self._idle(why)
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
                    width=branch_width(job, self.concurrency - self._used() - 1),
                    caller=Caller(lambda: self.lease_seconds))
        if not job.get("force"):
            slot.stage_cache = HttpStageStore(self.settings.url, self.client_token, jid,
                                              job["lease_token"])
        with self.lock:
            self.slots[jid] = slot
        self._tend_slot(slot)

    def _start(self, slot):
        """Start the job's child (its checkpoint, if any, is here by now)."""
        try:
            slot.pipe, child_end = self.ctx.Pipe(duplex=False)
            slot.process = self.ctx.Process(
                target=run_job, name=f"wetdem-job-{slot.job_id}",
                args=(slot.spec_json, slot.out_path, slot.ckpt_path, child_end,
                      os.getpid(), self.settings.worker_nice),
                kwargs={"stage_cache": slot.stage_cache, "branch_workers": slot.width,
                        "job_id": slot.job_id})
            slot.process.start()
            slot.sent_at = time.monotonic()
            child_end.close()
        except OSError as exc:  # no process could be made: give the job back
            log.warning("job %s: cannot start its process: %s", slot.job_id, exc)
            slot.process = None
            slot.final = self._give_back(slot, f"cannot start a process: {exc}")
            return
        log.info("job %s: started (attempt %d, pid %d, %d slot%s)", slot.job_id,
                 slot.attempts, slot.process.pid, slot.width, "" if slot.width == 1 else "s")

    def _download_checkpoint(self, client, slot):
        try:
            return client.get_checkpoint(
                slot.job_id, slot.token, slot.ckpt_path,
                max_dataset_bytes=self.settings.max_dataset_bytes,
                max_total_bytes=self.settings.max_upload_bytes)
        except UnsafeCheckpoint as exc:
            return exc

    # -- tending the jobs
    def _tend(self):
        self.verifier.tend()
        for slot in list(self.slots.values()):
            self._tend_slot(slot)

    def _tend_slot(self, slot):
        done = self.transfers.done(slot)
        if done is not None and self._transferred(slot, *done):
            return                                  # the service took its outcome
        if slot.final is None and slot.process is None:   # not started yet
            if self.stopping or slot.lost:
                slot.final = self._give_back(slot, "worker stopping") if not slot.lost \
                    else ("drop", lambda client: "lease lost before it started")
            elif slot.checkpoint is not None:
                self.transfers.start(slot, "checkpoint download",
                                     lambda client: self._download_checkpoint(client, slot))
                return
            else:
                self._start(slot)
        if slot.final is None:
            self._drain(slot)
            if slot.process.is_alive():
                self._watch(slot)
                return
            slot.process.join()
            self._drain(slot)
            slot.final = self._outcome(slot)
        self.transfers.start(slot, *slot.final)

    def _transferred(self, slot, what, answer):
        """A transfer's answer; True once the job is off this worker."""
        if answer is DOWN:
            return False
        if what == "checkpoint download":
            return self._downloaded(slot, answer)
        if what == "checkpoint upload":
            if answer is LOST:
                slot.lost = True
            elif isinstance(answer, Refused):   # not sent again; the next one may pass
                slot.sent = file_signature(slot.ckpt_path)
            else:
                slot.sent, slot.sent_at = answer, time.monotonic()
                log.info("job %s: checkpoint uploaded (%d bytes)", slot.job_id, answer[1])
            return False
        if isinstance(answer, Refused):
            slot.final = self._refused(slot, what, answer)
            if slot.final is not None:
                return False
            answer = f"{what} refused by the service: {answer}"
        elif answer is LOST:
            answer = f"{what} refused: the job is not ours any more; nothing changed"
        log.info("job %s: %s", slot.job_id, answer)
        self._forget(slot)
        return True

    def _downloaded(self, slot, got):
        if got is LOST or isinstance(got, Refused):
            slot.lost = True
            return False
        if isinstance(got, UnsafeCheckpoint):   # set aside: start from the beginning
            log.warning("job %s: %s", slot.job_id, got)
            slot.events.append(("checkpoint_unsafe", {"error": str(got)[:2000]}))
        else:
            log.info("job %s: resuming from the service's checkpoint (%s bytes, sha256 "
                     "%s)", slot.job_id, slot.checkpoint["bytes"], (got or "-")[:16])
        slot.checkpoint = None
        slot.sent = file_signature(slot.ckpt_path)
        return False

    def _forget(self, slot):
        slot.held = False
        with slot.lock:          # no heartbeat of it in flight past this point
            pass
        for path in (slot.out_path, slot.ckpt_path):
            if os.path.exists(path):
                os.remove(path)
        with self.lock:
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
        if slot.kill_at is not None and time.monotonic() >= slot.kill_at:
            slot.process.kill()
            slot.kill_at = None
        if slot.lost and slot.ending is None:
            log.info("job %s: lease lost, cancelled or failed; ending its child",
                     slot.job_id)
            self._end_child(slot, "lease lost")
        # the newest checkpoint, at most every checkpoint_upload_s (a short job sends none)
        if time.monotonic() < slot.sent_at + self.checkpoint_upload_s:
            return
        sig = file_signature(slot.ckpt_path)
        if slot.ending is None and sig not in (None, slot.sent):
            self.transfers.start(slot, "checkpoint upload",
                                 lambda client: self._upload(client, slot, sig))

    @staticmethod
    def _upload(client, slot, sig):
        client.put_checkpoint(slot.job_id, slot.token, slot.ckpt_path)
        return sig

    def _end_child(self, slot, why, grace=KILL_GRACE_S):
        """SIGTERM now (the child checkpoints and exits), SIGKILL after `grace`."""
        slot.ending = why
        if slot.process.is_alive():
            slot.process.terminate()
            slot.kill_at = time.monotonic() + grace

    def _used(self):   # slots: jobs with their parallel branches, verifications
        return sum(slot.width for slot in self.slots.values()) + self.verifier.used()
