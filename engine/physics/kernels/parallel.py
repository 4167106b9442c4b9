"""The step on several threads: stepper.run_steps with its loops over fixed ranges.

Imported, compiled (or loaded from numba's cache) only when an advance() asks for more
than one thread; a one-thread run never touches it. Numbers never depend on the thread
count: the pair forces run over ranges of rows whose order-sensitive additions are kept
back and replayed in pair order (ranges.py), the friction dissipation is summed in pair
order, and the integration and the displacement check run over ranges of disks, each
disk on its own (a maximum does not depend on the order it is taken in).
"""

from numba import prange

from .._jit import jit, pjit
from .forces import disk_disk_forces, disk_wall_forces
from .integrate import damping_work, integrate
from .neighbors import OK, max_displacement
from .ranges import disk_disk_rows, plan_ranges, replay_deferred
from .stepper import E_DAMPING, E_FRICTION, E_WALL_WORK, N_WALL, rebuild, servo_velocity


@pjit
def rows_parallel(n_ranges, bounds, hlims, counts, x, y, vx, vy, w, r, row_start, pair_j,
                  pair_ft, pair_mr, kn, kt, mu, mu_roll, dt, fx, fy, tq, pair_fx, pair_fy,
                  pair_mq, row_def, slide):
    """disk_disk_rows over each range of rows [bounds[c], bounds[c + 1]) at once."""
    for c in prange(n_ranges):
        counts[c] = disk_disk_rows(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr,
                                   kn, kt, mu, mu_roll, dt, fx, fy, tq, bounds[c],
                                   bounds[c + 1], hlims[c], pair_fx, pair_fy, pair_mq,
                                   row_def, slide)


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


@jit
def forces_ranges(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr, wc_p, wc_w,
                  wall_ft, wall_mr, box, kn, kt, mu, mu_wall, mu_platen, mu_roll, dt_slip,
                  fx, fy, tq, wall_fn, wall_nc, counters, energy, n_ranges, bounds, hlims,
                  counts, pair_fx, pair_fy, pair_mq, row_def, slide):
    """stepper.compute_forces (into the arrays integrate() cleared) with the disk–disk
    forces over the n_ranges ranges of plan_ranges(), in parallel."""
    if n_ranges > 1:
        rows_parallel(n_ranges, bounds, hlims, counts, x, y, vx, vy, w, r, row_start,
                      pair_j, pair_ft, pair_mr, kn, kt, mu, mu_roll, dt_slip, fx, fy, tq,
                      pair_fx, pair_fy, pair_mq, row_def, slide)
        for c in range(1, n_ranges):
            replay_deferred(r, row_start, pair_j, pair_ft, bounds[c], bounds[c + 1],
                            hlims[c], pair_fx, pair_fy, pair_mq, row_def, mu_roll, fx, fy,
                            tq)
        # the sliding (and rolling) contacts' dissipation in pair order, as the one
        # loop sums it
        per_pair = 2 if mu_roll > 0.0 else 1
        d1 = 0.0
        for c in range(n_ranges):
            s0 = row_start[bounds[c]] * per_pair
            for m in range(counts[c]):
                d1 += slide[s0 + m]
    else:
        d1 = disk_disk_forces(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr, kn,
                              kt, mu, mu_roll, dt_slip, fx, fy, tq)
    d2 = disk_wall_forces(x, y, vx, vy, w, r, wc_p, wc_w, counters[N_WALL], wall_ft,
                          wall_mr, box, kn, kt, mu_wall, mu_platen, mu_roll, dt_slip, fx,
                          fy, tq, wall_fn, wall_nc)
    energy[E_FRICTION] += d1 + d2


@jit
def run_steps_parallel(n_steps, x, y, vx, vy, w, r, mass, inertia, inv_mass, inv_inertia,
                       fx, fy, tq, row_start, pair_i, pair_j, pair_ft, pair_mr, row_tmp,
                       pi_tmp, pj_tmp, ft_tmp, mr_tmp, wc_p, wc_w, wall_ft, wall_mr, box,
                       box_build, x_build, y_build, wall_fn, wall_nc, counters, energy,
                       kn, kt, mu, mu_wall, mu_platen, mu_roll, gx, gy, damping, dt, skin,
                       servo_on, target_force, gain, vmax, track_energy, rebuild_every,
                       threads, bounds, hlims, counts, pair_fx, pair_fy, pair_mq, row_def,
                       slide, maxd):
    """stepper.run_steps on `threads` threads, with bitwise its numbers: the same
    arguments, then the scratch of the ranges (bounds: threads + 1 entries; hlims,
    counts, maxd: threads; pair_fx, pair_fy: one per pair; pair_mq: one per pair with
    rolling resistance; slide: one per pair, two with rolling resistance; row_def:
    (n, 3))."""
    n_ranges = plan_ranges(row_start, pair_j, threads, bounds, hlims)
    for s in range(n_steps):
        if track_energy:
            energy[E_DAMPING] += damping_work(vx, vy, w, fx, fy, tq, mass, inertia,
                                              inv_mass, inv_inertia, gx, gy, damping, dt)
        maxd_s = integrate_parallel(threads, x, y, vx, vy, w, fx, fy, tq, inv_mass,
                                    inv_inertia, gx, gy, damping, dt, x_build, y_build,
                                    maxd)
        if servo_on:
            v_top = servo_velocity(wall_fn[3], wall_nc[3], target_force, kn, dt, gain, vmax)
            box[3] += v_top * dt
            energy[E_WALL_WORK] -= wall_fn[3] * v_top * dt
        wall_moved = abs(box[3] - box_build[3])
        if (2.0 * maxd_s > skin or maxd_s + wall_moved > skin
                or (rebuild_every > 0 and (s + 1) % rebuild_every == 0)):
            code = rebuild(x, y, r, skin, box, row_start, pair_i, pair_j, pair_ft, pair_mr,
                           row_tmp, pi_tmp, pj_tmp, ft_tmp, mr_tmp, wc_p, wc_w, x_build,
                           y_build, box_build, counters, mu_roll > 0.0)
            if code != OK:
                return s, code
            n_ranges = plan_ranges(row_start, pair_j, threads, bounds, hlims)
        forces_ranges(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr, wc_p, wc_w,
                      wall_ft, wall_mr, box, kn, kt, mu, mu_wall, mu_platen, mu_roll, dt,
                      fx, fy, tq, wall_fn, wall_nc, counters, energy, n_ranges, bounds,
                      hlims, counts, pair_fx, pair_fy, pair_mq, row_def, slide)
    return n_steps, OK
