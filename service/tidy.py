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


# what the database picks from each wetting entry (queue.sweep_result_rows), in the
# order of the tidy columns from sigma_v_mpa to converged, then kind
_PATH = {"fractal_B": "fractal_after.B", "fractal_r2": "fractal_after.r2",
         "a_kn": "fabric_fit_after.a_kn", "b_kn": "fabric_fit_after.b_kn",
         "c_kn": "fabric_fit_after.c_kn"}
PATHS = ("sigma_v_mpa", *(_PATH.get(m, m) for m in METRICS), "converged", "kind")
_LUBRICATION_NULL = tuple(METRICS.index(m) + 1 for m in BREAKAGE_ONLY)


def read(conn, sweep_id, varied, compression=False):
    """(lean job rows, tidy rows) of a sweep."""
    from . import queue

    lean = queue.sweep_result_rows(conn, sweep_id, PATHS, compression=compression)
    return lean, rows(lean, varied)


def _all_json(texts):
    """Parse many JSON texts in one call (C speed), not one call each."""
    return json.loads("[" + ",".join(texts) + "]")


def rows(lean, varied):
    """Tidy rows of lean rows (queue.sweep_result_rows), in the sweep's order. A job
    without results (queued, running, failed) has one row with null metrics;
    breakage-only metrics are null on a lubrication run."""
    names = ["job_id", "state", *varied, "sigma_v_mpa", *METRICS, "converged", "n_warnings"]
    empty = [None] * (len(PATHS) - 1)
    params = {}
    texts = {}
    for j in lean:
        p = j.params
        if isinstance(p, str):
            texts.setdefault(j.id, p)
        else:
            params[j.id] = p or {}
    params.update(zip(texts, _all_json(texts.values())))
    vals = iter(_all_json([j.vals for j in lean if j.vals]))
    out = []
    for j in lean:
        pv = params[j.id] or {}
        if j.vals:
            v = next(vals)
            if v[-1] == "lubrication":
                for k in _LUBRICATION_NULL:
                    v[k] = None
            out.append(dict(zip(names, [j.id, j.state, *(pv.get(p) for p in varied),
                                        *v[:-1], j.n_warnings])))
        else:
            out.append(dict(zip(names, [j.id, j.state, *(pv.get(p) for p in varied),
                                        *empty, None])))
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
