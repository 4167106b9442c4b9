"""The transfers of a supervisor, off its loop: checkpoint downloads and uploads and the
final call of each job (finish with its results file, fail, release), on a few threads,
each with its own HTTP client (httpx clients are not shared across threads here: a
stalled upload then holds only its own connection, and the heartbeat thread's client
is never in its way).

At most one transfer per job is in flight (`slot.transfer`); it is sent through the job's
own backoff (`slot.caller`, worker/calls.py), so a failed upload is sent again later
while the heartbeat thread keeps the lease. `done(slot)` hands the answer back to the
supervisor's loop, which alone changes what the job does next.
"""

import logging
import queue
import threading
from concurrent.futures import Future

from service.client.worker import WorkerClient

from .calls import DOWN

log = logging.getLogger("wetdem.worker")


class Transfers:
    def __init__(self, sup, threads, on_done=None):
        self.sup = sup
        self.on_done = on_done     # called (on the transfer's thread) as each one ends
        self.todo = queue.SimpleQueue()
        self.threads = [threading.Thread(target=self._serve, daemon=True,
                                         name=f"wetdem-transfer-{k}")
                        for k in range(max(1, threads))]
        for t in self.threads:
            t.start()

    def _serve(self):
        sup = self.sup
        # busy_wait_s=0: a 429 goes back to the job's backoff, which waits its Retry-After
        client = WorkerClient(sup.settings.url, sup.client_token, sup.name, sup.engine,
                              busy_wait_s=0.0)
        try:
            while (item := self.todo.get()) is not None:
                slot, what, fn, future = item
                try:
                    future.set_result(slot.caller(f"job {slot.job_id}: {what}",
                                                  lambda: fn(client)))
                except BaseException as exc:  # noqa: BLE001 - handed to the loop
                    future.set_exception(exc)
        finally:
            client.close()

    def start(self, slot, what, fn):
        """Send fn(client) for the job, unless one of its transfers is in flight or its
        backoff says wait; True if started."""
        if slot.transfer is not None or not slot.caller.ready():
            return False
        future = Future()
        if self.on_done is not None:
            future.add_done_callback(self.on_done)
        slot.transfer = (what, future)
        self.todo.put((slot, what, fn, future))
        return True

    @staticmethod
    def done(slot):
        """(what, answer) of the job's transfer once it is over (then forgotten), else
        None."""
        if slot.transfer is None or not slot.transfer[1].done():
            return None
        what, future = slot.transfer
        slot.transfer = None
        if future.exception() is not None:   # a bug, not the service: log it, send again
            log.error("job %s: %s", slot.job_id, what, exc_info=future.exception())
            return what, DOWN
        return what, future.result()

    def stop(self):
        for _ in self.threads:
            self.todo.put(None)
