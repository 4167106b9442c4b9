"""HDF5 results, one file per run (design.md "Results"), and the run's summary.

Layout (names are a contract; README "Results file"):

    /spec                      canonical JSON of the experiment (string dataset)
    /summary                   the summary engine.run returns (JSON string dataset)
    /provenance                attrs: wetdem, numba, numpy, h5py versions, git revision,
                               host, python, seed, spec_hash, wall_seconds, steps
    /curves/compression        one row per ramp level: target_mpa, sigma_v_mpa,
                               sigma_h_mpa, k0, e, coordination, n_particles, steps,
                               breakage_events
    /curves/reference_compression   the same for the reference curve (if run)
    /curves/wetting/<label>    one row per equilibrium check while wetting: step, round,
                               e, sigma_v_mpa, sigma_h_mpa, k0, coordination,
                               n_particles, unbalanced
    /states/<label>            x, y, r, vx, vy, omega [SI], box; contacts/{i, j, fn, ft,
                               nx, ny}; wall_contacts/{p, wall, fn, ft, nx, ny}
    /analysis/<label>          fabric/{theta_deg, count, density, mean_fn, mean_ft},
                               gsd/{diameter_mm, count, percent_finer_by_mass,
                               percent_finer_by_number}, fractal/points; attrs: a, b, c [N],
                               k0_eq10, k0_walls, sigma_v, sigma_h [Pa], love_weber (2×2),
                               e, mean_fn, mean_abs_ft [N], fractal A, B, r2, cutoff_mm

Labels: `initial`, and `<σ>MPa_before` / `<σ>MPa_after` for each wetting stress, e.g.
`0.400MPa_before`.
"""

import json
import os
import platform
import subprocess
from pathlib import Path

import h5py
import numpy as np

from .analysis import (fabric_fits, fractal_fit, gsd, k0_eq10, k0_eq10_abs,
                       love_weber_stress, polar_histogram, void_ratio, wall_stresses)

CURVE_COLUMNS = ("target_mpa", "sigma_v_mpa", "sigma_h_mpa", "k0", "e", "coordination",
                 "n_particles", "steps", "breakage_events")
WETTING_COLUMNS = ("step", "round", "e", "sigma_v_mpa", "sigma_h_mpa", "k0", "coordination",
                   "n_particles", "unbalanced")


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
    return {
        "fabric": fab, "gsd": gsd(state["r"]), "fractal": frac,
        "a": fits["a"], "b": fits["b"], "c": fits["c"], "c_abs": fits["c_abs"],
        "k0_eq10": k0_eq10(fits["a"], fits["b"], fits["c"]),
        "k0_eq10_abs": k0_eq10_abs(fits["a"], fits["b"], fits["c_abs"]),
        "k0_walls": k0, "sigma_v": sv, "sigma_h": sh, "love_weber": lw,
        "e": void_ratio(state["r"], width, height),
        "mean_fn": float(np.mean(c["fn"])) if len(c["fn"]) else float("nan"),
        "mean_abs_ft": float(np.mean(np.abs(c["ft"]))) if len(c["ft"]) else float("nan"),
        "height": height, "solid_area": float(np.sum(np.pi * state["r"] ** 2)),
    }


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


def provenance(spec, spec_hash, timing):
    import numba

    from . import __version__
    from .identity import ENGINE_IDENTITY

    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return {"wetdem": __version__, "engine_identity": ENGINE_IDENTITY,
            "git_revision": rev or "unknown",
            "numba": numba.__version__, "numpy": np.__version__, "h5py": h5py.__version__,
            "python": platform.python_version(), "host": platform.node(),
            "seed": spec.specimen.seed if spec.specimen.seed is not None else -1,
            "spec_hash": spec_hash, "wall_seconds": timing["wall_seconds"],
            "steps": timing["steps"]}


def _columns(group, rows, columns):
    for col in columns:
        group.create_dataset(col, data=np.array([row[col] for row in rows], dtype=float))


def _write_dict(group, d):
    for key, value in d.items():
        if isinstance(value, dict):
            _write_dict(group.create_group(key), value)
        else:
            group.create_dataset(key, data=np.asarray(value))


def write(path, spec_json, summary, prov, records, states, analyses, extend=None):
    """Write the results file atomically (path.tmp, then rename); extend(f), if given,
    adds its groups (the snapshots) to the open file before the rename."""
    path = os.fspath(path)
    tmp = path + ".tmp"
    with h5py.File(tmp, "w") as f:
        f.create_dataset("spec", data=spec_json)
        f.create_dataset("summary", data=json.dumps(summary, allow_nan=True))
        g = f.create_group("provenance")
        for k, v in prov.items():
            g.attrs[k] = v
        curves = f.create_group("curves")
        _columns(curves.create_group("compression"), records["compression"], CURVE_COLUMNS)
        if records["reference_compression"]:
            _columns(curves.create_group("reference_compression"),
                     records["reference_compression"], CURVE_COLUMNS)
        wg = curves.create_group("wetting")
        for wet in records["wetting"]:
            _columns(wg.create_group(f"{wet['sigma_v_mpa']:.3f}MPa"), wet["curve"],
                     WETTING_COLUMNS)
        sg = f.create_group("states")
        for label, st in states.items():
            g = sg.create_group(label)
            for k in ("x", "y", "r", "vx", "vy", "omega", "box"):
                g.create_dataset(k, data=np.asarray(st[k]))
            _write_dict(g.create_group("contacts"), st["contacts"])
            _write_dict(g.create_group("wall_contacts"), st["wall_contacts"])
            for k, v in st["meta"].items():
                g.attrs[k] = v
        ag = f.create_group("analysis")
        for label, an in analyses.items():
            g = ag.create_group(label)
            _write_dict(g.create_group("fabric"), an["fabric"])
            _write_dict(g.create_group("gsd"), an["gsd"])
            fg = g.create_group("fractal")
            fg.create_dataset("points", data=np.array(an["fractal"]["points"], dtype=float)
                              .reshape(-1, 2))
            for k in ("A", "B", "r2", "cutoff_mm"):
                fg.attrs[k] = an["fractal"][k]
            for k in ("a", "b", "c", "k0_eq10", "k0_walls", "sigma_v", "sigma_h", "e",
                      "mean_fn", "mean_abs_ft"):
                g.attrs[k] = an[k]
            g.attrs["love_weber"] = np.asarray(an["love_weber"])
        if extend is not None:
            extend(f)
    os.replace(tmp, path)


class Results:
    """A results file read back: spec, summary, provenance (dicts) and curves, states,
    analysis (nested dicts of numpy arrays and attributes)."""

    def __init__(self, spec, summary, provenance, curves, states, analysis):
        self.spec = spec
        self.summary = summary
        self.provenance = provenance
        self.curves = curves
        self.states = states
        self.analysis = analysis

    def labels(self):
        return list(self.states)

    def n_particles(self, label):
        """Disks of a state (None without that state or its radii)."""
        st = self.states.get(label)
        if st is None or "r" not in st:
            return None
        return int(np.size(st["r"]))

    # pandas views (engine.frames; pandas imported on first use)
    def compression(self, reference=False):
        """DataFrame of the compression (or reference) curve, one row per ramp level."""
        from . import frames

        return frames.compression(self, reference, CURVE_COLUMNS)

    def wetting(self, sigma):
        """DataFrame of the checks while wetting at sigma [MPa] (or "0.400MPa")."""
        from . import frames

        return frames.wetting(self, sigma, WETTING_COLUMNS)

    def particles(self, label):
        """DataFrame of the disks of a state (x, y, r, vx, vy, omega; SI)."""
        from . import frames

        return frames.particles(self, label)

    def contacts(self, label):
        """DataFrame of the disk–disk contacts of a state (i, j, fn, ft, nx, ny)."""
        from . import frames

        return frames.contacts(self, label)


def _read_group(g):
    out = {k: v for k, v in g.attrs.items()}
    for key, item in g.items():
        out[key] = _read_group(item) if isinstance(item, h5py.Group) else item[()]
    return out


def load(path):
    """Read a results file written by engine.run, whole (a trusted file: one from the
    network goes through engine.h5gate first, as engine.lazy_results reads it)."""
    with h5py.File(os.fspath(path), "r") as f:
        return Results(
            spec=json.loads(f["spec"][()]), summary=json.loads(f["summary"][()]),
            provenance=_plain(dict(f["provenance"].attrs)), curves=_read_group(f["curves"]),
            states=_read_group(f["states"]), analysis=_read_group(f["analysis"]))
