"""Figures of a results file, of the kinds of the paper's figures 3–6 and 9–15.

    plot_names(results) -> list[str]      the plots this results file supports
    render(results, name, fmt) -> bytes   one figure as PNG, SVG or PDF
    figure(results, name) -> Figure       the same as a matplotlib Figure
    write_all(results, out_dir, formats) -> [Path]  every plot as <name>.<fmt>
    size_px(results, name) -> (w, h)      the PNG's size in pixels (DPI = 110)

`results` is an `engine.io.results.Results` (from `engine.io.results.load`). Everything is
drawn from the stored summary, curves, analysis and states; nothing is recomputed.

Plot names (in this order):
    compression              e vs σv, wetting jumps, reference curve (figs 3, 9)
    stress_path              σh vs σv, wetting jumps, reference curve (figs 4, 10)
    fabric_<L>               contact-angle density f(θ) before/after wetting at L (5, 11)
    forces_<L>               F̄n(θ), |F̄t(θ)| before/after with the eq. (5)/(6) fits (6, 12)
    wetting_<L>              e and particle count vs step while wetting at L, breakage
                             rounds marked (engine.viz.plots.wetting)
    gsd                      grain-size distributions (fig. 13), only with breakage
    fractal                  N(d ≥ D) vs D with A·D^−B fits (fig. 15), only with breakage
    specimen_<state>         disks to scale, coloured by diameter (fig. 14)
    forcechains_<state>      normal contact forces between disk centres
L is a wetting label such as "0.400MPa"; <state> is "initial", "<L>_before", "<L>_after".

Only matplotlib's object-oriented API with the Agg canvas is used (no pyplot, no
display). Disks are drawn with one EllipseCollection, force chains with one
LineCollection.

By role: figures.py (figure sizes, the Agg figure, save, colours and ticks), states.py
(a results file's wetting stresses, states, point letters and legend labels), curves.py
(compression, stress_path), polar.py (fabric_*, forces_*), grains.py (gsd, fractal),
maps.py (specimen_*, forcechains_*); this package's __init__ names the plots and renders
them.
"""

from pathlib import Path

from . import wetting as wetting_plots
from .curves import _compression, _stress_path
from .figures import DPI, FIGSIZES, FORMATS, STYLES, _figure, check_options, save, styled
from .grains import _fractal, _gsd
from .maps import _MAP_KINDS, _forcechains, _map_size, _specimen
from .polar import _fabric, _forces
from .states import _broken_after_labels, _has_breakage, _state_order, _wetting

__all__ = ["DPI", "FIGSIZES", "FORMATS", "STYLES", "check_options", "figure", "plot_names",
           "render", "save", "size_px", "write_all"]


def _registry(results):
    """{name: (kind, callable)} in plot_names order."""
    reg = {}
    if "compression" in results.curves:
        reg["compression"] = ("compression", lambda: _compression(results))
        reg["stress_path"] = ("stress_path", lambda: _stress_path(results))
    for label, _w in _wetting(results):
        if f"{label}_before" in results.analysis and f"{label}_after" in results.analysis:
            reg[f"fabric_{label}"] = ("fabric", lambda L=label: _fabric(results, L))
            reg[f"forces_{label}"] = ("forces", lambda L=label: _forces(results, L))
    for label in (results.curves.get("wetting") or {}):
        reg[f"wetting_{label}"] = ("wetting", lambda L=label: wetting_plots.draw(
            _figure("wetting"), results, L))
    if _has_breakage(results):
        if "initial" in results.analysis or _wetting(results):
            reg["gsd"] = ("gsd", lambda: _gsd(results))
        if _broken_after_labels(results):
            reg["fractal"] = ("fractal", lambda: _fractal(results))
    states = _state_order(results)
    for label in states:
        reg[f"specimen_{label}"] = ("specimen", lambda L=label: _specimen(results, L))
    for label in states:
        if "contacts" in results.states[label]:
            reg[f"forcechains_{label}"] = ("forcechains",
                                           lambda L=label: _forcechains(results, L))
    return reg


def plot_names(results):
    """Names of the plots this results file supports, in a stable order."""
    return list(_registry(results))


def size_px(results, name):
    """(width, height) in pixels of the PNG `render(results, name)` returns."""
    reg = _registry(results)
    if name not in reg:
        raise KeyError(_unknown(name, reg))
    kind = reg[name][0]
    if kind in _MAP_KINDS:
        w, h = _map_size(results.states[name.split("_", 1)[1]])
    else:
        w, h = FIGSIZES[kind]
    return int(round(w * DPI)), int(round(h * DPI))


def _unknown(name, reg):
    return (f"unknown plot {name!r} for this results file; available: "
            + ", ".join(reg))


def figure(results, name, size=None, style=None):
    """The named plot as a matplotlib Figure to restyle as you like (its artists hold the
    plotted data); size (w, h) [in] and style (STYLES: default, paper, talk, grayscale)
    optional."""
    reg = _registry(results)
    if name not in reg:
        raise KeyError(_unknown(name, reg))
    check_options(size, None, style)
    return styled(reg[name][1], size, style)


def render(results, name, fmt="png", size=None, dpi=None, style=None):
    """Bytes of the named plot as PNG, SVG or PDF; KeyError for a name plot_names does
    not list, ValueError for an unusable size, dpi or style."""
    check_options(size, dpi, style)
    return save(figure(results, name, size, style), fmt, dpi)


def write_all(results, out_dir, formats=("png",), size=None, dpi=None, style=None):
    """Write every plot as <out_dir>/<name>.<fmt> for each format (out_dir created if
    missing); returns the paths in plot_names order."""
    check_options(size, dpi, style)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, (_kind, draw) in _registry(results).items():
        fig = styled(draw, size, style)
        for fmt in formats:
            p = out / f"{name}.{fmt}"
            p.write_bytes(save(fig, fmt, dpi))
            paths.append(p)
    return paths
