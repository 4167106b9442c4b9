"""What the exports compute from one frame (a named state or a snapshot): the contact
normals (from the centres where a snapshot stores none), the force sum, contact torque
and Love–Weber stress of every particle, the four walls as geometry, the frame's field
data and the size class of every particle.

Conventions are the engine's (engine.analysis.stress): on a disk pair (i, j) with unit
normal n from i to j the force on j is F = fn n + ft t (t = n rotated +90°), applied at
x_j − r_j n, and −F on i at x_i + r_i n; a wall contact pushes its disk p with
fn n + ft t (n from the wall into the disk) at x_p − r_p n. Forces are contact forces
only (no gravity). The stress of particle p is

    σ_p = −(1/A_p) Σ_c f_c ⊗ l_c      (A_p = π r_p², l_c = contact point − centre)

symmetrised, compression positive, per unit depth (L = 1 m) as the specimen average,
so Σ_p A_p σ_p / A (A the box area) is the engine's Love–Weber stress.
"""

import numpy as np

from ...analysis import void_ratio

WALL_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def normals(fr):
    """(nx, ny) of the disk–disk contacts: stored (named states) or from the centres
    (snapshots), with the kernel's arithmetic."""
    c = fr["contacts"]
    if "nx" in c:
        return np.asarray(c["nx"], float), np.asarray(c["ny"], float)
    i, j = np.asarray(c["i"], np.int64), np.asarray(c["j"], np.int64)
    dx = np.asarray(fr["x"], float)[j] - np.asarray(fr["x"], float)[i]
    dy = np.asarray(fr["y"], float)[j] - np.asarray(fr["y"], float)[i]
    d = np.sqrt(dx * dx + dy * dy)
    d = np.where(d > 0.0, d, 1.0)
    return dx / d, dy / d


def particle_loads(fr):
    """{force (n, 2) [N], torque (n,) [N·m], stress (n, 3) [Pa] as xx, yy, xy} of every
    particle, from its disk–disk and wall contacts."""
    r = np.asarray(fr["r"], float)
    n = len(r)
    c, w = fr["contacts"], fr.get("wall_contacts") or {"p": [], "wall": [], "fn": [],
                                                        "ft": []}
    i, j = np.asarray(c["i"], np.int64), np.asarray(c["j"], np.int64)
    nx, ny = normals(fr)
    fn, ft = np.asarray(c["fn"], float), np.asarray(c["ft"], float)
    fx, fy = fn * nx - ft * ny, fn * ny + ft * nx              # force on j
    p = np.asarray(w["p"], np.int64)
    wn = WALL_NORMALS[np.asarray(w["wall"], np.int64)].reshape(-1, 2)
    wfn, wft = np.asarray(w["fn"], float), np.asarray(w["ft"], float)
    wfx, wfy = wfn * wn[:, 0] - wft * wn[:, 1], wfn * wn[:, 1] + wft * wn[:, 0]
    # every contact as (particle, force on it, lever arm l = contact point − centre)
    who = np.concatenate([j, i, p])
    f = np.concatenate([np.column_stack([fx, fy]), -np.column_stack([fx, fy]),
                        np.column_stack([wfx, wfy])])
    nrm = np.concatenate([np.column_stack([nx, ny]), np.column_stack([nx, ny]), wn])
    sign = np.concatenate([-np.ones(len(j)), np.ones(len(i)), -np.ones(len(p))])
    lever = (sign * r[who])[:, None] * nrm
    def per_particle(values):
        return np.bincount(who, weights=values, minlength=n)

    force = np.column_stack([per_particle(f[:, 0]), per_particle(f[:, 1])])
    torque = per_particle(lever[:, 0] * f[:, 1] - lever[:, 1] * f[:, 0])
    area = np.pi * r * r
    sxx = -per_particle(f[:, 0] * lever[:, 0]) / area
    syy = -per_particle(f[:, 1] * lever[:, 1]) / area
    sxy = -0.5 * per_particle(f[:, 0] * lever[:, 1] + f[:, 1] * lever[:, 0]) / area
    return {"force": force, "torque": torque, "stress": np.column_stack([sxx, syy, sxy])}


def walls(box):
    """The four walls (left, right, bottom, top) as segments [(x0, y0), (x1, y1)] [m]."""
    x0, x1, y0, y1 = (float(v) for v in box)
    return np.array([[[x0, y0], [x0, y1]], [[x1, y0], [x1, y1]],
                     [[x0, y0], [x1, y0]], [[x0, y1], [x1, y1]]])


def field_data(fr):
    """The frame's scalars: sigma_v_mpa, e, steps, round, t (and check, n_particles).
    A named state stores no σv, e or round: σv is its top wall's normal force over the
    width, e from its radii and box, round −1 (not recorded)."""
    x0, x1, y0, y1 = (float(v) for v in fr["box"])
    if "sigma_v_mpa" in fr:
        sv, e = float(fr["sigma_v_mpa"]), float(fr["e"])
    else:
        w = fr["wall_contacts"]
        top = np.asarray(w["wall"]) == 3
        sv = float(np.sum(np.asarray(w["fn"], float)[top])) / (x1 - x0) / 1e6
        e = float(void_ratio(np.asarray(fr["r"], float), x1 - x0, y1 - y0))
    return {"sigma_v_mpa": sv, "e": e, "steps": int(fr["steps"]),
            "round": int(fr.get("round", -1)), "t": float(fr["t"]),
            "check": int(fr.get("check", -1)), "n_particles": int(len(fr["r"]))}


def size_classes(initial_r):
    """The radii classes of the initial specimen, largest first [m]."""
    return np.unique(np.asarray(initial_r, float))[::-1]


def size_type(r, classes):
    """LAMMPS atom types: 1 … K for a radius equal to one of the K initial classes
    (largest first: an intact grain), K + 1 + m for a fragment, m = ⌊log2(r_min / r)⌋
    clipped at 0 (r_min the smallest initial radius): K + 1 a fragment larger than
    r_min / 2, K + 2 one in (r_min / 4, r_min / 2], and so on."""
    r = np.asarray(r, float)
    k = len(classes)
    t = np.zeros(len(r), np.int64)
    for m, rc in enumerate(classes):
        t[r == rc] = m + 1
    frag = t == 0
    if frag.any():
        octave = np.floor(np.log2(float(classes[-1]) / r[frag])).astype(np.int64)
        t[frag] = k + 1 + np.maximum(octave, 0)
    return t
