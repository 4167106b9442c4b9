"""Slow reference twins: plain-Python loops over every pair and wall, written from
eq. (1) (docs/model.md §2) without sharing code with the kernels."""

import math


def forces(x, y, vx, vy, w, r, box, kn, kt, mu, mu_wall, dt, history, wall_history):
    """Forces, torques and new shear histories for all touching pairs (brute force).

    history: {(i, j): ft} for i < j; wall_history: {(p, wall): ft}. Returns
    (fx, fy, tq, new_history, new_wall_history, wall_fn)."""
    n = len(x)
    fx = [0.0] * n
    fy = [0.0] * n
    tq = [0.0] * n
    new_hist = {}
    for i in range(n):
        for j in range(i + 1, n):
            dx = x[j] - x[i]
            dy = y[j] - y[i]
            d = math.hypot(dx, dy)
            overlap = r[i] + r[j] - d
            if overlap <= 0:
                continue
            nx, ny = dx / d, dy / d
            tx, ty = -ny, nx
            # velocity of j's contact point relative to i's, along t
            vci = (vx[i] - w[i] * r[i] * ny, vy[i] + w[i] * r[i] * nx)
            vcj = (vx[j] + w[j] * r[j] * ny, vy[j] - w[j] * r[j] * nx)
            vt = (vcj[0] - vci[0]) * tx + (vcj[1] - vci[1]) * ty
            fn = kn * overlap
            ft = history.get((i, j), 0.0) - kt * vt * dt
            ft = max(-mu * fn, min(mu * fn, ft))
            new_hist[(i, j)] = ft
            Fx, Fy = fn * nx + ft * tx, fn * ny + ft * ty  # force on j
            fx[j] += Fx
            fy[j] += Fy
            fx[i] -= Fx
            fy[i] -= Fy
            # torque = lever × force, lever from centre to the contact point
            tq[j] += (-r[j] * nx) * Fy - (-r[j] * ny) * Fx
            tq[i] += (r[i] * nx) * (-Fy) - (r[i] * ny) * (-Fx)
    new_wall = {}
    wall_fn = [0.0, 0.0, 0.0, 0.0]
    if box is not None:
        normals = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
        for p in range(n):
            gaps = [x[p] - box[0], box[1] - x[p], y[p] - box[2], box[3] - y[p]]
            for m in range(4):
                overlap = r[p] - gaps[m]
                if overlap <= 0:
                    continue
                nx, ny = normals[m]
                tx, ty = -ny, nx
                vcx = vx[p] + w[p] * r[p] * ny
                vcy = vy[p] - w[p] * r[p] * nx
                vt = vcx * tx + vcy * ty
                fn = kn * overlap
                ft = wall_history.get((p, m), 0.0) - kt * vt * dt
                ft = max(-mu_wall * fn, min(mu_wall * fn, ft))
                new_wall[(p, m)] = ft
                Fx, Fy = fn * nx + ft * tx, fn * ny + ft * ty
                fx[p] += Fx
                fy[p] += Fy
                tq[p] += (-r[p] * nx) * Fy - (-r[p] * ny) * Fx
                wall_fn[m] += fn
    return fx, fy, tq, new_hist, new_wall, wall_fn


def step(state, material, dt):
    """One step of eq. (1) then forces, as the engine orders it. state is a dict of lists
    (x, y, vx, vy, w, r, fx, fy, tq, hist, wall_hist, box)."""
    s = state
    a = material.damping
    g = material.gravity
    for i in range(len(s["x"])):
        rm = max(s["r"][i], material.mass_floor_radius)
        m = material.density * math.pi * rm * rm
        inertia = 0.5 * m * rm * rm
        s["vx"][i] = ((1 - a * dt / 2) * s["vx"][i] + s["fx"][i] / m * dt) / (1 + a * dt / 2)
        s["vy"][i] = ((1 - a * dt / 2) * s["vy"][i] + (s["fy"][i] / m - g) * dt) / (1 + a * dt / 2)
        s["w"][i] = ((1 - a * dt / 2) * s["w"][i] + s["tq"][i] / inertia * dt) / (1 + a * dt / 2)
        s["x"][i] += s["vx"][i] * dt
        s["y"][i] += s["vy"][i] * dt
    fx, fy, tq, hist, wall_hist, _ = forces(
        s["x"], s["y"], s["vx"], s["vy"], s["w"], s["r"], s["box"], material.kn,
        material.kt, material.friction, material.wall_friction, dt, s["hist"], s["wall_hist"])
    s.update(fx=fx, fy=fy, tq=tq, hist=hist, wall_hist=wall_hist)
