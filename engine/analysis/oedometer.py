"""Oedometer quantities from a state: void ratio, wall stresses, K0, coordination."""

import numpy as np


def void_ratio(r, width, height):
    """2D void ratio e = (A_box − ΣπR²)/ΣπR² [-] (docs/model.md §4; overlaps neglected).

    r [m] radii of the disks present, width, height [m] of the box between wall faces."""
    solid = float(np.sum(np.pi * np.asarray(r) ** 2))
    return (width * height - solid) / solid


def wall_stresses(wall_forces, width, height):
    """(σv, σh, K0) from the (left, right, bottom, top) wall normal forces [N].

    σv = F_top/(W·1 m), σh = ½(F_left + F_right)/(H·1 m), K0 = σh/σv (docs/model.md §4)."""
    left, right, _bottom, top = wall_forces
    sv = top / width
    sh = 0.5 * (left + right) / height
    return sv, sh, (sh / sv if sv > 0 else float("nan"))


def coordination(i, j, n, wall_p=None, exclude_rattlers=False):
    """Mean number of contacts per disk [-] from contact index arrays.

    wall_p: disks of the wall contacts, counted when given. exclude_rattlers: average
    only over disks with at least two contacts."""
    nc = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    if wall_p is not None:
        nc = nc + np.bincount(wall_p, minlength=n)
    if exclude_rattlers:
        nc = nc[nc >= 2]
    return float(nc.mean()) if nc.size else 0.0
