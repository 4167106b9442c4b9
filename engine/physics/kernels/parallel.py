"""The step's parallel loops: the same kernels over fixed ranges, one per thread.

Numbers never depend on the thread count. The pair forces run over ranges of rows whose
order-sensitive additions are kept back and replayed in pair order (forces.py); the
integration and the displacement check run over ranges of disks, each disk on its own,
and a maximum does not depend on the order it is taken in.
"""

from numba import prange

from .._jit import pjit
from .forces import disk_disk_rows
from .integrate import integrate
from .neighbors import max_displacement


@pjit
def rows_parallel(n_ranges, bounds, hlims, counts, x, y, vx, vy, w, r, row_start, pair_j,
                  pair_ft, kn, kt, mu, dt, fx, fy, tq, pair_fx, pair_fy, row_def, slide):
    """disk_disk_rows over each range of rows [bounds[c], bounds[c + 1]) at once."""
    for c in prange(n_ranges):
        counts[c] = disk_disk_rows(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, kn, kt,
                                   mu, dt, fx, fy, tq, bounds[c], bounds[c + 1], hlims[c],
                                   pair_fx, pair_fy, row_def, slide)


@pjit
def integrate_parallel(n_ranges, x, y, vx, vy, w, fx, fy, tq, inv_mass, inv_inertia, gx,
                       gy, damping, dt, x_build, y_build, maxd):
    """integrate() over ranges of disks; returns the largest displacement since the
    list was built (max_displacement of the new positions)."""
    n = x.shape[0]
    for c in prange(n_ranges):
        a = n * c // n_ranges
        b = n * (c + 1) // n_ranges
        integrate(x[a:b], y[a:b], vx[a:b], vy[a:b], w[a:b], fx[a:b], fy[a:b], tq[a:b],
                  inv_mass[a:b], inv_inertia[a:b], gx, gy, damping, dt)
        maxd[c] = max_displacement(x[a:b], y[a:b], x_build[a:b], y_build[a:b])
    m = 0.0
    for c in range(n_ranges):
        m = max(m, maxd[c])
    return m
