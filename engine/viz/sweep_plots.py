"""Figures across a sweep, drawn from its tidy rows (one row per job and wetting stress:
GET /v1/sweeps/{id}/results, or `Client.sweep_results`, as dicts or a DataFrame).

    plot_names(rows, params, curves=None, replicates=None) -> [str]
    figure(name, rows, params, curves=None, *, x=..., by=None, display=None,
           replicates=None) -> Figure
    render(name, rows, params, fmt="png", curves=None, **options) -> bytes  (PNG/SVG/PDF)
    write_all(out_dir, rows, params, curves=None, formats=FORMATS, **options) -> [Path]
    caption(name, rows, params, *, x=..., display=None, replicates=None) -> str

`params` are the sweep's varied paths (tidy columns); `replicates` the replicate
dimensions among them (a sweep's study.replicates; default specimen.seed): the figures
average over these and nothing else. `display` is a sweep's study.display ({path or
metric: {"name", "unit"}}), over the built-in names (engine.viz.sweep.common.DISPLAY).
`x` is sigma_v_mpa (default) or a varied path, `by` the path (or σv) that colours the
lines; another is an AxisError (a ValueError) naming what the sweep varies. Names:
    trend_<metric>       any numeric tidy metric against x, one line per combination
                         of the other varied paths: replicate means with dodged 95 % CI
                         bars, each replicate's value as a dot beside its mean
    compression_overlay  every job's compression curve e(σv) (`curves`: {job_id:
                         {"sigma_v_mpa": [...], "e": [...]}}) with its wetting jumps,
                         coloured by parameter, a line style per replicate
    map_<metric>         with exactly two varied dimensions besides the replicates (σv
                         counts when there are several): the replicate mean as a heat
                         map, one panel and colour scale per experiment kind (for
                         the PRIMARY metrics)

By role: sweep/common.py (records, names and units, the fold, axes), sweep/trend.py,
sweep/overlay.py, sweep/maps.py; this module names the figures and renders them.
"""

from pathlib import Path

from .plots.figures import FORMATS, check_options, save, styled
from .sweep import maps, overlay, trend
from .sweep.common import (DISPLAY, REPLICATE, X, AxisError, Labels, check_axes,
                           fold, is_number, metrics_of, records, replicate_dims)

__all__ = ["AxisError", "DISPLAY", "FORMATS", "REPLICATE", "caption", "figure", "folded",
           "plot_names", "render", "replicate_of", "write_all"]

TREND_METRICS = ("delta_e", "vertical_strain", "k0_after")
# the figures a page shows at once and the metrics with a map; the other trends by link
PRIMARY = ("delta_e", "vertical_strain", "k0_after", "n_particles_after", "fractal_B",
           "b_over_a")


def replicate_of(params, replicates=None):
    """The first replicate dimension among params, or None."""
    reps = replicate_dims(params, replicates)
    return reps[0] if reps else None


def trend_metrics(rows, params=()):
    return metrics_of(rows, params)


def plot_names(rows, params, curves=None, replicates=None):
    """The figures these tidy rows support, in order (curves: the compression curves
    by job id, for compression_overlay)."""
    return _names(records(rows), params, curves, replicates)


def _names(rows, params, curves, replicates):
    if not rows:
        return []
    metrics = metrics_of(rows, params)
    names = [f"trend_{m}" for m in metrics]
    if curves:
        names.append("compression_overlay")
    if len(maps.map_dims(rows, params, replicate_dims(params, replicates))) == 2:
        names += [f"map_{m}" for m in metrics if m in PRIMARY]
    return names


def primary(name):
    """Whether a page shows this figure at once (else it links to it)."""
    return name == "compression_overlay" or name.split("_", 1)[-1] in PRIMARY


def main_names(rows, params, curves=None, replicates=None):
    """The figures a page shows at once (and `wetdem plot` writes): the PRIMARY metrics'
    trends and maps, the particle count and B only where grains broke, the overlay."""
    rows_ = records(rows)
    broke = any(is_number(r.get("n_breakage_events")) and r["n_breakage_events"] > 0
                for r in rows_)
    return [n for n in _names(rows_, params, curves, replicates) if primary(n) and
            (broke or n.split("_", 1)[-1] not in ("n_particles_after", "fractal_B"))]


def folded(rows, params, metric, x=X, replicates=None):
    """Aggregate rows of one metric over the replicate dimensions (each job alone when
    the sweep has none): the numbers the trend figure draws."""
    reps = [d for d in replicate_dims(params, replicates) if d != x]
    return fold(records(rows), params, metric, x, reps)


def figure(name, rows, params, curves=None, *, x=X, by=None, display=None,
           replicates=None, size=None, style=None):
    """The named sweep figure as a matplotlib Figure (restyle it as you like; size (w, h)
    [in] and style as engine.viz.plots.STYLES); KeyError for a name plot_names does not
    list, AxisError for an x or by the sweep cannot use."""
    check_options(size, None, style)
    return styled(lambda: _figure(name, rows, params, curves, x, by, display, replicates),
                  size, style)


def _figure(name, rows, params, curves, x, by, display, replicates):
    rows = records(rows)
    check_axes(params, x, by)
    names = _names(rows, params, curves, replicates)
    if name not in names:
        raise KeyError(f"unknown sweep figure {name!r}; available: {', '.join(names)}")
    labels = Labels(display)
    reps = [d for d in replicate_dims(params, replicates) if d not in (x, by)]
    if name == "compression_overlay":
        return overlay.draw(rows, params, curves, reps, labels, by)
    kind, metric = name.split("_", 1)
    if kind == "trend":
        return trend.draw(rows, params, metric, x, by, reps, labels)
    return maps.draw(rows, params, metric, reps, labels)


def caption(name, rows, params, *, x=X, display=None, replicates=None):
    """One sentence on what a figure shows: its points and bars exactly."""
    rows = records(rows)
    labels = Labels(display)
    reps = [d for d in replicate_dims(params, replicates) if d != x]
    if name == "compression_overlay":
        return ("every job's compression curve e(σv) and its wetting jumps"
                + (f"; a line style per {' × '.join(labels.name(d) for d in reps)}"
                   if reps else ""))
    kind, metric = name.split("_", 1)
    if kind == "map":
        what = (f"the mean over {' × '.join(labels.name(d) for d in reps)} ± the 95 % CI "
                f"half-width of that mean" if reps else "one job per cell")
        return f"{labels.name(metric)}, heat map of {what}; one colour scale per kind"
    ns = [a[f"{metric}_n"] for a in fold(rows, params, metric, x, reps)
          if a[f"{metric}_n"]] if reps else []
    return f"{labels.name(metric)} against {labels.name(x)}: " + trend.caption(
        rows, params, metric, x, reps, labels, (min(ns), max(ns)) if ns else None)


def render(name, rows, params, fmt="png", curves=None, dpi=None, **options):
    """The figure's bytes (PNG at dpi, default 110; SVG; PDF)."""
    check_options(None, dpi, None)
    return save(figure(name, rows, params, curves, **options), fmt, dpi)


def write_all(out_dir, rows, params, curves=None, formats=FORMATS, dpi=None, **options):
    """Every sweep figure as <out_dir>/<name>.<fmt>; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in plot_names(rows, params, curves, options.get("replicates")):
        fig = figure(name, rows, params, curves, **options)
        for fmt in formats:
            p = out / f"{name}.{fmt}"
            p.write_bytes(save(fig, fmt, dpi))
            paths.append(p)
    return paths
