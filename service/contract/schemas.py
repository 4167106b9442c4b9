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
    progress: float
    varied: list[str]
    cancelled: bool
    created_at: str | None
    study: dict[str, Any] | None = Field(None, description="the sweep's study table as "
                                         "given (null: none)")
    replicates: list[str] = Field([], description="the varied paths that are replicate "
                                  "dimensions (study.replicates, default specimen.seed)")


class SweepCreated(SweepOut):
    job_ids: list[str]


def job_out(row, now):
    eta = None
    if row["state"] == JobState.running.value and row.get("started_at") and \
            row["progress"] and row["progress"] > 0.01:
        elapsed = now - row["started_at"]
        eta = max(elapsed / row["progress"] * (1.0 - row["progress"]), 0.0)
    return dict(
        id=row["id"], state=row["state"], sweep_id=row["sweep_id"],
        spec_hash=row["spec_hash"], engine_version=row["engine_version"],
        priority=row["priority"], progress=row["progress"], phase=row["phase"],
        message=row["message"], eta_seconds=eta, attempts=row["attempts"],
        max_attempts=row["max_attempts"], error=row["error"], params=row["params"] or {},
        seq=row["seq"],
        reused_from=row["reused_from"], result_checksum=row["result_checksum"],
        suspect=bool(row.get("suspect")),
        lease_owner=row["lease_owner"] if row["state"] == JobState.running.value else None,
        created_at=iso(row["created_at"]), started_at=iso(row["started_at"]),
        finished_at=iso(row["finished_at"]), heartbeat_at=iso(row["heartbeat_at"]))


def sweep_state(counts):
    """queued (nothing started), running, or when all jobs are finished: failed if any
    failed, else cancelled if any was cancelled, else succeeded."""
    if counts.get("queued", 0) + counts.get("running", 0):
        started = sum(counts.values()) - counts.get("queued", 0)
        return "running" if started else "queued"
    for state in ("failed", "cancelled"):
        if counts.get(state, 0):
            return state
    return "succeeded"
