"""A sweep's summary table: one row per job, the varied parameters and the key results of
every wetting stress; and the aggregate over replicate seeds (mean, std, n, 95 % CI)."""

import csv
import io
import json
import math
from collections import OrderedDict

from ..contract.summary_check import wetting_of

KEYS = ("delta_e", "e_before", "e_after", "k0_before", "k0_after", "sigma_h_before_mpa",
        "sigma_h_after_mpa", "n_particles_before", "n_particles_after",
        "n_breakage_events", "vertical_strain", "k0_eq10_after", "k0_eq10_abs_after",
        "mean_fn_before_kn", "mean_fn_after_kn", "mean_abs_ft_before_kn",
        "mean_abs_ft_after_kn", "coordination_before", "coordination_after")
BREAKAGE_ONLY = ("n_breakage_events",)   # null (not 0) on a lubrication run, as tidy

def t95(df):
    """t(0.975, df) from scipy.stats, the quantile the tidy route uses too."""
    from engine.analysis.replicates import t975

    return float(t975(df))


def job_row(job, summary, varied):
    """`summary`: the job's stored summary (its JSON text, or a dict), or None; read
    through the summary contract, so that a malformed one gives nulls, not an error."""
    row = OrderedDict(job_id=job["id"], state=job["state"], error=job.get("error"))
    for p in varied:
        row[p] = job["params"].get(p)
    if summary:
        for w in wetting_of(summary)[0]:
            tag = f"{w['sigma_v_mpa']:g}MPa"
            lubrication = w.get("kind") == "lubrication"
            for k in KEYS:
                row[f"{k}@{tag}"] = None if lubrication and k in BREAKAGE_ONLY else \
                    _finite(w.get(k))
            row[f"fractal_B@{tag}"] = (None if lubrication else
                                       _finite((w.get("fractal_after") or {}).get("B")))
            fit = w.get("fabric_fit_after") or {}
            for k in ("a_kn", "b_kn", "c_kn", "c_abs_kn"):
                row[f"{k}@{tag}"] = _finite(fit.get(k))
            row[f"b_over_a@{tag}"] = _ratio(row[f"b_kn@{tag}"], row[f"a_kn@{tag}"])
    return row


def _finite(v):
    """A number as stored; null for anything else (NaN, a string, a table)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return v if math.isfinite(v) else None


def sweep_rows(jobs, varied):
    """One row per job, in the sweep's own order (seq)."""
    return [job_row(j, j["summary_json"], varied) for j in sorted(jobs, key=lambda j: j["seq"])]


def table_sweep_rows(table, varied):
    """sweep_rows from the results table (queue.sweep_table_rows, with the jobs' error),
    not the summaries: the same rows."""
    from ..contract.tidy_columns import PICKED

    out = OrderedDict()
    for r in table:
        row = out.get(r.id)
        if row is None:
            params = json.loads(r.params) if isinstance(r.params, str) else r.params
            params = params if isinstance(params, dict) else {}
            row = out[r.id] = OrderedDict(job_id=r.id, state=r.state, error=r.error)
            for p in varied:
                row[p] = params.get(p)
        if r.k is None or r.sigma_v_mpa is None:
            continue
        m, mask = r._mapping, r.int_mask or 0
        lubrication = r.kind == "lubrication"

        def value(k):
            i = PICKED.index(k)
            return None if m[k] is None else int(m[k]) if mask >> i & 1 else m[k]

        sigma = int(r.sigma_v_mpa) if mask >> len(PICKED) & 1 else r.sigma_v_mpa
        tag = f"{sigma:g}MPa"
        for k in KEYS:
            row[f"{k}@{tag}"] = None if lubrication and k in BREAKAGE_ONLY else value(k)
        row[f"fractal_B@{tag}"] = None if lubrication else value("fractal_B")
        for k in ("a_kn", "b_kn", "c_kn", "c_abs_kn"):
            row[f"{k}@{tag}"] = value(k)
        row[f"b_over_a@{tag}"] = _ratio(row[f"b_kn@{tag}"], row[f"a_kn@{tag}"])
    return list(out.values())


def _ratio(b, a):
    """b / a, null when either is or the quotient is not finite (tidy's b_over_a)."""
    return b / a if a and b is not None and math.isfinite(b / a) else None


def aggregate(rows, over, varied):
    """Fold rows that differ only in `over` (e.g. specimen.seed): mean, std, n, ci95."""
    keep = [p for p in varied if p != over]
    groups = OrderedDict()
    for r in rows:
        groups.setdefault(tuple(_hashable(r.get(p)) for p in keep), []).append(r)
    result_cols = []
    for r in rows:
        for c in r:
            if "@" in c and c not in result_cols:
                result_cols.append(c)
    out = []
    for key, members in groups.items():
        agg = OrderedDict((p, v) for p, v in zip(keep, key))
        agg["n_jobs"] = len(members)
        agg[over] = [m.get(over) for m in members]
        for c in result_cols:
            vals = [m[c] for m in members if isinstance(m.get(c), (int, float))
                    and m.get(c) is not None and math.isfinite(m[c])]
            n = len(vals)
            mean = sum(vals) / n if n else None
            std = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1)) if n > 1 else None
            half = t95(n - 1) * std / math.sqrt(n) if n > 1 else None
            agg[f"{c}:mean"] = mean
            agg[f"{c}:std"] = std
            agg[f"{c}:n"] = n
            agg[f"{c}:ci95_low"] = None if half is None else mean - half
            agg[f"{c}:ci95_high"] = None if half is None else mean + half
        out.append(agg)
    return out


def _hashable(v):
    return tuple(v) if isinstance(v, list) else v


def to_csv(rows):
    cols = []
    for r in rows:
        for c in r:
            if c not in cols:
                cols.append(c)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if r.get(c) is None else
                    (";".join(map(str, r[c])) if isinstance(r.get(c), list) else r[c])
                    for c in cols])
    return buf.getvalue()
