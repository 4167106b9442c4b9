"""The work horse: one job in a child process that the supervisor can end at any time.

It never touches the database: progress and the outcome go to the supervisor through a
pipe. If the supervisor dies, the child dies too (PR_SET_PDEATHSIG, and a parent check
at every progress report), so no orphan keeps computing.
"""

import ctypes
import os
import signal
import traceback


def _die_with_parent(parent_pid):
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    if os.getppid() != parent_pid:
        os._exit(1)


def run_job(spec_json, out_path, checkpoint_path, pipe, parent_pid):
    _die_with_parent(parent_pid)
    import json

    import engine

    def progress(fraction, phase, message):
        if os.getppid() != parent_pid:
            os._exit(1)
        pipe.send(("progress", float(fraction), str(phase), str(message)))

    try:
        summary = engine.run(json.loads(spec_json), out_path, progress=progress,
                             checkpoint=checkpoint_path)
        pipe.send(("done", json.dumps(summary)))
    except BaseException as exc:  # report everything, then exit non-zero
        pipe.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
        raise SystemExit(1)
