"""HDF5 results, one file per run (docs/results.md), holding the run's summary
(built by engine/analysis/summary.py).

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
                               k0_eq10, k0_walls, k0_lw (Love–Weber), sigma_v, sigma_h
                               [Pa], love_weber (2×2), e, mean_fn, mean_abs_ft [N],
                               fractal A, B, r2 (NaN where no grain broke), cutoff_mm

Labels: `initial`, and `<σ>MPa_before` / `<σ>MPa_after` for each wetting stress, e.g.
`0.400MPa_before`.
"""

import functools
import json
import os
import platform
import subprocess
from pathlib import Path

import h5py
import numpy as np

from ..analysis.summary import (_plain, analyze_state, build_summary,
                                drop_unbroken_fractals)

CURVE_COLUMNS = ("target_mpa", "sigma_v_mpa", "sigma_h_mpa", "k0", "e", "coordination",
                 "n_particles", "steps", "breakage_events")
WETTING_COLUMNS = ("step", "round", "e", "sigma_v_mpa", "sigma_h_mpa", "k0", "coordination",
                   "n_particles", "unbalanced")


@functools.lru_cache(maxsize=1)
def git_revision():
    """The checkout's commit, asked of git once per process ("unknown" outside one)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return rev or "unknown"


def provenance(spec, spec_hash, timing):
    import numba

    from .. import __version__
    from ..identity import ENGINE_IDENTITY

    return {"wetdem": __version__, "engine_identity": ENGINE_IDENTITY,
            "git_revision": git_revision(),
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
            for k in ("a", "b", "c", "k0_eq10", "k0_walls", "k0_lw", "sigma_v", "sigma_h",
                      "e", "mean_fn", "mean_abs_ft"):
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

    # pandas views (engine.io.frames; pandas imported on first use)
    def compression(self, reference=False):
        """DataFrame of the compression (or reference) curve, one row per ramp level."""
        from . import frames

        return frames.compression(self, reference, CURVE_COLUMNS)

    def wetting(self, sigma):
        """DataFrame of the checks while wetting at sigma [MPa] (or "0.400MPa")."""
        from . import frames

        return frames.wetting(self, sigma, WETTING_COLUMNS)

    def particles(self, label, side=None, units="si"):
        """DataFrame of the disks of a state: particles("initial"), particles(0.4,
        "after") or particles("0.4MPa_after"); x, y, r [m], vx, vy [m/s], omega [rad/s],
        or with units="mm" x_mm, y_mm, r_mm, vx_mm_s, vy_mm_s, omega."""
        from . import frames

        return frames.particles(self, frames.state_label(label, side), units)

    def contacts(self, label, side=None, units="si"):
        """DataFrame of the disk–disk contacts of a state (labels as particles): i, j,
        fn, ft [N], nx, ny, or with units="kn" fn_kn, ft_kn."""
        from . import frames

        return frames.contacts(self, frames.state_label(label, side), units)

    def summary_frame(self):
        """DataFrame of the summary, one row per wetting stress (float columns, NaN where
        a value is missing; units in the names: _mpa, _kn, _mm)."""
        from . import frames

        return frames.summary_frame(self)

    def gsd(self, label=None, side=None):
        """DataFrame of the grain-size distributions (every state, or one)."""
        from . import frames

        return frames.gsd(self, label, side)

    def fabric(self, label=None, side=None):
        """DataFrame of the contact-orientation histograms (every state, or one)."""
        from . import frames

        return frames.fabric(self, label, side)

    def fractal(self, label=None, side=None):
        """DataFrame of the fractal points N(d ≥ D) (every state, or one)."""
        from . import frames

        return frames.fractal(self, label, side)

    def __repr__(self):
        from . import frames

        return frames.describe(self)


def _read_group(g):
    out = {k: v for k, v in g.attrs.items()}
    for key, item in g.items():
        out[key] = _read_group(item) if isinstance(item, h5py.Group) else item[()]
    return out


def load(path):
    """Read a results file written by engine.run, whole (a trusted file: one from the
    network goes through engine.io.h5gate first, as engine.io.lazy_results reads it)."""
    with h5py.File(os.fspath(path), "r") as f:
        return Results(
            spec=json.loads(f["spec"][()]), summary=json.loads(f["summary"][()]),
            provenance=_plain(dict(f["provenance"].attrs)), curves=_read_group(f["curves"]),
            states=_read_group(f["states"]), analysis=_read_group(f["analysis"]))
