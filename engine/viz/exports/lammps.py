"""OVITO series as LAMMPS text dumps (`dump custom`): one file per series, a frame per
state or snapshot.

    ITEM: TIMESTEP              the step count
    ITEM: BOX BOUNDS ff ff pp   the oedometer box [m]; z from −0.5 to 0.5 m: the 2D model
                                is per unit depth (L = 1 m, as the Love–Weber stress),
                                and LAMMPS's own 2D boxes straddle z = 0 the same way
    ITEM: ATOMS id type x y z radius vx vy vz omegaz fx fy fz tqz

SI units, z = vz = fz = 0; omegaz the spin [rad/s], fx fy the sum of the contact forces
[N], tqz their torque about the centre [N·m]. Ids run 1…n within each frame (a grain
that breaks is replaced by new particles). Types by size class (quantities.size_type):
1…K the K radii of the initial specimen, largest first; K + 1, K + 2, … fragments by
octave below the smallest initial radius.
"""

import io

import numpy as np

from . import quantities

COLUMNS = ("id", "type", "x", "y", "z", "radius", "vx", "vy", "vz", "omegaz", "fx", "fy",
           "fz", "tqz")
Z_BOUNDS = (-0.5, 0.5)


def frame(fr, classes):
    """One frame of the dump (`classes`: the initial radii classes, largest first)."""
    n = len(fr["x"])
    xmin, xmax, ymin, ymax = (float(v) for v in fr["box"])
    head = (f"ITEM: TIMESTEP\n{int(fr['steps'])}\nITEM: NUMBER OF ATOMS\n{n}\n"
            f"ITEM: BOX BOUNDS ff ff pp\n{xmin!r} {xmax!r}\n{ymin!r} {ymax!r}\n"
            f"{Z_BOUNDS[0]!r} {Z_BOUNDS[1]!r}\nITEM: ATOMS {' '.join(COLUMNS)}\n")
    loads = quantities.particle_loads(fr)
    z = np.zeros(n)
    table = np.column_stack([np.arange(1, n + 1), quantities.size_type(fr["r"], classes),
                             fr["x"], fr["y"], z, fr["r"], fr["vx"], fr["vy"], z,
                             fr["omega"], loads["force"][:, 0], loads["force"][:, 1], z,
                             loads["torque"]])
    buf = io.StringIO()
    np.savetxt(buf, table, fmt=["%d", "%d"] + ["%.17g"] * (len(COLUMNS) - 2))
    return head + buf.getvalue()


def write_series(out_dir, name, frames, tick, classes):
    with open(out_dir / f"{name}.dump", "w", encoding="ascii") as f:
        for fr in frames:
            f.write(frame(fr, classes))
            tick()
    return [f"{name}.dump"]
