"""The results table's later tidy columns (c_abs_kn, k0_eq10_abs_after, the mean Fn and
|Ft|, the coordination numbers), backfilled here from the stored summaries with the row
builder a finish uses, int_mask with them (its sigma_v_mpa bit moves past them)

Revision ID: 0013
Revises: 0012
"""

import sqlalchemy as sa
from alembic import op

revision = "0013"
down_revision = "0012"
branch_labels = None
depends_on = None

ADDED = ("c_abs_kn", "k0_eq10_abs_after", "mean_fn_before_kn", "mean_fn_after_kn",
         "mean_abs_ft_before_kn", "mean_abs_ft_after_kn", "coordination_before",
         "coordination_after")
BATCH = 500


def upgrade():
    for c in ADDED:
        op.add_column("job_results", sa.Column(c, sa.Float, nullable=True))
    from service.sweeps.result_rows import result_rows

    sets = ", ".join(f'"{c}" = :{c}' for c in (*ADDED, "int_mask"))
    update = sa.text(f"UPDATE job_results SET {sets} WHERE job_id = :job_id AND k = :k")
    conn = op.get_bind()
    last = ""
    while True:
        # every job with rows reads its own summary (a reused result has one too)
        jobs = conn.execute(sa.text(
            "SELECT id, summary_json FROM jobs WHERE summary_json IS NOT NULL AND id > :l "
            "AND id IN (SELECT job_id FROM job_results) ORDER BY id LIMIT :n"),
            {"l": last, "n": BATCH}).fetchall()
        if not jobs:
            break
        rows = [{**{c: r[c] for c in (*ADDED, "int_mask", "k")}, "job_id": j.id}
                for j in jobs for r in result_rows(j.summary_json)]
        if rows:
            conn.execute(update, rows)
        last = jobs[-1].id


def downgrade():
    # the sigma_v_mpa bit back where 0012 has it (after the first 17 metrics)
    conn = op.get_bind()
    n, old = 17, 17 + len(ADDED)
    conn.execute(sa.text(
        "UPDATE job_results SET int_mask = (int_mask % :low) + "
        "CASE WHEN (int_mask / :sig) % 2 = 1 THEN :low ELSE 0 END"),
        {"low": 1 << n, "sig": 1 << old})
    for c in ADDED:
        op.drop_column("job_results", c)
