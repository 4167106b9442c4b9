"""compression_overlay: every job's compression curve e(σv) with its wetting jumps,
coloured by a varied path, a line style per replicate; a curve several jobs share (the
same dry ramp) drawn once, in grey, and said so."""

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D

from ..plots.figures import _figure
from .common import LINESTYLES, color, distinct, hashable

MAX_LEGEND = 12
SHARED = "0.45"


def color_key(rows, params, reps, by=None):
    if by is not None:
        return by
    for p in [p for p in params if p not in reps]:
        if len(distinct(r.get(p) for r in rows)) > 1:
            return p
    return None


def _curve_key(curve):
    return (tuple(np.asarray(curve.get("sigma_v_mpa", ()), float).tolist()),
            tuple(np.asarray(curve.get("e", ()), float).tolist()))


def draw(rows, params, curves, reps, labels, by=None):
    fig = _figure("compression")
    ax = fig.add_subplot()
    by = color_key(rows, params, reps, by)
    first = {}
    for r in rows:
        first.setdefault(r["job_id"], r)
    values = distinct(first[j].get(by) for j in first) if by else [None]
    index = {hashable(v): k for k, v in enumerate(values)}
    rep_values = distinct(tuple(hashable(first[j].get(d)) for d in reps) for j in first)
    rindex = {v: k for k, v in enumerate(rep_values)}

    def col(r):
        return color(index.get(hashable(r.get(by)) if by else None, 0), len(values))

    def style(r):
        k = rindex.get(tuple(hashable(r.get(d)) for d in reps), 0)
        return LINESTYLES[k % len(LINESTYLES)]

    shared = {}
    for jid, curve in curves.items():
        if jid in first and len(curve.get("sigma_v_mpa") or ()):
            shared.setdefault(_curve_key(curve), []).append(jid)
    n_shared = 0
    for key, jids in shared.items():
        r = first[jids[0]]
        same = len({hashable(first[j].get(by)) for j in jids}) == 1 if by else True
        c = col(r) if same else SHARED
        n_shared += not same
        ax.plot(key[0], key[1], color=c, ls=style(r), lw=1.0, alpha=0.8,
                gid="shared by " + ", ".join(jids) if len(jids) > 1 else jids[0])
    jumps, jcols = [], []
    for r in rows:
        if r["job_id"] in curves and r.get("e_before") is not None and \
                r.get("e_after") is not None:
            jumps.append(((r["sigma_v_mpa"], r["e_before"]), (r["sigma_v_mpa"], r["e_after"])))
            jcols.append(col(r))
    if jumps:
        ax.add_collection(LineCollection(jumps, colors=jcols, lw=2.4))
        ends = np.array([j[1] for j in jumps])
        ax.scatter(ends[:, 0], ends[:, 1], c=jcols, marker="v", s=16, zorder=3)
    ax.autoscale_view()
    ax.margins(0.05)
    handles, names = [], []
    if by:
        for k, v in enumerate(values[:MAX_LEGEND]):
            handles.append(Line2D([], [], color=color(k, len(values)), lw=1.5))
            names.append(labels.value(by, v))
    if len(rep_values) > 1:
        for k, v in enumerate(rep_values[:MAX_LEGEND]):
            handles.append(Line2D([], [], color="0.2", lw=1.0,
                                  ls=LINESTYLES[k % len(LINESTYLES)]))
            names.append(", ".join(labels.value(d, x) for d, x in zip(reps, v)))
    if n_shared:
        handles.append(Line2D([], [], color=SHARED, lw=1.0))
        names.append("a curve shared by jobs of several colours (drawn once)")
    if jumps:
        handles.append(Line2D([], [], color="0.3", lw=2.4, marker="v", ms=4))
        names.append("wetting jump (e before → after)")
    if handles:
        ax.legend(handles, names, fontsize=7, loc="best")
    n_jobs = sum(len(j) for j in shared.values())
    ax.set_title(f"Compression curves of {n_jobs} jobs ({len(shared)} distinct), with "
                 f"their wetting jumps", fontsize=10)
    ax.set_xlabel(labels.axis("sigma_v_mpa").replace("wetting stress", "vertical stress"))
    ax.set_ylabel("void ratio e [-]")
    ax.grid(True, alpha=0.3)
    return fig
