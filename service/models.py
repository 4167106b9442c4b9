"""The system of record: SQLAlchemy 2 models. Times are UTC epoch seconds (floats), which
compare the same way in SQLite and PostgreSQL."""

from sqlalchemy import (JSON, BigInteger, Boolean, Float, ForeignKey, Index, Integer,
                        String, Text, UniqueConstraint, text)
from sqlalchemy import Column as sa_Column
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from .contract.states import FINISHED, JobState  # noqa: F401  (the job states, re-exported)
from .contract.tidy_columns import PICKED


class Base(DeclarativeBase):
    pass


class Experiment(Base):
    """A validated spec, stored once per canonical JSON."""

    __tablename__ = "experiments"
    spec_hash: Mapped[str] = mapped_column(String(64), primary_key=True)
    spec_json: Mapped[str] = mapped_column(Text)
    created_at: Mapped[float] = mapped_column(Float)


class Sweep(Base):
    __tablename__ = "sweeps"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    body_json: Mapped[str] = mapped_column(Text)        # base, grid, zip, overrides
    varied: Mapped[list] = mapped_column(JSON)           # dotted paths that vary
    n_jobs: Mapped[int] = mapped_column(Integer)
    cancelled: Mapped[bool] = mapped_column(Boolean, default=False)
    schedule_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    study_json: Mapped[str | None] = mapped_column(Text, nullable=True)  # never in a spec


_CLAIMABLE = "state = 'queued' AND reused_from IS NULL AND waits_for_stage IS NULL"


class Job(Base):
    __tablename__ = "jobs"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    sweep_id: Mapped[str | None] = mapped_column(ForeignKey("sweeps.id"), nullable=True)
    spec_hash: Mapped[str] = mapped_column(ForeignKey("experiments.spec_hash"))
    engine_version: Mapped[str] = mapped_column(String(80))  # engine identity
    state: Mapped[str] = mapped_column(String(16), default=JobState.queued.value)
    priority: Mapped[int] = mapped_column(Integer, default=0)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    lease_owner: Mapped[str | None] = mapped_column(String(200), nullable=True)
    lease_token: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_expires_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    heartbeat_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    phase: Mapped[str | None] = mapped_column(String(200), nullable=True)
    message: Mapped[str | None] = mapped_column(Text, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    params: Mapped[dict] = mapped_column(JSON, default=dict)  # varied parameters
    seq: Mapped[int] = mapped_column(BigInteger, default=0)   # order within a sweep
    created_at: Mapped[float] = mapped_column(Float)
    started_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    finished_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    result_path: Mapped[str | None] = mapped_column(Text, nullable=True)
    result_checksum: Mapped[str | None] = mapped_column(String(64), nullable=True)
    summary_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    reused_from: Mapped[str | None] = mapped_column(String(32), nullable=True)
    force: Mapped[bool] = mapped_column(Boolean, default=False)  # runs without the caches
    events_dropped: Mapped[int] = mapped_column(Integer, default=0)  # worker events not kept
    # a stage it used (or computed) failed verification: its results are in doubt
    suspect: Mapped[bool] = mapped_column(Boolean, default=False)
    claim_key: Mapped[str | None] = mapped_column(String(200), nullable=True)  # idempotency
    # queued, waiting for a stage another job computes: not claimable meanwhile (0017)
    waits_for_stage: Mapped[str | None] = mapped_column(String(128), nullable=True)

    __table_args__ = (
        # the claim's order over claimable rows only (migrations 0011, 0017)
        Index("ix_jobs_claimable", "engine_version", text("priority DESC"), "created_at",
              "seq", "id", postgresql_where=text(_CLAIMABLE), sqlite_where=text(_CLAIMABLE)),
        Index("ix_jobs_stage_wait", "waits_for_stage",
              postgresql_where=text("waits_for_stage IS NOT NULL"),
              sqlite_where=text("waits_for_stage IS NOT NULL")),
        Index("ix_jobs_running_lease", "lease_expires_at",
              postgresql_where=text("state = 'running'"),
              sqlite_where=text("state = 'running'")),
        Index("ix_jobs_claim_key", "claim_key"),
        Index("ix_jobs_attached", "reused_from",
              postgresql_where=text("state = 'queued' AND reused_from IS NOT NULL"),
              sqlite_where=text("state = 'queued' AND reused_from IS NOT NULL")),
        Index("ix_jobs_sweep", "sweep_id"),
        Index("ix_jobs_reuse", "spec_hash", "engine_version", "state"),
    )


class SpecText(Base):
    """A large text of specs (an inline particles_csv), stored once by its SHA-256 and
    referenced from experiments.spec_json as {"sha256": …} (service/queue/spec_store.py)."""

    __tablename__ = "spec_texts"
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    text: Mapped[str] = mapped_column(Text)
    created_at: Mapped[float] = mapped_column(Float)


class RenderLock(Base):
    """A movie render or an export running now, by its output (`key`): held by one
    service process (`owner`) while it renews `expires_at`; a holder that died stops
    counting once it expires (service/queue/render_locks.py)."""

    __tablename__ = "render_locks"
    key: Mapped[str] = mapped_column(String(300), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))
    owner: Mapped[str] = mapped_column(String(200))
    pid: Mapped[int | None] = mapped_column(Integer, nullable=True)
    acquired_at: Mapped[float] = mapped_column(Float)
    expires_at: Mapped[float] = mapped_column(Float, index=True)


class StageLease(Base):
    """A stage state (engine/protocol/stage_keys.py) a running job is computing: valid while
    that job's lease (lease_token, expiry) is, so a dead worker's stages pass to a
    waiter."""

    __tablename__ = "stage_leases"
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    job_id: Mapped[str] = mapped_column(String(32), index=True)
    lease_token: Mapped[str] = mapped_column(String(64))
    leased_at: Mapped[float] = mapped_column(Float)


class StageEntry(Base):
    """Who stored a stage state (service/queue/stages.py): the first entry of a key wins.
    status: unverified, verified (recomputed bitwise by another worker) or mismatch
    (evicted; the jobs that used it are suspect)."""

    __tablename__ = "stage_entries"
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64))          # of the blob
    size: Mapped[int] = mapped_column(BigInteger)
    job_id: Mapped[str] = mapped_column(String(32), index=True)  # the producing job
    spec_hash: Mapped[str] = mapped_column(String(64))
    worker: Mapped[str] = mapped_column(String(200))
    client_addr: Mapped[str] = mapped_column(String(64))
    engine: Mapped[str] = mapped_column(String(80))
    stored_at: Mapped[float] = mapped_column(Float)
    status: Mapped[str] = mapped_column(String(16), default="unverified")
    verified_by: Mapped[str | None] = mapped_column(String(200), nullable=True)
    verified_at: Mapped[float | None] = mapped_column(Float, nullable=True)


class StageUse(Base):
    """A stage state the service served to a job (GET /v1/worker/stages/{key})."""

    __tablename__ = "stage_uses"
    job_id: Mapped[str] = mapped_column(String(32), primary_key=True)
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64))
    used_at: Mapped[float] = mapped_column(Float)
    __table_args__ = (Index("ix_stage_uses_key", "key", "sha256"),)


class StageVerification(Base):
    """A stored stage state to recompute on another worker (service/queue/verify.py):
    claimed and fenced like a job (lease token and expiry)."""

    __tablename__ = "stage_verifications"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    key: Mapped[str] = mapped_column(String(64), index=True)
    sha256: Mapped[str] = mapped_column(String(64))          # the entry it verifies
    engine: Mapped[str] = mapped_column(String(80))
    producer_job: Mapped[str] = mapped_column(String(32))
    producer_worker: Mapped[str] = mapped_column(String(200))
    producer_addr: Mapped[str] = mapped_column(String(64))
    spec_hash: Mapped[str] = mapped_column(String(64))
    state: Mapped[str] = mapped_column(String(16), default="queued")  # queued running done
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    lease_owner: Mapped[str | None] = mapped_column(String(200), nullable=True)
    lease_addr: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_token: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_expires_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    verdict: Mapped[str | None] = mapped_column(String(16), nullable=True)
    detail: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    finished_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    __table_args__ = (Index("ix_stage_verifications_claim", "state", "engine", "id"),)


class JobEvent(Base):
    """Append-only: who did what to which job when."""

    __tablename__ = "job_events"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"),
                                        index=True)
    at: Mapped[float] = mapped_column(Float)
    actor: Mapped[str] = mapped_column(String(200))
    event: Mapped[str] = mapped_column(String(32))
    detail: Mapped[str | None] = mapped_column(Text, nullable=True)


class Schedule(Base):
    """A cron expression that submits a sweep template."""

    __tablename__ = "schedules"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    cron: Mapped[str] = mapped_column(String(200))
    timezone: Mapped[str] = mapped_column(String(64))
    sweep_json: Mapped[str] = mapped_column(Text)
    enabled: Mapped[bool] = mapped_column(Boolean)
    next_fire_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    last_fire_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    updated_at: Mapped[float] = mapped_column(Float)
    __table_args__ = (Index("ix_schedules_due", "enabled", "next_fire_at"),)


class ScheduleFiring(Base):
    """One firing per schedule and fire time (unique), however many services run."""

    __tablename__ = "schedule_firings"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    schedule_id: Mapped[str] = mapped_column(ForeignKey("schedules.id", ondelete="CASCADE"))
    fire_time: Mapped[float] = mapped_column(Float)
    fired_at: Mapped[float] = mapped_column(Float)
    sweep_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    __table_args__ = (UniqueConstraint("schedule_id", "fire_time",
                                       name="uq_firing_once_per_tick"),)


class IdempotencyKey(Base):
    """The first answer to a POST with an Idempotency-Key, per (route, key), for 24 h."""

    __tablename__ = "idempotency_keys"
    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    route: Mapped[str] = mapped_column(String(64))
    key: Mapped[str] = mapped_column(String(200))
    body_hash: Mapped[str] = mapped_column(String(64))
    response_status: Mapped[int] = mapped_column(Integer)
    response_json: Mapped[str] = mapped_column(Text)
    created_at: Mapped[float] = mapped_column(Float)
    __table_args__ = (UniqueConstraint("route", "key", name="uq_idempotency_route_key"),
                      Index("ix_idempotency_created", "created_at"))


class LoginSession(Base):
    """A signed-in browser: the SHA-256 of its session id (the cookie holds the id);
    POST /logout sets revoked_at, and then no service process accepts the cookie."""

    __tablename__ = "login_sessions"
    id_hash: Mapped[str] = mapped_column(String(64), primary_key=True)
    created_at: Mapped[float] = mapped_column(Float)
    expires_at: Mapped[float] = mapped_column(Float, index=True)
    revoked_at: Mapped[float | None] = mapped_column(Float, nullable=True)


class LoginFailure(Base):
    """Wrong logins of one client address in its current window (from window_start,
    login_window_s long), counted by one atomic upsert."""

    __tablename__ = "login_failures"
    address: Mapped[str] = mapped_column(String(100), primary_key=True)
    window_start: Mapped[float] = mapped_column(Float, index=True)
    failures: Mapped[int] = mapped_column(Integer)


class JobResult(Base):
    """The results table: one typed row per (job, wetting entry of its summary), the
    tidy columns (service/contract/tidy_columns.py), written when the job's summary is
    stored (finish, a reused or attached result; migrations 0012 and 0013 backfill) and
    read by the tidy routes instead of the summaries. int_mask: bit i set when picked
    metric i is an integer in the summary, bit len(PICKED) for sigma_v_mpa (so the tidy
    rows read back exactly as written)."""

    __tablename__ = "job_results"
    job_id: Mapped[str] = mapped_column(String(32), primary_key=True)
    k: Mapped[int] = mapped_column(Integer, primary_key=True)   # the entry's index
    sigma_v_mpa: Mapped[float | None] = mapped_column(Float, nullable=True)
    int_mask: Mapped[int] = mapped_column(Integer, default=0)
    converged: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    kind: Mapped[str | None] = mapped_column(Text, nullable=True)
    n_warnings: Mapped[int | None] = mapped_column(Integer, nullable=True)


for _m in PICKED:   # one float column per picked metric, in the tidy order
    JobResult.__table__.append_column(sa_Column(_m, Float, nullable=True))
