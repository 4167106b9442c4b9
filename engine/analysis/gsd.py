"""Grain size distribution of the disks (docs/model.md §6; sizes are discrete generations)."""

import numpy as np

__all__ = ["gsd"]


def size_groups(r, rel_tol=1e-6):
    """Group diameters equal within relative rel_tol.

    r [m] radii. Returns (d_sorted_mm, group index per sorted disk, group diameters [mm]
    ascending = mean of each group). Sorted neighbours closer than rel_tol (relative)
    join the same group."""
    d = np.sort(2.0e3 * np.asarray(r, float).ravel())
    if d.size == 0:
        return d, np.zeros(0, np.int64), np.zeros(0)
    new = np.empty(d.size, bool)
    new[0] = True
    new[1:] = np.diff(d) > rel_tol * d[:-1]
    g = np.cumsum(new) - 1
    ng = int(g[-1]) + 1
    dk = np.bincount(g, weights=d, minlength=ng) / np.bincount(g, minlength=ng)
    return d, g, dk


def gsd(r, rel_tol=1e-6):
    """Grain size distribution from radii r [m].

    Returns a dict: "diameter_mm" distinct diameters [mm] ascending (equal within relative
    rel_tol merged), "count" disks per size, "percent_finer_by_mass" cumulative % of the
    total solid area (= mass, 2D, equal density and L) with d ≤ D [%], ending at 100,
    "percent_finer_by_number" the same by count [%]."""
    d, g, dk = size_groups(r, rel_tol)
    ng = dk.size
    count = np.bincount(g, minlength=ng).astype(np.int64)
    mass = np.cumsum(np.bincount(g, weights=d * d, minlength=ng))  # ∝ π r² L ρ
    num = np.cumsum(count)
    with np.errstate(invalid="ignore", divide="ignore"):
        pm = 100.0 * mass / mass[-1] if ng else np.zeros(0)
        pn = 100.0 * num / num[-1] if ng else np.zeros(0)
    return {
        "diameter_mm": dk,
        "count": count,
        "percent_finer_by_mass": pm,
        "percent_finer_by_number": pn,
    }
