"""The results table (job_results): written at finish, copied for reused results,
backfilled by migrations 0012 and 0013 (the later columns); the tidy, CSV and aggregate
routes read it and answer the same bytes as the summaries' path (tidy.rows over
queue.sweep_result_rows) did, and so does /summary (table.sweep_rows over the jobs'
summaries). A real sweep (lubrication and breakage × two seeds, two wetting stresses) on
a real worker, SQLite and PostgreSQL."""

import json

import orjson
import pytest
from alembic import command
from alembic.config import Config
from fastapi.responses import JSONResponse
from sqlalchemy import text

from service import queue
from service.db import MIGRATIONS, Database
from service.sweeps import table, tidy
from service_harness import Service, tiny_spec

BASE = tiny_spec(1, wet_at_mpa=[0.1, 0.2])
OVERRIDES = [
    {"label": "lubrication", "protocol": {"wetting": {"kind": "lubrication",
                                                      "friction": 0.3}}},
    {"label": "breakage", "material": {"breakage": {"ref_strength_mpa": 10.0}},
     "protocol": {"wetting": {"kind": "breakage", "ref_strength_mpa": 0.5}}},
]
VARIED = ["override", "specimen.seed"]
ADDED = ("c_abs_kn", "k0_eq10_abs_after", "mean_fn_before_kn", "mean_fn_after_kn",
         "mean_abs_ft_before_kn", "mean_abs_ft_after_kn", "coordination_before",
         "coordination_after")     # migration 0013's columns


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, module_database_url):
    svc = Service(tmp_path_factory.mktemp("results_table"),
                  database_url=module_database_url).start()
    try:
        body = {"name": "t", "base": BASE, "overrides": OVERRIDES,
                "grid": {"specimen.seed": [1, 2]}}
        s = svc.post("/v1/sweeps", body).json()
        svc.start_worker(concurrency=2)
        assert svc.wait_sweep(s["id"], timeout=900)["state"] == "succeeded"
        # the same sweep again: every result reused (its rows copied)
        again = svc.post("/v1/sweeps", {**body, "name": "again"}).json()
        assert svc.wait_sweep(again["id"], timeout=60)["state"] == "succeeded"
        db = Database(module_database_url or
                      f"sqlite:///{svc.data_dir.resolve() / 'wetdem.db'}")
        yield svc, db, [s["id"], again["id"]]
        db.dispose()
    finally:
        svc.stop()


def old_path(db, sweep_id):
    """The tidy rows as the summaries gave them before the results table."""
    with db.read() as conn:
        lean = queue.sweep_result_rows(conn, sweep_id, tidy.PATHS)
        return tidy.rows(lean, VARIED)


def answers(svc, sweep_id):
    out = []
    for route in ("results", "summary"):
        base = f"/v1/sweeps/{sweep_id}/{route}"
        out += [svc.get(base).content, svc.get(base, params={"format": "csv"}).content,
                svc.get(base, params={"aggregate": "specimen.seed"}).content,
                svc.get(base, params={"aggregate": "specimen.seed",
                                      "format": "csv"}).content]
    return out


def expected(db, sweep_id):
    rows = old_path(db, sweep_id)
    agg = tidy.aggregate(rows, "specimen.seed", VARIED)
    cols = ["job_id", "state", *VARIED, *tidy.COLUMNS[2:]]
    with db.read() as conn:
        wide = table.sweep_rows(queue.list_jobs(conn, sweep=sweep_id, limit=10**9), VARIED)
    wagg = table.aggregate(wide, "specimen.seed", VARIED)
    # the tidy route encodes with orjson (the same numbers, another float spelling)
    return [orjson.dumps(rows), tidy.to_csv(rows, cols).encode(),
            orjson.dumps(agg), tidy.to_csv(agg).encode(),
            JSONResponse({"sweep_id": sweep_id, "varied": VARIED, "rows": wide}).body,
            table.to_csv(wide).encode(),
            JSONResponse({"sweep_id": sweep_id, "varied": VARIED, "rows": wagg}).body,
            table.to_csv(wagg).encode()]


def table_count(db, sweep_id):
    with db.read() as conn:
        return conn.execute(text(
            "SELECT COUNT(*) FROM job_results WHERE job_id IN "
            "(SELECT id FROM jobs WHERE sweep_id = :s)"), {"s": sweep_id}).scalar()


def test_the_routes_read_the_table_and_answer_the_same_bytes(sweep):
    svc, db, ids = sweep
    for sid in ids:
        assert table_count(db, sid) == 4 * 2          # a row per (job, stress)
        got, want = answers(svc, sid), expected(db, sid)
        assert got == want
        rows = json.loads(got[0])
        assert len(rows) == 8 and all(isinstance(r["n_particles_before"], int)
                                      for r in rows)
        # the added columns, from the table: each summary's numbers, b_over_a derived
        for r in rows:
            assert list(r)[-3:] == ["converged", "n_warnings", "kind"]
            assert r["kind"] == ("breakage" if r["override"] == "breakage"
                                 else "lubrication")
            for c in ADDED:
                assert r[c] is None or isinstance(r[c], float), (c, r[c])
            a, b = r["a_kn"], r["b_kn"]
            assert r["b_over_a"] == (b / a if a and b is not None else None)
        for c in ADDED:     # each filled on some row
            assert any(isinstance(r[c], float) for r in rows), c
        assert any(r["b_over_a"] is not None for r in rows)
        assert max(r["coordination_after"] or 0 for r in rows) > 1


def test_the_routes_use_the_table_not_the_summaries(sweep):
    svc, db, ids = sweep
    with db.write() as conn:
        conn.execute(text("UPDATE job_results SET delta_e = 12.5 WHERE job_id IN "
                          "(SELECT id FROM jobs WHERE sweep_id = :s) AND k = 0"),
                     {"s": ids[1]})
    try:
        rows = svc.get(f"/v1/sweeps/{ids[1]}/results").json()
        assert [r["delta_e"] for r in rows[::2]] == [12.5] * 4
    finally:
        with db.write() as conn:    # the migration's backfill restores the rows
            conn.execute(text("DELETE FROM job_results"))


def downgrade(db, revision):
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", db.url.replace("%", "%%"))
    with db.engine.connect() as conn:
        conn.info["immediate"] = db.is_sqlite   # the write lock up front (service.db)
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, revision)
        conn.commit()
        conn.info["immediate"] = False


def test_the_migration_backfills_the_table_from_the_summaries(sweep):
    svc, db, ids = sweep
    downgrade(db, "0011")
    with db.read() as conn:
        assert "job_results" not in conn.dialect.get_table_names(conn)
    db.upgrade()        # as the service starts: to the head, 0012 backfilling
    for sid in ids:
        assert table_count(db, sid) == 8
        assert answers(svc, sid) == expected(db, sid)


def test_migration_0013_backfills_the_added_columns(sweep):
    svc, db, ids = sweep
    downgrade(db, "0012")       # the table as 0012 made it: the first 17 metrics
    with db.read() as conn:
        cols = {c["name"] for c in conn.dialect.get_columns(conn, "job_results")}
        assert not cols & set(ADDED) and "delta_e" in cols
        masks = {m for (m,) in conn.execute(text("SELECT int_mask FROM job_results"))}
    assert masks and all(m < 1 << 18 for m in masks)      # 0012's bits
    db.upgrade()        # 0013 fills the columns from the summaries, 0014 after it
    with db.read() as conn:
        n = conn.execute(text("SELECT COUNT(*) FROM job_results WHERE coordination_after "
                              "IS NULL OR c_abs_kn IS NULL")).scalar()
    assert n == 0
    for sid in ids:
        assert table_count(db, sid) == 8
        assert answers(svc, sid) == expected(db, sid)
