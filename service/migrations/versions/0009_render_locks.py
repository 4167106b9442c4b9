"""Render locks (movies and exports, across service processes), spec texts (a large
inline particles_csv stored once, referenced from experiments.spec_json) and
jobs.events_dropped (worker events past the per-job cap)

Revision ID: 0009
Revises: 0008
"""

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade():
    op.create_table(
        "render_locks",
        sa.Column("key", sa.String(300), primary_key=True),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("owner", sa.String(200), nullable=False),
        sa.Column("pid", sa.Integer, nullable=True),
        sa.Column("acquired_at", sa.Float, nullable=False),
        sa.Column("expires_at", sa.Float, nullable=False),
    )
    op.create_index("ix_render_locks_expires_at", "render_locks", ["expires_at"])
    op.create_table(
        "spec_texts",
        sa.Column("sha256", sa.String(64), primary_key=True),
        sa.Column("text", sa.Text, nullable=False),
        sa.Column("created_at", sa.Float, nullable=False),
    )
    op.add_column("jobs", sa.Column("events_dropped", sa.Integer, nullable=False,
                                    server_default="0"))


def downgrade():
    op.drop_column("jobs", "events_dropped")
    op.drop_table("spec_texts")
    op.drop_index("ix_render_locks_expires_at", table_name="render_locks")
    op.drop_table("render_locks")
