"""The work horse: one job in a child process that the supervisor can end at any time.

It never touches the database: progress, notes (an unreadable checkpoint set aside) and
the outcome go to the supervisor through a pipe. It runs niced (`worker_nice`) so that a
service on the same cores stays responsive. If the supervisor dies, the child dies too
(PR_SET_PDEATHSIG, and a parent check at every progress report), so no orphan keeps
computing; started from the worker's fork server (worker/launch.py), it dies with that
server, which ends with the supervisor, and checks for both.

SIGTERM (the supervisor ending it, or a batch system's wall-time stop sent to the whole
process group) asks the run to stop at its next equilibrium check: it writes its
checkpoint there and the child reports ("interrupted", why) and exits, so that the job
resumes elsewhere having lost at most that one check interval. Before the run has
started there is nothing to save: it reports and exits at once.
"""

import ctypes
import os
import signal
import time
import traceback


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def _die_with_parent(parent_pid):
    """SIGKILL when the process that started this one dies: the supervisor, or its fork
    server (worker/launch.py), which ends with the supervisor. Returns a check for the
    progress reports: True while both are there."""
    server = os.getppid()
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass

    def parents_alive():
        return os.getppid() == server and (server == parent_pid or _alive(parent_pid))

    if not parents_alive():
        os._exit(1)
    return parents_alive


STOPPED = "the job's process got SIGTERM: it wrote its checkpoint and stopped"


def _stop_on_sigterm(pipe):
    running = []

    def on_term(_signum, _frame):
        if running:
            from engine.protocol.stopping import request_stop

            request_stop(STOPPED)
        else:
            pipe.send(("interrupted", "the job's process got SIGTERM before it started"))
            os._exit(0)

    signal.signal(signal.SIGTERM, on_term)
    return running


def run_job(spec_json, out_path, checkpoint_path, pipe, parent_pid, nice=0,
            stage_cache=None, branch_workers=1, job_id=None):
    """stage_cache: a StageStore (worker/stages.py) or None (force); branch_workers: the
    slots this job may use, for its parallel branches or as threads of one process;
    job_id: written into (and checked in) the job's checkpoints."""
    running = _stop_on_sigterm(pipe)
    parents_alive = _die_with_parent(parent_pid)
    if nice > 0:
        os.nice(nice)
    import json

    import engine
    from engine.protocol.stages import Interrupted
    from engine.protocol.stopping import StageWait

    def progress(fraction, phase, message):
        if not parents_alive():
            os._exit(1)
        pipe.send(("progress", float(fraction), str(phase), str(message)))

    def on_event(name, detail):
        pipe.send(("event", str(name), detail, time.time()))

    running.append(True)
    try:
        summary = engine.run(json.loads(spec_json), out_path, progress=progress,
                             checkpoint=checkpoint_path, on_event=on_event,
                             stage_cache=stage_cache, branch_workers=branch_workers,
                             job_id=job_id, threads=branch_workers)
        pipe.send(("done", json.dumps(summary)))
    except StageWait as exc:     # another job computes the next stage: wait queued
        pipe.send(("wait", exc.key, str(exc)))
    except Interrupted as exc:
        pipe.send(("interrupted", str(exc)))
    except BaseException as exc:  # report everything, then exit non-zero
        pipe.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
        raise SystemExit(1)
