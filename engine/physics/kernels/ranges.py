"""The pair forces over ranges of CSR rows, for the threads of one specimen (parallel.py).

Each range adds its pair forces as the one loop over all rows would, except those to the
disks the range before it also reaches: those it keeps, and replay_deferred adds them
afterwards in pair order. So every disk's force is the same sum in the same order as in
forces.disk_disk_forces, whatever the number of ranges.
"""

import numpy as np

from .._jit import jit
from .contact_law import linear_contact, rolling_moment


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
    """Add the pair forces of CSR rows [a, b) of the half list; update shear (and
    rolling) history, with the arithmetic of forces.disk_disk_forces.

    The force on i is summed in registers over its row, the force on j added as the row
    goes; the slip increment is the relative tangential velocity at the contact point
    times dt (velocities of the half step that moved the positions). Every disk's force
    is therefore the sum of its contributions in pair order: from the rows before its
    own, then its own row's sum. Additions to disks ≤ hlim (the disks an earlier range
    of rows also reaches, when ranges run in parallel) are kept instead — pair forces in
    pair_fx/pair_fy, rolling moments on j in pair_mq, row sums in row_def — for
    replay_deferred() to add in that order. The friction dissipation of sliding (and
    rolling) contacts [J] goes to slide[m·row_start[a]:] in pair order, m = 2 with
    rolling resistance (at most two entries a pair), else 1; returns how many.
    """
    n_slide = 0
    s0 = row_start[a] * (2 if mu_roll > 0.0 else 1)
    for i in range(a, b):
        xi = x[i]
        yi = y[i]
        ri = r[i]
        vxi = vx[i]
        vyi = vy[i]
        wri = w[i] * ri
        fxi = 0.0
        fyi = 0.0
        tqi = 0.0
        for k in range(row_start[i], row_start[i + 1]):
            j = pair_j[k]
            dx = x[j] - xi
            dy = y[j] - yi
            rs = ri + r[j]
            d2 = dx * dx + dy * dy
            if d2 >= rs * rs:
                pair_ft[k] = 0.0
                if mu_roll > 0.0:
                    pair_mr[k] = 0.0
                if np.int64(j) <= hlim:  # adds nothing when replayed (x + -0.0 = x)
                    pair_fx[k] = -0.0
                    pair_fy[k] = -0.0
                    if mu_roll > 0.0:
                        pair_mq[k] = -0.0
                continue
            d = np.sqrt(d2)
            if d > 0.0:
                inv = 1.0 / d
                nx = dx * inv
                ny = dy * inv
            else:
                nx = 1.0
                ny = 0.0
            rj = r[j]
            vt = (vx[j] - vxi) * (-ny) + (vy[j] - vyi) * nx - wri - w[j] * rj
            fn, ft, dis = linear_contact(rs - d, vt * dt, pair_ft[k], kn, kt, mu)
            pair_ft[k] = ft
            if dis != 0.0:  # the sum of all dis ≥ 0 in pair order skips the zeros
                slide[s0 + n_slide] = dis
                n_slide += 1
            fxj = fn * nx - ft * ny
            fyj = fn * ny + ft * nx
            if np.int64(j) <= hlim:
                pair_fx[k] = fxj
                pair_fy[k] = fyj
            else:
                fx[j] += fxj
                fy[j] += fyj
                tq[j] -= rj * ft
            fxi -= fxj
            fyi -= fyj
            tqi -= ri * ft
            if mu_roll > 0.0:
                reff = ri * rj / rs
                mr, dis = rolling_moment(pair_mr[k], (w[j] - w[i]) * dt, kt * reff * reff,
                                         mu_roll * reff * fn)
                pair_mr[k] = mr
                if dis != 0.0:
                    slide[s0 + n_slide] = dis
                    n_slide += 1
                if np.int64(j) <= hlim:
                    pair_mq[k] = mr
                else:
                    tq[j] += mr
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
