"""Tidy sweep results: one row per (job, wetting stress), the varied parameters under
their dotted paths, then the summary's own names (README "Tidy sweep results"), and the
fold over replicates (engine.analysis.replicates: mean, std, n, 95 % CI with scipy's t
quantile).
"""

import csv
import io
import json
import math
from types import SimpleNamespace

from engine.analysis.replicates import aggregate as fold

from ..contract.summary_check import stored

PICKED = ("delta_e", "e_before", "e_after", "vertical_strain", "k0_before", "k0_after",
          "k0_eq10_after", "sigma_h_before_mpa", "sigma_h_after_mpa", "n_particles_before",
          "n_particles_after", "n_breakage_events", "fractal_B", "fractal_r2", "a_kn",
          "b_kn", "c_kn", "c_abs_kn", "k0_eq10_abs_after", "mean_fn_before_kn",
          "mean_fn_after_kn", "mean_abs_ft_before_kn", "mean_abs_ft_after_kn",
          "coordination_before", "coordination_after")
DERIVED = ("b_over_a",)    # b_kn / a_kn of the fit after wetting
METRICS = PICKED + DERIVED
BREAKAGE_ONLY = ("n_breakage_events", "fractal_B", "fractal_r2")
FLAGS = ("converged", "n_warnings")
# + the varied paths after state; kind (lubrication, breakage, none) last
COLUMNS = ("job_id", "state", "sigma_v_mpa") + METRICS + FLAGS + ("kind",)
NUMERIC = METRICS + ("n_warnings",)
REPLICATE = "specimen.seed"  # the replicate axis of the trend figures, when varied


# what the database picks from each wetting entry (queue.sweep_result_rows), in the
# order of the tidy columns from sigma_v_mpa to converged, then kind
_PATH = {"fractal_B": "fractal_after.B", "fractal_r2": "fractal_after.r2",
         "a_kn": "fabric_fit_after.a_kn", "b_kn": "fabric_fit_after.b_kn",
         "c_kn": "fabric_fit_after.c_kn", "c_abs_kn": "fabric_fit_after.c_abs_kn"}
PATHS = ("sigma_v_mpa", *(_PATH.get(m, m) for m in PICKED), "converged", "kind")
_LUBRICATION_NULL = tuple(PICKED.index(m) + 1 for m in BREAKAGE_ONLY)
_A, _B = PICKED.index("a_kn") + 1, PICKED.index("b_kn") + 1


def read(conn, sweep_id, varied, compression=False):
    """(lean job rows, tidy rows) of a sweep."""
    from .. import queue

    lean = queue.sweep_result_rows(conn, sweep_id, PATHS, compression=compression)
    if lean is None:   # a summary the database cannot parse: pick the values here
        lean = lean_rows(queue.sweep_summaries(conn, sweep_id), compression)
    return lean, rows(lean, varied)


def _pick(entry, path):
    for part in path.split("."):
        entry = entry.get(part) if isinstance(entry, dict) else None
    return entry


def lean_rows(jobs, compression=False):
    """What queue.sweep_result_rows gives, from the jobs' summary texts (through the
    summary contract: what it refuses reads as null)."""
    out = []
    for j in jobs:
        s = stored(j.summary_json)
        base = {"id": j.id, "state": j.state, "params": j.params, "seq": j.seq,
                "result_checksum": j.result_checksum,
                "n_warnings": len(s["warnings"]) if s.get("warnings") is not None
                else None}
        if compression:
            base["compression"] = s.get("compression")
        entries = s.get("wetting") or [None]
        for w in entries:
            vals = None if w is None else json.dumps([_pick(w, p) for p in PATHS])
            out.append(SimpleNamespace(**base, vals=vals))
    return out


def _number(v):
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) and \
        math.isfinite(v) else None


def _clean(v):
    """The picked values of one wetting entry with the types of the tidy columns (a
    malformed stored summary gives nulls); None if its sigma_v_mpa is no number."""
    if not isinstance(v, list) or len(v) != len(PATHS) or _number(v[0]) is None:
        return None
    out = [_number(x) for x in v[:-2]]
    out.append(v[-2] if isinstance(v[-2], bool) else None)
    out.append(v[-1] if isinstance(v[-1], str) else None)
    return out


def _all_json(texts):
    """Parse many JSON texts in one call (C speed), not one call each."""
    return json.loads("[" + ",".join(texts) + "]")


def rows(lean, varied):
    """Tidy rows of lean rows (queue.sweep_result_rows), in the sweep's order. A job
    without results (queued, running, failed) has one row with null metrics;
    breakage-only metrics are null on a lubrication run."""
    names = ["job_id", "state", *varied, "sigma_v_mpa", *PICKED, "converged", *DERIVED,
             "n_warnings", "kind"]
    empty = [None] * (len(PATHS) + len(DERIVED) + 1)   # sigma_v_mpa … kind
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
    out, done = [], set()
    for k, j in enumerate(lean):
        pv = params[j.id] if isinstance(params[j.id], dict) else {}
        v = _clean(next(vals)) if j.vals else None
        if v is not None:
            if v[-1] == "lubrication":
                for i in _LUBRICATION_NULL:
                    v[i] = None
            a, b = v[_A], v[_B]
            ratio = b / a if a and b is not None and math.isfinite(b / a) else None
            out.append(_ordered(dict(zip(names, [
                j.id, j.state, *(pv.get(p) for p in varied), *v[:-1], ratio,
                _number(j.n_warnings), v[-1]])), varied))
            done.add(j.id)
        elif j.id not in done and (k + 1 == len(lean) or lean[k + 1].id != j.id):
            # no (usable) wetting entry: one row of nulls for the job
            out.append(_ordered(dict(zip(names, [j.id, j.state,
                                                 *(pv.get(p) for p in varied), *empty])),
                                varied))
    return out


def _ordered(row, varied):
    """A tidy row in the column order: job_id, state, varied, then COLUMNS[2:]."""
    return {c: row[c] for c in ("job_id", "state", *varied, *COLUMNS[2:])}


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
