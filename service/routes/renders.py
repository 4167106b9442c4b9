"""Background renders of one service process (movies and exports), each under a render
lock of the database (service/queue/render_locks.py).

`Renders.start(key, kind, work)` takes the lock of `key` and runs `work` in a thread of
this process, the request answering at once; one thread renews this process's locks
every third of the lock period while any work runs, and a finished work releases its
lock. Work runs its renderer as a child process (`run_child`), ended after
RENDER_TIMEOUT_S and when the service stops, so no render outlives its lock for long.
"""

import logging
import os
import secrets
import signal
import socket
import subprocess
import threading

from ..queue import render_locks
from ..queue.render_locks import QUEUED, RENDERING, STARTED  # noqa: F401  (re-exported)

log = logging.getLogger("wetdem.renders")
RENDER_TIMEOUT_S = 3600.0


class Renders:
    def __init__(self, db, limit, ttl):
        self.db, self.limit, self.ttl = db, limit, ttl
        self.owner = f"{socket.gethostname()[:120]}:{os.getpid()}:{secrets.token_hex(4)}"
        self.running = {}            # key → the child process (None before it starts)
        self.mutex = threading.Lock()
        self.stopping = threading.Event()
        self.beat = None

    def start(self, key, kind, work):
        """STARTED (work(run_child) now runs in the background), RENDERING (someone
        renders `key`) or QUEUED (the limit is reached: ask again later)."""
        if self.stopping.is_set():
            return QUEUED
        with self.db.write() as conn:
            state = render_locks.acquire(conn, key, kind, self.owner, self.limit, self.ttl)
        if state != STARTED:
            return state
        with self.mutex:
            self.running[key] = None
            if self.beat is None:
                self.beat = threading.Thread(target=self._renew, name="wetdem-render-locks",
                                             daemon=True)
                self.beat.start()
        threading.Thread(target=self._run, args=(key, work), name=f"render {kind}",
                         daemon=True).start()
        return STARTED

    def _run(self, key, work):
        try:
            work(lambda cmd, **kw: self.run_child(key, cmd, **kw))
        except Exception:
            log.exception("render %s failed", key)
        finally:
            with self.mutex:
                self.running.pop(key, None)
            try:
                with self.db.write() as conn:
                    render_locks.release(conn, key, self.owner)
            except Exception:   # it expires on its own
                log.exception("could not release the render lock of %s", key)

    def run_child(self, key, cmd, **popen):
        """Run `cmd` (stdin closed, its own session) to its end; its return code (ended
        after RENDER_TIMEOUT_S or when the service stops: -SIGTERM/-SIGKILL)."""
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, start_new_session=True,
                                **popen)
        with self.mutex:
            self.running[key] = proc
        try:
            with self.db.write() as conn:
                render_locks.set_pid(conn, key, self.owner, proc.pid)
        except Exception:
            pass
        try:
            return proc.wait(RENDER_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            _end(proc)
            return proc.returncode

    def _renew(self):
        while not self.stopping.wait(self.ttl / 3):
            with self.mutex:
                busy = bool(self.running)
            if not busy:
                continue
            try:
                with self.db.write() as conn:
                    render_locks.renew(conn, self.owner, self.ttl)
            except Exception:   # the database is briefly away: try at the next beat
                log.warning("could not renew the render locks", exc_info=True)

    def stop(self):
        """End this process's renders and release their locks (the service stops)."""
        self.stopping.set()
        with self.mutex:
            running = dict(self.running)
        for proc in running.values():
            if proc is not None:
                _end(proc)
        try:
            with self.db.write() as conn:
                for key in running:
                    render_locks.release(conn, key, self.owner)
        except Exception:
            pass


def _end(proc, grace=5.0):
    """SIGTERM to the child's process group (ffmpeg too), SIGKILL if it lingers."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            continue
