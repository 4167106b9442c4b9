"""The scripting API: advance a scene in time and read its contacts, wall loads, energy."""

import contextlib
import math

import numpy as np

from .kernels import neighbors as nb
from .kernels.forces import elastic_energy
from .kernels.stepper import compute_forces, rebuild, run_steps
from .material import Material, Servo
from .scene import ContactState, Scene, validate
from . import threads as thr

DEFAULT_DT_SAFETY = 0.2   # Δt = 0.2·√(m_min/kn), docs/model.md §2
MAX_DT_FACTOR = 0.5       # an explicit Δt above 0.5·√(m_min/kn) is unstable
OK = nb.OK


def masses(r, material):
    """Mass [kg] and moment of inertia [kg·m²] of unit-thickness disks, with the floor."""
    rm = np.maximum(r, material.mass_floor_radius)
    m = material.density * math.pi * rm * rm
    return m, 0.5 * m * rm * rm


def critical_dt(scene, material):
    """√(m_min/kn) [s]: the period scale of the stiffest, lightest contact."""
    m, _ = masses(scene.r, material)
    return math.sqrt(float(m.min()) / material.kn)


def safe_dt(scene, material, safety=DEFAULT_DT_SAFETY):
    """The automatic step Δt = safety·√(m_min/kn) [s] (docs/model.md §2)."""
    return safety * critical_dt(scene, material)


def _check_inputs(scene, material):
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be an engine.Scene, got {type(scene).__name__}")
    if not isinstance(material, Material):
        raise TypeError(f"material must be an engine.Material, got {type(material).__name__}")
    validate(scene)


def _resolve_dt(scene, material, dt):
    limit = MAX_DT_FACTOR * critical_dt(scene, material)
    if dt is None:
        return DEFAULT_DT_SAFETY * critical_dt(scene, material)
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if dt > limit:
        raise ValueError(
            f"dt = {dt:.4g} s is above the stability limit 0.5·√(m_min/kn) = {limit:.4g} s")
    return float(dt)


def _state(scene):
    """The scene's contact state, created (or reset if the disk count changed)."""
    st = scene._contacts
    skin = scene.skin if scene.skin is not None else 0.2 * float(scene.r.min())
    if st is None or st.n != scene.n:
        st = ContactState(scene.n, skin)
        scene._contacts = st
    if st.skin != skin:
        st.skin = skin
        st.built = False
    return st


def _needs_rebuild(scene, st):
    if not st.built or not np.array_equal(scene.r, st.r_build):
        return True
    box = scene.box_array()
    finite = np.isfinite(box) & np.isfinite(st.box_build)
    if not np.array_equal(np.isfinite(box), np.isfinite(st.box_build)):
        return True
    shift = float(np.max(np.abs(box[finite] - st.box_build[finite]), initial=0.0))
    d = nb.max_displacement(scene.x, scene.y, st.x_build, st.y_build)
    return 2.0 * d > st.skin or d + shift > st.skin


def _rebuild(scene, st):
    box = scene.box_array()
    while True:
        code = rebuild(scene.x, scene.y, scene.r, st.skin, box, st.row_start, st.pair_i,
                       st.pair_j, st.pair_ft, st.pair_mr, st.row_tmp, st.pi_tmp, st.pj_tmp,
                       st.ft_tmp, st.mr_tmp, st.wc_p, st.wc_w, st.x_build, st.y_build,
                       st.box_build, st.counters, True)
        if code == OK:
            break
        if st.counters[0] > st.pair_j.shape[0]:
            st.grow_pairs(int(st.counters[0]))
        if st.counters[1] > st.wc_p.shape[0]:
            st.grow_walls(int(st.counters[1]))
    st.r_build[:] = scene.r
    st.built = True


def _forces(scene, material, st, dt_slip, clear=True):
    compute_forces(scene.x, scene.y, scene.vx, scene.vy, scene.omega, scene.r, st.row_start,
                   st.pair_j, st.pair_ft, st.pair_mr, st.wc_p, st.wc_w, st.wall_ft,
                   st.wall_mr, scene.box_array(), material.kn, material.kt,
                   material.friction, material.wall_friction, material.platen,
                   material.rolling_friction, dt_slip, scene.fx, scene.fy, scene.torque,
                   st.wall_fn, st.wall_nc, st.counters, st.energy, clear)


# what the forces stored in a scene were computed from (and the forces themselves)
STAMPED = ("x", "y", "r", "vx", "vy", "omega", "fx", "fy", "torque")


def _stamp(scene, material, st):
    """Remember the state the stored forces belong to (copies, so that in-place edits
    of the scene's arrays are seen)."""
    st.stamp = (material, scene.skin, scene.box_array().tobytes(),
                tuple(_signature(getattr(scene, name)) for name in STAMPED))


def _signature(a):
    """What the forces read of an array: its type, shape and bytes (a byte comparison
    costs a fraction of np.array_equal's on the few disks of many calls)."""
    return (a.dtype.str, a.shape, a.tobytes()) if isinstance(a, np.ndarray) else None


def _unchanged(scene, material, st):
    """True if nothing the forces depend on changed since they were computed."""
    if st is None or st.stamp is None:
        return False
    mat, skin, box, arrays = st.stamp
    if mat != material or skin != scene.skin or box != scene.box_array().tobytes():
        return False
    for name, old in zip(STAMPED, arrays):
        sig = _signature(getattr(scene, name))
        if sig is None or sig != old:
            return False
    return True


def _prepare(scene, material):
    """Make the contact state match the scene; forces from positions and stored history.

    Idempotent: on an unchanged scene it reproduces the stored forces bitwise, so when
    nothing changed since the last force evaluation it does nothing (the readers —
    contacts, wall_forces, energy, … — are called many times per equilibrium check)."""
    if not isinstance(scene, Scene) or not isinstance(material, Material):
        _check_inputs(scene, material)  # raises TypeError naming the argument
    if _unchanged(scene, material, scene._contacts):
        return scene._contacts
    _check_inputs(scene, material)
    st = _state(scene)
    if _needs_rebuild(scene, st):
        _rebuild(scene, st)
    _forces(scene, material, st, 0.0)
    _stamp(scene, material, st)
    return st


def advance(scene, material, steps, dt=None, servo=None, track_energy=False,
            rebuild_every=0, *, threads=None):
    """Advance `scene` in place by `steps` steps and return it.

    dt [s]: None picks safe_dt(); above 0.5·√(m_min/kn) raises ValueError.
    servo: an engine.Servo holding the top wall at σv = F_top/(width·1 m); None keeps
    every wall where `scene.box` puts it. track_energy accumulates damping dissipation
    (friction dissipation and platen work are always kept); see energy().
    rebuild_every > 0 forces a neighbour rebuild at that interval (tests only).
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be a non-negative integer, got {steps!r}")
    threads = thr.count(threads)
    if servo is not None and not isinstance(servo, Servo):
        raise TypeError(f"servo must be an engine.Servo, got {type(servo).__name__}")
    if servo is not None and scene.box is None:
        raise ValueError("a servo needs a box: the top wall is the platen")
    st = _prepare(scene, material)
    if material.rolling_friction == 0.0 and (st.pair_mr.any() or st.wall_mr.any()):
        st.pair_mr[:] = 0.0  # no rolling spring: no moments kept (rebuilds skip them)
        st.wall_mr[:] = 0.0
    dt = _resolve_dt(scene, material, dt)
    mass, inertia = masses(scene.r, material)
    box = scene.box_array()
    servo_on = servo is not None
    target = servo.sigma_v * scene.width if servo_on else 0.0
    gain = servo.gain if servo_on else 0.5
    vmax = 0.0
    if servo_on:
        vmax = servo.max_speed if servo.max_speed is not None else \
            servo.speed_cap * float(scene.r.min()) / dt
    done = 0
    parallel = threads > 1
    with thr.numba_threads(threads) if parallel else contextlib.nullcontext():
        while done < steps:
            args = (steps - done, scene.x, scene.y, scene.vx, scene.vy, scene.omega,
                    scene.r, mass, inertia, 1.0 / mass, 1.0 / inertia, scene.fx, scene.fy,
                    scene.torque, st.row_start, st.pair_i, st.pair_j, st.pair_ft,
                    st.pair_mr, st.row_tmp, st.pi_tmp, st.pj_tmp, st.ft_tmp, st.mr_tmp,
                    st.wc_p, st.wc_w, st.wall_ft, st.wall_mr, box, st.box_build,
                    st.x_build, st.y_build, st.wall_fn, st.wall_nc, st.counters, st.energy,
                    material.kn, material.kt, material.friction, material.wall_friction,
                    material.platen, material.rolling_friction, 0.0, -material.gravity,
                    material.damping, dt, st.skin, servo_on, target, gain, vmax,
                    track_energy, rebuild_every)
            if parallel:
                k, code = thr.run_steps(threads, st, args,
                                        material.rolling_friction > 0.0)
            else:
                k, code = run_steps(*args)
            done += k
            if code != OK:  # a rebuild ran out of room mid-step: grow, finish that step
                _rebuild(scene, st)
                _forces(scene, material, st, dt, clear=False)
                done += 1
    scene.t += steps * dt
    scene.steps += steps
    st.dt = dt
    _stamp(scene, material, st)
    return scene


def contacts(scene, material):
    """Active disk–disk contacts as arrays: i, j (i < j), fn [N] ≥ 0 compressive,
    ft [N] along t = n rotated +90°, nx, ny (unit normal from i to j)."""
    st = _prepare(scene, material)
    n_pairs = int(st.counters[0])
    i = st.pair_i[:n_pairs].astype(np.int64)
    j = st.pair_j[:n_pairs].astype(np.int64)
    dx = scene.x[j] - scene.x[i]
    dy = scene.y[j] - scene.y[i]
    d = np.sqrt(dx * dx + dy * dy)  # the kernel's arithmetic, so fn matches it bitwise
    overlap = scene.r[i] + scene.r[j] - d
    on = overlap > 0.0
    d = np.where(d[on] > 0.0, d[on], 1.0)
    return {
        "i": i[on].copy(), "j": j[on].copy(),
        "fn": material.kn * overlap[on], "ft": st.pair_ft[:n_pairs][on].copy(),
        "nx": dx[on] / d, "ny": dy[on] / d,
    }


def wall_contacts(scene, material):
    """Active disk–wall contacts: p (disk), wall (0 left, 1 right, 2 bottom, 3 top),
    fn [N], ft [N] and the unit normal nx, ny pointing from the wall into the disk."""
    st = _prepare(scene, material)
    n_wc = int(st.counters[1])
    p = st.wc_p[:n_wc].astype(np.int64)
    w = st.wc_w[:n_wc].astype(np.int64)
    box = scene.box_array()
    gap = np.select([w == 0, w == 1, w == 2], [scene.x[p] - box[0], box[1] - scene.x[p],
                                                scene.y[p] - box[2]], box[3] - scene.y[p])
    overlap = scene.r[p] - gap
    on = overlap > 0.0
    nx = np.array([1.0, -1.0, 0.0, 0.0])[w[on]]
    ny = np.array([0.0, 0.0, 1.0, -1.0])[w[on]]
    return {"p": p[on].copy(), "wall": w[on].copy(), "fn": material.kn * overlap[on],
            "ft": st.wall_ft[p[on], w[on]], "nx": nx, "ny": ny}


def wall_forces(scene, material):
    """Normal force magnitudes [N] on the (left, right, bottom, top) walls."""
    st = _prepare(scene, material)
    return tuple(float(f) for f in st.wall_fn)


def energy(scene, material):
    """Energy budget [J]: kinetic (translational, rotational, at the full step), elastic
    (springs), gravitational potential (relative to y = 0), and the accumulated damping
    dissipation (if tracked), friction dissipation and work done by the servo platen."""
    st = _prepare(scene, material)
    m, inertia = masses(scene.r, material)
    h = 0.5 * st.dt
    c = 1.0 + 0.5 * material.damping * h
    a = (1.0 - 0.5 * material.damping * h) / c
    # velocities at the full step: half a step of eq. (1) from the stored half step
    vx = a * scene.vx + h / c * scene.fx / m
    vy = a * scene.vy + h / c * (scene.fy / m - material.gravity)
    w = a * scene.omega + h / c * scene.torque / inertia
    box = scene.box_array()
    elastic = elastic_energy(scene.x, scene.y, scene.r, st.pair_i, st.pair_j, st.pair_ft,
                             st.pair_mr, st.counters[0], st.wc_p, st.wc_w, st.counters[1],
                             st.wall_ft, st.wall_mr, box, material.kn, material.kt,
                             material.rolling_friction > 0.0)
    return {
        "kinetic": float(0.5 * np.sum(m * (vx * vx + vy * vy))),
        "rotational": float(0.5 * np.sum(inertia * w * w)),
        "elastic": float(elastic),
        "gravitational": float(np.sum(m * material.gravity * scene.y)),
        "damping_dissipated": float(st.energy[0]),
        "friction_dissipated": float(st.energy[1]),
        "platen_work": float(st.energy[2]),
    }


def sigma_v(scene, material):
    """Vertical stress on the top platen σv = F_top/(W·1 m) [Pa]."""
    return wall_forces(scene, material)[3] / scene.width
