"""Request and response models of the API."""

import datetime as dt
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from ..models import JobState
from .study import StudyIn


def iso(t):
    return None if t is None else dt.datetime.fromtimestamp(t, dt.timezone.utc).isoformat()


# strict: JSON bodies are not coerced ("20" is not 20, true is not 1); query strings are
# not models and are parsed as usual
STRICT = ConfigDict(extra="forbid", strict=True)


DottedPath = Annotated[str, Field(min_length=1, max_length=200)]


class JobIn(BaseModel):
    model_config = STRICT
    spec: dict[str, Any]
    priority: int = Field(0, ge=-1000, le=1000)
    force: bool = False


class SweepIn(BaseModel):
    model_config = STRICT
    name: str = Field(..., min_length=1, max_length=200)
    base: dict[str, Any]
    grid: dict[DottedPath, list[Any]] | None = None
    zip: dict[DottedPath, list[Any]] | None = None
    overrides: list[dict[str, Any]] | None = None
    priority: int = Field(0, ge=-1000, le=1000)
    force: bool = False
    study: StudyIn | None = Field(None, description="what the sweep is for (display names "
                                  "and units, replicate dimensions, margins, notes); "
                                  "stored with the sweep, never part of a spec")


class ScheduleIn(BaseModel):
    model_config = STRICT
    name: str = Field(..., min_length=1, max_length=200)
    cron: str = Field(..., min_length=1, max_length=200)
    timezone: str = Field("UTC", min_length=1, max_length=64)
    sweep: dict[str, Any]
    enabled: bool = True


class SchedulePatch(BaseModel):
    model_config = STRICT
    name: str | None = Field(None, min_length=1, max_length=200)
    cron: str | None = Field(None, min_length=1, max_length=200)
    timezone: str | None = Field(None, min_length=1, max_length=64)
    sweep: dict[str, Any] | None = None
    enabled: bool | None = None


class JobOut(BaseModel):
    id: str
    state: JobState
    sweep_id: str | None
    spec_hash: str
    engine_version: str
    priority: int
    progress: float
    phase: str | None
    message: str | None
    eta_seconds: float | None
    attempts: int
    max_attempts: int
    error: str | None
    params: dict[str, Any]
    seq: int
    reused_from: str | None
    result_checksum: str | None
    suspect: bool = Field(False, description="a stage state it used failed verification "
                                             "(GET /v1/jobs/{id}/stages); retry reruns it")
    lease_owner: str | None
    created_at: str | None
    started_at: str | None
    finished_at: str | None
    heartbeat_at: str | None


class JobDetail(JobOut):
    spec: dict[str, Any]
    events: list[dict[str, Any]]
    events_dropped: int = Field(0, description="workers' events not kept (past 50 per "
                                               "heartbeat or 1,000 per job)")


class SweepOut(BaseModel):
    id: str
    name: str
    n_jobs: int
    state: str
    counts: dict[str, int]
    progress: float = Field(description="the share of the sweep's work done: a job that "
                            "ran to an end (succeeded or failed) counts 1, a cancelled "
                            "one 0, a running one its progress")
    eta_seconds: float | None = Field(None, description="the running jobs' own ETAs and "
                                      "the queued jobs at the duration of those finished, "
                                      "over the jobs running at once; none when nothing runs")
    varied: list[str]
    cancelled: bool
    created_at: str | None
    study: dict[str, Any] | None = Field(None, description="the sweep's study table as "
                                         "given (null: none)")
    replicates: list[str] = Field([], description="the varied paths that are replicate "
                                  "dimensions (study.replicates, default specimen.seed)")


class SweepCreated(SweepOut):
    job_ids: list[str]


class SweepExtend(BaseModel):
    model_config = STRICT
    grid: dict[DottedPath, list[Any]] | None = Field(None, description="new values of "
                                                     "the sweep's grid axes (appended)")
    zip: dict[DottedPath, list[Any]] | None = Field(None, description="new tuples of its "
                                                    "zip axes: every zip path, equally many")
    priority: int | None = Field(None, ge=-1000, le=1000, description="of the new jobs "
                                 "(default: the highest of the sweep's jobs)")
    force: bool = False


class SweepExtended(SweepOut):
    job_ids: list[str] = Field(description="the new jobs (the existing ones keep theirs)")
    reused: int = Field(description="how many of the new jobs reuse stored results")


def engine_eta(message, heartbeat_at, now):
    """(the message without its ETA, the engine's ETA as of `now`): the engine ends its
    message with its estimate (engine/protocol/progress.py), made when the worker last
    reported; the time since comes off it."""
    from engine.protocol.progress import split_eta

    text, eta = split_eta(message)
    if eta is None:
        return message, None
    return text, max(eta - max(now - (heartbeat_at or now), 0.0), 0.0)


def job_out(row, now):
    """A job in its public form. Its one ETA is the engine's, in `eta_seconds` and at
    the end of `message` alike; none unless it runs."""
    message, eta = row["message"], None
    if row["state"] == JobState.running.value:
        text, eta = engine_eta(message, row.get("heartbeat_at"), now)
        if eta is not None:
            from engine.protocol.progress import ETA_FORMAT

            message = text + ETA_FORMAT.format(eta)
    return dict(
        id=row["id"], state=row["state"], sweep_id=row["sweep_id"],
        spec_hash=row["spec_hash"], engine_version=row["engine_version"],
        priority=row["priority"], progress=row["progress"], phase=row["phase"],
        message=message, eta_seconds=eta, attempts=row["attempts"],
        max_attempts=row["max_attempts"], error=row["error"], params=row["params"] or {},
        seq=row["seq"],
        reused_from=row["reused_from"], result_checksum=row["result_checksum"],
        suspect=bool(row.get("suspect")),
        lease_owner=row["lease_owner"] if row["state"] == JobState.running.value else None,
        created_at=iso(row["created_at"]), started_at=iso(row["started_at"]),
        finished_at=iso(row["finished_at"]), heartbeat_at=iso(row["heartbeat_at"]))


def sweep_state(counts, cancelled=False):
    """queued (nothing started), running, or when all jobs are finished: cancelled if
    the sweep was cancelled, else failed if any failed, else cancelled if any was
    cancelled, else succeeded."""
    if counts.get("queued", 0) + counts.get("running", 0):
        started = sum(counts.values()) - counts.get("queued", 0)
        return "running" if started else "queued"
    if cancelled:
        return "cancelled"
    for state in ("failed", "cancelled"):
        if counts.get(state, 0):
            return state
    return "succeeded"


def sweep_eta(counts, running, durations, now):
    """A sweep's ETA [s]: its running jobs' ETAs (the engine's) and its queued jobs at
    the mean duration of its jobs that finished (else of the running ones, elapsed plus
    ETA), shared among the jobs running at once; None when nothing runs or nothing is
    known yet."""
    etas, spans = [], []
    for message, heartbeat_at, started_at in running:
        _, eta = engine_eta(message, heartbeat_at, now)
        if eta is None:
            return None
        etas.append(eta)
        if started_at:
            spans.append(max(now - started_at, 0.0) + eta)
    if not etas:
        return None
    queued = counts.get("queued", 0)
    per_job = (sum(durations) / len(durations) if durations else
               sum(spans) / len(spans) if spans else None)
    if queued and per_job is None:
        return None
    return max(max(etas), (sum(etas) + queued * (per_job or 0.0)) / len(etas))
