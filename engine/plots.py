"""Figures of a results file, of the kinds of the paper's figures 3–6 and 9–15.

    plot_names(results) -> list[str]      the plots this results file supports
    render(results, name, fmt) -> bytes   one figure as PNG, SVG or PDF
    figure(results, name) -> Figure       the same as a matplotlib Figure
    write_all(results, out_dir, formats) -> [Path]  every plot as <name>.<fmt>
    size_px(results, name) -> (w, h)      the PNG's size in pixels (DPI = 110)

`results` is an `engine.results.Results` (from `engine.results.load`). Everything is
drawn from the stored summary, curves, analysis and states; nothing is recomputed.

Plot names (in this order):
    compression              e vs σv, wetting jumps, reference curve (figs 3, 9)
    stress_path              σh vs σv, wetting jumps, reference curve (figs 4, 10)
    fabric_<L>               contact-angle density f(θ) before/after wetting at L (5, 11)
    forces_<L>               F̄n(θ), |F̄t(θ)| before/after with the eq. (5)/(6) fits (6, 12)
    wetting_<L>              e and particle count vs step while wetting at L, breakage
                             rounds marked (engine.wetting_plots)
    gsd                      grain-size distributions (fig. 13), only with breakage
    fractal                  N(d ≥ D) vs D with A·D^−B fits (fig. 15), only with breakage
    specimen_<state>         disks to scale, coloured by diameter (fig. 14)
    forcechains_<state>      normal contact forces between disk centres
L is a wetting label such as "0.400MPa"; <state> is "initial", "<L>_before", "<L>_after".

Only matplotlib's object-oriented API with the Agg canvas is used (no pyplot, no
display). Disks are drawn with one EllipseCollection, force chains with one
LineCollection.
"""

import io
import re
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.ticker import FuncFormatter, MaxNLocator

from . import wetting_plots

__all__ = ["DPI", "FIGSIZES", "FORMATS", "figure", "plot_names", "render", "save", "size_px",
           "write_all"]

DPI = 110
# figure size [in] per plot kind (the PNG is exactly FIGSIZES[kind] * DPI pixels); the
# specimen and force-chain maps keep the width and fit the height to the box (_map_size)
FIGSIZES = {
    "compression": (6.0, 4.5),
    "stress_path": (6.0, 4.5),
    "fabric": (6.0, 3.4),
    "forces": (6.0, 6.0),
    "wetting": (6.0, 5.0),
    "gsd": (6.0, 4.5),
    "fractal": (6.0, 4.5),
    "specimen": (6.0, 5.0),
    "forcechains": (6.0, 5.0),
}
_MAP_KINDS = ("specimen", "forcechains")

_STATE_RE = re.compile(r"^(\d+(?:\.\d+)?MPa)_(before|after)$")
_JUMP_COLOR = "tab:red"
_REF_COLOR = "0.35"


# ----------------------------------------------------------------------------- helpers

# map layout [in]: margins around the equal-aspect axes, colorbar strip on the right
_MAP_LEFT, _MAP_RIGHT, _MAP_BOTTOM, _MAP_TOP = 0.7, 1.15, 0.55, 0.55
_MAP_CB_GAP, _MAP_CB_WIDTH = 0.12, 0.16
_MAP_HEIGHTS = (3.5, 7.0)


def _map_limits(state):
    """Data limits [mm] of a map: the box plus a 2 % pad."""
    xmin, xmax, ymin, ymax = (1e3 * float(v) for v in state["box"])
    pad = 0.02 * max(xmax - xmin, ymax - ymin)
    return xmin - pad, xmax + pad, ymin - pad, ymax + pad


def _map_geometry(state):
    """(figure size [in], axes rect [in]: left, bottom, width, height) of a map: the
    FIGSIZES width, the height fitted to the box's aspect ratio (clamped)."""
    fw = FIGSIZES["specimen"][0]
    x0, x1, y0, y1 = _map_limits(state)
    aspect = (y1 - y0) / (x1 - x0) if x1 > x0 and y1 > y0 else 1.0
    aw = fw - _MAP_LEFT - _MAP_RIGHT
    ah = aw * aspect
    fh = float(np.clip(round(_MAP_BOTTOM + _MAP_TOP + ah, 1), *_MAP_HEIGHTS))
    ah_max = fh - _MAP_BOTTOM - _MAP_TOP
    if ah > ah_max:  # too tall: shrink the axes and centre them
        ah = ah_max
        aw = ah / aspect
    left = _MAP_LEFT + 0.5 * (fw - _MAP_LEFT - _MAP_RIGHT - aw)
    bottom = _MAP_BOTTOM + 0.5 * (fh - _MAP_BOTTOM - _MAP_TOP - ah)
    return (fw, fh), (left, bottom, aw, ah)


def _map_size(state):
    return _map_geometry(state)[0]


def _figure(kind, size=None):
    fig = Figure(figsize=size or FIGSIZES[kind], dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


FORMATS = ("png", "svg", "pdf")
_NO_DATE = {"svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None}}


def save(fig, fmt="png"):
    """The figure's bytes as PNG (DPI), SVG or PDF (without a date, so the same data
    give the same bytes)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown figure format {fmt!r}; use one of {', '.join(FORMATS)}")
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "wetdem"}):  # stable SVG element ids
        fig.savefig(buf, format=fmt, dpi=DPI, metadata=_NO_DATE.get(fmt))
    return buf.getvalue()


def _series_color(k):
    return matplotlib.colormaps["tab10"](k % 10)


_PLAIN = FuncFormatter(lambda v, _pos: f"{v:g}")


def _plain_log_ticks(axis):
    """Plain numbers (0.5, 1, 2, …) rather than 10^x on a log axis; the minor ticks are
    labelled at 2–5 when the view spans at most ~1.3 decades, at 2 and 5 up to 2.5
    decades, not at all beyond."""
    axis.set_major_formatter(_PLAIN)

    def minor(v, _pos):
        lo, hi = sorted(axis.get_view_interval())
        span = np.log10(hi / lo) if lo > 0 and hi > 0 else np.inf
        digit = f"{v:.1e}"[0]
        if span <= 1.3 and digit in "2345" or span <= 2.5 and digit in "25":
            return f"{v:g}"
        return ""

    axis.set_minor_formatter(FuncFormatter(minor))


def _finite(*values):
    return all(v is not None and np.isfinite(float(v)) for v in values)


def _wetting(results):
    """[(label, summary entry)] in the summary's order (ascending stress)."""
    out = []
    for w in results.summary.get("wetting", []):
        out.append((f"{float(w['sigma_v_mpa']):.3f}MPa", w))
    return out


def _state_order(results):
    """State labels: initial first, then before/after of each wetting stress, then any
    other state in file order."""
    states = list(results.states)
    order = [s for s in ("initial",) if s in results.states]
    for label, _w in _wetting(results):
        for when in ("before", "after"):
            name = f"{label}_{when}"
            if name in results.states:
                order.append(name)
    order += sorted((s for s in states if s not in order),
                    key=lambda s: (_state_sort_key(s), s))
    return order


def _state_sort_key(label):
    m = _STATE_RE.match(label)
    if not m:
        return (0.0, 0)
    return (float(m.group(1)[:-3]), 0 if m.group(2) == "before" else 1)


def _letters(results):
    """The paper's point letters: a, b for before/after of the first wetting, c, d, …"""
    out = {}
    for k, (label, _w) in enumerate(_wetting(results)):
        out[f"{label}_before"] = _letter(2 * k)
        out[f"{label}_after"] = _letter(2 * k + 1)
    return out


def _letter(k):
    s = ""
    k += 1
    while k:
        k, rem = divmod(k - 1, 26)
        s = chr(ord("a") + rem) + s
    return s


def _n_particles(results, label):
    st = results.states.get(label)
    return None if st is None else int(np.size(st["r"]))


def _has_breakage(results):
    """True if any state holds a particle count different from the initial state."""
    n0 = _n_particles(results, "initial")
    if n0 is None:
        counts = [_n_particles(results, s) for s in results.states]
        return len(set(counts)) > 1
    return any(_n_particles(results, s) != n0 for s in results.states)


def _broken_after_labels(results):
    """Wetting labels whose after state has more particles than its before state (or
    breakage events reported)."""
    out = []
    for label, w in _wetting(results):
        if f"{label}_after" not in results.analysis:
            continue
        nb, na = w.get("n_particles_before"), w.get("n_particles_after")
        if (nb is not None and na is not None and int(na) != int(nb)) or \
                int(w.get("n_breakage_events") or 0) > 0:
            out.append(label)
    return out


def _series_labels(results):
    """Legend labels for the main and reference compression curves."""
    spec = results.spec or {}
    mat = spec.get("material", {}) or {}
    prot = spec.get("protocol", {}) or {}
    wet = prot.get("wetting", {}) or {}
    kind = wet.get("kind")
    if kind == "lubrication":
        mu0, mu1 = mat.get("friction"), wet.get("friction")
        main = f"dry, μ = {mu0:g}" if mu0 is not None else "dry"
        ref = f"wet from start, μ = {mu1:g}" if mu1 is not None else "wet from start"
        return main, ref
    if kind == "breakage":
        s0 = (mat.get("breakage") or {}).get("ref_strength_mpa")
        s1 = wet.get("ref_strength_mpa")
        main = f"dry, σref = {s0:g} MPa" if s0 is not None else "dry"
        ref = (f"wet from start, σref = {s1:g} MPa" if s1 is not None
               else "wet from start")
        return main, ref
    return "compression", "reference"


def _title_suffix(results):
    kind = ((results.spec or {}).get("protocol", {}) or {}).get("wetting", {}) or {}
    kind = kind.get("kind")
    return {"lubrication": " (lubrication)", "breakage": " (breakage)"}.get(kind, "")


# ----------------------------------------------------------------- compression curves

def _curve_plot(results, kind, ykey, before_key, after_key, ylabel, title):
    fig = _figure(kind)
    ax = fig.add_subplot()
    main_label, ref_label = _series_labels(results)
    comp = results.curves.get("compression", {})
    if len(comp.get("sigma_v_mpa", ())):
        ax.plot(comp["sigma_v_mpa"], comp[ykey], "-o", color="tab:blue", ms=4, lw=1.5,
                label=main_label)
    ref = results.curves.get("reference_compression")
    if ref is not None and len(ref.get("sigma_v_mpa", ())):
        ax.plot(ref["sigma_v_mpa"], ref[ykey], "--s", color=_REF_COLOR, ms=3.5, lw=1.2,
                mfc="none", label=ref_label)
    letters = _letters(results)
    jumps = 0
    for label, w in _wetting(results):
        sv, y0, y1 = w.get("sigma_v_mpa"), w.get(before_key), w.get(after_key)
        if not _finite(sv, y0, y1):
            continue
        jumps += 1
        ax.annotate("", xy=(sv, y1), xytext=(sv, y0),
                    arrowprops=dict(arrowstyle="-|>", color=_JUMP_COLOR, lw=1.6,
                                    shrinkA=0, shrinkB=0, mutation_scale=12))
        ax.plot([sv, sv], [y0, y1], "o", color=_JUMP_COLOR, ms=4, zorder=3)
        # the before letter on the far side of the jump, the after letter beyond its
        # end, so that the two never overlap however small the jump
        up = 1.0 if y1 >= y0 else -1.0
        for y, state, dy in ((y0, f"{label}_before", -up), (y1, f"{label}_after", up)):
            ax.annotate(letters.get(state, ""), (sv, y), xytext=(4, 5 * dy),
                        textcoords="offset points", ha="left", fontsize=9,
                        va="bottom" if dy > 0 else "top", color=_JUMP_COLOR,
                        fontweight="bold")
    if jumps:
        ax.plot([], [], color=_JUMP_COLOR, lw=1.6, marker=">", ms=5,
                label="wetting at constant σv")
    ax.set_xlabel("vertical stress σv [MPa]")
    ax.set_ylabel(ylabel)
    ax.set_title(title + _title_suffix(results))
    sv_all = [float(v) for v in comp.get("sigma_v_mpa", ())]
    if ref is not None:
        sv_all += [float(v) for v in ref.get("sigma_v_mpa", ())]
    sv_all += [float(w["sigma_v_mpa"]) for _l, w in _wetting(results)]
    ax.set_xlim(0.0, 1.08 * max(sv_all) if sv_all else None)
    ax.margins(y=0.08)
    ax.grid(True, alpha=0.3)
    if len(ax.get_legend_handles_labels()[0]) > 1:
        ax.legend(fontsize=8, loc="best")
    return fig


def _compression(results):
    return _curve_plot(results, "compression", "e", "e_before", "e_after",
                       "void ratio e [-]", "Compression curve")


def _stress_path(results):
    return _curve_plot(results, "stress_path", "sigma_h_mpa", "sigma_h_before_mpa",
                       "sigma_h_after_mpa", "horizontal stress σh [MPa]", "Stress path")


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


def _forces(results, label):
    fig = _figure("forces")
    letters = _letters(results)
    sv = float(label[:-3])
    fine = np.linspace(0.0, 2.0 * np.pi, 361)
    lims = {}  # radial limit [kN] per panel (each panel on its own scale)
    axes = {}
    for row, when in enumerate(("before", "after")):
        state = f"{label}_{when}"
        an = results.analysis[state]
        fab = an["fabric"]
        a, b, c = (float(an.get(k, np.nan)) / 1e3 for k in ("a", "b", "c"))
        color = "tab:blue" if when == "before" else "tab:orange"
        letter = letters.get(state, "")
        # normal force + eq. (5) ellipse
        ax = _polar_axes(fig, 2, 2, 2 * row + 1)
        fn = np.asarray(fab["mean_fn"], float) / 1e3
        _rose(ax, fab["theta_deg"], fn, color)
        if _finite(a, b):
            fit = np.sqrt(a * a * np.cos(fine) ** 2 + b * b * np.sin(fine) ** 2)
            ax.plot(fine, fit, "-", color="k", lw=1.2)
            lims[(row, "fn")] = max(lims.get((row, "fn"), 0.0), float(np.max(fit)))
            fit_txt = f"a = {a:.2f}, b = {b:.2f} kN"
        else:
            fit_txt = "no fit"
        ax.set_title(f"$\\bar F_n$ [kN], {when} ({letter})\n{fit_txt}", fontsize=8,
                     pad=10)
        ax.set_xlabel("θ [°]", fontsize=7, labelpad=1)
        if np.isfinite(fn).any():
            lims[(row, "fn")] = max(lims.get((row, "fn"), 0.0), float(np.nanmax(fn)))
        axes[(row, "fn")] = ax
        # tangential force magnitude + eq. (6) rose
        ax = _polar_axes(fig, 2, 2, 2 * row + 2)
        ft = np.abs(np.asarray(fab["mean_ft"], float)) / 1e3
        _rose(ax, fab["theta_deg"], ft, color)
        if _finite(c):
            fit = np.abs(c * np.sin(2.0 * fine))
            ax.plot(fine, fit, "-", color="k", lw=1.2)
            lims[(row, "ft")] = max(lims.get((row, "ft"), 0.0), float(np.max(fit)))
            fit_txt = f"c = {c:.3f} kN"
        else:
            fit_txt = "no fit"
        ax.set_title(f"$|\\bar F_t|$ [kN], {when} ({letter})\n{fit_txt}", fontsize=8,
                     pad=10)
        ax.set_xlabel("θ [°]", fontsize=7, labelpad=1)
        if np.isfinite(ft).any():
            lims[(row, "ft")] = max(lims.get((row, "ft"), 0.0), float(np.nanmax(ft)))
        axes[(row, "ft")] = ax
    for (row, q), ax in axes.items():
        top = lims.get((row, q), 0.0) * 1.08
        ax.set_ylim(0.0, top if top > 0 else 1.0)
    fig.legend(handles=[Line2D([], [], color="0.5", lw=6, alpha=0.55),
                        Line2D([], [], color="k", lw=1.2)],
               labels=["bin mean", "fit: eq. (5) √(a²cos²θ + b²sin²θ), eq. (6) |c sin 2θ|"],
               loc="outside lower center", ncol=2, fontsize=7, frameon=False)
    fig.suptitle(f"Mean contact forces, wetting at σv = {sv:g} MPa", fontsize=10)
    return fig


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


# ------------------------------------------------------------------------ specimen maps

def _map_figure(state):
    """Figure, equal-aspect axes [mm] with the box outline, and colorbar axes."""
    (fw, fh), (left, bottom, aw, ah) = _map_geometry(state)
    fig = Figure(figsize=(fw, fh), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((left / fw, bottom / fh, aw / fw, ah / fh))
    cax = fig.add_axes(((left + aw + _MAP_CB_GAP) / fw, bottom / fh, _MAP_CB_WIDTH / fw,
                        ah / fh))
    xmin, xmax, ymin, ymax = (1e3 * float(v) for v in state["box"])
    ax.add_patch(Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False,
                           ec="k", lw=1.2, zorder=4))
    x0, x1, y0, y1 = _map_limits(state)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    return fig, ax, cax


def _disks(ax, state, **kw):
    x, y, r = (1e3 * np.asarray(state[k], float) for k in ("x", "y", "r"))
    coll = EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy",
                             offsets=np.column_stack([x, y]),
                             offset_transform=ax.transData, **kw)
    ax.add_collection(coll)
    return coll


def _state_title(results, label, what):
    if label == "initial":
        return f"{what}, initial state"
    m = _STATE_RE.match(label)
    if m:
        letter = _letters(results).get(label, "")
        sv = float(m.group(1)[:-3])
        return f"{what}, {m.group(2)} wetting at {sv:g} MPa ({letter})"
    return f"{what}, {label}"


def _specimen(results, label):
    state = results.states[label]
    fig, ax, cax = _map_figure(state)
    d = 2e3 * np.asarray(state["r"], float)
    coll = _disks(ax, state, cmap="viridis", edgecolors="0.15", linewidths=0.25)
    coll.set_array(d)
    if d.size:
        lo, hi = float(d.min()), float(d.max())
        coll.set_clim(lo, hi if hi > lo else lo + 1e-9)
    fig.colorbar(coll, cax=cax, label="diameter [mm]")
    ax.set_title(_state_title(results, label, "Specimen") + f"\n{d.size} disks",
                 fontsize=9)
    return fig


def _forcechains(results, label):
    state = results.states[label]
    fig, ax, cax = _map_figure(state)
    _disks(ax, state, facecolors="0.88", edgecolors="0.7", linewidths=0.3)
    c = state.get("contacts", {}) or {}
    fn = np.asarray(c.get("fn", np.zeros(0)), float)
    i = np.asarray(c.get("i", np.zeros(0)), np.int64)
    j = np.asarray(c.get("j", np.zeros(0)), np.int64)
    x, y = 1e3 * np.asarray(state["x"], float), 1e3 * np.asarray(state["y"], float)
    keep = fn > 0.0
    fn, i, j = fn[keep] / 1e3, i[keep], j[keep]
    fmax = float(fn.max()) if fn.size else 0.0
    lw_max = 3.0
    if fn.size:
        order = np.argsort(fn)  # strongest chains on top
        fn, i, j = fn[order], i[order], j[order]
        segs = np.stack([np.column_stack([x[i], y[i]]), np.column_stack([x[j], y[j]])],
                        axis=1)
        lines = LineCollection(segs, linewidths=0.15 + lw_max * fn / fmax, cmap="inferno_r",
                               capstyle="round", zorder=3)
        lines.set_array(fn)
        lines.set_clim(0.0, fmax)
        ax.add_collection(lines)
        fig.colorbar(lines, cax=cax, label="normal contact force Fn [kN]")
    else:
        cax.set_visible(False)
    ax.set_title(_state_title(results, label, "Force chains")
                 + f"\n{fn.size} disk–disk contacts, line width ∝ Fn "
                 f"(max {fmax:.2f} kN)", fontsize=9)
    return fig


# ------------------------------------------------------------------------------ the API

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


def figure(results, name):
    """The named plot as a matplotlib Figure (its artists hold the plotted data)."""
    reg = _registry(results)
    if name not in reg:
        raise KeyError(_unknown(name, reg))
    return reg[name][1]()


def render(results, name, fmt="png"):
    """Bytes of the named plot as PNG, SVG or PDF; KeyError for a name plot_names does
    not list."""
    return save(figure(results, name), fmt)


def write_all(results, out_dir, formats=("png",)):
    """Write every plot as <out_dir>/<name>.<fmt> for each format (out_dir created if
    missing); returns the paths in plot_names order."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, (_kind, draw) in _registry(results).items():
        fig = draw()
        for fmt in formats:
            p = out / f"{name}.{fmt}"
            p.write_bytes(save(fig, fmt))
            paths.append(p)
    return paths
