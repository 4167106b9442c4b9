"""The job states: one enum, the same strings in the database, the API and the command
line, and the states a job ends in. Dependency-free, so that the client side (the CLI's
client commands) knows them without the models or the database (a client-only install
needs no SQLAlchemy); service/models.py re-exports them."""

import enum


class JobState(str, enum.Enum):
    """One enum for job states: the same strings in the database, the API and the CLI."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"


FINISHED = (JobState.succeeded.value, JobState.failed.value, JobState.cancelled.value)
