"""trend_<metric>: a tidy metric against σv or any varied path, one line per combination
of the other varied paths (colour by `by`, line style and marker by the rest), replicate
means with dodged 95 % CI bars and each replicate's value beside its mean."""

import numpy as np
from matplotlib.collections import LineCollection

from ..plots.figures import _figure
from .common import (LINESTYLES, MARKERS, X, color, distinct, fold, hashable, is_number,
                     series_dims)

MAX_ERRORBAR_LINES = 30  # more combinations: one collection, no legend per line
MAX_LEGEND = 12
DODGE = 0.3              # the lines' points spread over this fraction of the x spacing


def lines_of(rows, params, metric, x, by, reps, labels):
    """[(label, colour index, style index, [agg rows sorted by x])] of the lines with at
    least one value, and (by, the other series dimensions, the number of colours)."""
    dims = series_dims(rows, params, x, reps)
    if by is None and dims:
        by = dims[0]
    others = [d for d in dims if d != by]
    agg = fold(rows, params, metric, x, reps)
    by_values = distinct(a.get(by) for a in agg) if by else [None]
    cidx = {hashable(v): k for k, v in enumerate(by_values)}
    combos = distinct(tuple(a.get(d) for d in others) for a in agg)
    sidx = {hashable(list(c)): k for k, c in enumerate(combos)}
    groups = {}
    for a in agg:
        key = (hashable(a.get(by)) if by else None,
               hashable([a.get(d) for d in others]))
        groups.setdefault(key, []).append(a)
    out = []
    for (bv, ov), members in groups.items():
        if not any(is_number(a.get(f"{metric}_mean")) for a in members):
            continue   # a line with no value: no legend entry
        parts = ([labels.value(by, members[0].get(by))] if by else []) + \
            [labels.value(d, members[0].get(d)) for d in others]
        out.append((", ".join(parts), cidx[bv], sidx[ov], members))
    xs_all = distinct(a.get(x) for a in agg)
    numeric = all(is_number(v) for v in xs_all)
    order = {hashable(v): k for k, v in enumerate(xs_all)}
    out.sort(key=lambda t: (t[1], t[2]))
    for _label, _c, _s, members in out:
        members.sort(key=lambda a: a[x] if numeric else order[hashable(a.get(x))])
    return out, (by, others, len(by_values)), (numeric, xs_all, order)


def _positions(members, x, numeric, order):
    return np.array([float(a[x]) if numeric else float(order[hashable(a.get(x))])
                     for a in members], float)


def _spacing(xs_all, numeric):
    pos = np.array(sorted(float(v) for v in xs_all) if numeric else
                   range(len(xs_all)), float)
    gaps = np.diff(pos)
    gaps = gaps[gaps > 0]
    return float(gaps.min()) if gaps.size else (abs(pos[0]) * 0.2 if pos.size and pos[0]
                                                else 1.0)


def caption(rows, params, metric, x, reps, labels, n_range=None):
    """What the points, bars and dots of a trend figure are, in words."""
    if reps:
        names = " × ".join(labels.name(d) for d in reps)
        n = "" if n_range is None else (f" (n = {n_range[0]})" if n_range[0] == n_range[1]
                                        else f" (n = {n_range[0]}–{n_range[1]})")
        return (f"points: mean over {names}{n}; bars: 95 % CI of that "
                f"mean (Student t, n − 1 degrees of freedom), none where n < 2; "
                f"dots: each {names} alone")
    return ("one job per point: no replicate dimension is varied, so no mean and no "
            "error bars")


def draw(rows, params, metric, x, by, reps, labels):
    fig = _figure("compression")
    ax = fig.add_subplot()
    lines, (by, others, n_colors), (numeric, xs_all, order) = lines_of(
        rows, params, metric, x, by, reps, labels)
    many = len(lines) > MAX_ERRORBAR_LINES
    width = DODGE * _spacing(xs_all, numeric)
    g = len(lines)
    segs, bars, cols = [], [], []
    ns = []
    for k, (label, ci, si, members) in enumerate(lines):
        px = _positions(members, x, numeric, order)
        y = np.array([a[f"{metric}_mean"] if is_number(a[f"{metric}_mean"]) else np.nan
                      for a in members], float)
        hi = np.array([a[f"{metric}_ci95_high"] if is_number(a[f"{metric}_ci95_high"])
                       else np.nan for a in members], float)
        half = hi - y
        ns += [a[f"{metric}_n"] for a in members if a[f"{metric}_n"]]
        c = color(ci, n_colors)
        if many:
            segs.append(np.column_stack([px, y]))
            bars += [((xi, yi - h), (xi, yi + h)) for xi, yi, h in zip(px, y, half)
                     if np.isfinite(h)]
            cols.append(c)
            continue
        off = (k - (g - 1) / 2) * width / max(g - 1, 1) if g > 1 else 0.0
        cont = ax.errorbar(px + off, y, yerr=half, marker=MARKERS[si % len(MARKERS)],
                           ls=LINESTYLES[si % len(LINESTYLES)], ms=4, lw=1.4, capsize=3,
                           color=c, label=label or None, gid=label)
        cont.dodge = off   # the drawn x = the value (or category index) + dodge
        if reps:
            _dots(ax, rows, members, metric, x, reps, px + off, width / max(g, 1), c,
                  label, numeric, order)
    if many:
        ax.add_collection(LineCollection(segs, colors=cols, lw=0.8, alpha=0.6))
        ax.add_collection(LineCollection(bars, colors="0.3", lw=0.5, alpha=0.4))
        ax.autoscale_view()
        ax.text(0.01, 0.99, f"{len(lines)} parameter combinations", transform=ax.transAxes,
                va="top", fontsize=8)
    n_range = (min(ns), max(ns)) if ns else None
    text = caption(rows, params, metric, x, reps, labels, n_range)
    ax.set_title(f"{labels.name(metric)}\nagainst {labels.name(x)}", fontsize=10)
    fig.supxlabel(_wrap(text), fontsize=7, color="0.25")
    ax.set_xlabel(labels.axis(x))
    ax.set_ylabel(labels.axis(metric))
    if not numeric:
        ax.set_xticks(range(len(xs_all)), [labels.value(x, v).split(" = ", 1)[1]
                                           for v in xs_all])
    ax.grid(True, alpha=0.3)
    ax.margins(x=0.08, y=0.1)
    handles, names = ax.get_legend_handles_labels()
    if names and any(names):
        if len(names) > MAX_LEGEND:
            handles, names = handles[:MAX_LEGEND], names[:MAX_LEGEND]
            names[-1] += f" (+{len(lines) - MAX_LEGEND} more)"
        ax.legend(handles, names, fontsize=7, loc="best")
    return fig


def _dots(ax, rows, members, metric, x, reps, px, room, c, label, numeric, order):
    """Each replicate's own value, right of its (dodged) mean: the spread behind it."""
    keys = [p for p in members[0] if p not in (x, "n_jobs", "kind", "converged")
            and not p.startswith(f"{metric}_")]
    dx, dy = [], []
    for a, xi in zip(members, px):
        vals = [r[metric] for r in rows if is_number(r.get(metric))
                and hashable(r.get(x)) == hashable(a.get(x))
                and all(hashable(r.get(p)) == hashable(a.get(p)) for p in keys)]
        n = len(vals)
        spread = (np.arange(n) - (n - 1) / 2) * room * 0.3 / max(n, 1)
        dx += list(xi + room * 0.45 + spread)
        dy += vals
    if dx:
        ax.plot(dx, dy, ls="none", marker="o", ms=3.2, alpha=0.55, color=c,
                markeredgewidth=0, gid=f"{label} per {' × '.join(reps)}")


def _wrap(text, width=105):
    words, lines, cur = text.split(), [], ""
    for w in words:
        if cur and len(cur) + 1 + len(w) > width:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}" if cur else w
    return "\n".join(lines + [cur])
