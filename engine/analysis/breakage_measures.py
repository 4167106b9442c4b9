"""Measures of a broken specimen's sizes: Einav's relative breakage Br (the GSD's breadth)
and the lineage of the fragments (breakage by size class and by generation, Fig. 14).

    relative_breakage(d, w, d0, w0, d_max, d_min, exponent)   Br of a GSD against its initial
    ultimate_fraction(d, d_max, d_min, exponent)              the ultimate fractal GSD
    lineage(r, r_initial, ...)                                 classes (radius, generation)
    coordination_by_class(r, i, j, wall_p, classes)            mean Nc per class of `lineage`

Br (Einav 2007): on a log size axis, the area between the current and the initial
cumulative mass (2D: area) fraction finer, over the area between the ultimate and the
initial one, both from d_min to d_max. The ultimate GSD is the fractal distribution
truncated at d_min: F_u(d) = (d^k − d_min^k)/(d_max^k − d_min^k), k = 2 − B_u the
exponent of the area finer (docs/model-choices.md gives wetdem's k and d_min).

Lineage: a fragment's radius is its parent's × 1/2, 1/3 or 1/6, times RADIUS_SHRINK
= 1 − 1e-9 (engine.physics.breakage), so r = ρ·(1 − 1e-9)^g with ρ = r0·2^−p·3^−q its
nominal radius and g its generation (the number of breakages since the initial grain),
both recoverable from r alone in float64. A disk of class (ρ, g) that breaks gives 2 of
(ρ/2, g + 1), 2 of (ρ/3, g + 1) and 4 of (ρ/6, g + 1); from the initial counts and the
survivors of every class, the number that ever existed (E) and that broke (K = E − S)
follow generation by generation, and must account for every survivor.
"""

import math

import numpy as np

from engine.physics.breakage import FRAGMENT_R, RADIUS_SHRINK

__all__ = ["relative_breakage", "ultimate_fraction", "lineage", "coordination_by_class"]

_CHILDREN = [(float(f), int(np.sum(np.isclose(FRAGMENT_R, f)))) for f in
             sorted(set(np.round(FRAGMENT_R, 12)), reverse=True)]  # (factor, multiplicity)
_LN_S = math.log(RADIUS_SHRINK)


def ultimate_fraction(d, d_max, d_min, exponent):
    """F_u(d): the truncated fractal cumulative fraction finer, 0 at d_min, 1 at d_max."""
    d = np.clip(np.asarray(d, float), d_min, d_max)
    k = float(exponent)
    return (d ** k - d_min ** k) / (d_max ** k - d_min ** k)


def _finer(d, w):
    """(sorted distinct sizes, cumulative fraction finer or equal at each)."""
    d, w = np.asarray(d, float), np.asarray(w, float)
    order = np.argsort(d)
    return d[order], np.cumsum(w[order]) / w.sum()


def _step_integral(d, f, lo, hi):
    """∫ F d(ln D) over [lo, hi] of the right-continuous step F (F = f[k] on [d_k, d_k+1),
    0 below d_0, 1 from the last size on)."""
    edges = np.concatenate(([lo], np.clip(d, lo, hi), [hi]))
    vals = np.concatenate(([0.0], f))
    return float(np.sum(vals * np.diff(np.log(edges))))


def relative_breakage(d, w, d0, w0, d_max, d_min, exponent=0.5):
    """Einav's Br of the sizes d with weights w (mass or area per size, any units)
    against the initial sizes d0, weights w0: (B_p, B_t, Br = B_p/B_t), the areas on a
    natural-log size axis from d_min to d_max (d's units). B_t uses ultimate_fraction."""
    if not 0 < d_min < d_max:
        raise ValueError(f"need 0 < d_min < d_max, got {d_min!r}, {d_max!r}")
    lo, hi = math.log(d_min), math.log(d_max)
    f0 = _step_integral(*_finer(d0, w0), d_min, d_max)
    f = _step_integral(*_finer(d, w), d_min, d_max)
    k = float(exponent)
    a, b = d_min ** k, d_max ** k
    fu = ((b - a) / k - a * (hi - lo)) / (b - a)  # ∫ F_u d(ln D), closed form
    bp, bt = f - f0, fu - f0
    return bp, bt, bp / bt


def lineage(r, r_initial, max_generation=40):
    """The classes of a broken specimen from its radii r and the initial radii r_initial
    (any length unit). Returns a dict of equal-length arrays, one entry per class
    (nominal radius ρ, generation g) that ever existed, generations ascending:
    "radius" ρ, "generation" g, "existed" E, "broke" K, "survived" S; and "class_of",
    the class index of every disk of r. Raises ValueError when the radii are not a
    breakage lineage of r_initial (a disk of no class, or more survivors than existed)."""
    r, r0 = np.asarray(r, float), np.asarray(r_initial, float)
    roots, root_count = np.unique(r0, return_counts=True)
    # nominal radius and generation of every disk: ρ = r0·2^-p·3^-q nearest in log
    grid = np.array(sorted({math.log(x) - p * math.log(2) - q * math.log(3)
                            for x in roots for p in range(max_generation + 1)
                            for q in range(max_generation + 1 - p)}))
    grid = grid[np.concatenate(([True], np.diff(grid) > 1e-12))]  # one entry per ρ
    lr = np.log(r)
    k = np.clip(np.searchsorted(grid, lr), 1, grid.size - 1)
    k = np.where(np.abs(grid[k - 1] - lr) < np.abs(grid[k] - lr), k - 1, k)
    resid = lr - grid[k]
    g = np.rint(resid / _LN_S).astype(np.int64)
    bad = (g < 0) | (np.abs(resid - g * _LN_S) > 0.25 * abs(_LN_S))
    if bad.any():
        raise ValueError(f"{int(bad.sum())} disks are not fragments of the initial sizes "
                         f"(first radius {r[bad][0]!r})")
    # survivors per class, classes keyed by (grid index, generation)
    survivors = {}
    for key in zip(k.tolist(), g.tolist()):
        survivors[key] = survivors.get(key, 0) + 1
    existed = {(int(np.argmin(np.abs(grid - math.log(x)))), 0): int(c)
               for x, c in zip(roots, root_count)}
    rows, gen = [], 0
    while existed:
        if gen > max_generation:
            raise ValueError(f"breakage beyond generation {max_generation}: disks missing "
                             "from the lineage")
        nxt = {}
        for (gi, gg), e in sorted(existed.items()):
            s = survivors.pop((gi, gg), 0)
            if s > e:
                raise ValueError(f"class radius {math.exp(grid[gi])!r}, generation {gg}: "
                                 f"{s} survivors of {e}")
            rows.append((gi, gg, e, e - s, s))
            for f, mult in _CHILDREN:
                if e - s:
                    ci = int(np.argmin(np.abs(grid - (grid[gi] + math.log(f)))))
                    nxt[(ci, gg + 1)] = nxt.get((ci, gg + 1), 0) + mult * (e - s)
        existed, gen = nxt, gen + 1
    if survivors:
        raise ValueError(f"{sum(survivors.values())} disks in classes no breakage made")
    index = {(gi, gg): n for n, (gi, gg, *_rest) in enumerate(rows)}
    out = {"radius": np.exp(grid[[x[0] for x in rows]]),
           "generation": np.array([x[1] for x in rows], np.int64),
           "existed": np.array([x[2] for x in rows], np.int64),
           "broke": np.array([x[3] for x in rows], np.int64),
           "survived": np.array([x[4] for x in rows], np.int64)}
    out["class_of"] = np.array([index[key] for key in zip(k.tolist(), g.tolist())],
                               np.int64)
    return out


def coordination_by_class(n_disks, i, j, wall_p, class_of, n_classes):
    """Mean coordination number (disk–disk contacts i–j and wall contacts of disk wall_p,
    the active ones only: pass those with fn > 0) of the disks of each class; NaN for a
    class with no survivor."""
    nc = np.zeros(n_disks)
    np.add.at(nc, np.asarray(i, np.int64), 1)
    np.add.at(nc, np.asarray(j, np.int64), 1)
    np.add.at(nc, np.asarray(wall_p, np.int64), 1)
    cnt = np.bincount(class_of, minlength=n_classes)
    tot = np.bincount(class_of, weights=nc, minlength=n_classes)
    with np.errstate(invalid="ignore", divide="ignore"):
        return tot / cnt
