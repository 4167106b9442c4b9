"""The summary of a run: the analysis of each named state (`analyze_state`: fabric, force
polar distributions and their fits, K0 by the walls and by eq. 10, Love–Weber stress, GSD,
fractal fit) and the summary `engine.run` returns (`build_summary`; its names are a
contract, README "The summary").

Pure: states and records in, numbers out; the results file (engine/io/results.py) stores
what this builds. Part of the engine identity.
"""

import numpy as np

from . import (fabric_fits, fractal_fit, gsd, k0_eq10, k0_eq10_abs, love_weber_stress,
               polar_histogram, void_ratio, wall_stresses)


def analyze_state(state):
    """Fabric, force polar distributions and fits, K0 (walls and eq. 10), Love–Weber
    stress, GSD and fractal fit of one named state (disk–disk contacts for the fabric)."""
    c = state["contacts"]
    w = state["wall_contacts"]
    xmin, xmax, ymin, ymax = (float(v) for v in state["box"])
    width, height = xmax - xmin, ymax - ymin
    fab = polar_histogram(c["nx"], c["ny"], c["fn"], c["ft"])
    fits = fabric_fits(c["nx"], c["ny"], c["fn"], c["ft"])
    lw = love_weber_stress(state["x"], state["y"], state["r"], c["i"], c["j"], c["fn"],
                           c["ft"], c["nx"], c["ny"], width * height, wall_p=w["p"],
                           wall_fn=w["fn"], wall_ft=w["ft"], wall_nx=w["nx"],
                           wall_ny=w["ny"])
    fw = np.zeros(4)
    np.add.at(fw, w["wall"].astype(np.int64), w["fn"])
    sv, sh, k0 = wall_stresses(fw, width, height)
    frac = fractal_fit(state["r"])
    # K0 of the specimen's own average stress: horizontal over vertical (Love–Weber)
    k0_lw = float(lw[0, 0] / lw[1, 1]) if lw[1, 1] > 0 else float("nan")
    return {
        "fabric": fab, "gsd": gsd(state["r"]), "fractal": frac,
        "a": fits["a"], "b": fits["b"], "c": fits["c"], "c_abs": fits["c_abs"],
        "k0_eq10": k0_eq10(fits["a"], fits["b"], fits["c"]),
        "k0_eq10_abs": k0_eq10_abs(fits["a"], fits["b"], fits["c_abs"]),
        "k0_walls": k0, "k0_lw": k0_lw, "sigma_v": sv, "sigma_h": sh, "love_weber": lw,
        "e": void_ratio(state["r"], width, height),
        "mean_fn": float(np.mean(c["fn"])) if len(c["fn"]) else float("nan"),
        "mean_abs_ft": float(np.mean(np.abs(c["ft"]))) if len(c["ft"]) else float("nan"),
        "height": height, "solid_area": float(np.sum(np.pi * state["r"] ** 2)),
    }


def drop_unbroken_fractals(analyses):
    """No fractal fit for a state whose grains never broke (as many disks as the
    initial state): its A, B and r² become NaN (null in the results), its points stay.
    Changes `analyses` in place; returns it."""
    if "initial" not in analyses:
        return analyses
    n_initial = int(np.sum(analyses["initial"]["gsd"]["count"]))
    for an in analyses.values():
        if int(np.sum(an["gsd"]["count"])) == n_initial:
            an["fractal"] = dict(an["fractal"], A=float("nan"), B=float("nan"),
                                 r2=float("nan"))
    return analyses


def _kn(x):
    return float(x) / 1e3


def build_summary(spec_hash, records, analyses, timing, reference_curve):
    """The summary engine.run returns; its names are a contract (the service serves it)."""
    comp = records["compression"]
    summary = {
        "spec_hash": spec_hash,
        "compression": {k: [row[k] for row in comp] for k in
                        ("sigma_v_mpa", "sigma_h_mpa", "e", "coordination", "k0",
                         "n_particles", "breakage_events")},
        "wetting": [],
        "quasi_static": {
            "max_kinetic_to_elastic": max(
                (q["max_kinetic_to_elastic"] for q in records["quasi_static"].values()),
                default=0.0),
            "max_inertial_number": max(
                (q["max_inertial_number"] for q in records["quasi_static"].values()),
                default=0.0),
            "stages": records["quasi_static"],
        },
        "warnings": list(records["warnings"]),
        "timing": timing,
    }
    if reference_curve:
        ref = records["reference_compression"]
        summary["reference_compression"] = {
            k: [row[k] for row in ref] for k in
            ("sigma_v_mpa", "sigma_h_mpa", "e", "coordination", "k0", "n_particles",
             "breakage_events")}
    n_initial = (int(np.sum(analyses["initial"]["gsd"]["count"]))
                 if "initial" in analyses else None)
    for wet in records["wetting"]:
        label = f"{wet['sigma_v_mpa']:.3f}MPa"
        before, after = analyses[f"{label}_before"], analyses[f"{label}_after"]
        b, a = wet["before"], wet["after"]
        frac = after["fractal"]
        # no grain broke: a fit to the initial sizes is not a fractal distribution
        broke = (int(a["n_particles"]) != n_initial if n_initial is not None
                 else int(wet["n_breakage_events"]) > 0)
        summary["wetting"].append({
            "sigma_v_mpa": wet["sigma_v_mpa"], "kind": wet["kind"],
            "e_before": b["e"], "e_after": a["e"], "delta_e": a["e"] - b["e"],
            "sigma_h_before_mpa": b["sigma_h_mpa"], "sigma_h_after_mpa": a["sigma_h_mpa"],
            "k0_before": b["k0"], "k0_after": a["k0"],
            "k0_lw_before": before["k0_lw"], "k0_lw_after": after["k0_lw"],
            "n_particles_before": b["n_particles"], "n_particles_after": a["n_particles"],
            "n_breakage_events": wet["n_breakage_events"],
            "mean_fn_before_kn": _kn(before["mean_fn"]),
            "mean_fn_after_kn": _kn(after["mean_fn"]),
            "mean_abs_ft_before_kn": _kn(before["mean_abs_ft"]),
            "mean_abs_ft_after_kn": _kn(after["mean_abs_ft"]),
            "fabric_fit_after": {"a_kn": _kn(after["a"]), "b_kn": _kn(after["b"]),
                                 "c_kn": _kn(after["c"]), "c_abs_kn": _kn(after["c_abs"])},
            "fabric_fit_before": {"a_kn": _kn(before["a"]), "b_kn": _kn(before["b"]),
                                  "c_kn": _kn(before["c"]),
                                  "c_abs_kn": _kn(before["c_abs"])},
            "k0_eq10_after": after["k0_eq10"],
            "k0_eq10_before": before["k0_eq10"],
            "k0_eq10_abs_after": after["k0_eq10_abs"],
            "k0_eq10_abs_before": before["k0_eq10_abs"],
            "fractal_after": ({"A": frac["A"], "B": frac["B"], "r2": frac["r2"],
                               "cutoff_mm": frac["cutoff_mm"], "points": frac["points"]}
                              if broke else None),
            "vertical_strain": (before["height"] - after["height"]) / before["height"],
            "solid_area_lost_fraction":
                (before["solid_area"] - after["solid_area"]) / before["solid_area"],
            "coordination_before": b["coordination"], "coordination_after": a["coordination"],
            "breakage_rounds": wet["breakage_rounds"], "converged": wet["converged"],
            "steps": wet["steps"],
        })
        if "relaxed" in wet:  # protocol.equilibrium.relax_steps past equilibrium
            r = wet["relaxed"]
            summary["wetting"][-1].update(relax_steps=r["steps"], e_relaxed=r["e"],
                                          k0_relaxed=r["k0"])
    return _plain(summary)


def _plain(obj):
    """JSON-serialisable copy: numpy scalars → Python numbers, NaN/inf → None."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj
