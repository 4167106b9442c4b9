"""The collapse as it happens: the figure `wetting_<L>` of a results file.

    draw(fig, results, label) -> fig

Void ratio e and particle count against the step while wetting at the stress L (one
point per equilibrium check, /curves/wetting/<L>), with the breakage rounds marked: a
dashed line where a round begins (the `round` column increments). Drawn into the figure
engine.viz.plots makes, so that the layout and formats stay those of every job figure.
"""

import numpy as np

_ROUND_COLOR = "tab:red"


def series(results, label):
    """{column: 1-D array} of the wetting curve at `label` (e.g. "0.400MPa")."""
    curve = results.curves["wetting"][label]
    return {k: np.asarray(v, float).ravel() for k, v in curve.items()
            if not isinstance(v, dict)}


def round_starts(s):
    """(step, round) where each breakage round ≥ 1 begins."""
    if not len(s.get("round", ())):
        return []
    rnd = s["round"].astype(np.int64)
    first = np.flatnonzero(np.diff(rnd, prepend=0) > 0)
    return [(float(s["step"][i]), int(rnd[i])) for i in first]


def draw(fig, results, label):
    """e (and, where it changes, the particle count) against the step."""
    s = series(results, label)
    n = s.get("n_particles", np.zeros(0))
    if n.size and np.all(n == n[0]):   # nothing broke: no flat particle panel
        return _e_only(fig, results, label, s, int(n[0]))
    ax_e, ax_n = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    step = s.get("step", np.zeros(0))
    ms = 3 if len(step) <= 150 else 0  # a marker per check only while they stay apart
    ax_e.plot(step, s.get("e", np.zeros(0)), "-o", ms=ms, lw=1.3, color="tab:blue",
              label="void ratio e")
    ax_n.plot(step, s.get("n_particles", np.zeros(0)), "-s", ms=ms, lw=1.3,
              color="tab:green", drawstyle="steps-post", label="particles")
    starts = round_starts(s)
    for k, (x, rnd) in enumerate(starts):
        for ax in (ax_e, ax_n):
            ax.axvline(x, color=_ROUND_COLOR, ls="--", lw=0.9, alpha=0.8,
                       label="breakage round begins" if (k == 0 and ax is ax_e) else None)
        ax_n.annotate(f"{rnd}", (x, 1.0), xycoords=("data", "axes fraction"),
                      xytext=(2, -2), textcoords="offset points", va="top", fontsize=7,
                      color=_ROUND_COLOR)
    sv = label[:-3] if label.endswith("MPa") else label
    kind = ((results.spec or {}).get("protocol", {}) or {}).get("wetting", {}) or {}
    kind = kind.get("kind")
    ax_e.set_title(f"Wetting at σv = {float(sv):g} MPa" + (f" ({kind})" if kind else "")
                   + (f": {len(starts)} breakage rounds" if starts else ""))
    ax_e.set_ylabel("void ratio e [-]")
    ax_n.set_ylabel("particles [-]")
    ax_n.set_xlabel("time step")
    for ax in (ax_e, ax_n):
        ax.grid(True, alpha=0.3)
        ax.margins(y=0.1)
    if starts:
        ax_e.legend(fontsize=8, loc="best")
    return fig


def _e_only(fig, results, label, s, n):
    ax = fig.subplots()
    step = s.get("step", np.zeros(0))
    ax.plot(step, s.get("e", np.zeros(0)), "-o", ms=3 if len(step) <= 150 else 0, lw=1.3,
            color="tab:blue", label="void ratio e")
    sv = label[:-3] if label.endswith("MPa") else label
    kind = (((results.spec or {}).get("protocol", {}) or {}).get("wetting", {}) or {}
            ).get("kind")
    ax.set_title(f"Wetting at σv = {float(sv):g} MPa" + (f" ({kind})" if kind else "")
                 + f": {n} particles throughout")
    ax.set_ylabel("void ratio e [-]")
    ax.set_xlabel("time step")
    ax.grid(True, alpha=0.3)
    ax.margins(y=0.1)
    return fig
