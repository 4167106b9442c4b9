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


def wetting_row(w):
    """The summary's names of one wetting entry; breakage-only metrics are None on a
    lubrication run, the fractal fit is None where no grain broke."""
    frac = w.get("fractal_after") or {}
    fit = w.get("fabric_fit_after") or {}
    row = {k: w.get(k) for k in METRICS if k in w}
    row.update(fractal_B=frac.get("B"), fractal_r2=frac.get("r2"), a_kn=fit.get("a_kn"),
               b_kn=fit.get("b_kn"), c_kn=fit.get("c_kn"))
    if w.get("kind") == "lubrication":
        for k in BREAKAGE_ONLY:
            row[k] = None
    return row


def rows(jobs, varied):
    """Tidy rows of lean job rows (queue.sweep_result_rows), in the sweep's order. A job
    without results (queued, running, failed) has one row with null metrics."""
    out = []
    for j in jobs:
        head = {"job_id": j["id"], "state": j["state"]}
        params = j.get("params") or {}
        for p in varied:
            head[p] = params.get(p)
        wetting = j.get("wetting")
        if isinstance(wetting, str):
            wetting = json.loads(wetting)
        n_warn = j.get("n_warnings")
        if not wetting:
            out.append({**head, "sigma_v_mpa": None, **dict.fromkeys(METRICS),
                        "converged": None, "n_warnings": n_warn})
            continue
        for w in wetting:
            r = {**head, "sigma_v_mpa": w.get("sigma_v_mpa"), **dict.fromkeys(METRICS)}
            r.update(wetting_row(w))
            r["converged"] = w.get("converged")
            r["n_warnings"] = n_warn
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
