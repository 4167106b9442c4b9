"""map_<metric>: with exactly two varied dimensions besides the replicates (σv counts
when there are several), the replicate mean as a heat map — one panel and one colour
scale per experiment kind (lubrication and breakage never share one), "n/a" in every cell
without a value."""

import numpy as np

from ..plots.figures import _figure
from .common import X, distinct, fold, hashable, is_number

MAX_ANNOTATED_CELLS = 80
CMAPS = {"breakage": "magma", "lubrication": "viridis"}


def map_dims(rows, params, reps):
    dims = [p for p in params if p not in reps and len(distinct(r.get(p) for r in rows)) > 1]
    if len(distinct(r.get(X) for r in rows)) > 1:
        dims.append(X)
    return dims


def kinds_of(rows):
    return distinct(r.get("kind") for r in rows if r.get("kind") is not None) or [None]


def draw(rows, params, metric, reps, labels):
    dy, dx = map_dims(rows, params, reps)
    kinds = kinds_of(rows)
    w, h = 6.0, 4.5
    fig = _figure("compression", size=(w * len(kinds) ** 0.5 * 1.25, h)
                  if len(kinds) > 1 else None)
    axes = fig.subplots(1, len(kinds), squeeze=False)[0]
    for ax, kind in zip(axes, kinds):
        sub = [r for r in rows if kind is None or r.get("kind") == kind]
        _panel(fig, ax, sub, params, metric, reps, labels, dy, dx, kind)
    what = (f"mean over {' × '.join(labels.name(d) for d in reps)}, ± the 95 % CI "
            f"half-width of that mean" if reps else "one job per cell (no replicates)")
    fig.suptitle(f"{labels.name(metric)}: {what}", fontsize=10)
    return fig


def _panel(fig, ax, rows, params, metric, reps, labels, dy, dx, kind):
    agg = fold(rows, params, metric, X, reps)
    ys = distinct(a.get(dy) for a in agg)
    xs = distinct(a.get(dx) for a in agg)
    iy = {hashable(v): k for k, v in enumerate(ys)}
    ix = {hashable(v): k for k, v in enumerate(xs)}
    grid = np.full((len(ys), len(xs)), np.nan)
    half = np.full_like(grid, np.nan)
    for a in agg:
        i, j = iy[hashable(a.get(dy))], ix[hashable(a.get(dx))]
        if is_number(a[f"{metric}_mean"]):
            grid[i, j] = a[f"{metric}_mean"]
            if is_number(a[f"{metric}_ci95_high"]):
                half[i, j] = a[f"{metric}_ci95_high"] - a[f"{metric}_mean"]
    ax.set_facecolor("0.92")
    finite = grid[np.isfinite(grid)]
    if finite.size:
        mesh = ax.pcolormesh(np.ma.masked_invalid(grid), cmap=CMAPS.get(kind, "cividis"),
                             shading="flat")
        fig.colorbar(mesh, ax=ax, label=labels.axis(metric) if kind is None else
                     f"{kind}: {labels.axis(metric)}")
    else:
        ax.set_xlim(0, len(xs))
        ax.set_ylim(0, len(ys))
    mid = 0.5 * (finite.min() + finite.max()) if finite.size else 0.0
    small = grid.size <= MAX_ANNOTATED_CELLS
    for i in range(len(ys)):
        for j in range(len(xs)):
            if np.isfinite(grid[i, j]):
                if small:
                    text = f"{grid[i, j]:.3g}" + (f"\n± {half[i, j]:.2g}"
                                                  if np.isfinite(half[i, j]) else "")
                    ax.text(j + 0.5, i + 0.5, text, ha="center", va="center", fontsize=7,
                            color="w" if grid[i, j] < mid else "k")
            else:   # no value: said, not left blank
                ax.text(j + 0.5, i + 0.5, "n/a", ha="center", va="center", fontsize=7,
                        color="0.35", gid="n/a")
    ax.set_xticks(np.arange(len(xs)) + 0.5, [_tick(labels, dx, v) for v in xs])
    ax.set_yticks(np.arange(len(ys)) + 0.5, [_tick(labels, dy, v) for v in ys])
    ax.set_xlabel(labels.axis(dx))
    ax.set_ylabel(labels.axis(dy))
    if kind is not None:
        ax.set_title(kind, fontsize=9)
    ax.grid_values = grid   # the cell means, rows = dy values, columns = dx values


def _tick(labels, key, v):
    return labels.value(key, v).split(" = ", 1)[1]
