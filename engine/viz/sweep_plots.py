"""Figures across a sweep, drawn from its tidy rows (one row per job and wetting stress:
GET /v1/sweeps/{id}/results, or `Client.sweep_results`, as dicts or a DataFrame).

    plot_names(rows, params, curves=None) -> [str]
    figure(name, rows, params, curves=None) -> Figure
    render(name, rows, params, fmt="png", curves=None) -> bytes   (PNG, SVG or PDF)
    write_all(out_dir, rows, params, curves=None, formats=FORMATS) -> [Path]

`params` are the sweep's varied parameters (tidy columns); the replicate axis is
`specimen.seed` when it is varied. Names:
    trend_<metric>       the metric against σv, one line per combination of the other
                         parameters (legend name=value): replicate means with 95 % CI
                         error bars (engine.analysis.replicates, the numbers of
                         ?aggregate=), each replicate's value as a dot beside its mean
                         delta_e, vertical_strain, k0_after; with breakage also
                         n_particles_after and fractal_B
    compression_overlay  every job's compression curve e(σv) (`curves`: {job_id:
                         {"sigma_v_mpa": [...], "e": [...]}}) with its wetting jumps,
                         coloured by parameter
    map_<metric>         with exactly two varied dimensions besides the replicates (σv
                         counts when there are several): the replicate mean as a heat map
"""

import math
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D

from .plots.figures import FORMATS, _figure, save
from ..analysis.replicates import aggregate

REPLICATE = "specimen.seed"
TREND_METRICS = ("delta_e", "vertical_strain", "k0_after")
BREAKAGE_METRICS = ("n_particles_after", "fractal_B")
LABELS = {
    "delta_e": ("Δe", "change of void ratio on wetting Δe [-]"),
    "vertical_strain": ("vertical strain", "vertical strain on wetting [-]"),
    "k0_after": ("K0 after wetting", "K0 = σh/σv after wetting [-]"),
    "n_particles_after": ("particles after wetting", "particles after wetting [-]"),
    "fractal_B": ("fractal B", "fractal dimension B after wetting [-]"),
}
MAX_ERRORBAR_LINES = 30  # more combinations: one collection, no legend per line
MAX_LEGEND = 12
MAX_ANNOTATED_CELLS = 80
X = "sigma_v_mpa"


def _records(rows):
    """Tidy rows with a σv, as a list of dicts (a DataFrame's NaN → None)."""
    if hasattr(rows, "to_dict"):
        rows = [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                 for k, v in r.items()} for r in rows.to_dict("records")]
    return [r for r in rows if r.get(X) is not None]


def replicate_of(params):
    return REPLICATE if REPLICATE in params else None


def _show(v):
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    return str(v)


def _distinct(values):
    """Distinct values, numbers ascending, anything else in order of appearance."""
    seen, keys = [], set()
    for v in values:
        k = _hashable(v)
        if k not in keys:
            keys.add(k)
            seen.append(v)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in seen):
        seen.sort()
    return seen


def _hashable(v):
    return tuple(_hashable(x) for x in v) if isinstance(v, list) else v


def _has(rows, metric):
    return any(isinstance(r.get(metric), (int, float)) and r.get(metric) is not None
               for r in rows)


def trend_metrics(rows):
    out = [m for m in TREND_METRICS if _has(rows, m)]
    if _has(rows, "n_breakage_events"):  # breakage rows carry it; lubrication rows null
        out += [m for m in BREAKAGE_METRICS if _has(rows, m)]
    return out


def _map_dims(rows, params):
    rep = replicate_of(params)
    dims = [p for p in params if p != rep and len(_distinct(r.get(p) for r in rows)) > 1]
    if len(_distinct(r.get(X) for r in rows if r.get(X) is not None)) > 1:
        dims.append(X)
    return dims


def plot_names(rows, params, curves=None):
    """The figures these tidy rows support, in order (curves: the compression curves
    by job id, for compression_overlay)."""
    return _names(_records(rows), params, curves)


def _names(rows, params, curves):
    if not rows:
        return []
    metrics = trend_metrics(rows)
    names = [f"trend_{m}" for m in metrics]
    if curves:
        names.append("compression_overlay")
    if len(_map_dims(rows, params)) == 2:
        names += [f"map_{m}" for m in metrics]
    return names


def folded(rows, params, metric):
    """Aggregate rows of one metric over the replicate axis (each job alone when the
    sweep has none): the numbers the trend figure draws."""
    rep = replicate_of(params)
    return aggregate(rows, rep or "job_id", list(params), [metric])


def _groups(agg, keep):
    """[(legend label, [agg rows sorted by σv])] per combination of `keep`."""
    out = {}
    for a in agg:
        key = tuple(_hashable(a.get(p)) for p in keep)
        out.setdefault(key, (", ".join(f"{p}={_show(a.get(p))}" for p in keep), []))[1] \
            .append(a)
    return [(label, sorted(members, key=lambda a: a[X])) for label, members in out.values()]


def _per_replicate(rows, keep, rep, metric):
    """{(combination of `keep`, σv): [(replicate, value), ...]}: the single jobs behind
    each point of a trend line, in replicate order."""
    out = {}
    for r in rows:
        v = r.get(metric)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            key = (tuple(_hashable(r.get(p)) for p in keep), float(r[X]))
            out.setdefault(key, []).append((r.get(rep), float(v)))
    return {k: sorted(v, key=lambda t: _hashable(t[0])) for k, v in out.items()}


def _color(k, n):
    if n <= 10:
        return matplotlib.colormaps["tab10"](k % 10)
    return matplotlib.colormaps["viridis"](k / max(n - 1, 1))


def _trend(rows, params, metric):
    fig = _figure("compression")
    ax = fig.add_subplot()
    rep = replicate_of(params)
    keep = [p for p in params if p != rep]
    agg = folded(rows, params, metric)
    groups = _groups(agg, keep)
    many = len(groups) > MAX_ERRORBAR_LINES
    singles = _per_replicate(rows, keep, rep, metric) if rep and not many else {}
    span = np.ptp([float(r[X]) for r in rows]) if rows else 0.0
    dx = 0.012 * (span or 1.0)   # the replicates' dots side by side, beside the mean
    lines, bars, colors = [], [], []
    for k, (label, members) in enumerate(groups):
        x = np.array([a[X] for a in members], float)
        y = np.array([np.nan if a[f"{metric}_mean"] is None else a[f"{metric}_mean"]
                      for a in members], float)
        lo = np.array([np.nan if a[f"{metric}_ci95_low"] is None else a[f"{metric}_ci95_low"]
                       for a in members], float)
        half = y - lo
        c = _color(k, len(groups))
        if not many:
            ax.errorbar(x, y, yerr=np.where(np.isfinite(half), half, np.nan), fmt="-o",
                        ms=4, lw=1.4, capsize=3, color=c, label=label or None, gid=label)
            key = tuple(_hashable(members[0].get(p)) for p in keep) if members else ()
            px, py = [], []
            for xi in x:
                vals = singles.get((key, float(xi)), [])
                off = (np.arange(len(vals)) - (len(vals) - 1) / 2) * dx / max(len(vals), 1)
                px += list(xi + dx * (1 + 1.3 * k) + off)   # each line's dots apart
                py += [v for _, v in vals]
            if px:   # each replicate's own value: the spread behind the mean and its CI
                ax.plot(px, py, ls="none", marker="o", ms=3.2, alpha=0.55, color=c,
                        markeredgewidth=0, gid=f"{label} per {rep}")
        else:
            lines.append(np.column_stack([x, y]))
            bars += [((xi, yi - hi), (xi, yi + hi)) for xi, yi, hi in zip(x, y, half)
                     if np.isfinite(hi)]
            colors.append(c)
    if many:
        ax.add_collection(LineCollection(lines, colors=colors, lw=0.8, alpha=0.6))
        ax.add_collection(LineCollection(bars, colors="0.3", lw=0.5, alpha=0.4))
        ax.autoscale_view()
        ax.text(0.01, 0.99, f"{len(groups)} parameter combinations", transform=ax.transAxes,
                va="top", fontsize=8)
    short, ylabel = LABELS.get(metric, (metric, metric))
    ns = sorted({a.get(f"{metric}_n") or 0 for a in agg}) or [0]
    n_text = f"n = {ns[0]}" if len(ns) == 1 else f"n = {ns[0]}–{ns[-1]}"
    note = (f"mean ± 95 % CI half-width over {rep} ({n_text})" if rep else
            "one job per point (no replicates varied)")
    if rep and not many:
        note += f"\ndots: each {rep} alone"
    ax.set_title(f"{short} vs σv\n{note}", fontsize=10)
    ax.set_xlabel("wetting stress σv [MPa]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.margins(x=0.08, y=0.1)
    handles, labels = ax.get_legend_handles_labels()
    if labels and any(labels):
        if len(labels) > MAX_LEGEND:
            handles, labels = handles[:MAX_LEGEND], labels[:MAX_LEGEND]
            labels[-1] += f" (+{len(groups) - MAX_LEGEND} more)"
        ax.legend(handles, labels, fontsize=7, loc="best")
    return fig


def _color_key(rows, params):
    rep = replicate_of(params)
    for p in [p for p in params if p != rep] + ([rep] if rep else []):
        if len(_distinct(r.get(p) for r in rows)) > 1:
            return p
    return None


def _overlay(rows, params, curves):
    fig = _figure("compression")
    ax = fig.add_subplot()
    by = _color_key(rows, params)
    first = {}
    for r in rows:
        first.setdefault(r["job_id"], r)
    values = _distinct(first[j].get(by) for j in first) if by else [None]
    index = {_hashable(v): k for k, v in enumerate(values)}
    segs, cols, jumps, jcols = [], [], [], []
    for jid, curve in curves.items():
        if jid not in first:
            continue
        c = _color(index.get(_hashable(first[jid].get(by)) if by else None, 0), len(values))
        sv, e = np.asarray(curve.get("sigma_v_mpa", ()), float), np.asarray(
            curve.get("e", ()), float)
        if sv.size:
            segs.append(np.column_stack([sv, e]))
            cols.append(c)
    for r in rows:
        if r["job_id"] in curves and r.get("e_before") is not None and \
                r.get("e_after") is not None:
            jumps.append(((r[X], r["e_before"]), (r[X], r["e_after"])))
            jcols.append(_color(index.get(_hashable(r.get(by)) if by else None, 0),
                                len(values)))
    ax.add_collection(LineCollection(segs, colors=cols, lw=1.0, alpha=0.75))
    ax.add_collection(LineCollection(jumps, colors=jcols, lw=2.4))
    if jumps:
        ends = np.array([j[1] for j in jumps])
        ax.scatter(ends[:, 0], ends[:, 1], c=jcols, marker="v", s=16, zorder=3)
    ax.autoscale_view()
    ax.margins(0.05)
    handles = [Line2D([], [], color=_color(k, len(values)), lw=1.5)
               for k in range(min(len(values), MAX_LEGEND))]
    if by:
        labels = [f"{by}={_show(v)}" for v in values[:MAX_LEGEND]]
        handles.append(Line2D([], [], color="0.3", lw=2.4, marker="v", ms=4))
        labels.append("wetting jump (e before → after)")
        ax.legend(handles, labels, fontsize=7, loc="best")
    ax.set_title(f"Compression curves of {len(segs)} jobs, with their wetting jumps",
                 fontsize=10)
    ax.set_xlabel("vertical stress σv [MPa]")
    ax.set_ylabel("void ratio e [-]")
    ax.grid(True, alpha=0.3)
    return fig


def _map(rows, params, metric):
    fig = _figure("compression")
    ax = fig.add_subplot()
    dy, dx = _map_dims(rows, params)
    agg = folded(rows, params, metric)
    ys = _distinct(a.get(dy) for a in agg)
    xs = _distinct(a.get(dx) for a in agg)
    iy = {_hashable(v): k for k, v in enumerate(ys)}
    ix = {_hashable(v): k for k, v in enumerate(xs)}
    grid = np.full((len(ys), len(xs)), np.nan)
    half = np.full_like(grid, np.nan)
    for a in agg:
        i, j = iy[_hashable(a.get(dy))], ix[_hashable(a.get(dx))]
        if a[f"{metric}_mean"] is not None:
            grid[i, j] = a[f"{metric}_mean"]
        if a[f"{metric}_ci95_low"] is not None:
            half[i, j] = a[f"{metric}_mean"] - a[f"{metric}_ci95_low"]
    mesh = ax.pcolormesh(np.ma.masked_invalid(grid), cmap="viridis", shading="flat")
    short, ylabel = LABELS.get(metric, (metric, metric))
    fig.colorbar(mesh, ax=ax, label=ylabel)
    if grid.size <= MAX_ANNOTATED_CELLS:
        finite = grid[np.isfinite(grid)]
        mid = 0.5 * (finite.min() + finite.max()) if finite.size else 0.0
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(grid[i, j]):
                    text = f"{grid[i, j]:.3g}" + (f"\n± {half[i, j]:.2g}"
                                                  if np.isfinite(half[i, j]) else "")
                    ax.text(j + 0.5, i + 0.5, text, ha="center", va="center", fontsize=7,
                            color="w" if grid[i, j] < mid else "k")
    ax.set_xticks(np.arange(len(xs)) + 0.5, [_show(v) for v in xs])
    ax.set_yticks(np.arange(len(ys)) + 0.5, [_show(v) for v in ys])
    ax.set_xlabel("wetting stress σv [MPa]" if dx == X else dx)
    ax.set_ylabel("wetting stress σv [MPa]" if dy == X else dy)
    rep = replicate_of(params)
    ax.set_title(f"{short}: " + (f"mean over {rep}, ± 95 % CI half-width" if rep
                                 else "one job per cell"), fontsize=10)
    return fig


def figure(name, rows, params, curves=None):
    """The named sweep figure as a matplotlib Figure; KeyError for a name plot_names
    does not list."""
    rows = _records(rows)
    names = _names(rows, params, curves)
    if name not in names:
        raise KeyError(f"unknown sweep figure {name!r}; available: {', '.join(names)}")
    if name == "compression_overlay":
        return _overlay(rows, params, curves)
    kind, metric = name.split("_", 1)
    return (_trend if kind == "trend" else _map)(rows, params, metric)


def render(name, rows, params, fmt="png", curves=None):
    return save(figure(name, rows, params, curves), fmt)


def write_all(out_dir, rows, params, curves=None, formats=FORMATS):
    """Every sweep figure as <out_dir>/<name>.<fmt>; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in plot_names(rows, params, curves):
        fig = figure(name, rows, params, curves)
        for fmt in formats:
            p = out / f"{name}.{fmt}"
            p.write_bytes(save(fig, fmt))
            paths.append(p)
    return paths
