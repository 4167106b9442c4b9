"""Tidy sweep results: one row per (job, wetting stress), the varied parameters under
their dotted paths, then the summary's own names (README "Tidy sweep results"), and the
fold over replicates (engine.replicates: mean, std, n, 95 % CI with scipy's t quantile).
"""

import csv
import io
import json

from engine.replicates import aggregate as fold

METRICS = ("delta_e", "e_before", "e_after", "vertical_strain", "k0_before", "k0_after",
           "k0_eq10_after", "sigma_h_before_mpa", "sigma_h_after_mpa", "n_particles_before",
           "n_particles_after", "n_breakage_events", "fractal_B", "fractal_r2", "a_kn",
           "b_kn", "c_kn")
BREAKAGE_ONLY = ("n_breakage_events", "fractal_B", "fractal_r2")
FLAGS = ("converged", "n_warnings")
COLUMNS = ("job_id", "state", "sigma_v_mpa") + METRICS + FLAGS  # + varied, after state
NUMERIC = METRICS + ("n_warnings",)
REPLICATE = "specimen.seed"  # the replicate axis of the trend figures, when varied


# what the database picks from each wetting entry (queue.sweep_result_rows), in order
FIELDS = {"sigma_v_mpa": "sigma_v_mpa", "kind": "kind", "converged": "converged",
          **{m: m for m in METRICS if m not in ("fractal_B", "fractal_r2", "a_kn", "b_kn",
                                                 "c_kn")},
          "fractal_B": "fractal_after.B", "fractal_r2": "fractal_after.r2",
          "a_kn": "fabric_fit_after.a_kn", "b_kn": "fabric_fit_after.b_kn",
          "c_kn": "fabric_fit_after.c_kn"}
PATHS = tuple(FIELDS.values())


def read(conn, sweep_id, varied, compression=False):
    """(lean job rows, tidy rows) of a sweep."""
    from . import queue

    lean = queue.sweep_result_rows(conn, sweep_id, PATHS, compression=compression)
    return lean, rows(lean, varied)


def rows(lean, varied):
    """Tidy rows of lean rows (queue.sweep_result_rows), in the sweep's order. A job
    without results (queued, running, failed) has one row with null metrics;
    breakage-only metrics are null on a lubrication run."""
    names = list(FIELDS)
    # one parse of every entry's values at once (C speed), not one per row
    parsed = iter(json.loads("[" + ",".join(j["vals"] for j in lean if j.get("vals")) + "]"))
    out = []
    for j in lean:
        params = j.get("params") or {}
        r = {"job_id": j["id"], "state": j["state"]}
        for p in varied:
            r[p] = params.get(p)
        vals = j.get("vals")
        w = dict(zip(names, next(parsed))) if vals else {}
        r["sigma_v_mpa"] = w.get("sigma_v_mpa")
        for m in METRICS:
            r[m] = w.get(m)
        if w.get("kind") == "lubrication":
            for m in BREAKAGE_ONLY:
                r[m] = None
        c = w.get("converged")
        r["converged"] = None if c is None else bool(c)
        r["n_warnings"] = j.get("n_warnings") if vals else None
        out.append(r)
    return out


def aggregate(tidy, over, varied):
    """One row per (the other varied parameters, sigma_v_mpa): n_jobs and for each
    numeric metric m_mean, m_std, m_n, m_ci95_low, m_ci95_high."""
    return fold(tidy, over, list(varied), NUMERIC)


def to_csv(rows_, columns=None):
    cols = list(columns or [])
    for r in rows_:
        for c in r:
            if c not in cols:
                cols.append(c)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows_:
        w.writerow([_cell(r.get(c)) for c in cols])
    return buf.getvalue()


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, list):
        return ";".join(map(str, v))
    if isinstance(v, float):
        return repr(v)
    return v
