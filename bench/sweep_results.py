"""Sweep results at scale: a 10,000-job sweep of stored summaries (synthetic, of the
size and shape the engine writes, ~8–9 KB each), inserted through service.queue; the
time of GET /v1/sweeps/{id}/results, of ?aggregate=specimen.seed and of rendering the
trend figures (first request, nothing cached), and the memory of the service process.

    python bench/sweep_results.py [--jobs 10000] [--backends sqlite postgresql]

Targets (issue 9): tidy and aggregate < 2 s, the trend figures < 10 s on this machine.
A real uvicorn server on 127.0.0.1 with a temporary data directory (SQLite in it, or a
fresh database on the PostgreSQL server at WETDEM_TEST_POSTGRES_URL).
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from sqlalchemy import text  # noqa: E402

from service_harness import Service  # noqa: E402

STRESSES = (0.4, 0.8, 1.2)


def synthetic_summary(rng, mu, strength):
    """A summary of the engine's shape: 40 ramp levels, three wetting stresses with
    every key, fractal points, quasi-static stages."""
    n = 40
    sv = np.round(np.linspace(0.05, 1.25, n), 3)
    e = 0.30 - 0.05 * sv + rng.normal(0, 0.002, n)
    comp = {"sigma_v_mpa": sv.tolist(), "sigma_h_mpa": (0.5 * sv).tolist(), "e": e.tolist(),
            "coordination": (3.5 + rng.random(n)).tolist(), "k0": (0.5 + 0.1 * rng.random(n))
            .tolist(), "n_particles": [90] * n, "breakage_events": [0] * n}
    wetting = []
    for s in STRESSES:
        de = -0.01 * s * mu / strength + rng.normal(0, 0.002)
        eb = 0.30 - 0.05 * s
        nb, na = 90, 90 + 7 * int(rng.integers(0, 6))
        wetting.append({
            "sigma_v_mpa": s, "kind": "breakage", "e_before": eb, "e_after": eb + de,
            "delta_e": de, "sigma_h_before_mpa": 0.5 * s, "sigma_h_after_mpa": 0.6 * s,
            "k0_before": 0.5 + 0.05 * rng.random(), "k0_after": 0.6 + 0.05 * rng.random(),
            "n_particles_before": nb, "n_particles_after": na, "n_breakage_events": (na - nb) // 7,
            "mean_fn_before_kn": rng.random(), "mean_fn_after_kn": rng.random(),
            "mean_abs_ft_before_kn": rng.random(), "mean_abs_ft_after_kn": rng.random(),
            "fabric_fit_after": {"a_kn": rng.random(), "b_kn": rng.random(),
                                 "c_kn": rng.random()},
            "fabric_fit_before": {"a_kn": rng.random(), "b_kn": rng.random(),
                                  "c_kn": rng.random()},
            "k0_eq10_after": 0.9 + 0.05 * rng.random(), "k0_eq10_before": 0.9,
            "fractal_after": ({"A": rng.random(), "B": 1.5 + 0.3 * rng.random(),
                               "r2": 0.9 + 0.1 * rng.random(), "cutoff_mm": 2.0,
                               "points": rng.random((8, 2)).tolist()} if na > nb else None),
            "vertical_strain": -de / (1 + eb), "solid_area_lost_fraction": 0.01 * rng.random(),
            "coordination_before": 3.9, "coordination_after": 3.7, "breakage_rounds": 3,
            "converged": bool(rng.random() > 0.02), "steps": int(rng.integers(1e4, 1e5))})
    stages = {k: {"max_kinetic_to_elastic": rng.random(), "max_inertial_number": rng.random()}
              for k in ["compression"] + [f"wetting_{s:.3f}MPa" for s in STRESSES]}
    return {"spec_hash": "0" * 64, "compression": comp, "wetting": wetting,
            "quasi_static": {"max_kinetic_to_elastic": 1.0, "max_inertial_number": 0.01,
                             "stages": stages},
            "warnings": ["synthetic"] if rng.random() < 0.05 else [],
            "timing": {"wall_seconds": 100 * rng.random(), "steps": 200000}}


def populate(url, n_jobs):
    """A sweep over material.friction × wet strength × specimen.seed with n_jobs
    succeeded jobs, inserted through queue.enqueue; returns (sweep id, mean summary KB)."""
    from service import queue
    from service.db import Database
    from service.queue import results_table
    from service.sweeps.result_rows import result_rows

    rng = np.random.default_rng(1)
    mus = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1]
    strengths = [0.5, 1.0, 2.0, 4.0, 8.0]
    n_seeds = max(n_jobs // (len(mus) * len(strengths)), 1)
    params = [{"material.friction": m, "protocol.wetting.ref_strength_mpa": s,
               "specimen.seed": k} for m in mus for s in strengths
              for k in range(1, n_seeds + 1)][:n_jobs]
    db = Database(url)
    sid = queue.new_id("s")
    varied = ["material.friction", "protocol.wetting.ref_strength_mpa", "specimen.seed"]
    with db.write() as conn:
        conn.execute(text(
            "INSERT INTO sweeps (id, name, body_json, varied, n_jobs, cancelled, created_at) "
            "VALUES (:id, 'bench', '{}', :v, :n, :c, :t)"),
            {"id": sid, "v": json.dumps(varied), "n": len(params), "c": False,
             "t": time.time()})
        rows = queue.enqueue(conn, [{"spec_hash": f"{i:064x}", "spec_json": "{}",
                                     "params": p} for i, p in enumerate(params)],
                             actor="bench", sweep_id=sid)
        sizes, updates = [], []
        for r, p in zip(rows, params):
            s = json.dumps(synthetic_summary(rng, p["material.friction"],
                                             p["protocol.wetting.ref_strength_mpa"]))
            sizes.append(len(s))
            updates.append({"id": r["id"], "s": s, "c": f"{r['id']:0>64}"})
        conn.execute(text("UPDATE jobs SET state = 'succeeded', progress = 1.0, "
                          "summary_json = :s, result_checksum = :c, finished_at = 0 "
                          "WHERE id = :id"), updates)
        # as a finish writes them: the rows of the results table the tidy routes read
        cols = results_table.COLUMNS
        quoted = ", ".join(f'"{c}"' for c in cols)
        conn.execute(text(f"INSERT INTO job_results ({quoted}) "
                          f"VALUES ({', '.join(':' + c for c in cols)})"),
                     [{**dict.fromkeys(cols), **r, "job_id": u["id"]}
                      for u in updates for r in result_rows(u["s"])])
    db.dispose()
    return sid, float(np.mean(sizes)) / 1e3


def rss_mb(pid):
    """(current, peak) resident memory of a process [MB], from /proc."""
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        k, _, v = line.partition(":")
        fields[k] = v.strip()
    return (int(fields["VmRSS"].split()[0]) / 1024, int(fields["VmHWM"].split()[0]) / 1024)


def timed(svc, path, **kw):
    t0 = time.perf_counter()
    r = svc.get(path, timeout=300, **kw)
    dt = time.perf_counter() - t0
    r.raise_for_status()
    return dt, r


def bench(tmp, database_url, backend, n_jobs):
    svc = Service(tmp, database_url=database_url).start()
    try:
        url = database_url or f"sqlite:///{Path(tmp, 'wetdem.db').resolve()}"
        t0 = time.perf_counter()
        sid, kb = populate(url, n_jobs)
        print(f"\n{backend}: {n_jobs} jobs stored in {time.perf_counter() - t0:.1f} s "
              f"(summary {kb:.1f} KB each, {kb * n_jobs / 1e3:.0f} MB in all)")
        base = f"/v1/sweeps/{sid}"
        print(f"  service memory before: {rss_mb(svc.server.pid)[0]:.0f} MB")
        dt, r = timed(svc, f"{base}/results")
        print(f"  GET /results                         {dt:6.2f} s  {len(r.json())} rows, "
              f"{len(r.content) / 1e6:.1f} MB  (target < 2 s)")
        dt, r = timed(svc, f"{base}/results", params={"format": "csv"})
        print(f"  GET /results?format=csv              {dt:6.2f} s  "
              f"{len(r.content) / 1e6:.1f} MB")
        dt, r = timed(svc, f"{base}/results", params={"aggregate": "specimen.seed"})
        print(f"  GET /results?aggregate=specimen.seed {dt:6.2f} s  {len(r.json())} rows "
              f"(target < 2 s)")
        dt, r = timed(svc, f"{base}/plots")
        names = [n for n in r.json()["plots"] if n.startswith("trend_")]
        print(f"  GET /plots (names; reads the rows)   {dt:6.2f} s")
        total = 0.0
        for n in names:
            dt, r = timed(svc, f"{base}/plots/{n}.png")
            total += dt
            print(f"  GET /plots/{n + '.png':<31}{dt:6.2f} s  {len(r.content) / 1e3:.0f} KB")
        print(f"  trend figures, all {len(names)}:            {total:6.2f} s  (target < 10 s)")
        now, peak = rss_mb(svc.server.pid)
        print(f"  service memory after: {now:.0f} MB (peak {peak:.0f} MB)")
    finally:
        svc.stop()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=10_000)
    ap.add_argument("--backends", nargs="+", default=["sqlite"],
                    choices=["sqlite", "postgresql"])
    args = ap.parse_args()
    for backend in args.backends:
        with tempfile.TemporaryDirectory() as tmp:
            if backend == "sqlite":
                bench(tmp, None, "SQLite", args.jobs)
            else:
                from conftest import postgres_database

                with postgres_database() as url:
                    bench(tmp, url, "PostgreSQL", args.jobs)


if __name__ == "__main__":
    main()
