"""The request bodies of the worker protocol's routes (service/routes/worker.py): what a
claim, a heartbeat (with the child's notes), a fail and a release may carry, each field
bounded and nothing else accepted."""

from pydantic import BaseModel, ConfigDict, Field

MAX_WAIT_S = 3600.0   # a claim's wait_s above it is a 422; above the setting, capped


class ClaimIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    worker: str = Field(..., min_length=1, max_length=200)
    engine: str = Field(..., min_length=1, max_length=80)
    # a long-poll: wait up to this long for a job (capped at WETDEM_MAX_CLAIM_WAIT_S)
    wait_s: float = Field(0.0, ge=0, le=MAX_WAIT_S)


class EventIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    event: str = Field(..., min_length=1, max_length=32)
    detail: dict | None = None


class HeartbeatIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    worker: str = Field("worker", min_length=1, max_length=200)
    engine: str | None = Field(None, max_length=80)
    progress: float | None = Field(None, ge=0.0, le=1.0)
    phase: str | None = Field(None, max_length=200)
    message: str | None = Field(None, max_length=2000)
    # past queue.events.MAX_PER_BEAT (50) events are counted, not kept
    events: list[EventIn] = Field(default_factory=list, max_length=10_000)


class FailIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    worker: str = Field("worker", min_length=1, max_length=200)
    error: str = Field(..., max_length=100_000)
    # the failure is not the job's (its process was killed by a signal): queue it again
    retry: bool = False


class ReleaseIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    worker: str = Field("worker", min_length=1, max_length=200)
    reason: str = Field("worker stopping", max_length=2000)
    wait_for_stage: str | None = Field(None, pattern=r"^[0-9a-f]{64}$")  # queue/stage_waits
