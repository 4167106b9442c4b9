"""Scalar contact physics (eq. 1; docs/model.md §2): linear springs with a Coulomb cap."""

from .._jit import jit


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
