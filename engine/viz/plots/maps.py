"""Maps of a state to scale: the specimen's disks coloured by diameter (fig. 14) and
the force chains; the figure's height fits the box (one EllipseCollection for the
disks, one LineCollection for the chains)."""

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from .figures import DPI, FIGSIZES
from .states import _STATE_RE, _letters

_MAP_KINDS = ("specimen", "forcechains")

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
    scale = max(job_fmax_kn(results), fmax)   # one scale for every state of the job
    lw_max = 3.0
    if fn.size:
        order = np.argsort(fn)  # strongest chains on top
        fn, i, j = fn[order], i[order], j[order]
        segs = np.stack([np.column_stack([x[i], y[i]]), np.column_stack([x[j], y[j]])],
                        axis=1)
        lines = LineCollection(segs, linewidths=0.15 + lw_max * fn / scale, cmap="inferno_r",
                               capstyle="round", zorder=3)
        lines.set_array(fn)
        lines.set_clim(0.0, scale)
        ax.add_collection(lines)
        fig.colorbar(lines, cax=cax, label="normal contact force Fn [kN]")
    else:
        cax.set_visible(False)
    ax.set_title(_state_title(results, label, "Force chains")
                 + f"\n{fn.size} disk–disk contacts, line width ∝ Fn (max {fmax:.2f} kN; "
                 f"the scale of every state of this job: 0–{scale:.2f} kN)", fontsize=9)
    return fig


def job_fmax_kn(results):
    """The largest normal contact force [kN] over every stored state of the job: the
    force-chain panels share it, so that before and after compare."""
    top = 0.0
    for st in results.states.values():
        fn = np.asarray((st.get("contacts", {}) or {}).get("fn", np.zeros(0)), float)
        if fn.size:
            top = max(top, float(fn.max()) / 1e3)
    return top
