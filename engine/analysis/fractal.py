"""Grain-number fractal fit, eq. (11) (docs/model.md §6)."""

import numpy as np

from .gsd import size_groups

__all__ = ["fractal_fit"]


def fractal_fit(r, cutoff_mm=0.5, rel_tol=1e-6):
    """Fit eq. (11) N(d ≥ D) = A·D^(−B), D [mm], to the disks of radii r [m].

    This is the "d ≥ D" variant (docs/model.md §6; the strict N(d > D) of the paper's
    printed eq. (11) would drop the largest size and shift B). N_k = #{d ≥ D_k} is
    evaluated at each DISTINCT diameter D_k ≥ cutoff_mm (diameters equal within relative
    rel_tol are one size; the cutoff test is D_k ≥ cutoff_mm·(1 − rel_tol)), and
    log10 N_k = log10 A − B log10 D_k is fitted by ordinary least squares, one point per
    size. Count-based. Returns {"A" [-], "B" [-], "r2" [-], "cutoff_mm", "points":
    [[D_mm, N_k], ...]}; A, B, r2 are NaN with fewer than 2 points."""
    _d, g, dk = size_groups(r, rel_tol)
    count = np.bincount(g, minlength=dk.size)
    n_ge = np.cumsum(count[::-1])[::-1]  # N(d ≥ D_k), all sizes
    keep = dk >= cutoff_mm * (1.0 - rel_tol)
    dk, n_ge = dk[keep], n_ge[keep]
    points = [[float(D), int(N)] for D, N in zip(dk, n_ge)]
    out = {"A": float("nan"), "B": float("nan"), "r2": float("nan"),
           "cutoff_mm": float(cutoff_mm), "points": points}
    if dk.size < 2:
        return out
    lx, ly = np.log10(dk), np.log10(n_ge.astype(float))
    slope, intercept = np.polyfit(lx, ly, 1)
    res = ly - (intercept + slope * lx)
    ss_tot = float(np.sum((ly - ly.mean()) ** 2))
    out["A"] = float(10.0**intercept)
    out["B"] = float(-slope)
    out["r2"] = float(1.0 - np.sum(res**2) / ss_tot) if ss_tot > 0 else float("nan")
    return out
