"""What a campaign record keeps from a job's results file (GET /v1/jobs/{id}/hdf5).

Per stored state (`initial`, `<σ>MPa_before`, `<σ>MPa_after`), small numbers only:
  fabric      the 10° contact histogram (theta_deg, count), for the older measures
  harmonics   bench/stats.py's fabric_harmonics of the disk–disk contact normals (fn > 0)
              and 95 % bootstrap CIs over contacts (seeded, 1,000 resamples)
  love_weber  the specimen's average stress tensor [Pa] (2×2, compression positive,
              [1][1] vertical) and k0_lw = σxx/σyy from it
  walls       total normal force on each wall [N] (left, right, bottom, top) and the box
  sizes       breakage only: per distinct diameter [mm], the disk count and the mean
              coordination number (disk and wall contacts with fn > 0)
and per wetting stress of a breakage job the threshold margins (replicates.breakage_margin),
and the fractal fit's (D, N) points of each state after wetting where grains broke.
"""

import numpy as np

from replicates import breakage_margin
from stats import bootstrap_harmonics, fabric_harmonics


def _sizes(state):
    r = np.asarray(state["r"], float)
    c, w = state["contacts"], state["wall_contacts"]
    nc = np.zeros(r.size)
    on = np.asarray(c["fn"]) > 0
    np.add.at(nc, np.asarray(c["i"])[on], 1)
    np.add.at(nc, np.asarray(c["j"])[on], 1)
    np.add.at(nc, np.asarray(w["p"])[np.asarray(w["fn"]) > 0], 1)
    d = np.round(2e3 * r, 6)
    uniq, inv = np.unique(d, return_inverse=True)
    count = np.bincount(inv)
    return {"diameter_mm": uniq.tolist(), "count": count.tolist(),
            "mean_coordination": (np.bincount(inv, weights=nc) / count).tolist()}


def _walls(state):
    w = state["wall_contacts"]
    force = np.bincount(np.asarray(w["wall"], np.int64), weights=np.asarray(w["fn"], float),
                        minlength=4)
    return {"normal_force_n": force.tolist(), "box_m": np.asarray(state["box"]).tolist()}


def state_extras(state, analysis, breakage):
    c = state["contacts"]
    h = fabric_harmonics(c["nx"], c["ny"], c["fn"])
    ci = bootstrap_harmonics(c["nx"], c["ny"], c["fn"], n_boot=1000, seed=0)
    lw = np.asarray(analysis["love_weber"], float)
    out = {"fabric": {"theta_deg": analysis["fabric"]["theta_deg"].tolist(),
                      "count": analysis["fabric"]["count"].tolist()},
           "harmonics": {**h, "ci95": ci},
           "love_weber": lw.tolist(),
           "k0_lw": float(lw[0, 0] / lw[1, 1]) if lw[1, 1] > 0 else None,
           "walls": _walls(state)}
    if breakage:
        out["sizes"] = _sizes(state)
    return out


def results_extras(path, summary, spec):
    """The record's additions from the results file at `path` (engine.io.results.load)."""
    from engine.io.results import load

    res = load(path)
    brk = spec["material"].get("breakage") if spec["protocol"]["wetting"]["kind"] == \
        "breakage" else None
    states = {label: state_extras(st, res.analysis[label], brk is not None)
              for label, st in res.states.items() if label in res.analysis}
    out = {"states": states}
    fractal = {}
    for w in summary["wetting"]:
        label = f"{float(w['sigma_v_mpa']):.3f}MPa_after"
        if w.get("fractal_after") and label in res.analysis:
            fractal[label] = {"points": np.asarray(res.analysis[label]["fractal"]["points"])
                              .tolist()}
    out["fractal"] = fractal
    if brk is not None:
        tr = spec["protocol"]["wetting"]["ref_strength_mpa"]
        out["threshold"] = {
            label.removesuffix("_before"): breakage_margin(
                st, brk["a"], brk["b"], brk["ref_radius_mm"], brk["min_radius_mm"], tr)
            for label, st in res.states.items() if label.endswith("_before")}
    return out
