"""What the supervisor tells the service once a job's child is gone: the job's outcome as
one call, (what, fn(client) -> what to log), which its transfer thread sends (worker/
transfers.py) until the service takes it, while the heartbeat thread keeps the lease.

- finished: the summary and the results file (`finish`); a 413 or 422 to it (too large,
  or refused by the summary contract or the HDF5 gate) fails the job at once with that
  reason: sending the same file again cannot help;
- the engine raised: `fail` with its error (a deterministic failure is not retried);
- killed by a signal (the OOM killer sends SIGKILL): `fail` with `retry`, so that the
  service queues it again with the attempt counted, the reason named (`killed by signal
  9 — out of memory?`), or fails it once its attempts are used up;
- ended by the supervisor (cancelled, lease lost, worker stopping) or stopped by SIGTERM
  after its checkpoint: given back with its last checkpoint (`release`);
- stopped to wait for a stage another job computes: given back likewise, with the key
  (`release` with `wait_for_stage`): its slot is free, the job queued until the stage is
  stored (the attempt not counted).
"""

import os
import signal

from service.client.worker import LeaseLost, Refused

from .slots import file_signature


def signal_reason(exitcode):
    """Why a child that sent no outcome is gone, from its exit code."""
    if exitcode is not None and exitcode < 0:
        n = -exitcode
        if n == signal.SIGKILL:
            return f"killed by signal {n} — out of memory?"
        try:
            return f"killed by signal {n} ({signal.Signals(n).name})"
        except ValueError:
            return f"killed by signal {n}"
    return None


class Outcomes:
    """The supervisor's outcomes (worker/supervisor.py derives from it): each method reads
    a job's slot; the calls get the transfer thread's client."""

    def _flush_events(self, client, slot):
        """The child's last notes, by a heartbeat (refused once the lease is lost)."""
        with slot.lock:
            if slot.events:
                pending = list(slot.events)
                try:
                    client.heartbeat(slot.job_id, slot.token, slot.progress, slot.phase,
                                     slot.message, pending)
                except (LeaseLost, Refused):
                    pass    # the final call says so too (or the notes are not wanted)
                del slot.events[:len(pending)]

    def _give_back(self, slot, why, wait_for_stage=None):
        def fn(client):
            if slot.ending != "lease lost" and not slot.lost:
                self._flush_events(client, slot)
                self._upload_checkpoint_now(client, slot)
            back = client.release(slot.job_id, slot.token, why, wait_for_stage)
            return f"child ended ({why}); " + ("released" if back.get("released") else
                                               "not ours any more")
        return "release", fn

    @staticmethod
    def _upload_checkpoint_now(client, slot):
        sig = file_signature(slot.ckpt_path)
        if sig is not None and sig != slot.sent:
            client.put_checkpoint(slot.job_id, slot.token, slot.ckpt_path)
            slot.sent = sig

    def _outcome(self, slot):
        kind = slot.outcome[0] if slot.outcome else None
        if slot.ending is not None or (kind is None and self.stopping):
            # cancelled, lease lost, or the child died with us (a SIGTERM to the whole
            # process group, as a batch system sends): give the job back
            return self._give_back(slot, slot.ending or "worker stopping")
        if kind == "interrupted":     # SIGTERM from elsewhere: it checkpointed first
            return self._give_back(slot, slot.outcome[1])
        if kind == "wait":    # another job computes its next stage: wait for it queued
            return self._give_back(slot, slot.outcome[2], wait_for_stage=slot.outcome[1])
        if kind == "done":
            if not os.path.exists(slot.out_path):
                return self._failure(slot, "the results file is missing")
            summary = slot.outcome[1]

            def fn(client):
                self._flush_events(client, slot)
                client.finish(slot.job_id, slot.token, summary, slot.out_path)
                return "succeeded (results uploaded)"
            return "finish", fn
        if kind == "error":
            return self._failure(slot, slot.outcome[1])
        why = signal_reason(slot.process.exitcode)
        if why is not None:
            return self._failure(slot, why, retry=True)
        return self._failure(slot, f"the job's process died with exit code "
                                   f"{slot.process.exitcode}")

    def _failure(self, slot, error, retry=False):
        def fn(client):
            self._flush_events(client, slot)
            back = client.fail(slot.job_id, slot.token, error, retry=retry)
            head = (error.splitlines() or [""])[0]
            if back.get("state") == "queued":
                return f"requeued: {head}"
            return f"failed: {head}"
        return ("retry" if retry else "fail"), fn

    def _refused(self, slot, what, exc):
        """The service refused the final call itself (a 413 or 422): fail the job with
        the reason, or give up on a refused fail or release (the lease runs out)."""
        if what == "finish":
            return self._failure(slot, f"the service refused the results: {exc}")
        return None
