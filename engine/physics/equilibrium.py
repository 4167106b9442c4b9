"""When is a state "stable"? The unbalanced-force criterion of docs/model.md §7.

Protocols decide, they never integrate: `settle` only calls `advance` in chunks and
reads the state between them; every decision is keyed to step counts and state.
"""

import math
from dataclasses import dataclass

import numpy as np

from .dynamics import advance, contacts, masses, sigma_v, wall_contacts


class NonFiniteState(ValueError):
    """The state holds NaN or infinity: the run cannot go on (the spec's material or
    time step is not sane for its specimen)."""


def check_finite(scene):
    """Raise NonFiniteState naming the first non-finite position, velocity, spin, force
    or torque (one vectorised pass per array; cheap next to the steps between two
    checks)."""
    for name in ("x", "y", "vx", "vy", "omega", "fx", "fy", "torque"):
        a = getattr(scene, name)
        ok = np.isfinite(a)
        if not ok.all():
            k = int(np.flatnonzero(~ok)[0])
            raise NonFiniteState(
                f"the state is not finite at step {int(scene.steps)}: {name}[{k}] = "
                f"{float(a[k])!r} ({int((~ok).sum())} such entries); NaN or infinity "
                f"means the material or the time step is not sane for this specimen")
    if scene.box is not None and not all(map(math.isfinite, scene.box)):
        raise NonFiniteState(f"the state is not finite at step {int(scene.steps)}: the "
                             f"box is {scene.box}")


def unbalanced_force_ratio(scene, material, trim_fraction=0.01):
    """Mean |net force| over non-rattler disks / mean contact force [-].

    Rattlers (fewer than two contacts, walls included) are left out, and so is the
    trim_fraction of disks with the largest net force (at least one disk when
    trim_fraction > 0): a single trapped disk oscillating forever must not hold the
    whole specimen "unstable" (docs/model.md §7). Returns (trimmed, untrimmed); NaN when
    nothing is in contact.
    """
    c = contacts(scene, material)
    wc = wall_contacts(scene, material)
    forces = np.concatenate([np.hypot(c["fn"], c["ft"]), np.hypot(wc["fn"], wc["ft"])])
    if forces.size == 0:
        return float("nan"), float("nan")
    mean_contact = float(forces.mean())
    nc = np.bincount(c["i"], minlength=scene.n) + np.bincount(c["j"], minlength=scene.n) \
        + np.bincount(wc["p"], minlength=scene.n)
    m, _ = masses(scene.r, material)
    net = np.hypot(scene.fx, scene.fy - m * material.gravity)[nc >= 2]
    if net.size == 0 or mean_contact == 0.0:
        return float("nan"), float("nan")
    untrimmed = float(net.mean()) / mean_contact
    if trim_fraction > 0.0:
        drop = max(1, int(trim_fraction * net.size))
        net = np.sort(net)[: max(net.size - drop, 1)]
    return float(net.mean()) / mean_contact, untrimmed


def inertial_number(scene, density, sigma):
    """Inertial number I = ε̇·d̄·√(ρ/σ) [-] from the specimen's own motion (docs/model.md §7).

    ε̇ = 2·v̄/H with v̄ the mean translational speed of the disks and H the box height:
    a uniform vertical strain rate ε̇ moves the disks at ε̇·y, whose mean is ε̇·H/2, and
    random motion counts too. σ [Pa] is the stress the specimen is held at (the servo
    target), not the platen's reading, which is 0 while a collapse leaves it off contact;
    d̄ = mean diameter. Returns 0 for an empty scene or σ ≤ 0."""
    if scene.n == 0 or not sigma > 0:
        return 0.0
    height = scene.box[3] - scene.box[2]
    rate = 2.0 * float(np.mean(np.hypot(scene.vx, scene.vy))) / height
    return rate * 2.0 * float(np.mean(scene.r)) * float(np.sqrt(density / sigma))


@dataclass
class Settled:
    steps: int           # steps taken
    converged: bool
    ratio: float         # last trimmed unbalanced-force ratio
    ratio_untrimmed: float
    sigma_v: float       # last platen stress [Pa] (NaN without a box)


def settle(scene, material, servo=None, dt=None, tolerance=1e-3, check_interval=100,
           consecutive=3, stress_tolerance=0.01, trim_fraction=0.01, max_steps=1_000_000,
           on_check=None):
    """Advance until stable: ratio < tolerance and, with a servo, |σv − target| <
    stress_tolerance·target, held for `consecutive` checks every `check_interval` steps.

    on_check(scene, settled) is called after every check (progress, recording).
    """
    held = 0
    taken = 0
    ratio = untrimmed = sv = float("nan")
    while taken < max_steps:
        k = min(check_interval, max_steps - taken)
        advance(scene, material, k, dt=dt, servo=servo)
        taken += k
        check_finite(scene)
        ratio, untrimmed = unbalanced_force_ratio(scene, material, trim_fraction)
        sv = sigma_v(scene, material) if scene.box is not None else float("nan")
        ok = ratio < tolerance
        if servo is not None:
            ok = ok and abs(sv - servo.sigma_v) <= stress_tolerance * servo.sigma_v
        held = held + 1 if ok else 0
        state = Settled(taken, held >= consecutive, ratio, untrimmed, sv)
        if on_check is not None:
            on_check(scene, state)
        if held >= consecutive:
            return state
    return Settled(taken, False, ratio, untrimmed, sv)
