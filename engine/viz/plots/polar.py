"""Polar roses before and after wetting: the contact-angle fabric f(θ) and the mean
contact forces with the fits of eqs. (5) and (6) (the paper's figs. 5, 6, 11, 12)."""

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from .figures import _figure, _finite
from .states import _letters


# ------------------------------------------------------------------------ polar plots

def _mirror(theta_deg, values):
    """Bins over [0°, 180°) mirrored to [180°, 360°): (θ [rad], values) of 2n bins."""
    th = np.deg2rad(np.asarray(theta_deg, float))
    v = np.asarray(values, float)
    return np.concatenate([th, th + np.pi]), np.concatenate([v, v])


def _bin_width(theta_deg):
    th = np.asarray(theta_deg, float)
    return np.deg2rad(180.0 / th.size) if th.size else np.deg2rad(10.0)


def _polar_axes(fig, *args):
    ax = fig.add_subplot(*args, projection="polar")
    ax.set_theta_zero_location("E")
    ax.set_theta_direction(1)
    ax.set_thetagrids(range(0, 360, 45))
    ax.tick_params(labelsize=7)
    ax.tick_params(axis="x", pad=1)
    ax.set_rlabel_position(112.5)
    ax.yaxis.set_major_locator(MaxNLocator(3))
    return ax


def _rose(ax, theta_deg, values, color):
    th, v = _mirror(theta_deg, values)
    v = np.where(np.isfinite(v), v, 0.0)
    ax.bar(th, v, width=_bin_width(theta_deg), color=color, alpha=0.55,
           edgecolor=color, lw=0.6, align="center")


def _fabric(results, label):
    fig = _figure("fabric")
    letters = _letters(results)
    sv = float(label[:-3])
    axes, rmax = [], 0.0
    for k, when in enumerate(("before", "after")):
        state = f"{label}_{when}"
        fab = results.analysis[state]["fabric"]
        ax = _polar_axes(fig, 1, 2, k + 1)
        color = "tab:blue" if when == "before" else "tab:orange"
        _rose(ax, fab["theta_deg"], fab["density"], color)
        circ = np.linspace(0.0, 2.0 * np.pi, 181)
        ax.plot(circ, np.full_like(circ, 1.0 / np.pi), "--", color="0.3", lw=0.9)
        n = int(np.sum(fab["count"]))
        ax.set_title(f"{when} ({letters.get(state, '')}), {n} contacts", fontsize=9,
                     pad=12)
        ax.set_xlabel("θ [°]", fontsize=8, labelpad=2)
        d = np.asarray(fab["density"], float)
        rmax = max(rmax, float(np.nanmax(d)) if d.size and np.isfinite(d).any() else 0.0)
        axes.append(ax)
    for ax in axes:
        ax.set_ylim(0.0, max(rmax, 1.0 / np.pi) * 1.1)
    fig.legend(handles=[Line2D([], [], ls="--", color="0.3", lw=0.9)],
               labels=["uniform 1/π"], loc="outside lower center", fontsize=7,
               frameon=False)
    fig.suptitle(f"Contact-angle density f(θ) [1/rad], wetting at σv = {sv:g} MPa",
                 fontsize=10)
    return fig


def _force_panel(fig, position, theta_deg, values, fit, symbol, fit_txt, caption, color):
    """One rose of bin-mean forces [kN] with its fit curve over `fine` (or None); the
    panel's radial extent (the larger of the bins and the fit), or 0 if nothing is
    finite."""
    ax = _polar_axes(fig, 2, 2, position)
    _rose(ax, theta_deg, values, color)
    top = 0.0
    if fit is not None:
        ax.plot(FINE, fit, "-", color="k", lw=1.2)
        top = float(np.max(fit))
    ax.set_title(f"{symbol} [kN], {caption}\n{fit_txt}", fontsize=8, pad=10)
    ax.set_xlabel("θ [°]", fontsize=7, labelpad=1)
    if np.isfinite(values).any():
        top = max(top, float(np.nanmax(values)))
    return ax, top


FINE = np.linspace(0.0, 2.0 * np.pi, 361)


def _forces(results, label):
    fig = _figure("forces")
    letters = _letters(results)
    sv = float(label[:-3])
    panels = []   # (axes, radial extent [kN]): each panel on its own scale
    for row, when in enumerate(("before", "after")):
        state = f"{label}_{when}"
        an = results.analysis[state]
        fab = an["fabric"]
        a, b, c = (float(an.get(k, np.nan)) / 1e3 for k in ("a", "b", "c"))
        color = "tab:blue" if when == "before" else "tab:orange"
        caption = f"{when} ({letters.get(state, '')})"
        # normal force + eq. (5) ellipse
        fn = np.asarray(fab["mean_fn"], float) / 1e3
        ellipse = (np.sqrt(a * a * np.cos(FINE) ** 2 + b * b * np.sin(FINE) ** 2)
                   if _finite(a, b) else None)
        panels.append(_force_panel(
            fig, 2 * row + 1, fab["theta_deg"], fn, ellipse, "$\\bar F_n$",
            f"a = {a:.2f}, b = {b:.2f} kN" if ellipse is not None else "no fit",
            caption, color))
        # tangential force magnitude + eq. (6) rose
        ft = np.abs(np.asarray(fab["mean_ft"], float)) / 1e3
        rose = np.abs(c * np.sin(2.0 * FINE)) if _finite(c) else None
        panels.append(_force_panel(
            fig, 2 * row + 2, fab["theta_deg"], ft, rose, "$|\\bar F_t|$",
            f"c = {c:.3f} kN" if rose is not None else "no fit", caption, color))
    for ax, top in panels:
        top *= 1.08
        ax.set_ylim(0.0, top if top > 0 else 1.0)
    fig.legend(handles=[Line2D([], [], color="0.5", lw=6, alpha=0.55),
                        Line2D([], [], color="k", lw=1.2)],
               labels=["bin mean", "fit: eq. (5) √(a²cos²θ + b²sin²θ), eq. (6) |c sin 2θ|"],
               loc="outside lower center", ncol=2, fontsize=7, frameon=False)
    fig.suptitle(f"Mean contact forces, wetting at σv = {sv:g} MPa", fontsize=10)
    return fig
