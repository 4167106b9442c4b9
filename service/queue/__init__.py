"""The job queue: every statement about jobs' states lives here (docs/service.md, "The
queue and the workers").

Each operation is one transaction: the state change (one UPDATE … RETURNING, or an
INSERT) and its line in the append-only job_events log. A worker's writes about a job
(heartbeat, finish, fail, release) carry its lease token in the WHERE clause, so a worker
that lost its lease — expired, or the job was cancelled — changes nothing.

Claims pick the job by a partial index over queued jobs (and one over running leases)
inside BEGIN IMMEDIATE on SQLite, with `FOR UPDATE SKIP LOCKED` on PostgreSQL, then take
it in one UPDATE. A claim also takes running jobs whose lease expired.

A job taken from its worker by someone else (cancelled, or failed by the wall-time limit)
keeps its lease token and expiry: retried, it stays queued but is not claimable until
that worker confirms its child gone (`child_ended` clears the lease) or the lease
expires — so a job never has two live children.

The statements by role (this package re-exports every public name, so callers use
`service.queue.<name>`):

    common.py     the state names, the job columns, ids, the database's clock, events
    claims.py     claim (by the claim index, with an idempotency key), claimable
    lifecycle.py  submit (enqueue), heartbeat, finish, fail, release, child_ended,
                  record_event; cancel, retry, cancel_sweep, delete_sweep
    reuse.py      result reuse and in-flight reuse (twins attach, settle_attached)
    stages.py     stage leases (the stage cache, one holder at a time), stage provenance
    stage_waits.py jobs queued to wait for a stage another job computes, woken at its store
    spec_store.py how specs are stored and read back (a particles_csv text once)
    events.py     workers' notes in a job's events, bounded and counted
    verify.py     verification of stored stages by another worker; suspect jobs
    sweeper.py    the service's expiry and wall-time sweep (requeue_expired, overtime,
                  lapsing)
    results_table.py  the results table (one typed row per job and wetting stress)
    reading.py    jobs, events, specs and sweeps as the API and the pages read them;
                  the work waiting per engine identity (demand, for the autoscaler)
"""

from .common import (CANCELLED, ENGINE_VERSION, FAILED, JOB_COLUMNS, QUEUED, RUNNING,
                     SUCCEEDED, db_now, new_id)
from .claims import claim, claimable, claimable_engines, waiting_by_engine
from .lifecycle import (cancel, cancel_sweep, child_ended, delete_sweep, enqueue, fail,
                        finish, heartbeat, holds_lease, record_event, release, retry)
from .reading import (SWEEP_COLUMNS, demand, engines_heard, get_job, get_sweep, job_events,
                      list_jobs, list_sweeps, sweep_counts, sweep_result_rows,
                      sweep_results_mark, sweep_summaries, sweep_timing)
from .events import events_dropped, record_worker_events
from .results_table import copy_results, drop_results, store_results, sweep_table_rows
from .spec_store import pack_body, spec_of, store_experiments
from .reuse import inflight_jobs, reusable_results, settle_attached
from .stages import (holds_stage_lease, job_force, job_plan_source, lease_stages,
                     offer_stage, record_stage_use, stage_entry, stage_leases,
                     store_stage_entry)
from .stage_waits import end_lapsed_waits, stage_stored
from .sweeper import (fail_overtime, lapsing, overtime_jobs, requeue_expired,
                      running_seconds)

__all__ = [
    "CANCELLED", "ENGINE_VERSION", "FAILED", "JOB_COLUMNS", "QUEUED", "RUNNING", "SUCCEEDED",
    "SWEEP_COLUMNS", "cancel", "cancel_sweep", "child_ended", "claim", "claimable",
    "claimable_engines",
    "db_now", "delete_sweep", "demand", "engines_heard", "enqueue", "fail", "fail_overtime",
    "finish", "get_job", "get_sweep", "heartbeat", "holds_lease", "holds_stage_lease",
    "inflight_jobs",
    "job_plan_source", "lapsing", "offer_stage", "record_stage_use", "stage_entry", "store_stage_entry", "job_events", "job_force",
    "lease_stages", "list_jobs", "list_sweeps", "new_id", "overtime_jobs", "record_event",
    "release", "requeue_expired", "retry", "reusable_results", "running_seconds",
    "settle_attached", "spec_of", "stage_leases", "store_experiments", "sweep_counts",
    "sweep_result_rows", "sweep_results_mark", "sweep_summaries", "sweep_timing",
    "waiting_by_engine",
    "copy_results", "drop_results", "store_results", "sweep_table_rows",
    "end_lapsed_waits", "stage_stored",
]
