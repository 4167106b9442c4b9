"""Settings from WETDEM_* environment variables (pydantic-settings).

`serve`, `worker` and `up` read the same settings, so a worker started with the same
environment finds the service's queue and results.
"""

from functools import cached_property
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="WETDEM_", extra="ignore")

    data_dir: Path = Field(Path("./wetdem-data"),
                           description="holds the SQLite database, results and checkpoints")
    database_url: str | None = Field(None, description="any SQLAlchemy URL; default SQLite "
                                                        "in the data directory")
    host: str = "127.0.0.1"
    port: int = 8000
    lease_seconds: float = Field(20.0, gt=0, description="a worker's claim lasts this long "
                                                         "without a heartbeat")
    heartbeat_seconds: float = Field(1.0, gt=0)
    max_attempts: int = Field(3, ge=1, description="claims of one job before it fails")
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
    max_renders: int = Field(2, ge=1, description="movie renders running at once")
    stage_cache_bytes: int = Field(10 * 1024 ** 3, ge=0,
                                   description="size cap of the stage cache "
                                               "(<data_dir>/stages/); least recently "
                                               "used stage states go first")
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
    def _worker_token_not_blank(cls, v):
        if v is not None and not v.strip():
            raise ValueError("WETDEM_WORKER_TOKEN is blank (empty or whitespace only): set "
                             "a real token, or unset the variable on a loopback bind")
        return v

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
        for d in (self.data_dir, self.results_dir, self.checkpoints_dir, self.plots_dir,
                  self.stages_dir):
            d.mkdir(parents=True, exist_ok=True)
