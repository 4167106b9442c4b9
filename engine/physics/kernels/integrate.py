"""Leap-frog integration with mass-proportional damping, the paper's eq. (1)."""

from .._jit import jit


@jit
def integrate(x, y, vx, vy, w, fx, fy, tq, inv_mass, inv_inertia, gx, gy, damping, dt):
    """Advance velocities to t+dt/2 by eq. (1) (α = β = γ = damping) and positions to t+dt.

    v⁺ = [(1 − αdt/2) v⁻ + (F/m + g) dt] / (1 + αdt/2),  x ← x + v⁺ dt; spin likewise
    with M/I and no gravity. Clears fx, fy, tq after use (the next force pass adds into
    them). Branch-free, so that it vectorizes.
    """
    c1 = (1.0 - 0.5 * damping * dt) / (1.0 + 0.5 * damping * dt)
    c2 = dt / (1.0 + 0.5 * damping * dt)
    for i in range(x.shape[0]):
        vx1 = c1 * vx[i] + c2 * (fx[i] * inv_mass[i] + gx)
        vy1 = c1 * vy[i] + c2 * (fy[i] * inv_mass[i] + gy)
        w[i] = c1 * w[i] + c2 * (tq[i] * inv_inertia[i])
        vx[i] = vx1
        vy[i] = vy1
        fx[i] = 0.0
        fy[i] = 0.0
        tq[i] = 0.0
        x[i] += vx1 * dt
        y[i] += vy1 * dt


@jit
def damping_work(vx, vy, w, fx, fy, tq, mass, inertia, inv_mass, inv_inertia, gx, gy,
                 damping, dt):
    """Energy [J] the damping of eq. (1) will dissipate in the coming step: the work of
    the damping force α·m·v̄ over v̄·dt, with v̄ the mean of the old and new velocity.
    Call before integrate() with the same arguments."""
    c1 = (1.0 - 0.5 * damping * dt) / (1.0 + 0.5 * damping * dt)
    c2 = dt / (1.0 + 0.5 * damping * dt)
    e = 0.0
    for i in range(vx.shape[0]):
        ax = 0.5 * (vx[i] + c1 * vx[i] + c2 * (fx[i] * inv_mass[i] + gx))
        ay = 0.5 * (vy[i] + c1 * vy[i] + c2 * (fy[i] * inv_mass[i] + gy))
        aw = 0.5 * (w[i] + c1 * w[i] + c2 * (tq[i] * inv_inertia[i]))
        e += damping * dt * (mass[i] * (ax * ax + ay * ay) + inertia[i] * aw * aw)
    return e
