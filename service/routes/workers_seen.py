"""Which workers the service heard from lately (claims, heartbeats), per service
process, for /metrics and the engines the queue reports."""

import threading
import time
from collections import OrderedDict

SEEN_SECONDS = 300.0   # /metrics counts the workers heard from this recently


class WorkersSeen:
    """(worker, engine identity) → when the service last heard from it (claims and
    heartbeats), and why it was idle; in memory, per service process, the most recent
    MAX_TRACKED pairs (names are the workers' own: /metrics labels only the 200 most
    recent, service/routes/metrics.py)."""

    MAX_TRACKED = 10_000

    def __init__(self):
        self.last = OrderedDict()     # (worker, engine) → (time, idle), oldest first
        self.lock = threading.Lock()

    def heard(self, worker, engine, idle=None):
        with self.lock:
            self.last[(worker, engine)] = (time.time(), idle)
            self.last.move_to_end((worker, engine))
            while len(self.last) > self.MAX_TRACKED:
                self.last.popitem(last=False)

    def recent(self, now=None):
        """[(worker, engine, age s, idle)] heard from in the last SEEN_SECONDS, most
        recent first."""
        now = time.time() if now is None else now
        with self.lock:
            items = list(self.last.items())
        out = []
        for (w, e), (t, idle) in reversed(items):
            if now - t > SEEN_SECONDS:
                break
            out.append((w, e, now - t, idle))
        return out
