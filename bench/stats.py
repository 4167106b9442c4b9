"""Comparison statistics of the paper's verdicts and the convergence campaigns.

    prediction_interval(values)          where ONE new specimen falls: mean ± t·s·√(1+1/n)
    single_value_verdict(values, paper)  consistent with one specimen / outside the spread
    single_value_p(values, paper)        its two-sided p-value (t with n − 1 dof)
    single_value_family(items)           several of those, Holm-adjusted across them
    direction_verdict(values, sign)      reproduced / not reproduced / inconclusive at n = k
    equivalence(diffs, margin)           paired equivalence against a declared margin (TOST)
    holm(p), benjamini_hochberg(p)       adjusted p-values across a table
    fabric_harmonics(nx, ny)             a2, a4 of the contact-orientation distribution
    bootstrap_harmonics(nx, ny, seed)    their percentile CIs, resampling contacts
    histogram_distance(theta), isotropic_histogram_distance(n)   the old measure and its bias

Conventions. A paired effect is the mean of per-seed differences; its CI is Student's t
with n − 1 degrees of freedom (scipy.stats). Equivalence: the 90 % CI of the paired mean
inside (−M, M) is "equivalent" (two one-sided t tests at 5 %, TOST); the 90 % CI wholly
outside [−M, M] is "different" (|δ| > M at 5 % one-sided); anything else "inconclusive".
Contact angles are folded to [0, π) as engine.analysis.fabric does, so the distribution
is π-periodic and its harmonics are e^{2iθ}, e^{4iθ}: for f(θ) = (1/π)(1 + a2·cos 2(θ − θ2)
+ a4·cos 4(θ − θ4)), ⟨e^{2kiθ}⟩ = (a_{2k}/2)·e^{2kiθ_{2k}}, so a2 = 2|⟨e^{2iθ}⟩|.
"""

import math

import numpy as np

CONSISTENT, OUTSIDE = "consistent with one specimen", "outside wetdem's spread"
EQUIVALENT, DIFFERENT, INCONCLUSIVE = "equivalent", "different", "inconclusive"


def _finite(values):
    return np.asarray([v for v in values if v is not None and math.isfinite(v)], float)


def _t(q, dof):
    from scipy import stats

    return float(stats.t.ppf(q, dof))


def mean_ci(values, level=0.95):
    """(mean, CI half-width, n) of the finite values; the half-width by Student's t."""
    x = _finite(values)
    if x.size == 0:
        return float("nan"), float("nan"), 0
    if x.size == 1:
        return float(x[0]), float("nan"), 1
    half = _t(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half), int(x.size)


# ------------------------------------------------------------ one paper value


def prediction_interval(values, level=0.95):
    """(low, high, mean, n): the interval that holds ONE new specimen's value with
    probability `level` if the seeds' values are normal: mean ± t(n−1)·s·√(1 + 1/n)."""
    x = _finite(values)
    n = x.size
    if n < 2:
        return float("nan"), float("nan"), float(x.mean()) if n else float("nan"), n
    half = _t(0.5 + level / 2, n - 1) * x.std(ddof=1) * math.sqrt(1 + 1 / n)
    m = float(x.mean())
    return m - half, m + half, m, n


def single_value_verdict(values, paper, what="value"):
    """A single specimen of the paper against wetdem's seeds: (verdict, evidence)."""
    lo, hi, m, n = prediction_interval(values)
    if n < 2:
        return INCONCLUSIVE, f"{what}: too few seeds"
    v = CONSISTENT if lo <= paper <= hi else OUTSIDE
    return v, (f"{what} = {m:.4g}, 95 % prediction interval [{lo:.4g}, {hi:.4g}] "
               f"(n = {n}) against the paper's {paper:g}")


def single_value_p(values, paper):
    """(t, p): t = (paper − mean)/(s·√(1 + 1/n)), p its two-sided p-value with n − 1
    degrees of freedom — p < 0.05 exactly when the paper's value is outside the 95 %
    prediction interval. NaN with fewer than two seeds or no spread."""
    from scipy import stats

    x = _finite(values)
    n = x.size
    if n < 2:
        return float("nan"), float("nan")
    if x.std(ddof=1) == 0:  # every seed alike: consistent only if equal to the paper's
        return (0.0, 1.0) if paper == x[0] else (math.copysign(math.inf, paper - x[0]), 0.0)
    t = (paper - x.mean()) / (x.std(ddof=1) * math.sqrt(1 + 1 / n))
    return float(t), float(2.0 * stats.t.sf(abs(t), n - 1))


def single_value_family(items, alpha=0.05):
    """Several single paper values at once: items = [(values, paper), ...]. Returns one
    dict per item — mean, low, high (95 % prediction interval), n, t, p, p_holm (Holm
    across the items) and verdict: OUTSIDE where p_holm < alpha, CONSISTENT where not,
    INCONCLUSIVE with fewer than two seeds."""
    rows = []
    for values, paper in items:
        lo, hi, m, n = prediction_interval(values)
        t, p = single_value_p(values, paper)
        rows.append({"mean": m, "low": lo, "high": hi, "n": n, "t": t, "p": p,
                     "paper": paper})
    for row, q in zip(rows, holm([r["p"] for r in rows])):
        row["p_holm"] = float(q)
        row["verdict"] = (INCONCLUSIVE if not math.isfinite(q) else
                          OUTSIDE if q < alpha else CONSISTENT)
    return rows


# ------------------------------------------------------------ signs and effects


def t_test(values):
    """(mean, 95 % CI half-width, n, two-sided p of mean = 0) (scipy.stats.ttest_1samp)."""
    from scipy import stats

    x = _finite(values)
    m, h, n = mean_ci(x)
    if n < 2:
        return m, h, n, float("nan")
    if np.all(x == x[0]):
        return m, h, n, 0.0 if x[0] != 0 else 1.0
    return m, h, n, float(stats.ttest_1samp(x, 0.0).pvalue)


def direction_verdict(values, sign, what="effect"):
    """Claim: the mean has the sign `sign` (+1/−1). Decided by the 95 % CI alone:
    "inconclusive at n = k" whenever it crosses 0, whatever the seeds' signs."""
    m, h, n, _ = t_test(values)
    if n < 2:
        return f"inconclusive at n = {n}", f"{what}: too few seeds"
    k = int(np.sum(_finite(values) * sign > 0))
    if m - h > 0 or m + h < 0:
        v = "reproduced" if (m > 0) == (sign > 0) else "not reproduced"
    else:
        v = f"inconclusive at n = {n}"
    rel = ">" if sign > 0 else "<"
    return v, f"{what} = {m:+.4g} ± {h:.2g} ({k} of {n} seeds {rel} 0)"


def equivalence(diffs, margin, alpha=0.05):
    """Paired equivalence of per-seed differences against the margin M > 0.

    Returns a dict: mean, low, high (the 1 − 2α = 90 % CI), n, p_equivalent (TOST: the
    larger of the two one-sided p-values of δ ≤ −M and δ ≥ M), p_different (one-sided
    p-value of |δ| ≤ M against |δ| > M, on the side of the estimate) and verdict:
    "equivalent" (CI inside (−M, M)), "different" (CI wholly beyond ±M), else
    "inconclusive"."""
    from scipy import stats

    if not margin > 0:
        raise ValueError(f"the margin must be positive, got {margin!r}")
    x = _finite(diffs)
    n = x.size
    out = {"n": n, "margin": float(margin), "mean": float(x.mean()) if n else float("nan")}
    if n < 2:
        return {**out, "low": float("nan"), "high": float("nan"), "p_equivalent": 1.0,
                "p_different": 1.0, "verdict": INCONCLUSIVE}
    m, se, dof = float(x.mean()), float(x.std(ddof=1) / math.sqrt(n)), n - 1
    half = _t(1 - alpha, dof) * se
    if se == 0:  # identical differences: the CI is a point
        p_eq = 0.0 if abs(m) < margin else 1.0
        p_diff = 0.0 if abs(m) > margin else 1.0
    else:
        p_eq = float(max(stats.t.sf((m + margin) / se, dof),
                         stats.t.cdf((m - margin) / se, dof)))
        p_diff = float(min(stats.t.sf((m - margin) / se, dof),
                           stats.t.cdf((m + margin) / se, dof)))
    lo, hi = m - half, m + half
    if -margin < lo and hi < margin:
        v = EQUIVALENT
    elif lo > margin or hi < -margin:
        v = DIFFERENT
    else:
        v = INCONCLUSIVE
    return {**out, "low": lo, "high": hi, "p_equivalent": p_eq, "p_different": p_diff,
            "verdict": v}


def holm(pvalues):
    """Holm's step-down adjusted p-values (same order as given; NaN stays NaN)."""
    p = np.asarray(pvalues, float)
    ok = np.isfinite(p)
    q = p[ok]
    m = q.size
    order = np.argsort(q, kind="stable")
    adj = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * q[i]))
        adj[i] = running
    out = np.full(p.shape, np.nan)
    out[ok] = adj
    return out


def benjamini_hochberg(pvalues):
    """Benjamini–Hochberg adjusted p-values (scipy.stats.false_discovery_control)."""
    from scipy import stats

    p = np.asarray(pvalues, float)
    ok = np.isfinite(p)
    out = np.full(p.shape, np.nan)
    if ok.any():
        out[ok] = stats.false_discovery_control(p[ok], method="bh")
    return out


# ------------------------------------------------------------ fabric


def _angles(nx, ny):
    th = np.mod(np.arctan2(np.asarray(ny, float), np.asarray(nx, float)), np.pi)
    return np.where(th >= np.pi, 0.0, th)


def _harmonics_of(z2_sum, z4_sum, n):
    """The measures from Σe^{2iθ}, Σe^{4iθ} over n contacts (arrays broadcast)."""
    out = {}
    for k, s in ((2, z2_sum), (4, z4_sum)):
        mean = s / n
        # |Σ|² − n over n(n − 1): unbiased for |E e^{ikθ}|² (the i ≠ j terms of |Σ|²)
        sq = (np.abs(s) ** 2 - n) / (n * (n - 1.0)) if n > 1 else np.abs(s) * np.nan
        out[f"a{k}"] = 2.0 * np.abs(mean)
        out[f"a{k}_sq_unbiased"] = 4.0 * sq
        out[f"a{k}_debiased"] = 2.0 * np.sqrt(np.maximum(sq, 0.0))
        out[f"theta{k}_deg"] = np.degrees(np.angle(mean) / k) % (180.0 / (k / 2))
        out[f"cos{k}"], out[f"sin{k}"] = mean.real, mean.imag
    return out


def fabric_harmonics(nx, ny, fn=None):
    """The second and fourth harmonics of the contact-orientation distribution of the
    unit normals (nx, ny) (contacts with fn > 0 if fn is given): n, a2, a4 (2|⟨e^{ikθ}⟩|,
    biased upward for few contacts: E a2 ≈ √(π/n) when isotropic), a2_sq_unbiased,
    a4_sq_unbiased (unbiased estimates of a2², a4²), a2_debiased = 2·√max(0, ·/4),
    theta2_deg (the preferred direction, 90 = vertical), theta4_deg, and the mean
    cos/sin components."""
    nx, ny = np.asarray(nx, float), np.asarray(ny, float)
    if fn is not None:
        keep = np.asarray(fn, float) > 0
        nx, ny = nx[keep], ny[keep]
    th = _angles(nx, ny)
    n = th.size
    if n == 0:
        return {"n": 0}
    out = _harmonics_of(np.exp(2j * th).sum(), np.exp(4j * th).sum(), n)
    return {"n": int(n), **{k: float(v) for k, v in out.items()}}


def bootstrap_harmonics(nx, ny, fn=None, n_boot=2000, seed=0, level=0.95, chunk=250):
    """Percentile bootstrap CIs (contacts resampled with replacement, numpy's PCG64 seeded
    with `seed`) of a2, a4, a2_sq_unbiased, a4_sq_unbiased: {name: (low, high)}. Contacts
    of one specimen are not independent, so these CIs are the sampling spread of one
    state's contacts, not the spread between specimens (that is the seeds')."""
    nx, ny = np.asarray(nx, float), np.asarray(ny, float)
    if fn is not None:
        keep = np.asarray(fn, float) > 0
        nx, ny = nx[keep], ny[keep]
    th = _angles(nx, ny)
    n = th.size
    if n < 2:
        return {}
    z2, z4 = np.exp(2j * th), np.exp(4j * th)
    rng = np.random.default_rng(seed)
    parts = []
    for start in range(0, n_boot, chunk):
        idx = rng.integers(0, n, size=(min(chunk, n_boot - start), n))
        parts.append(_harmonics_of(z2[idx].sum(axis=1), z4[idx].sum(axis=1), n))
    q = [50 * (1 - level), 50 * (1 + level)]
    out = {}
    for name in ("a2", "a4", "a2_sq_unbiased", "a4_sq_unbiased"):
        v = np.concatenate([p[name] for p in parts])
        lo, hi = np.percentile(v, q)
        out[name] = (float(lo), float(hi))
    return out


def histogram_distance(theta, nbins=18):
    """The old anisotropy statistic: ½ Σ_k |p_k − 1/K| of the K-bin histogram of the
    angles θ [rad] in [0, π) (0 = isotropic)."""
    th = np.asarray(theta, float)
    k = np.clip(np.floor(th / (np.pi / nbins)).astype(np.int64), 0, nbins - 1)
    p = np.bincount(k, minlength=nbins) / max(th.size, 1)
    return float(0.5 * np.abs(p - 1.0 / nbins).sum())


def isotropic_histogram_distance(n, nbins=18):
    """E[histogram_distance] of n isotropic contacts, exactly: each bin count is
    Binomial(n, 1/K), whose mean absolute deviation is de Moivre's
    2ν·C(n, ν)·p^ν·q^(n−ν+1), ν = ⌊np⌋ + 1; so E = ½·K·MAD/n. Its large-n limit is
    ½·√(2/π)·√((K − 1)/n): the statistic of a perfectly isotropic fabric shrinks only
    as 1/√n, so fabrics of different contact counts cannot be compared by it."""
    p = 1.0 / nbins
    nu = math.floor(n * p) + 1
    log_c = math.lgamma(n + 1) - math.lgamma(nu + 1) - math.lgamma(n - nu + 1)
    mad = 2 * nu * math.exp(log_c + nu * math.log(p) + (n - nu + 1) * math.log(1 - p))
    return 0.5 * nbins * mad / n
