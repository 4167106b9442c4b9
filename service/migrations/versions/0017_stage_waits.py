"""Stage waits: jobs.waits_for_stage, the stage key a queued job waits for (another job
computes it); such a job is not claimable until the stage is stored or the holder's stage
lease lapses. ix_jobs_claimable leaves waiting jobs out; ix_jobs_stage_wait finds them by
key; the NOTIFY trigger also fires when a wait is cleared

Revision ID: 0017
Revises: 0014
"""

import sqlalchemy as sa
from alembic import op

revision = "0017"
down_revision = "0014"
branch_labels = None
depends_on = None

CLAIMABLE = "state = 'queued' AND reused_from IS NULL"
NOT_WAITING = CLAIMABLE + " AND waits_for_stage IS NULL"
COLUMNS = ["engine_version", sa.text("priority DESC"), "created_at", "seq", "id"]
TRIGGER = """
CREATE TRIGGER jobs_claimable AFTER INSERT OR UPDATE OF state, lease_token, reused_from{more}
ON jobs FOR EACH ROW WHEN (NEW.state = 'queued' AND NEW.reused_from IS NULL{when})
EXECUTE FUNCTION wetdem_notify_claimable()
"""


def _trigger(waits):
    op.execute("DROP TRIGGER IF EXISTS jobs_claimable ON jobs")
    op.execute(TRIGGER.format(more=", waits_for_stage" if waits else "",
                              when=" AND NEW.waits_for_stage IS NULL" if waits else ""))


def _claimable_index(where):
    op.drop_index("ix_jobs_claimable", table_name="jobs")
    op.create_index("ix_jobs_claimable", "jobs", COLUMNS,
                    postgresql_where=sa.text(where), sqlite_where=sa.text(where))


def upgrade():
    op.add_column("jobs", sa.Column("waits_for_stage", sa.String(128), nullable=True))
    _claimable_index(NOT_WAITING)
    op.create_index("ix_jobs_stage_wait", "jobs", ["waits_for_stage"],
                    postgresql_where=sa.text("waits_for_stage IS NOT NULL"),
                    sqlite_where=sa.text("waits_for_stage IS NOT NULL"))
    if op.get_bind().dialect.name == "postgresql":
        _trigger(True)


def downgrade():
    if op.get_bind().dialect.name == "postgresql":
        _trigger(False)
    op.drop_index("ix_jobs_stage_wait", table_name="jobs")
    _claimable_index(CLAIMABLE)
    # a plain DROP COLUMN (SQLite >= 3.35): a batch copy would drop jobs' dependants
    op.drop_column("jobs", "waits_for_stage")
