"""Stage cache: stage leases (which job computes which stage state now) and jobs.force

Revision ID: 0006
Revises: 0004
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade():
    op.create_table(
        "stage_leases",
        sa.Column("key", sa.String(64), primary_key=True),
        sa.Column("job_id", sa.String(32), nullable=False),
        sa.Column("lease_token", sa.String(64), nullable=False),
        sa.Column("leased_at", sa.Float, nullable=False),
    )
    op.create_index("ix_stage_leases_job_id", "stage_leases", ["job_id"])
    op.add_column("jobs", sa.Column("force", sa.Boolean, nullable=False,
                                    server_default=sa.false()))


def downgrade():
    op.drop_column("jobs", "force")
    op.drop_index("ix_stage_leases_job_id", table_name="stage_leases")
    op.drop_table("stage_leases")
