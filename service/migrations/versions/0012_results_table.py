"""The results table job_results: one typed row per (job, wetting entry of its summary)
with the tidy columns, backfilled here from the stored summaries

Revision ID: 0012
Revises: 0011
"""

import sqlalchemy as sa
from alembic import op

revision = "0012"
down_revision = "0011"
branch_labels = None
depends_on = None

METRICS = ("delta_e", "e_before", "e_after", "vertical_strain", "k0_before", "k0_after",
           "k0_eq10_after", "sigma_h_before_mpa", "sigma_h_after_mpa", "n_particles_before",
           "n_particles_after", "n_breakage_events", "fractal_B", "fractal_r2", "a_kn",
           "b_kn", "c_kn")
BATCH = 500


def upgrade():
    table = op.create_table(
        "job_results",
        sa.Column("job_id", sa.String(32), primary_key=True),
        sa.Column("k", sa.Integer, primary_key=True),
        sa.Column("sigma_v_mpa", sa.Float, nullable=True),
        sa.Column("int_mask", sa.Integer, nullable=False, server_default="0"),
        sa.Column("converged", sa.Boolean, nullable=True),
        sa.Column("kind", sa.Text, nullable=True),
        sa.Column("n_warnings", sa.Integer, nullable=True),
        *(sa.Column(m, sa.Float, nullable=True) for m in METRICS),
    )
    from service.sweeps.result_rows import result_rows

    own = set(table.c.keys())   # the builder's later columns come with 0013
    conn = op.get_bind()
    last = ""
    while True:
        jobs = conn.execute(sa.text(
            "SELECT id, summary_json FROM jobs WHERE summary_json IS NOT NULL AND id > :l "
            "ORDER BY id LIMIT :n"), {"l": last, "n": BATCH}).fetchall()
        if not jobs:
            break
        rows = [{c: v for c, v in r.items() if c in own} | {"job_id": j.id}
                for j in jobs for r in result_rows(j.summary_json)]
        if rows:
            op.bulk_insert(table, rows)
        last = jobs[-1].id


def downgrade():
    op.drop_table("job_results")
