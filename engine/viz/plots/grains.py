"""Grain sizes after breakage: the grain-size distributions (fig. 13) and the fractal
fit N(d ≥ D) = A·D^−B of eq. (11) (fig. 15)."""

import numpy as np
from matplotlib.legend_handler import HandlerTuple

from .figures import _figure, _finite, _plain_log_ticks, _series_color
from .states import _broken_after_labels, _letters, _n_particles, _title_suffix, _wetting


# ------------------------------------------------------------------- size distribution

def _gsd(results):
    fig = _figure("gsd")
    ax = fig.add_subplot()
    names = [s for s in ("initial",) if s in results.analysis]
    names += [f"{label}_after" for label, _w in _wetting(results)
              if f"{label}_after" in results.analysis]
    letters = _letters(results)
    for k, state in enumerate(names):
        g = results.analysis[state]["gsd"]
        d = np.asarray(g["diameter_mm"], float)
        p = np.asarray(g["percent_finer_by_mass"], float)
        if d.size and p[0] > 0:   # nothing is finer than the smallest grain: from 0 %
            d, p = np.concatenate([d[:1], d]), np.concatenate([[0.0], p])
        n = _n_particles(results, state)
        if state == "initial":
            lab, style = f"initial ({n} disks)", dict(color="k", ls="--", marker="s")
        else:
            sv = float(state.split("MPa")[0])
            lab = f"after wetting at {sv:g} MPa ({letters.get(state, '')}, {n} disks)"
            style = dict(color=_series_color(k - 1), ls="-", marker="o")
        ax.plot(d, p, ms=4, lw=1.4, label=lab, **style)
    ax.set_xscale("log")
    _plain_log_ticks(ax.xaxis)
    ax.set_ylim(0.0, 102.0)
    ax.set_xlabel("diameter D [mm]")
    ax.set_ylabel("percent finer by mass [%]")
    ax.set_title("Grain-size distribution" + _title_suffix(results))
    ax.grid(True, which="both", alpha=0.3)
    if len(names) > 1:
        ax.legend(fontsize=8, loc="upper left")
    return fig


def _fractal(results):
    fig = _figure("fractal")
    ax = fig.add_subplot()
    labels = _broken_after_labels(results)
    cutoff = None
    handles, names = [], []
    for k, label in enumerate(labels):
        fr = results.analysis[f"{label}_after"]["fractal"]
        pts = np.asarray(fr.get("points", np.zeros((0, 2))), float).reshape(-1, 2)
        color = _series_color(k)
        sv = float(label[:-3])
        (dots,) = ax.plot(pts[:, 0], pts[:, 1], "o", color=color, ms=5)
        A, B, r2 = (float(fr.get(key, np.nan)) for key in ("A", "B", "r2"))
        if _finite(A, B) and len(pts) >= 2:
            dd = np.geomspace(pts[:, 0].min(), pts[:, 0].max(), 50)
            (line,) = ax.plot(dd, A * dd ** (-B), "-", color=color, lw=1.2)
            handles.append((dots, line))
            names.append(f"{sv:g} MPa: N = {A:.3g}·D$^{{-B}}$, B = {B:.2f}"
                         + (f", r² = {r2:.3f}" if np.isfinite(r2) else ""))
        else:
            handles.append(dots)
            names.append(f"{sv:g} MPa: N(d ≥ D), no fit")
        if "cutoff_mm" in fr:
            cutoff = float(fr["cutoff_mm"])
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_log_ticks(ax.xaxis)
    _plain_log_ticks(ax.yaxis)
    ax.set_xlabel("diameter D [mm]")
    ax.set_ylabel("number of grains N(d ≥ D) [-]")
    title = "Grain-number distribution after breakage"
    if cutoff is not None:
        title += f" (D ≥ {cutoff:g} mm)"
    ax.set_title(title, fontsize=11)
    ax.grid(True, which="both", alpha=0.3)
    if handles:
        ax.legend(handles, names, handler_map={tuple: HandlerTuple(ndivide=None)},
                  fontsize=8, loc="upper right", title="points N(d ≥ D), lines fits",
                  title_fontsize=8)
    return fig
