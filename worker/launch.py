"""Where the job processes come from: a fork server (multiprocessing's "forkserver"
context) started by the supervisor at its first job, which imports the engine and loads
its one-thread compiled kernels from numba's cache once (worker/warm.py); each job process
is forked from it, so it starts with them instead of paying an interpreter, the engine's
imports and the kernels' loading (~3 s) for each job. The server ends when the
supervisor does (multiprocessing's alive pipe), and its children with it (PR_SET_PDEATHSIG,
worker/child.py); it ignores SIGTERM, so that a stop sent to the worker's process group
reaches the job processes, which checkpoint, and not a server that would take them down.
`WETDEM_WORKER_START=spawn` starts each job in a fresh interpreter instead."""

import multiprocessing
import os

SERVER_ENV = "WETDEM_FORKSERVER_OF"   # the supervisor's pid, for worker/warm.py


def job_context(method=None):
    """The multiprocessing context the supervisor starts job processes with."""
    method = method or os.environ.get("WETDEM_WORKER_START", "forkserver")
    if method not in ("forkserver", "spawn"):
        raise ValueError(f"WETDEM_WORKER_START must be forkserver or spawn, got {method!r}")
    ctx = multiprocessing.get_context(method)
    if method == "forkserver":
        os.environ[SERVER_ENV] = str(os.getpid())
        ctx.set_forkserver_preload(["worker.warm"])
    return ctx


def start_server(ctx):
    """Start the fork server now (it warms up while the supervisor claims), if ctx has
    one."""
    if ctx.get_start_method() == "forkserver":
        from multiprocessing import forkserver

        forkserver.ensure_running()
