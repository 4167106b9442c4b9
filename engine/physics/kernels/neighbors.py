"""Neighbour search: cell list → Verlet half list with skin, history kept across rebuilds.

The Verlet list holds every pair i < j whose gap is below `skin`, sorted by i then j
(CSR rows). Because the order is canonical and non-touching pairs add nothing, forces do
not depend on when the list was rebuilt: results are bitwise independent of rebuilds.
"""

import numpy as np

from .._jit import jit

OK = 0
OVERFLOW = 1


@jit
def grid_for(x, y, r, skin):
    """Cell grid covering the particles: (x0, y0, cell, ncx, ncy)."""
    n = x.shape[0]
    xlo = np.inf
    xhi = -np.inf
    ylo = np.inf
    yhi = -np.inf
    rmax = 0.0
    for i in range(n):
        xlo = min(xlo, x[i])
        xhi = max(xhi, x[i])
        ylo = min(ylo, y[i])
        yhi = max(yhi, y[i])
        rmax = max(rmax, r[i])
    cell = 2.0 * rmax + skin
    # keep the grid at most ~4 cells per particle (sparse or spread-out scenes)
    span_x = xhi - xlo + 1e-12
    span_y = yhi - ylo + 1e-12
    while (span_x / cell + 1.0) * (span_y / cell + 1.0) > 4.0 * n + 16.0:
        cell *= 1.5
    ncx = int(span_x / cell) + 1
    ncy = int(span_y / cell) + 1
    return xlo, ylo, cell, ncx, ncy


@jit
def bin_particles(x, y, x0, y0, cell, ncx, ncy, cell_start, cell_items, cell_of):
    """Counting sort of particles into cells (stable: ascending index within a cell)."""
    n = x.shape[0]
    ncell = ncx * ncy
    for c in range(ncell + 1):
        cell_start[c] = 0
    for i in range(n):
        cx = min(max(int((x[i] - x0) / cell), 0), ncx - 1)
        cy = min(max(int((y[i] - y0) / cell), 0), ncy - 1)
        c = cy * ncx + cx
        cell_of[i] = c
        cell_start[c + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:ncell].copy()
    for i in range(n):
        c = cell_of[i]
        cell_items[fill[c]] = i
        fill[c] += 1


@jit
def build_verlet(x, y, r, skin, row_start, pair_i, pair_j):
    """Fill the CSR half list (i < j, gap < skin). Returns (n_pairs, code)."""
    n = x.shape[0]
    cap = pair_j.shape[0]
    x0, y0, cell, ncx, ncy = grid_for(x, y, r, skin)
    cell_start = np.empty(ncx * ncy + 1, np.int64)
    cell_items = np.empty(n, np.int64)
    cell_of = np.empty(n, np.int64)
    bin_particles(x, y, x0, y0, cell, ncx, ncy, cell_start, cell_items, cell_of)
    k = 0
    code = OK
    for i in range(n):
        row_start[i] = k
        c = cell_of[i]
        cx = c % ncx
        cy = c // ncx
        first = k
        for dy in range(-1, 2):
            yy = cy + dy
            if yy < 0 or yy >= ncy:
                continue
            for dx in range(-1, 2):
                xx = cx + dx
                if xx < 0 or xx >= ncx:
                    continue
                cc = yy * ncx + xx
                for m in range(cell_start[cc], cell_start[cc + 1]):
                    j = cell_items[m]
                    if j <= i:
                        continue
                    ddx = x[j] - x[i]
                    ddy = y[j] - y[i]
                    cut = r[i] + r[j] + skin
                    if ddx * ddx + ddy * ddy < cut * cut:
                        if k < cap:
                            pair_j[k] = j
                            pair_i[k] = i
                            # insertion sort keeps the row ascending in j
                            m2 = k
                            while m2 > first and pair_j[m2 - 1] > j:
                                pair_j[m2] = pair_j[m2 - 1]
                                m2 -= 1
                            pair_j[m2] = j
                        else:
                            code = OVERFLOW
                        k += 1
    row_start[n] = k
    return k, code


@jit
def carry_history(old_row, old_j, old_ft, new_row, new_j, new_ft):
    """Copy the shear history of pairs present in both CSR lists (same particle indices)."""
    n = new_row.shape[0] - 1
    for i in range(n):
        a = old_row[i]
        a_end = old_row[i + 1]
        for k in range(new_row[i], new_row[i + 1]):
            j = new_j[k]
            while a < a_end and old_j[a] < j:
                a += 1
            if a < a_end and old_j[a] == j:
                new_ft[k] = old_ft[a]
            else:
                new_ft[k] = 0.0


@jit
def build_wall_candidates(x, y, r, skin, box, wc_p, wc_w):
    """Particles within r + skin of each wall face, ordered by particle then wall.

    Walls: 0 left, 1 right, 2 bottom, 3 top. Returns (count, code).
    """
    n = x.shape[0]
    cap = wc_p.shape[0]
    k = 0
    code = OK
    for i in range(n):
        lim = r[i] + skin
        for w in range(4):
            if w == 0:
                gap = x[i] - box[0]
            elif w == 1:
                gap = box[1] - x[i]
            elif w == 2:
                gap = y[i] - box[2]
            else:
                gap = box[3] - y[i]
            if gap < lim:
                if k < cap:
                    wc_p[k] = i
                    wc_w[k] = w
                else:
                    code = OVERFLOW
                k += 1
    return k, code


@jit
def max_displacement(x, y, x_build, y_build):
    """Largest particle displacement [m] since the list was built."""
    d2 = 0.0
    for i in range(x.shape[0]):
        dx = x[i] - x_build[i]
        dy = y[i] - y_build[i]
        d2 = max(d2, dx * dx + dy * dy)
    return np.sqrt(d2)


def brute_force_pairs(x, y, r, skin=0.0):
    """Reference twin: every pair i < j with gap < skin, by O(n²) numpy."""
    dx = x[None, :] - x[:, None]
    dy = y[None, :] - y[:, None]
    cut = r[None, :] + r[:, None] + skin
    i, j = np.nonzero(np.triu(dx * dx + dy * dy < cut * cut, k=1))
    return set(zip(i.tolist(), j.tolist()))
