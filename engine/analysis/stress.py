"""Average (Love–Weber) stress tensor of the disk assembly (docs/model.md §4)."""

import numpy as np

__all__ = ["love_weber_stress"]


def _f_outer_n(fn, ft, nx, ny):
    """Per-contact force F = fn n + ft t [N] (t = n rotated +90°) and normal n, as (N, 2) arrays."""
    nx, ny, fn, ft = (np.asarray(v, float).ravel() for v in (nx, ny, fn, ft))
    fx = fn * nx - ft * ny  # t = (−ny, nx)
    fy = fn * ny + ft * nx
    return np.stack([fx, fy], axis=1), np.stack([nx, ny], axis=1)


def love_weber_stress(x, y, r, i, j, fn, ft, nx, ny, area,
                      wall_p=None, wall_fn=None, wall_ft=None, wall_nx=None, wall_ny=None):
    """Symmetric Love–Weber stress σ [Pa] (2×2, compression positive), L = 1 m.

    σ_ab = −(1/(A·L)) Σ_p Σ_{c∈p} f_a^c (x^c − x_p)_b, f^c the force ON p, x^c the contact
    point (docs/model.md §4). Disk pair (i, j), n [-] from i to j: force on j F = fn n + ft t
    [N] at x_j − r_j n, force on i −F at x_i + r_i n, so the pair adds (r_i + r_j) F ⊗ n.
    Wall contact on disk wall_p, n from the wall into the disk: force on p F = fn n + ft t
    at x_p − r_p n, adding r_p F ⊗ n. area A [m²] is the box area.

    x, y [m] are accepted for the API but cancel: contact points are placed at r_p along
    n from each centre, so the lever arms are r_p n (r [m] radii). σ[1, 1] (yy) is the
    vertical stress, σ[0, 0] (xx) the horizontal one, σ[0, 1] = σ[1, 0] the shear."""
    r = np.asarray(r, float)
    i = np.asarray(i, np.int64).ravel()
    j = np.asarray(j, np.int64).ravel()
    f, n = _f_outer_n(fn, ft, nx, ny)
    lever = r[i] + r[j]
    s = np.einsum("c,ca,cb->ab", lever, f, n)
    if wall_p is not None and np.size(wall_p) > 0:
        p = np.asarray(wall_p, np.int64).ravel()
        fw, nw = _f_outer_n(wall_fn, wall_ft, wall_nx, wall_ny)
        s = s + np.einsum("c,ca,cb->ab", r[p], fw, nw)
    s = s / (float(area) * 1.0)  # L = 1 m
    return 0.5 * (s + s.T)
