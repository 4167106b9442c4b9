"""The arrays every VTK writer gives a frame: point data of the disks, cell data of the
contacts and walls, field data (the same names in .vtp and .vtkhdf)."""

import numpy as np

from . import quantities


def point_data(fr):
    """{name: array} of the disks: radius [m], diameter_mm, velocity [m/s] (3),
    omega [rad/s], force [N] (3: the sum of the contact forces), torque [N·m] (of the
    contact forces about the centre), stress [Pa] (3: Love–Weber xx, yy, xy)."""
    loads = quantities.particle_loads(fr)
    zeros = np.zeros(len(fr["r"]))
    return {"radius": np.asarray(fr["r"], float),
            "diameter_mm": 2e3 * np.asarray(fr["r"], float),
            "velocity": np.column_stack([fr["vx"], fr["vy"], zeros]),
            "omega": np.asarray(fr["omega"], float),
            "force": np.column_stack([loads["force"], zeros]),
            "torque": loads["torque"],
            "stress": loads["stress"]}


STRESS_COMPONENTS = ("xx", "yy", "xy")


def contact_data(fr):
    c = fr["contacts"]
    return {"fn": np.asarray(c["fn"], float), "ft": np.asarray(c["ft"], float)}


def wall_data(fr):
    """Per wall (left, right, bottom, top): wall id 0-3 and its normal force [N]."""
    fw = np.zeros(4)
    w = fr.get("wall_contacts")
    if w is not None and len(w["p"]):
        np.add.at(fw, np.asarray(w["wall"], np.int64), np.asarray(w["fn"], float))
    return {"wall": np.arange(4, dtype=float), "fn": fw}


def wall_points(fr):
    """The 8 end points (z = 0) of the four wall segments."""
    seg = quantities.walls(fr["box"]).reshape(-1, 2)
    return np.column_stack([seg, np.zeros(len(seg))])
