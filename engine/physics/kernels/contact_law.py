"""Scalar contact physics (eq. 1; docs/model.md §2): linear springs with a Coulomb cap,
the rolling spring, and the disk–disk pair law every pair loop inlines."""

import numpy as np

from .._jit import inline, jit


@jit
def linear_contact(overlap, slip, ft_old, kn, kt, mu):
    """Linear normal spring and incremental tangential spring capped by Coulomb.

    overlap [m] > 0, slip [m] = tangential displacement increment of the second body
    relative to the first along t, ft_old [N] stored shear force, kn, kt [N/m], mu [-].
    Returns (fn, ft, dissipated): fn = kn·overlap ≥ 0, ft = ft_old − kt·slip capped to
    |ft| ≤ mu·fn, and the energy [J] dissipated by sliding in this increment.
    """
    fn = kn * overlap
    ft = ft_old - kt * slip
    cap = mu * fn
    dissipated = 0.0
    if ft > cap:
        dissipated = cap * (ft - cap) / kt
        ft = cap
    elif ft < -cap:
        dissipated = cap * (-cap - ft) / kt
        ft = -cap
    return fn, ft, dissipated


@jit
def rolling_moment(m_old, dtheta, kr, cap):
    """Elastic–plastic rolling spring: m = m_old − kr·dtheta capped to |m| ≤ cap.

    m_old [N·m] stored moment on the second body, dtheta [rad] rotation increment of the
    second body relative to the first, kr [N·m/rad] = kt·R*², cap [N·m] = μr·R*·Fn.
    Returns (m, dissipated [J])."""
    m = m_old - kr * dtheta
    dissipated = 0.0
    if m > cap:
        dissipated = cap * (m - cap) / kr
        m = cap
    elif m < -cap:
        dissipated = cap * (-cap - m) / kr
        m = -cap
    return m, dissipated


@inline
def pair_law(k, j, xi, yi, ri, vxi, vyi, wi, wri, x, y, vx, vy, w, r, pair_ft, pair_mr,
             kn, kt, mu, mu_roll, dt):
    """The contact of pair k = (i, j) of the half list, the one law of every pair loop.

    xi … wri are disk i's values (wri = wi·ri), held by the caller over its row. The
    normal n points from i to j; the slip increment is the relative tangential velocity
    at the contact point times dt; mu_roll > 0 adds the rolling moment (kt·R*², cap
    mu_roll·R*·fn, R* = ri·rj/(ri + rj)) driven by (ωj − ωi)·dt. Updates the history
    pair_ft[k] (and pair_mr[k] if mu_roll > 0; zero when apart). Returns (touching,
    fxj, fyj, rj, ft, mr, dis, dis_roll): the force on j, j's radius, the shear force,
    the moment on j, and the sliding and rolling dissipation [J]; all zero when apart.
    """
    dx = x[j] - xi
    dy = y[j] - yi
    rs = ri + r[j]
    d2 = dx * dx + dy * dy
    if d2 >= rs * rs:
        pair_ft[k] = 0.0
        if mu_roll > 0.0:
            pair_mr[k] = 0.0
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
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
    fxj = fn * nx - ft * ny
    fyj = fn * ny + ft * nx
    mr = 0.0
    dis_roll = 0.0
    if mu_roll > 0.0:
        reff = ri * rj / rs
        mr, dis_roll = rolling_moment(pair_mr[k], (w[j] - wi) * dt, kt * reff * reff,
                                      mu_roll * reff * fn)
        pair_mr[k] = mr
    return True, fxj, fyj, rj, ft, mr, dis, dis_roll
