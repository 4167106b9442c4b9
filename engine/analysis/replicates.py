"""Replicate statistics of tidy sweep rows (one row per job and wetting stress).

    aggregate(rows, over, params, metrics) -> rows    fold the replicates of `over`

Each output row holds the remaining parameters, `sigma_v_mpa`, `n_jobs`, the folded
parameter's values (a list) and for each metric m: m_mean, m_std (sample, ddof = 1), m_n
(values that are not null), m_ci95_low and m_ci95_high = mean ∓ t(0.975, n−1)·std/√n
with the Student t quantile of scipy (scipy.special.stdtrit). Statistics that need n ≥ 2 are None below.
Vectorised over groups (numpy bincount), so 10,000 jobs fold in well under a second.
"""

import math

import numpy as np

STATS = ("mean", "std", "n", "ci95_low", "ci95_high")


def t975(df):
    """Two-sided 95 % Student t quantile t(0.975, df) (df ≥ 1, array or scalar): scipy's
    inverse t distribution function, what scipy.stats.t.ppf computes, without importing
    scipy.stats (0.9 s against 0.45 s, on a service's first aggregate)."""
    from scipy.special import stdtrit

    return stdtrit(df, 0.975)


def _key(v):
    if isinstance(v, list):
        return tuple(_key(x) for x in v)
    if isinstance(v, dict):
        return tuple(sorted((k, _key(x)) for k, x in v.items()))
    return v


def _number(v):
    if isinstance(v, bool) or v is None:
        return math.nan
    if isinstance(v, (int, float)):
        return float(v)
    return math.nan


def _column(rows, m):
    """The metric as floats, NaN where null (or not a number)."""
    values = [r.get(m) for r in rows]
    try:
        return np.array(values, dtype=float)
    except (TypeError, ValueError):
        return np.array([_number(v) for v in values], dtype=float)


def aggregate(rows, over, params, metrics, x="sigma_v_mpa"):
    """Fold rows that differ only in `over` (e.g. "specimen.seed"). `params` are the
    row's parameter columns (with `over` among them), `metrics` the numeric columns to
    fold; rows without an `x` value (a job with no results) are left out. Groups keep
    the order of their first row."""
    keep = [p for p in params if p != over]
    index, firsts, members, present, of_row = {}, [], [], [], []
    for r in rows:
        if r.get(x) is None:
            continue
        key = tuple(_key(r.get(p)) for p in keep) + (r.get(x),)
        g = index.get(key)
        if g is None:
            g = index[key] = len(firsts)
            firsts.append(r)
            members.append([])
        members[g].append(r)
        present.append(r)
        of_row.append(g)
    groups = np.array(of_row, dtype=np.int64)
    ng = len(firsts)
    out = []
    for g, first in enumerate(firsts):
        agg = {p: first.get(p) for p in keep}
        agg[x] = first.get(x)
        agg["n_jobs"] = len(members[g])
        agg[over] = [m.get(over) for m in members[g]]
        if "converged" in first:
            flags = [m.get("converged") for m in members[g] if m.get("converged") is not None]
            agg["converged"] = all(flags) if flags else None
        out.append(agg)
    if not ng:
        return out
    for m in metrics:
        v = _column(present, m)
        ok = np.isfinite(v)
        n = np.bincount(groups[ok], minlength=ng)
        s = np.bincount(groups[ok], weights=v[ok], minlength=ng)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = s / n
            dev = v - mean[groups]
            ss = np.bincount(groups[ok], weights=dev[ok] ** 2, minlength=ng)
            std = np.sqrt(ss / (n - 1))
            half = t975(np.maximum(n - 1, 1)) * std / np.sqrt(n)
        for g, agg in enumerate(out):
            k = int(n[g])
            agg[f"{m}_mean"] = float(mean[g]) if k else None
            agg[f"{m}_std"] = float(std[g]) if k > 1 else None
            agg[f"{m}_n"] = k
            agg[f"{m}_ci95_low"] = float(mean[g] - half[g]) if k > 1 else None
            agg[f"{m}_ci95_high"] = float(mean[g] + half[g]) if k > 1 else None
    return out
