"""jobs.engine_version holds the engine identity (version + source digest): widen it

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade():
    if op.get_bind().dialect.name == "sqlite":  # SQLite does not enforce VARCHAR lengths
        return
    op.alter_column("jobs", "engine_version", type_=sa.String(80),
                    existing_type=sa.String(32), existing_nullable=False)


def downgrade():
    if op.get_bind().dialect.name == "sqlite":
        return
    op.alter_column("jobs", "engine_version", type_=sa.String(32),
                    existing_type=sa.String(80), existing_nullable=False)
