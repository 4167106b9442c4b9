"""Settings from WETDEM_* environment variables (pydantic-settings).

`serve`, `worker` and `up` read the same settings, so a worker started with the same
environment finds the service's queue and results.
"""

import ipaddress
import logging
import os
import re
import socket
from functools import cached_property
from pathlib import Path

from pydantic import Field, ValidationInfo, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


# The default of WETDEM_MAX_DATASET_BYTES scales engine.io.h5gate's (256 MiB at the default
# budget: its largest table, 200,000 particles × 8 fragments × 20 neighbour-list entries ×
# 8 bytes, with room; honest files are written uncompressed) with WETDEM_MAX_PARTICLES.
GATE_DEFAULT_BYTES = 256 * 1024 ** 2     # engine.io.h5gate.DEFAULT_MAX_DATASET_BYTES
GATE_DEFAULT_PARTICLES = 200_000


def default_max_dataset_bytes(max_particles):
    """256 MiB × max_particles / 200,000, never less than 256 MiB."""
    return max(GATE_DEFAULT_BYTES,
               -(-GATE_DEFAULT_BYTES * int(max_particles) // GATE_DEFAULT_PARTICLES))


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="WETDEM_", extra="ignore")

    data_dir: Path = Field(Path("./wetdem-data"),
                           description="holds the SQLite database, results and checkpoints")
    database_url: str | None = Field(None, description="any SQLAlchemy URL; default SQLite "
                                                        "in the data directory")
    storage_url: str | None = Field(None, description="s3://bucket[/prefix]: results, "
                                    "checkpoints, stage states, exports and movies in "
                                    "S3-compatible object storage (endpoint "
                                    "and credentials from the AWS_* variables); default the "
                                    "data directory")

    @field_validator("storage_url")
    @classmethod
    def _storage_url(cls, v):
        if not v:
            return None
        if v is not None and not re.match(r"^s3://[a-z0-9][a-z0-9.-]{1,61}[a-z0-9](/.*)?$", v):
            raise ValueError("WETDEM_STORAGE_URL: s3://bucket[/prefix] (a bucket name of "
                             "3 to 63 lowercase letters, digits, dots and hyphens)")
        return v
    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1,
                         description="the worker slots `wetdem up` starts")
    lease_seconds: float = Field(20.0, gt=0, description="a worker's claim lasts this long "
                                                         "without a heartbeat")
    heartbeat_seconds: float = Field(1.0, gt=0)
    max_claim_wait_s: float = Field(30.0, ge=0, le=3600, description="longest wait of a "
                                    "long-poll claim (its wait_s is capped at this)")
    max_attempts: int = Field(3, ge=1, description="claims of one job before it fails")
    checkpoint_upload_s: float = Field(10.0, ge=0, allow_inf_nan=False, description=(
        "a worker uploads a running job's newest checkpoint at most this often, the "
        "first this long after the job's process started (a job that ends sooner "
        "sends none; a stopped or ended one sends its last at once); the service's "
        "value is told to its workers with every claim and heartbeat"))
    sweeper_seconds: float = Field(2.0, gt=0, description="how often expired leases are "
                                                          "requeued by the service")
    scheduler_seconds: float = Field(1.0, gt=0, description="how often due schedules fire")
    max_sweep_jobs: int = Field(10_000, ge=1)
    max_body_bytes: int = Field(8 * 1024 * 1024, ge=1024)
    max_particles: int = Field(200_000, ge=1)
    max_ramp_levels: int = Field(2_000, ge=1, description="largest wetting stress / ramp "
                                                          "increment of a spec")
    max_wetting_stresses: int = Field(200, ge=1, description="entries of wet_at_mpa")
    max_particle_steps: float = Field(2e12, ge=1, allow_inf_nan=False,
                                      description="initial particles × equilibrium "
                                                  "max_steps (which is per stage)")
    job_wall_seconds: float = Field(172_800.0, gt=0, allow_inf_nan=False,
                                    description="a running job whose accumulated running "
                                                "time passes this fails")
    worker_nice: int = Field(10, ge=0, le=19, description="niceness added to workers' job "
                                                          "processes (the API stays responsive)")
    max_renders: int = Field(2, ge=1, description="movie renders and exports running at "
                                                  "once, over every service process of "
                                                  "the database")
    render_lock_seconds: float = Field(30.0, gt=0, description="a render or export whose "
                                       "service process stopped renewing its lock for "
                                       "this long no longer counts (and is started "
                                       "again on request)")
    max_sweep_spec_bytes: int = Field(64 * 1024 ** 2, ge=1024, description="what one "
                                      "sweep's distinct specs may store (a shared "
                                      "particles_csv counted once)")
    stage_cache_bytes: int = Field(10 * 1024 ** 3, ge=0,
                                   description="size cap of the stage cache "
                                               "(<data_dir>/stages/); least recently "
                                               "used stage states go first")
    object_cache_bytes: int = Field(2 * 1024 ** 3, ge=0,
                                    description="size cap of the local copies of "
                                                "objects (<data_dir>/objects/, with "
                                                "WETDEM_STORAGE_URL); least recently used "
                                                "copies go first, never one in use")
    verify_fraction: float = Field(0.0, ge=0.0, le=1.0, allow_inf_nan=False,
                                   description="share of newly stored stage states that "
                                               "another worker recomputes and compares "
                                               "bitwise (another name and client address, "
                                               "the same engine identity)")
    url: str = Field("http://127.0.0.1:8000", description="the service, for the CLI client")
    api_token: str | None = Field(None, description="required on a non-loopback bind; "
                                                    "then every request but /healthz needs it")
    # hardening of the HTTP side (issue 8)
    max_upload_bytes: int = Field(2 * 1024 ** 3, ge=1024,
                                  description="largest request body under /v1/worker/")
    max_dataset_bytes: int | None = Field(
        None, ge=1, description="largest declared size of one dataset in an uploaded or "
        "stored HDF5 file (results, checkpoints, stage states), checked before anything "
        "is read; default 256 MiB × max_particles / 200,000 (the largest admitted "
        "job's particles × 8 fragments × 20 neighbour-list entries × 8 bytes, with "
        "room), never below 256 MiB")
    max_concurrent_uploads: int = Field(8, ge=1, description="uploads streaming at once "
                                        "per worker token (per service process); over "
                                        "it a 429 with Retry-After")
    results_cache_bytes: int = Field(256 * 1024 ** 2, ge=0, description="bytes of "
                                     "results-file data the service keeps in memory "
                                     "for its routes (least recently used goes first)")
    max_json_depth: int = Field(64, ge=2, le=1000, description="deepest JSON nesting")
    min_free_bytes: int = Field(100 * 1024 ** 2, ge=0, description="below this free space "
                                                                  "in data_dir /healthz "
                                                                  "says degraded")
    min_schedule_interval_s: float = Field(60.0, gt=0, description="fastest cron allowed")
    max_queued_per_schedule: int = Field(10_000, ge=1, description="a firing that would "
                                         "leave more queued jobs of its schedule is skipped")
    login_max_failures: int = Field(10, ge=1, description="wrong logins per client address "
                                                          "per login_window_s, then 429")
    login_window_s: float = Field(60.0, gt=0)
    idempotency_seconds: float = Field(24 * 3600.0, gt=0, description="how long an "
                                       "Idempotency-Key is remembered")

    replica_id: str | None = Field(None, description="this service process's name in "
                                   "/metrics (wetdem_replica_info) and in the "
                                   "X-Wetdem-Replica header of every answer; default "
                                   "<host>:<pid>")

    @field_validator("replica_id")
    @classmethod
    def _replica_name(cls, v):
        if v is not None and not re.match(r"^[A-Za-z0-9_.:@-]{1,64}$", v):
            raise ValueError("WETDEM_REPLICA_ID: 1 to 64 letters, digits and _.:@-")
        return v

    @property
    def replica(self) -> str:
        """The replica id: replica_id, or this host's name and this process's id."""
        return self.replica_id or f"{socket.gethostname()}:{os.getpid()}"[:64]

    @model_validator(mode="after")
    def _dataset_default(self):
        if self.max_dataset_bytes is None:
            self.max_dataset_bytes = default_max_dataset_bytes(self.max_particles)
        return self

    @field_validator("api_token")
    @classmethod
    def _token_not_blank(cls, v):
        if v is not None and not v.strip():
            raise ValueError("WETDEM_API_TOKEN is blank (empty or whitespace only): set a "
                             "real token, or unset the variable on a loopback bind")
        return v

    worker_token: str | None = Field(None, description="the workers' token for the "
                                     "/v1/worker/ routes (and nothing else); required on "
                                     "a non-loopback bind")

    @field_validator("worker_token")
    @classmethod
    def _worker_token_not_blank(cls, v, info: ValidationInfo):
        if v is not None and not v.strip():
            raise ValueError("WETDEM_WORKER_TOKEN is blank (empty or whitespace only): set "
                             "a real token, or unset the variable on a loopback bind")
        api = info.data.get("api_token")
        if v is not None and api is not None and v.strip() == api.strip():
            raise ValueError("WETDEM_WORKER_TOKEN must differ from WETDEM_API_TOKEN "
                             "(compared without surrounding whitespace): the worker token "
                             "opens only the worker routes")
        return v

    forwarded_allow_ips: str | None = Field(
        None, description="proxies whose X-Forwarded-For and X-Forwarded-Proto are "
                          "believed: comma-separated addresses or networks, or *; unset: "
                          "no proxy header is believed")

    @field_validator("forwarded_allow_ips")
    @classmethod
    def _forwarded_ips(cls, v):
        if v is None:
            return v
        if v.strip() == "*":
            return "*"
        entries = [e.strip() for e in v.split(",")]
        for e in entries:
            try:
                ipaddress.ip_network(e, strict=False) if "/" in e else ipaddress.ip_address(e)
            except ValueError:
                raise ValueError(f"WETDEM_FORWARDED_ALLOW_IPS: {e!r} is not an IP address or "
                                 f"network (give the proxies' addresses, comma-separated, "
                                 f"or *)") from None
        return ",".join(entries)

    @cached_property
    def sqlalchemy_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'wetdem.db').resolve()}"

    @property
    def results_dir(self) -> Path:
        return self.data_dir / "results"

    @property
    def checkpoints_dir(self) -> Path:
        return self.data_dir / "checkpoints"

    @property
    def stages_dir(self) -> Path:
        return self.data_dir / "stages"

    @property
    def plots_dir(self) -> Path:
        return self.data_dir / "plots"

    def ensure_dirs(self):
        """Create the data directory and its folders, private to this user: the process
        umask becomes 077 (every file this process and its children write is 0600, every
        folder 0700) and the directories, and the SQLite database if it is there
        already, are set so whether or not they existed. Returns the previous umask."""
        previous = os.umask(0o077)
        for d in (self.data_dir, self.results_dir, self.checkpoints_dir, self.plots_dir,
                  self.stages_dir):
            d.mkdir(parents=True, exist_ok=True)
            _private(d, 0o700)
        if not self.database_url:
            for f in self.data_dir.glob("wetdem.db*"):    # with its -wal and -shm
                _private(f, 0o600)
        return previous


def _private(path, mode):
    try:
        os.chmod(path, mode)
    except PermissionError:     # another user's (a bind mount, say): say so, go on
        logging.getLogger("wetdem").warning(
            "cannot set %s to mode %o (it belongs to another user): other local users "
            "may read it", path, mode)
