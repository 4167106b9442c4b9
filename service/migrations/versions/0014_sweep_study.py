"""A sweep's study table (display names and units, replicate dimensions, margins, notes):
sweeps.study_json, never part of a spec

Revision ID: 0014
Revises: 0010
"""

import sqlalchemy as sa
from alembic import op

revision = "0014"
down_revision = "0010"
branch_labels = None
depends_on = None


def upgrade():
    op.add_column("sweeps", sa.Column("study_json", sa.Text, nullable=True))


def downgrade():
    with op.batch_alter_table("sweeps") as batch:
        batch.drop_column("study_json")
