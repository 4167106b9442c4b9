"""Contact forces: disk–disk over the Verlet list, disk–wall over the wall candidates.

Sign convention (docs/model.md §1): for a pair (i, j) the normal n points from i to j and
t = n rotated +90°; the force on j is fn·n + ft·t, the force on i its opposite.
"""

import numpy as np

from .._jit import jit
from .contact_law import linear_contact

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
def disk_disk_forces(x, y, vx, vy, w, r, row_start, pair_j, pair_ft,
                     kn, kt, mu, dt, fx, fy, tq):
    """Add pair forces and torques; update shear history. Returns friction dissipation [J].

    Loops over the CSR rows of the half list; the force on i is summed in registers over
    its row. The slip increment is the relative tangential velocity at the contact
    point times dt (velocities of the half step that moved the positions).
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
def disk_wall_forces(x, y, vx, vy, w, r, wc_p, wc_w, n_wc, wall_ft, box,
                     kn, kt, mu_wall, dt, fx, fy, tq, wall_fn, wall_nc):
    """Add disk–wall forces (the wall acts as body i, the disk as body j).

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
            continue
        nx = WALL_NX[m]
        ny = WALL_NY[m]
        vt = vx[p] * (-ny) + vy[p] * nx - w[p] * r[p]
        fn, ft, dis = linear_contact(overlap, vt * dt, wall_ft[p, m], kn, kt, mu_wall)
        wall_ft[p, m] = ft
        dissipated += dis
        fx[p] += fn * nx - ft * ny
        fy[p] += fn * ny + ft * nx
        tq[p] -= r[p] * ft
        wall_fn[m] += fn
        wall_nc[m] += 1
    return dissipated


@jit
def elastic_energy(x, y, r, pair_i, pair_j, pair_ft, n_pairs, wc_p, wc_w, n_wc,
                   wall_ft, box, kn, kt):
    """Energy [J] stored in normal and tangential springs (disk–disk and disk–wall)."""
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
    for k in range(n_wc):
        p = wc_p[k]
        m = wc_w[k]
        delta = r[p] - wall_gap(x[p], y[p], box, m)
        if delta > 0.0:
            e += 0.5 * kn * delta * delta + 0.5 * wall_ft[p, m] * wall_ft[p, m] / kt
    return e
