"""Particle breakage: the criterion of eqs. (2)–(4) and the 8-fragment split
(docs/model.md §3).

Topology changes happen only here, between calls to advance (LAMMPS's pre_exchange):
the broken disks are replaced, their contacts dropped, and the list is rebuilt.
"""

from dataclasses import dataclass

import numpy as np

from .dynamics import contacts, wall_contacts
from .scene import Scene
from .specimen import spatial_sort

L = 1.0  # out-of-plane thickness [m]
RADIUS_SHRINK = 1.0 - 1e-9  # fragments touch exactly; shrink against round-off overlaps
MIN_RADIUS_TOL = 1e-6  # fragment radii land exactly on R_min: compare with a tolerance

# fragment layout in the frame (e1 along F1, e2 = e1 rotated +90°), in units of R:
# two halves R/2 either side of the loading line, R/3 at the loading points, four R/6
FRAGMENT_E1 = np.array([0.0, 0.0, 2 / 3, -2 / 3, 2 / 3, 2 / 3, -2 / 3, -2 / 3])
FRAGMENT_E2 = np.array([0.5, -0.5, 0.0, 0.0, 0.5, -0.5, 0.5, -0.5])
FRAGMENT_R = np.array([1 / 2, 1 / 2, 1 / 3, 1 / 3, 1 / 6, 1 / 6, 1 / 6, 1 / 6])


@dataclass(frozen=True)
class Criterion:
    """Eqs. (2)–(4) in SI: T = (2/Nc)^a·F1/(π L R) ≥ T_cr = strength·(ref_radius/R)^b,
    for disks with Nc ≥ 2 and R ≥ min_radius. strength, ref_radius, min_radius [Pa, m, m]."""

    a: float
    b: float
    ref_radius: float
    strength: float
    min_radius: float


def particle_loads(scene, material):
    """Per disk: number of contacts Nc (walls included), the largest normal force F1 [N]
    and the unit normal (nx, ny) of that contact (sign irrelevant)."""
    c = contacts(scene, material)
    w = wall_contacts(scene, material)
    p = np.concatenate([c["i"], c["j"], w["p"]])
    fn = np.concatenate([c["fn"], c["fn"], w["fn"]])
    nx = np.concatenate([c["nx"], c["nx"], w["nx"]])
    ny = np.concatenate([c["ny"], c["ny"], w["ny"]])
    on = fn > 0.0
    p, fn, nx, ny = p[on], fn[on], nx[on], ny[on]
    nc = np.bincount(p, minlength=scene.n)
    f1 = np.zeros(scene.n)
    e1x = np.ones(scene.n)
    e1y = np.zeros(scene.n)
    if p.size:
        order = np.lexsort((fn, p))           # by disk, then ascending force
        ps = p[order]
        last = np.flatnonzero(np.r_[ps[1:] != ps[:-1], True])  # max force of each disk
        k = order[last]
        f1[p[k]] = fn[k]
        e1x[p[k]] = nx[k]
        e1y[p[k]] = ny[k]
    return nc, f1, e1x, e1y


def tensile_stress(nc, f1, r, a):
    """Eqs. (2)–(3): T = (2/Nc)^a · F1/(π L R) [Pa]; 0 where Nc < 2."""
    fc = np.where(nc >= 2, (2.0 / np.maximum(nc, 1)) ** a, 0.0)
    return fc * f1 / (np.pi * L * r)


def strength(r, crit):
    """Eq. (4): T_cr(R) = T_r (R_r/R)^b [Pa]."""
    return crit.strength * (crit.ref_radius / r) ** crit.b


def breakable(scene, material, crit):
    """Mask of the disks that break now, and the direction e1 of their F1."""
    nc, f1, e1x, e1y = particle_loads(scene, material)
    t = tensile_stress(nc, f1, scene.r, crit.a)
    big_enough = scene.r >= crit.min_radius * (1.0 - MIN_RADIUS_TOL)
    mask = (nc >= 2) & big_enough & (t >= strength(scene.r, crit))
    return mask, e1x, e1y


def fragments(x, y, r, vx, vy, omega, e1x, e1y):
    """The eight fragments of each parent (docs/model.md §3), oriented by F1.

    All inputs are arrays over the parents; returns arrays of 8·n fragments (parent by
    parent) with the parents' rigid-body motion: v = v_p + ω_p × (x − x_p), ω = ω_p."""
    e2x, e2y = -e1y, e1x
    ox = np.outer(r, FRAGMENT_E1) * e1x[:, None] + np.outer(r, FRAGMENT_E2) * e2x[:, None]
    oy = np.outer(r, FRAGMENT_E1) * e1y[:, None] + np.outer(r, FRAGMENT_E2) * e2y[:, None]
    fr = np.outer(r, FRAGMENT_R) * RADIUS_SHRINK
    fvx = vx[:, None] - omega[:, None] * oy
    fvy = vy[:, None] + omega[:, None] * ox
    fw = np.repeat(omega[:, None], 8, axis=1)
    return ((x[:, None] + ox).ravel(), (y[:, None] + oy).ravel(), fr.ravel(),
            fvx.ravel(), fvy.ravel(), fw.ravel())


def break_disks(scene, mask, e1x, e1y):
    """A new Scene with the masked disks replaced by their fragments.

    Survivors keep their contacts and shear history; every contact of a broken disk is
    removed (the paper's rule 5). The disks are then sorted by cell for locality."""
    keep = ~mask
    parents = np.flatnonzero(mask)
    fx, fy, fr, fvx, fvy, fw = fragments(scene.x[parents], scene.y[parents],
                                         scene.r[parents], scene.vx[parents],
                                         scene.vy[parents], scene.omega[parents],
                                         e1x[parents], e1y[parents])
    n_keep = int(keep.sum())
    out = Scene(np.r_[scene.x[keep], fx], np.r_[scene.y[keep], fy], np.r_[scene.r[keep], fr],
                np.r_[scene.vx[keep], fvx], np.r_[scene.vy[keep], fvy],
                np.r_[scene.omega[keep], fw], box=scene.box)
    out.t = scene.t
    out.steps = scene.steps
    out.skin = scene.skin
    if scene._contacts is not None:
        new_of_old = np.full(scene.n, -1, np.int64)
        new_of_old[keep] = np.arange(n_keep)
        out._contacts = scene._contacts.reindex(new_of_old, out.n)
    spatial_sort(out)
    return out
