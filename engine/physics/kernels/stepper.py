"""The time step as one literal sequence, looped inside numba.

    integrate (eq. 1; consumes and clears the forces) → move the servo platen →
    rebuild neighbours if needed → disk–disk forces → disk–wall forces

Forces at the end of a step belong to the positions at the end of that step, so the
state between calls is consistent (contacts(), wall_forces() read it as it is).
This is the one-thread step; parallel.py runs the same step on several threads.
"""

from .._jit import jit
from .forces import clear_forces, disk_disk_forces, disk_wall_forces
from .integrate import damping_work, integrate
from .neighbors import (OK, build_verlet, build_wall_candidates, carry_history,
                        max_displacement)

# indices into the integer counters array
N_PAIRS, N_WALL, N_REBUILDS = 0, 1, 2
# indices into the energy accumulator array [J]
E_DAMPING, E_FRICTION, E_WALL_WORK = 0, 1, 2

@jit
def servo_velocity(force, n_contacts, target_force, kn, dt, gain, vmax):
    """Velocity [m/s] of the platen along its outward normal (docs/model.md §7).

    v = G (F − F_target) with G = gain / (kn · max(Nc, 1) · dt): each step corrects
    `gain` of the force error through the stiffness of the wall's contacts; |v| ≤ vmax.
    """
    v = gain * (force - target_force) / (kn * max(n_contacts, 1) * dt)
    if v > vmax:
        return vmax
    if v < -vmax:
        return -vmax
    return v

@jit
def rebuild(x, y, r, skin, box, row_start, pair_i, pair_j, pair_ft, pair_mr,
            row_tmp, pi_tmp, pj_tmp, ft_tmp, mr_tmp, wc_p, wc_w, x_build, y_build, box_build,
            counters, rolling):
    """New Verlet list and wall candidates; shear history (and the rolling moments if
    `rolling`) carried over. Returns a code."""
    n = x.shape[0]
    n_new, code = build_verlet(x, y, r, skin, row_tmp, pi_tmp, pj_tmp)
    if code != OK:
        counters[N_PAIRS] = n_new  # the size needed, for the caller to grow buffers
        return code
    n_wc, code = build_wall_candidates(x, y, r, skin, box, wc_p, wc_w)
    if code != OK:
        counters[N_WALL] = n_wc
        return code
    carry_history(row_start, pair_j, pair_ft, row_tmp, pj_tmp, ft_tmp)
    if rolling:
        carry_history(row_start, pair_j, pair_mr, row_tmp, pj_tmp, mr_tmp)
        for k in range(n_new):
            pair_mr[k] = mr_tmp[k]
    for i in range(n + 1):
        row_start[i] = row_tmp[i]
    for k in range(n_new):
        pair_i[k] = pi_tmp[k]
        pair_j[k] = pj_tmp[k]
        pair_ft[k] = ft_tmp[k]
    for i in range(n):
        x_build[i] = x[i]
        y_build[i] = y[i]
    for m in range(4):
        box_build[m] = box[m]
    counters[N_PAIRS] = n_new
    counters[N_WALL] = n_wc
    counters[N_REBUILDS] += 1
    return OK

@jit
def compute_forces(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr, wc_p, wc_w,
                   wall_ft, wall_mr, box, kn, kt, mu, mu_wall, mu_platen, mu_roll, dt_slip,
                   fx, fy, tq, wall_fn, wall_nc, counters, energy, clear):
    """Add disk–disk and disk–wall forces (into cleared arrays if `clear`). dt_slip = 0
    refreshes forces from the stored history without a shear increment."""
    if clear:
        clear_forces(fx, fy, tq)
    d1 = disk_disk_forces(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr,
                          kn, kt, mu, mu_roll, dt_slip, fx, fy, tq)
    d2 = disk_wall_forces(x, y, vx, vy, w, r, wc_p, wc_w, counters[N_WALL], wall_ft,
                          wall_mr, box, kn, kt, mu_wall, mu_platen, mu_roll, dt_slip,
                          fx, fy, tq, wall_fn, wall_nc)
    energy[E_FRICTION] += d1 + d2

@jit
def run_steps(n_steps, x, y, vx, vy, w, r, mass, inertia, inv_mass, inv_inertia, fx, fy, tq,
              row_start, pair_i, pair_j, pair_ft, pair_mr, row_tmp, pi_tmp, pj_tmp, ft_tmp,
              mr_tmp, wc_p, wc_w, wall_ft, wall_mr, box, box_build, x_build, y_build,
              wall_fn, wall_nc, counters, energy,
              kn, kt, mu, mu_wall, mu_platen, mu_roll, gx, gy, damping, dt, skin,
              servo_on, target_force, gain, vmax, track_energy, rebuild_every):
    """Take up to n_steps steps. Returns (steps completed, code).

    On a buffer overflow during a rebuild the step in progress is left integrated but
    without forces; the caller grows the buffers, rebuilds, computes forces and goes on.
    rebuild_every > 0 forces a rebuild at that interval (for tests).
    """
    for s in range(n_steps):
        if track_energy:
            energy[E_DAMPING] += damping_work(vx, vy, w, fx, fy, tq, mass, inertia,
                                              inv_mass, inv_inertia, gx, gy, damping, dt)
        integrate(x, y, vx, vy, w, fx, fy, tq, inv_mass, inv_inertia, gx, gy, damping, dt)
        if servo_on:
            v_top = servo_velocity(wall_fn[3], wall_nc[3], target_force, kn, dt, gain, vmax)
            box[3] += v_top * dt
            energy[E_WALL_WORK] -= wall_fn[3] * v_top * dt
        maxd = max_displacement(x, y, x_build, y_build)
        wall_moved = abs(box[3] - box_build[3])
        if (2.0 * maxd > skin or maxd + wall_moved > skin
                or (rebuild_every > 0 and (s + 1) % rebuild_every == 0)):
            code = rebuild(x, y, r, skin, box, row_start, pair_i, pair_j, pair_ft, pair_mr,
                           row_tmp, pi_tmp, pj_tmp, ft_tmp, mr_tmp, wc_p, wc_w, x_build,
                           y_build, box_build, counters, mu_roll > 0.0)
            if code != OK:
                return s, code
        compute_forces(x, y, vx, vy, w, r, row_start, pair_j, pair_ft, pair_mr, wc_p, wc_w,
                       wall_ft, wall_mr, box, kn, kt, mu, mu_wall, mu_platen, mu_roll, dt,
                       fx, fy, tq, wall_fn, wall_nc, counters, energy, False)  # integrate() cleared the arrays
    return n_steps, OK
