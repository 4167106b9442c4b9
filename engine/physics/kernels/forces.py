"""Contact forces: disk–disk over the Verlet list, disk–wall over the wall candidates.

Sign convention (docs/model.md §1): for a pair (i, j) the normal n points from i to j and
t = n rotated +90°; the force on j is fn·n + ft·t, the force on i its opposite.
"""

import numpy as np

from .._jit import jit
from .contact_law import linear_contact, rolling_moment

# inward unit normals of the walls 0 left, 1 right, 2 bottom, 3 top (from wall to disk)
WALL_NX = np.array([1.0, -1.0, 0.0, 0.0])
WALL_NY = np.array([0.0, 0.0, 1.0, -1.0])


@jit
def clear_forces(fx, fy, tq):
    for i in range(fx.shape[0]):
        fx[i] = 0.0
        fy[i] = 0.0
        tq[i] = 0.0


@jit
def disk_disk_forces(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr,
                     kn, kt, mu, mu_roll, dt, fx, fy, tq):
    """Add pair forces and torques; update shear (and rolling) history. Returns friction
    dissipation [J].

    Loops over the CSR rows of the half list; the force on i is summed in registers over
    its row. The slip increment is the relative tangential velocity at the contact
    point times dt (velocities of the half step that moved the positions). mu_roll > 0
    adds the rolling moment (kt·R*², cap mu_roll·R*·fn, R* = ri·rj/(ri + rj)) driven by
    (ωj − ωi)·dt; at 0 that branch never runs and pair_mr is untouched.
    """
    dissipated = 0.0
    for i in range(row_start.shape[0] - 1):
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
            dissipated += dis
            fxj = fn * nx - ft * ny
            fyj = fn * ny + ft * nx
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
                dissipated += dis
                tq[j] += mr
                tqi -= mr
        fx[i] += fxi
        fy[i] += fyi
        tq[i] += tqi
    return dissipated


@jit
def wall_gap(x, y, box, w):
    """Distance [m] from a disk centre to the face of wall w."""
    if w == 0:
        return x - box[0]
    elif w == 1:
        return box[1] - x
    elif w == 2:
        return y - box[2]
    return box[3] - y


@jit
def disk_wall_forces(x, y, vx, vy, w, r, wc_p, wc_w, n_wc, wall_ft, wall_mr, box,
                     kn, kt, mu_wall, mu_platen, mu_roll, dt, fx, fy, tq, wall_fn, wall_nc):
    """Add disk–wall forces (the wall acts as body i, the disk as body j).

    mu_wall is the friction of the side walls (0, 1), mu_platen of the bottom and top
    walls (2, 3). mu_roll > 0 adds the rolling moment with R* = r (a wall is flat and
    does not turn).

    Fills wall_fn[4] (normal force magnitude on each wall [N]) and wall_nc[4] (contacts).
    Returns friction dissipation [J].
    """
    for m in range(4):
        wall_fn[m] = 0.0
        wall_nc[m] = 0
    dissipated = 0.0
    for k in range(n_wc):
        p = wc_p[k]
        m = wc_w[k]
        overlap = r[p] - wall_gap(x[p], y[p], box, m)
        if overlap <= 0.0:
            wall_ft[p, m] = 0.0
            if mu_roll > 0.0:
                wall_mr[p, m] = 0.0
            continue
        nx = WALL_NX[m]
        ny = WALL_NY[m]
        vt = vx[p] * (-ny) + vy[p] * nx - w[p] * r[p]
        mu = mu_wall if m < 2 else mu_platen
        fn, ft, dis = linear_contact(overlap, vt * dt, wall_ft[p, m], kn, kt, mu)
        wall_ft[p, m] = ft
        dissipated += dis
        fx[p] += fn * nx - ft * ny
        fy[p] += fn * ny + ft * nx
        tq[p] -= r[p] * ft
        if mu_roll > 0.0:
            rp = r[p]
            mr, dis = rolling_moment(wall_mr[p, m], w[p] * dt, kt * rp * rp,
                                     mu_roll * rp * fn)
            wall_mr[p, m] = mr
            dissipated += dis
            tq[p] += mr
        wall_fn[m] += fn
        wall_nc[m] += 1
    return dissipated


@jit
def elastic_energy(x, y, r, pair_i, pair_j, pair_ft, pair_mr, n_pairs, wc_p, wc_w, n_wc,
                   wall_ft, wall_mr, box, kn, kt, rolling):
    """Energy [J] stored in normal, tangential and (if `rolling`) rolling springs
    (disk–disk and disk–wall)."""
    e = 0.0
    for k in range(n_pairs):
        i = pair_i[k]
        j = pair_j[k]
        dx = x[j] - x[i]
        dy = y[j] - y[i]
        rs = r[i] + r[j]
        d2 = dx * dx + dy * dy
        if d2 < rs * rs:
            delta = rs - np.sqrt(d2)
            e += 0.5 * kn * delta * delta + 0.5 * pair_ft[k] * pair_ft[k] / kt
            if rolling:
                reff = r[i] * r[j] / rs
                e += 0.5 * pair_mr[k] * pair_mr[k] / (kt * reff * reff)
    for k in range(n_wc):
        p = wc_p[k]
        m = wc_w[k]
        delta = r[p] - wall_gap(x[p], y[p], box, m)
        if delta > 0.0:
            e += 0.5 * kn * delta * delta + 0.5 * wall_ft[p, m] * wall_ft[p, m] / kt
            if rolling:
                e += 0.5 * wall_mr[p, m] * wall_mr[p, m] / (kt * r[p] * r[p])
    return e
