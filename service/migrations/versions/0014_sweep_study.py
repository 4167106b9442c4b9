"""A sweep's study table (display names and units, replicate dimensions, margins, notes):
sweeps.study_json, never part of a spec

Revision ID: 0014
Revises: 0013
"""

import sqlalchemy as sa
from alembic import op

revision = "0014"
down_revision = "0013"
branch_labels = None
depends_on = None


def upgrade():
    op.add_column("sweeps", sa.Column("study_json", sa.Text, nullable=True))


def downgrade():
    # a plain DROP COLUMN (SQLite ≥ 3.35): a batch copy would drop sweeps, which jobs
    # reference
    op.drop_column("sweeps", "study_json")
