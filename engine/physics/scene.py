"""The simulated state: disks as a structure of arrays, four rigid walls, contact state.

A Scene holds data, not behaviour; `engine.advance` and friends act on it.
"""

import math

import numpy as np

WALL_NAMES = ("left", "right", "bottom", "top")


def _vector(name, values, n=None):
    a = np.array(values, dtype=np.float64, copy=True).reshape(-1)
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} has {a.shape[0]} entries, expected {n} (one per disk)")
    return a


class Scene:
    """Disks of unit thickness in an optional box of rigid walls (SI units).

    x, y [m] centres, r [m] radii, vx, vy [m/s] velocities, omega [rad/s] spins
    (counter-clockwise positive); box = (xmin, xmax, ymin, ymax) [m] of the wall faces
    or None for no walls. Assigning a new box between calls moves the walls; during
    `advance` with a servo the top wall moves and `box` follows it. t [s] is the
    simulated time, `steps` the number of steps taken. fx, fy [N] and torque [N·m] are
    the forces of the last force evaluation. `skin` [m] is the Verlet skin (None: 0.2 ×
    the smallest radius).
    """

    def __init__(self, x, y, r, vx=None, vy=None, omega=None, box=None):
        self.r = _vector("r", r)
        n = self.r.shape[0]
        self.x = _vector("x", x, n)
        self.y = _vector("y", y, n)
        self.vx = np.zeros(n) if vx is None else _vector("vx", vx, n)
        self.vy = np.zeros(n) if vy is None else _vector("vy", vy, n)
        self.omega = np.zeros(n) if omega is None else _vector("omega", omega, n)
        self.box = box
        self.t = 0.0
        self.steps = 0
        self.skin = None
        self.fx = np.zeros(n)
        self.fy = np.zeros(n)
        self.torque = np.zeros(n)
        self._contacts = None  # ContactState, built on first use
        validate(self)

    @property
    def n(self):
        return self.r.shape[0]

    @property
    def box(self):
        if self._box is None:
            return None
        return tuple(float(v) for v in self._box)

    @box.setter
    def box(self, value):
        if value is None:
            self._box = None
            return
        b = np.array(value, dtype=np.float64).reshape(-1)
        if b.shape[0] != 4:
            raise ValueError(f"box must be (xmin, xmax, ymin, ymax), got {value!r}")
        if not np.all(np.isfinite(b)):
            raise ValueError(f"box must be finite, got {value!r}")
        if not (b[0] < b[1] and b[2] < b[3]):
            raise ValueError(f"box needs xmin < xmax and ymin < ymax, got {value!r}")
        self._box = b

    @property
    def width(self):
        """Inner width of the box [m]."""
        return float(self._box[1] - self._box[0])

    @property
    def height(self):
        """Inner height of the box [m]."""
        return float(self._box[3] - self._box[2])

    def box_array(self):
        """The wall faces as a float64 array; ±inf when there are no walls."""
        if self._box is None:
            return np.array([-np.inf, np.inf, -np.inf, np.inf])
        return self._box


def _first_bad(name, a, bad, why):
    k = int(np.flatnonzero(bad)[0])
    return ValueError(f"{name}[{k}] = {a[k]!r}: {why} ({int(bad.sum())} such entries)")


def validate(scene):
    """Raise ValueError naming the first problem: shapes, NaN, radii, disks outside."""
    n = scene.r.shape[0]
    for name in ("x", "y", "r", "vx", "vy", "omega"):
        a = getattr(scene, name)
        if not isinstance(a, np.ndarray) or a.dtype != np.float64 or a.ndim != 1 \
                or not a.flags.c_contiguous:
            a = _vector(name, a)
            setattr(scene, name, a)
        if a.shape[0] != n:
            raise ValueError(f"{name} has {a.shape[0]} entries, expected {n} (one per disk)")
        bad = ~np.isfinite(a)
        if bad.any():
            raise _first_bad(name, a, bad, "must be finite (no NaN or inf)")
    bad = scene.r <= 0.0
    if bad.any():
        raise _first_bad("r", scene.r, bad, "radii must be positive")
    if scene._box is not None:
        xmin, xmax, ymin, ymax = scene._box
        out = (scene.x <= xmin) | (scene.x >= xmax) | (scene.y <= ymin) | (scene.y >= ymax)
        if out.any():
            k = int(np.flatnonzero(out)[0])
            raise ValueError(
                f"disk {k} at ({scene.x[k]!r}, {scene.y[k]!r}) is outside the box "
                f"{scene.box} ({int(out.sum())} disks outside)")
    if scene.skin is not None and not (math.isfinite(scene.skin) and scene.skin > 0):
        raise ValueError(f"skin must be a positive length, got {scene.skin!r}")


class ContactState:
    """Verlet list with shear history, wall candidates and their history, wall loads.

    pair_mr, wall_mr hold the rolling moments [N·m] (stay zero without rolling
    resistance).

    Fixed-capacity buffers; kernels report overflow and Python grows them.
    """

    def __init__(self, n, skin):
        self.n = n
        self.skin = skin
        cap = 8 * n + 64
        # unsigned indices: numba then skips negative-index wraparound in hot loops
        self.row_start = np.zeros(n + 1, np.uint32)
        self.pair_i = np.zeros(cap, np.uint32)
        self.pair_j = np.zeros(cap, np.uint32)
        self.pair_ft = np.zeros(cap)
        self.pair_mr = np.zeros(cap)
        self._alloc_tmp(cap)
        wcap = n + 16
        self.wc_p = np.zeros(wcap, np.uint32)
        self.wc_w = np.zeros(wcap, np.uint32)
        self.wall_ft = np.zeros((n, 4))
        self.wall_mr = np.zeros((n, 4))
        self.x_build = np.zeros(n)
        self.y_build = np.zeros(n)
        self.r_build = np.zeros(n)
        self.box_build = np.zeros(4)
        self.built = False                        # the list matches x_build, r_build
        self.wall_fn = np.zeros(4)
        self.wall_nc = np.zeros(4, np.int64)
        self.counters = np.zeros(3, np.int64)   # n_pairs, n_wall, n_rebuilds
        self.energy = np.zeros(3)                 # damping, friction, wall work [J]
        self.dt = 0.0                             # the last step used [s]
        self.stamp = None                         # what the stored forces belong to

    def _alloc_tmp(self, cap):
        self.row_tmp = np.zeros(self.n + 1, np.uint32)
        self.pi_tmp = np.zeros(cap, np.uint32)
        self.pj_tmp = np.zeros(cap, np.uint32)
        self.ft_tmp = np.zeros(cap)
        self.mr_tmp = np.zeros(cap)

    def grow_pairs(self, needed):
        cap = int(needed * 1.5) + 64
        for name in ("pair_i", "pair_j", "pair_ft", "pair_mr"):
            old = getattr(self, name)
            new = np.zeros(cap, old.dtype)
            k = min(old.shape[0], cap)
            new[:k] = old[:k]
            setattr(self, name, new)
        self._alloc_tmp(cap)

    def grow_walls(self, needed):
        cap = int(needed * 1.5) + 16
        self.wc_p = np.zeros(cap, np.uint32)
        self.wc_w = np.zeros(cap, np.uint32)

    def permute(self, order):
        """Re-index after the disks were reordered: new disk k = old disk order[k]."""
        new_of_old = np.empty_like(order)
        new_of_old[order] = np.arange(order.shape[0])
        return self.reindex(new_of_old, order.shape[0])

    def reindex(self, new_of_old, n_new):
        """A contact state for a new set of disks: old disk k becomes new_of_old[k], or
        is gone where that is −1. Shear history follows surviving pairs; pairs with a
        removed disk are dropped. The list must then be rebuilt (built = False)."""
        npairs = int(self.counters[0])
        a = new_of_old[self.pair_i[:npairs].astype(np.int64)]
        b = new_of_old[self.pair_j[:npairs].astype(np.int64)]
        mr = self.pair_mr[:npairs]
        keep = (a >= 0) & (b >= 0) & ((self.pair_ft[:npairs] != 0.0) | (mr != 0.0))
        # a pair swapped i↔j flips n and t: the force on the new j is minus the force on
        # the old j, and t flipped too, so ft (along t, force on j) keeps its sign
        lo, hi = np.minimum(a, b)[keep], np.maximum(a, b)[keep]
        ft = self.pair_ft[:npairs][keep]
        # the rolling moment on j: a swap makes it the moment on the old i, −mr
        mr = np.where(a < b, mr, -mr)[keep]
        srt = np.lexsort((hi, lo))
        out = ContactState(n_new, self.skin)
        m = lo.shape[0]
        if m > out.pair_j.shape[0]:
            out.grow_pairs(m)
        out.row_start[:] = np.searchsorted(lo[srt], np.arange(n_new + 1))
        out.pair_i[:m] = lo[srt]
        out.pair_j[:m] = hi[srt]
        out.pair_ft[:m] = ft[srt]
        out.pair_mr[:m] = mr[srt]
        out.counters[0] = m
        out.counters[2] = self.counters[2]
        alive = new_of_old >= 0
        out.wall_ft[new_of_old[alive]] = self.wall_ft[alive]
        out.wall_mr[new_of_old[alive]] = self.wall_mr[alive]
        out.energy[:] = self.energy
        out.dt = self.dt
        return out
