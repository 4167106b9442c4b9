"""The disks of a movie frame, drawn straight into the figure's RGBA pixels.

Agg spends ~20 µs on each disk of a collection (a Bézier circle filled, then stroked),
most of a frame's time with hundreds of grains. This draws them as matplotlib would
draw an EllipseCollection of circles (face, then a thin edge, each disk over the ones
before it, clipped to the axes) with an exact-position antialiased coverage per pixel
(linear in the distance to the circle over one pixel), in a compiled loop. The tests
compare it with matplotlib's own drawing of the same frame.
"""

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _paint(img, cx, cy, rad, face, edge, half_w, clip):
    """Composite the disks (centres cx, cy and radii rad in pixels, y down from the top
    row) into img (H×W×4 uint8, opaque) in order: face colour face[k] (RGBA in 0..1),
    then a ring of half-width half_w [px] in colour edge[k]. clip = (x0, y0, x1, y1),
    the pixel columns and rows drawn (half-open)."""
    x0, y0, x1, y1 = clip
    f255, e255 = face[:, :3] * 255.0, edge[:, :3] * 255.0
    for k in range(cx.shape[0]):
        r = rad[k]
        if not r > 0.0:
            continue
        ro = r + half_w + 0.5           # pixels farther away are not touched
        ri = r - half_w - 0.5           # pixels nearer are covered by the face only
        fa, ea = face[k, 3], edge[k, 3]
        j0, j1 = max(y0, int(np.floor(cy[k] - ro))), min(y1, int(np.ceil(cy[k] + ro)))
        for j in range(j0, j1):
            dy = j + 0.5 - cy[k]
            if dy * dy >= ro * ro:
                continue
            so = np.sqrt(ro * ro - dy * dy)
            si = np.sqrt(ri * ri - dy * dy) if ri > 0.0 and dy * dy < ri * ri else -1.0
            i0 = max(x0, int(np.floor(cx[k] - so - 0.5)))
            i1 = min(x1, int(np.ceil(cx[k] + so - 0.5)) + 1)
            for i in range(i0, i1):
                dx = i + 0.5 - cx[k]
                if dx * dx <= si * si and si >= 0.0:
                    af, ae = fa, 0.0
                else:
                    d = np.sqrt(dx * dx + dy * dy)
                    af = fa * min(max(r - d + 0.5, 0.0), 1.0)
                    ae = ea * (min(max(r + half_w - d + 0.5, 0.0), 1.0)
                               - min(max(r - half_w - d + 0.5, 0.0), 1.0))
                    if af <= 0.0 and ae <= 0.0:
                        continue
                for c in range(3):
                    v = float(img[j, i, c])
                    v += (f255[k, c] - v) * af
                    v += (e255[k, c] - v) * ae
                    img[j, i, c] = np.uint8(min(max(v + 0.5, 0.0), 255.0))


def draw(canvas, ax, x, y, r, rgba, edgecolor, linewidth_pt, alpha):
    """Draw disks of centres (x, y) and radii r (data units of `ax`, aspect equal) in
    face colours rgba (N×4, opaque but for a colour map's clear "bad"), edge colour
    `edgecolor` and edge width `linewidth_pt`, all with `alpha`, into the pixels of
    `canvas` (an Agg canvas drawn at least once), clipped to the axes: as
    `ax.draw_artist` of an EllipseCollection of circles."""
    from matplotlib.colors import to_rgba

    img = np.asarray(canvas.buffer_rgba())
    h = img.shape[0]
    if len(x) == 0:
        return
    t = ax.transData
    p = t.transform(np.column_stack([x, y]))
    scale = abs(t.transform((1.0, 0.0))[0] - t.transform((0.0, 0.0))[0])
    face = np.array(rgba, float).reshape(-1, 4).copy()
    face[:, 3] *= alpha         # as matplotlib: a colour map's "bad" colour stays clear
    edge = np.empty_like(face)
    edge[:] = to_rgba(edgecolor)
    edge[:, 3] = alpha
    # Agg's clip box: the axes' extent rounded to whole pixels
    bx0, by0, bx1, by1 = ax.bbox.extents

    def px(v):
        return int(np.floor(v + 0.5))

    clip = (max(px(bx0), 0), max(px(h - by1), 0), min(px(bx1), img.shape[1]),
            min(px(h - by0), h))
    half_w = 0.5 * linewidth_pt * canvas.figure.dpi / 72.0
    _paint(img, np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(h - p[:, 1]),
           np.asarray(r, float) * scale, face, edge, half_w, clip)
