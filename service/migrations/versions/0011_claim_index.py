"""Claims by an index that matches them: ix_jobs_claimable over queued unattached jobs
(engine identity, priority DESC, created_at, seq, id), ix_jobs_running_lease over running
jobs' lease expiry, ix_jobs_attached over jobs attached to a twin (settle_attached);
jobs.claim_key (a claim's idempotency key); on PostgreSQL a trigger
that NOTIFYs wetdem_claimable (payload: the engine identity) when a job becomes queued,
which wakes long-poll claims

Revision ID: 0011
Revises: 0010
"""

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None

NOTIFY_FUNCTION = """
CREATE OR REPLACE FUNCTION wetdem_notify_claimable() RETURNS trigger AS $$
BEGIN
    PERFORM pg_notify('wetdem_claimable', NEW.engine_version);
    RETURN NULL;
END
$$ LANGUAGE plpgsql
"""
NOTIFY_TRIGGER = """
CREATE TRIGGER jobs_claimable AFTER INSERT OR UPDATE OF state, lease_token, reused_from
ON jobs FOR EACH ROW WHEN (NEW.state = 'queued' AND NEW.reused_from IS NULL)
EXECUTE FUNCTION wetdem_notify_claimable()
"""


def upgrade():
    with op.batch_alter_table("jobs") as b:
        b.add_column(sa.Column("claim_key", sa.String(200), nullable=True))
    op.drop_index("ix_jobs_claim", table_name="jobs")
    op.create_index("ix_jobs_claimable", "jobs",
                    ["engine_version", sa.text("priority DESC"), "created_at", "seq", "id"],
                    postgresql_where=sa.text("state = 'queued' AND reused_from IS NULL"),
                    sqlite_where=sa.text("state = 'queued' AND reused_from IS NULL"))
    op.create_index("ix_jobs_running_lease", "jobs", ["lease_expires_at"],
                    postgresql_where=sa.text("state = 'running'"),
                    sqlite_where=sa.text("state = 'running'"))
    op.create_index("ix_jobs_claim_key", "jobs", ["claim_key"])
    op.create_index("ix_jobs_attached", "jobs", ["reused_from"],
                    postgresql_where=sa.text("state = 'queued' AND reused_from IS NOT NULL"),
                    sqlite_where=sa.text("state = 'queued' AND reused_from IS NOT NULL"))
    if op.get_bind().dialect.name == "postgresql":
        op.execute(NOTIFY_FUNCTION)
        op.execute(NOTIFY_TRIGGER)


def downgrade():
    if op.get_bind().dialect.name == "postgresql":
        op.execute("DROP TRIGGER IF EXISTS jobs_claimable ON jobs")
        op.execute("DROP FUNCTION IF EXISTS wetdem_notify_claimable()")
    op.drop_index("ix_jobs_attached", table_name="jobs")
    op.drop_index("ix_jobs_claim_key", table_name="jobs")
    op.drop_index("ix_jobs_running_lease", table_name="jobs")
    op.drop_index("ix_jobs_claimable", table_name="jobs")
    op.create_index("ix_jobs_claim", "jobs", ["state", "priority", "created_at"])
    with op.batch_alter_table("jobs") as b:
        b.drop_column("claim_key")
