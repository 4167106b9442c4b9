"""What the supervisor tells the service once a job's child is gone: the job's outcome
(finished with its results, failed with its error, or given back with its last checkpoint)
as one call, (what, fn() -> what to log), which the supervisor sends until the service takes
it.
"""

import os

from service.client.worker import LeaseLost, ServiceDown

from .slots import file_signature


class Outcomes:
    """The supervisor's outcomes (worker/supervisor.py derives from it): each method reads
    the supervisor's client and a job's slot.
    """

    # -- outcomes: each (what, fn() -> what to log), sent by _tend until the service
    # takes it
    def _flush_events(self, slot):
        """The child's last notes, by a heartbeat (refused once the lease is lost)."""
        if slot.events:
            try:
                self.client.heartbeat(slot.job_id, slot.token, slot.progress, slot.phase,
                                      slot.message, list(slot.events))
            except LeaseLost:
                pass      # the final call says so too, and still confirms the child gone
            slot.events.clear()

    def _give_back(self, slot, why):
        def fn():
            if slot.ending != "lease lost":
                self._flush_events(slot)
                if not self._upload_checkpoint_now(slot):
                    raise ServiceDown("the last checkpoint is not uploaded yet")
            back = self.client.release(slot.job_id, slot.token, why)
            return f"child ended ({why}); " + ("released" if back.get("released") else
                                               "not ours any more")
        return fn

    def _upload_checkpoint_now(self, slot):
        sig = file_signature(slot.ckpt_path)
        if sig is None or sig == slot.sent:
            return True
        self.client.put_checkpoint(slot.job_id, slot.token, slot.ckpt_path)
        slot.sent = sig
        return True

    def _outcome(self, slot):
        kind = slot.outcome[0] if slot.outcome else None
        if slot.ending is not None or (kind is None and self.stopping):
            # cancelled, lease lost, or the child died with us (a SIGTERM to the whole
            # process group, as a batch system sends): give the job back
            return "release", self._give_back(slot, slot.ending or "worker stopping")
        if kind == "done":
            if not os.path.exists(slot.out_path):
                return self._failure(slot, "the results file is missing")
            summary = slot.outcome[1]

            def fn():
                self._flush_events(slot)
                self.client.finish(slot.job_id, slot.token, summary, slot.out_path)
                return "succeeded (results uploaded)"
            return "finish", fn
        error = slot.outcome[1] if kind == "error" else \
            f"the job's process died with exit code {slot.process.exitcode}"
        return self._failure(slot, error)

    def _failure(self, slot, error):
        def fn():
            self._flush_events(slot)
            self.client.fail(slot.job_id, slot.token, error)
            return "failed: " + (error.splitlines() or [""])[0]
        return "fail", fn
