"""GET /metrics in Prometheus text format (prometheus-client), computed from the database
at each scrape, so every service process reports the same numbers."""

import shutil
import time

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import GaugeMetricFamily, HistogramMetricFamily
from prometheus_client.exposition import CONTENT_TYPE_LATEST
from sqlalchemy import text

from .models import JobState

DURATION_BUCKETS = (1, 5, 15, 30, 60, 120, 300, 600, 1800, 3600, 7200, float("inf"))


class _Collector:
    def __init__(self, db, data_dir=None):
        self.db, self.data_dir = db, data_dir

    def collect(self):
        now = time.time()
        with self.db.read() as conn:
            by_state = dict(conn.execute(text(
                "SELECT state, COUNT(*) FROM jobs GROUP BY state")).fetchall())
            durations = [r[0] for r in conn.execute(text(
                "SELECT finished_at - started_at FROM jobs WHERE state = 'succeeded' "
                "AND reused_from IS NULL AND started_at IS NOT NULL"))]
            beats = conn.execute(text(
                "SELECT lease_owner, MAX(heartbeat_at), COUNT(*) FROM jobs "
                "WHERE state = 'running' AND lease_owner IS NOT NULL "
                "GROUP BY lease_owner")).fetchall()
            sweeps = conn.execute(text("SELECT COUNT(*) FROM sweeps")).scalar()
            scheds = conn.execute(text("SELECT COUNT(*) FROM schedules WHERE enabled = :t"),
                                  {"t": True}).scalar()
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
        for owner, last, n in beats:
            hb.add_metric([owner], max(now - (last or now), 0.0))
            running.add_metric([owner], n)
        yield hb
        yield running
        yield GaugeMetricFamily("wetdem_workers_active", "Workers holding a lease",
                                value=len(beats))
        yield GaugeMetricFamily("wetdem_sweeps", "Sweeps stored", value=sweeps or 0)
        yield GaugeMetricFamily("wetdem_schedules_enabled", "Enabled schedules",
                                value=scheds or 0)
        if self.data_dir is not None:
            try:
                free = shutil.disk_usage(self.data_dir).free
            except OSError:
                free = float("nan")
            yield GaugeMetricFamily("wetdem_data_dir_free_bytes",
                                    "Free bytes on the data directory's file system "
                                    "(/healthz degraded below WETDEM_MIN_FREE_BYTES)",
                                    value=free)


def render(db, data_dir=None):
    registry = CollectorRegistry(auto_describe=False)
    registry.register(_Collector(db, data_dir))
    return generate_latest(registry), CONTENT_TYPE_LATEST
