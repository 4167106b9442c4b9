"""The pair forces over ranges of CSR rows, for the threads of one specimen (parallel.py).

Each range adds its pair forces as the one loop over all rows would, except those to the
disks the range before it also reaches: those it keeps, and replay_deferred adds them
afterwards in pair order. So every disk's force is the same sum in the same order as in
forces.disk_disk_forces, whatever the number of ranges.
"""

import numpy as np

from .._jit import jit
from .contact_law import pair_law


@jit
def plan_ranges(row_start, pair_j, n_ranges, bounds, hlims):
    """Split the rows into n_ranges ranges of about equal pair counts: bounds[c] … bounds[c
    + 1]; hlims[c] = the largest disk the rows before range c reach (−1 for the first).
    Returns the number of ranges to use: 1 when a range would reach past its neighbour
    (too few disks for that many ranges)."""
    n = row_start.shape[0] - 1
    n_pairs = np.int64(row_start[n])
    bounds[0] = 0
    hlims[0] = -1
    i = 0
    for c in range(1, n_ranges):
        target = n_pairs * c // n_ranges
        while i < n and np.int64(row_start[i]) < target:
            i += 1
        bounds[c] = i
    bounds[n_ranges] = n
    for c in range(1, n_ranges):
        if bounds[c] <= bounds[c - 1]:
            return 1
        h = np.int64(-1)
        for k in range(row_start[bounds[c - 1]], row_start[bounds[c]]):
            h = max(h, np.int64(pair_j[k]))
        if c + 1 <= n_ranges and h >= bounds[c + 1]:
            return 1
        hlims[c] = h
    if n_ranges > 1 and bounds[n_ranges] <= bounds[n_ranges - 1]:
        return 1
    return n_ranges


@jit
def disk_disk_rows(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr, kn, kt, mu,
                   mu_roll, dt, fx, fy, tq, a, b, hlim, pair_fx, pair_fy, pair_mq, row_def,
                   slide):
    """Add the pair forces of CSR rows [a, b) of the half list (contact_law.pair_law);
    update shear (and rolling) history.

    The force on i is summed in registers over its row, the force on j added as the row
    goes, as in forces.disk_disk_forces. Every disk's force is therefore the sum of its
    contributions in pair order: from the rows before its own, then its own row's sum.
    Additions to disks ≤ hlim (the disks an earlier range of rows also reaches, when
    ranges run in parallel) are kept instead — pair forces in pair_fx/pair_fy, row sums
    in row_def, rolling moments on j in pair_mq — for replay_deferred() to add in that
    order. The friction dissipation of sliding (and rolling) contacts [J] goes to
    slide[m·row_start[a]:] in pair order, m = 2 with rolling resistance (two entries a
    pair at most), else 1; returns how many.
    """
    n_slide = 0
    s0 = row_start[a] * (2 if mu_roll > 0.0 else 1)
    for i in range(a, b):
        xi = x[i]
        yi = y[i]
        ri = r[i]
        vxi = vx[i]
        vyi = vy[i]
        wi = w[i]
        wri = wi * ri
        fxi = 0.0
        fyi = 0.0
        tqi = 0.0
        for k in range(row_start[i], row_start[i + 1]):
            j = pair_j[k]
            touching, fxj, fyj, rj, ft, mr, dis, dis_roll = pair_law(
                k, j, xi, yi, ri, vxi, vyi, wi, wri, x, y, vx, vy, w, r, pair_ft, pair_mr,
                kn, kt, mu, mu_roll, dt)
            if not touching:
                if np.int64(j) <= hlim:  # adds nothing when replayed (x + -0.0 = x)
                    pair_fx[k] = -0.0
                    pair_fy[k] = -0.0
                    if mu_roll > 0.0:
                        pair_mq[k] = -0.0
                continue
            if dis != 0.0:  # the sum of all dis ≥ 0 in pair order skips the zeros
                slide[s0 + n_slide] = dis
                n_slide += 1
            if np.int64(j) <= hlim:
                pair_fx[k] = fxj
                pair_fy[k] = fyj
                if mu_roll > 0.0:
                    pair_mq[k] = mr
            else:
                fx[j] += fxj
                fy[j] += fyj
                tq[j] -= rj * ft
                if mu_roll > 0.0:
                    tq[j] += mr
            fxi -= fxj
            fyi -= fyj
            tqi -= ri * ft
            if mu_roll > 0.0:
                if dis_roll != 0.0:
                    slide[s0 + n_slide] = dis_roll
                    n_slide += 1
                tqi -= mr
        if i <= hlim:
            row_def[i, 0] = fxi
            row_def[i, 1] = fyi
            row_def[i, 2] = tqi
        else:
            fx[i] += fxi
            fy[i] += fyi
            tq[i] += tqi
    return n_slide


@jit
def replay_deferred(r, row_start, pair_j, pair_ft, a, b, hlim, pair_fx, pair_fy, pair_mq,
                    row_def, mu_roll, fx, fy, tq):
    """Add what disk_disk_rows(a, b, hlim) kept back, in pair order: for rows a … hlim
    (below b), the forces (and rolling moments if mu_roll > 0) on disks ≤ hlim, each
    row's sum at its end. Run after the range before [a, b) has added its own."""
    for i in range(a, min(b, hlim + 1)):
        for k in range(row_start[i], row_start[i + 1]):
            j = pair_j[k]
            if np.int64(j) > hlim:
                break
            fx[j] += pair_fx[k]
            fy[j] += pair_fy[k]
            tq[j] -= r[j] * pair_ft[k]
            if mu_roll > 0.0:
                tq[j] += pair_mq[k]
        fx[i] += row_def[i, 0]
        fy[i] += row_def[i, 1]
        tq[i] += row_def[i, 2]
