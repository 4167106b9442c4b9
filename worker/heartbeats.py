"""The heartbeat thread of a supervisor: it renews the lease of every job the supervisor
holds, every `heartbeat_seconds`, from the claim until the service has taken the job's
outcome (a finished child's results included), with the job's progress and the child's
notes.

It has its own HTTP client, with short timeouts, and its own backoff (worker/calls.py):
no transfer (a checkpoint upload or download, the final results upload) shares its
connections or waits in its way, so an upload longer than the lease loses no lease. It
never touches a child: a refused lease only sets the slot's `lost`, which the
supervisor's loop acts on (it ends the child).
"""

import logging
import threading
import time

import httpx

from service.client.worker import WorkerClient

from .calls import DOWN, LOST, Caller

log = logging.getLogger("wetdem.worker")
BEAT_TIMEOUT = httpx.Timeout(10.0, connect=5.0)


class Heartbeats(threading.Thread):
    def __init__(self, sup):
        super().__init__(name="wetdem-heartbeats", daemon=True)
        self.sup = sup
        self.client = WorkerClient(sup.settings.url, sup.client_token, sup.name, sup.engine,
                                   timeout=BEAT_TIMEOUT, busy_wait_s=0.0)
        self.caller = Caller(lambda: sup.lease_seconds)
        self.halt = False

    def run(self):
        # time.sleep, not a timed wait on an Event: under libfaketime (a worker clock set
        # off by faketime) timed lock waits never return
        while not self.halt:
            time.sleep(min(0.1, self.sup.heartbeat_seconds / 5))
            for slot in self.sup.held_slots():
                if self.halt:
                    break
                if slot.held and not slot.lost and \
                        time.monotonic() - slot.last_beat >= self.sup.heartbeat_seconds:
                    self.beat(slot)

    def beat(self, slot):
        with slot.lock:
            if not slot.held:
                return
            t0 = time.monotonic()
            pending = list(slot.events)
            # once the outcome is on its way, its acceptance ends the lease: no news
            ending = slot.final is not None
            ok = self.caller(f"job {slot.job_id}: heartbeat", lambda: self.client.heartbeat(
                slot.job_id, slot.token, slot.progress, slot.phase, slot.message, pending),
                lost_expected=ending)
            if ok is DOWN or not (ok is LOST or isinstance(ok, dict)):
                return
            slot.last_beat = t0
            if ok is LOST:
                if not ending:
                    log.info("job %s: lease lost, cancelled or failed", slot.job_id)
                slot.lost = True
                return
            del slot.events[:len(pending)]
            self.sup._timing(ok)

    def stop(self):
        self.halt = True
        self.join()            # at most one heartbeat's timeout
        self.client.close()
