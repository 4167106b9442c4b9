"""Stage provenance and verification: stage_entries (who stored each stage state),
stage_uses (which job was served which), stage_verifications (recomputations on another
worker) and jobs.suspect

Revision ID: 0010
Revises: 0009
"""

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None


def upgrade():
    op.create_table(
        "stage_entries",
        sa.Column("key", sa.String(64), primary_key=True),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("size", sa.BigInteger, nullable=False),
        sa.Column("job_id", sa.String(32), nullable=False),
        sa.Column("spec_hash", sa.String(64), nullable=False),
        sa.Column("worker", sa.String(200), nullable=False),
        sa.Column("client_addr", sa.String(64), nullable=False),
        sa.Column("engine", sa.String(80), nullable=False),
        sa.Column("stored_at", sa.Float, nullable=False),
        sa.Column("status", sa.String(16), nullable=False, server_default="unverified"),
        sa.Column("verified_by", sa.String(200), nullable=True),
        sa.Column("verified_at", sa.Float, nullable=True),
    )
    op.create_index("ix_stage_entries_job_id", "stage_entries", ["job_id"])
    op.create_table(
        "stage_uses",
        sa.Column("job_id", sa.String(32), primary_key=True),
        sa.Column("key", sa.String(64), primary_key=True),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("used_at", sa.Float, nullable=False),
    )
    op.create_index("ix_stage_uses_key", "stage_uses", ["key", "sha256"])
    op.create_table(
        "stage_verifications",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("key", sa.String(64), nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("engine", sa.String(80), nullable=False),
        sa.Column("producer_job", sa.String(32), nullable=False),
        sa.Column("producer_worker", sa.String(200), nullable=False),
        sa.Column("producer_addr", sa.String(64), nullable=False),
        sa.Column("spec_hash", sa.String(64), nullable=False),
        sa.Column("state", sa.String(16), nullable=False, server_default="queued"),
        sa.Column("attempts", sa.Integer, nullable=False, server_default="0"),
        sa.Column("lease_owner", sa.String(200), nullable=True),
        sa.Column("lease_addr", sa.String(64), nullable=True),
        sa.Column("lease_token", sa.String(64), nullable=True),
        sa.Column("lease_expires_at", sa.Float, nullable=True),
        sa.Column("verdict", sa.String(16), nullable=True),
        sa.Column("detail", sa.Text, nullable=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("finished_at", sa.Float, nullable=True),
    )
    op.create_index("ix_stage_verifications_key", "stage_verifications", ["key"])
    op.create_index("ix_stage_verifications_claim", "stage_verifications",
                    ["state", "engine", "id"])
    op.add_column("jobs", sa.Column("suspect", sa.Boolean, nullable=False,
                                    server_default=sa.false()))


def downgrade():
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("suspect")
    op.drop_table("stage_verifications")
    op.drop_table("stage_uses")
    op.drop_table("stage_entries")
