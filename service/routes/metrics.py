"""GET /metrics in Prometheus text format (prometheus-client), computed from the database
at each scrape, so every service process reports the same numbers — but for
wetdem_replica_info, which names the replica that answered, and the workers heard from
lately (wetdem_workers_seen, _idle, wetdem_worker_last_seen_seconds), which each process
counts from the claims and heartbeats it served.

Worker names and engine identities are chosen by workers, so their series are bounded:
the MAX_WORKER_SERIES most recently heard workers (and MAX_ENGINE_SERIES engines) have
their own label, the rest are folded into one series labelled `other`
(wetdem_workers_folded says how many)."""

import shutil
import time

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import (CounterMetricFamily, GaugeMetricFamily,
                                    HistogramMetricFamily)
from prometheus_client.exposition import CONTENT_TYPE_LATEST
from sqlalchemy import text

from ..models import JobState
from ..queue import verify as verification

DURATION_BUCKETS = (1, 5, 15, 30, 60, 120, 300, 600, 1800, 3600, 7200, float("inf"))
MAX_WORKER_SERIES = 200
MAX_ENGINE_SERIES = 20
OTHER = "other"


def _fold(names, limit):
    """name → its label: the first `limit` distinct names (in the order given, most
    recent first) keep theirs, the others get OTHER."""
    keep = list(dict.fromkeys(names))[:limit]
    keep = set(keep)
    return lambda name: name if name in keep else OTHER


class _Collector:
    def __init__(self, db, data_dir=None, workers=None, replica=None):
        self.db, self.data_dir, self.workers = db, data_dir, workers
        self.replica = replica

    def collect(self):
        now = time.time()
        if self.replica is not None:
            info = GaugeMetricFamily("wetdem_replica_info", "The service process that "
                                     "answered this scrape (WETDEM_REPLICA_ID); the "
                                     "other series are the database's, the same on "
                                     "every replica, but the wetdem_workers_seen family's",
                                     labels=["replica"])
            info.add_metric([self.replica], 1)
            yield info
        with self.db.read() as conn:
            by_state = dict(conn.execute(text(
                "SELECT state, COUNT(*) FROM jobs GROUP BY state")).fetchall())
            durations = [r[0] for r in conn.execute(text(
                "SELECT finished_at - started_at FROM jobs WHERE state = 'succeeded' "
                "AND reused_from IS NULL AND started_at IS NOT NULL"))]
            beats = conn.execute(text(
                "SELECT lease_owner, MAX(heartbeat_at) AS last, COUNT(*) FROM jobs "
                "WHERE state = 'running' AND lease_owner IS NOT NULL "
                "GROUP BY lease_owner ORDER BY last DESC")).fetchall()
            by_engine = conn.execute(text(
                "SELECT engine_version, COUNT(DISTINCT lease_owner), COUNT(*) FROM jobs "
                "WHERE state = 'running' GROUP BY engine_version")).fetchall()
            sweeps = conn.execute(text("SELECT COUNT(*) FROM sweeps")).scalar()
            scheds = conn.execute(text("SELECT COUNT(*) FROM schedules WHERE enabled = :t"),
                                  {"t": True}).scalar()
            checks = verification.counts(conn)
        jobs = GaugeMetricFamily("wetdem_jobs", "Jobs by state", labels=["state"])
        for state in JobState:
            jobs.add_metric([state.value], by_state.get(state.value, 0))
        yield jobs
        yield GaugeMetricFamily("wetdem_queue_depth", "Jobs waiting to be claimed",
                                value=by_state.get(JobState.queued.value, 0))
        counts = [(str(edge) if edge != float("inf") else "+Inf",
                   sum(1 for d in durations if d <= edge)) for edge in DURATION_BUCKETS]
        total = float(sum(durations))
        yield HistogramMetricFamily("wetdem_job_duration_seconds",
                                    "Wall time of succeeded jobs, claim to finish",
                                    buckets=counts, sum_value=total)
        hb = GaugeMetricFamily("wetdem_worker_heartbeat_age_seconds",
                               "Seconds since each worker's last heartbeat", labels=["worker"])
        running = GaugeMetricFamily("wetdem_worker_running_jobs",
                                    "Jobs each worker is running", labels=["worker"])
        label = _fold([owner for owner, _, _ in beats], MAX_WORKER_SERIES)
        ages, counts = {}, {}
        for owner, last, n in beats:    # a folded series: its stalest age, all its jobs
            key = label(owner)
            ages[key] = max(ages.get(key, 0.0), max(now - (last or now), 0.0))
            counts[key] = counts.get(key, 0) + n
        for key in ages:
            hb.add_metric([key], ages[key])
            running.add_metric([key], counts[key])
        yield hb
        yield running
        yield GaugeMetricFamily("wetdem_workers_active", "Workers holding a lease",
                                value=len(beats))
        yield from self._by_engine(by_engine, now)
        yield GaugeMetricFamily("wetdem_sweeps", "Sweeps stored", value=sweeps or 0)
        yield GaugeMetricFamily("wetdem_schedules_enabled", "Enabled schedules",
                                value=scheds or 0)
        yield from self._verification(checks)
        if self.data_dir is not None:
            try:
                free = shutil.disk_usage(self.data_dir).free
            except OSError:
                free = float("nan")
            yield GaugeMetricFamily("wetdem_data_dir_free_bytes",
                                    "Free bytes on the data directory's file system "
                                    "(/healthz degraded below WETDEM_MIN_FREE_BYTES)",
                                    value=free)


    @staticmethod
    def _verification(c):
        """Stage verification (service/queue/verify.py): mismatches found, suspect jobs,
        verification tasks by state, stage entries by status."""
        yield CounterMetricFamily("wetdem_stage_mismatches", "Stored stage states that "
                                  "another worker's recomputation found different",
                                  value=c["mismatches"])
        yield GaugeMetricFamily("wetdem_jobs_suspect", "Jobs that used a stage state "
                                "found different", value=c["suspect_jobs"])
        tasks = GaugeMetricFamily("wetdem_stage_verifications", "Verification tasks by "
                                  "state", labels=["state"])
        for state in ("queued", "running", "done"):
            tasks.add_metric([state], c["verifications"].get(state, 0))
        yield tasks
        entries = GaugeMetricFamily("wetdem_stage_entries", "Stored stage states by "
                                    "verification status", labels=["status"])
        for status in ("unverified", "verified", "mismatch"):
            entries.add_metric([status], c["entries"].get(status, 0))
        yield entries

    def _by_engine(self, by_engine, now):
        """Workers by engine identity: those running jobs (from the database) and those
        heard from lately by this service process (claims, heartbeats; idle ones too)."""
        holding = GaugeMetricFamily("wetdem_workers_running_by_engine",
                                    "Workers holding a lease, by engine identity",
                                    labels=["engine"])
        jobs = GaugeMetricFamily("wetdem_running_jobs_by_engine",
                                 "Running jobs by engine identity", labels=["engine"])
        for engine, owners, n in by_engine:
            holding.add_metric([engine], owners)
            jobs.add_metric([engine], n)
        yield holding
        yield jobs
        seen = GaugeMetricFamily("wetdem_workers_seen",
                                 "Workers heard from (claim or heartbeat) in the last "
                                 "5 minutes, by engine identity", labels=["engine"])
        idle = GaugeMetricFamily("wetdem_workers_idle",
                                 "Of those, the ones whose last claim found nothing",
                                 labels=["engine"])
        last = GaugeMetricFamily("wetdem_worker_last_seen_seconds",
                                 "Seconds since each worker's last claim or heartbeat",
                                 labels=["worker", "engine"])
        recent = self.workers.recent(now) if self.workers else []   # most recent first
        worker_of = _fold([w for w, _, _, _ in recent], MAX_WORKER_SERIES)
        engine_of = _fold([e for _, e, _, _ in recent], MAX_ENGINE_SERIES)
        counts, idles, ages, folded = {}, {}, {}, set()
        for worker, engine, age, why in recent:
            engine = engine_of(engine)
            counts[engine] = counts.get(engine, 0) + 1
            idles[engine] = idles.get(engine, 0) + (why is not None)
            key = (worker_of(worker), engine)
            if key[0] == OTHER:           # one series for them all, whatever the engine
                folded.add(worker)
                key = (OTHER, OTHER)
            ages.setdefault(key, max(age, 0.0))      # the most recent of a folded series
        for key, age in ages.items():
            last.add_metric(list(key), age)
        for engine in sorted(counts):
            seen.add_metric([engine], counts[engine])
            idle.add_metric([engine], idles[engine])
        yield seen
        yield idle
        yield last
        yield GaugeMetricFamily("wetdem_workers_folded",
                                f"Workers heard from lately beyond the {MAX_WORKER_SERIES} "
                                f"most recent, counted under worker=\"{OTHER}\"",
                                value=len(folded))


def render(db, data_dir=None, workers=None, replica=None):
    registry = CollectorRegistry(auto_describe=False)
    registry.register(_Collector(db, data_dir, workers, replica))
    return generate_latest(registry), CONTENT_TYPE_LATEST
