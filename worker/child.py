"""The work horse: one job in a child process that the supervisor can end at any time.

It never touches the database: progress, notes (an unreadable checkpoint set aside) and
the outcome go to the supervisor through a pipe. It runs niced (`worker_nice`) so that a
service on the same cores stays responsive. If the supervisor dies, the child dies too
(PR_SET_PDEATHSIG, and a parent check at every progress report), so no orphan keeps
computing.
"""

import ctypes
import os
import signal
import time
import traceback


def _die_with_parent(parent_pid):
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    if os.getppid() != parent_pid:
        os._exit(1)


def run_job(spec_json, out_path, checkpoint_path, pipe, parent_pid, nice=0,
            stage_cache=None, branch_workers=1, job_id=None):
    """stage_cache: a StageStore (worker/stages.py) or None (force); branch_workers: the
    slots this job may use, for its parallel branches or as threads of one process;
    job_id: written into (and checked in) the job's checkpoints."""
    _die_with_parent(parent_pid)
    if nice > 0:
        os.nice(nice)
    import json

    import engine

    def progress(fraction, phase, message):
        if os.getppid() != parent_pid:
            os._exit(1)
        pipe.send(("progress", float(fraction), str(phase), str(message)))

    def on_event(name, detail):
        pipe.send(("event", str(name), detail, time.time()))

    try:
        summary = engine.run(json.loads(spec_json), out_path, progress=progress,
                             checkpoint=checkpoint_path, on_event=on_event,
                             stage_cache=stage_cache, branch_workers=branch_workers,
                             job_id=job_id, threads=branch_workers)
        pipe.send(("done", json.dumps(summary)))
    except BaseException as exc:  # report everything, then exit non-zero
        pipe.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
        raise SystemExit(1)
