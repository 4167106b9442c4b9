"""pandas views of a results file (engine.io.results.Results): one DataFrame per curve,
wetting series, particle state or contact table, the per-stress summary, the GSD, the
fabric and the fractal points; state labels from a stress and a side (0.4, "after").
pandas is imported here only, when a view is asked for, so that `import engine` stays
light. A missing number is NaN in a float column (never an object column of None)."""

import math

import numpy as np

COUNTS = ("n_particles", "steps", "breakage_events", "step", "round", "i", "j")


def _frame(columns, order=()):
    """DataFrame of named arrays, the names in `order` first (HDF5 sorts them)."""
    import pandas as pd

    names = [k for k in order if k in columns] + [k for k in columns if k not in order]
    data = {}
    for k in names:
        v = np.asarray(columns[k]).ravel()
        if k in COUNTS and v.dtype.kind == "f" and np.all(np.isfinite(v)):
            v = v.astype(np.int64)  # counts are stored as floats in the curves
        data[k] = v
    return pd.DataFrame(data)


def _pick(group, what, key, available):
    if key not in group:
        raise KeyError(f"no {what} {key!r} in this results file; available: "
                       f"{', '.join(available) or 'none'}")
    return group[key]


def wetting_label(sigma):
    """"0.400MPa" from 0.4 (MPa), "0.4", "0.4MPa" or the label itself."""
    if isinstance(sigma, str):
        text = sigma.strip()
        number = text[:-3] if text.lower().endswith("mpa") else text
        try:
            return f"{float(number):.3f}MPa"
        except ValueError:
            return sigma
    return f"{float(sigma):.3f}MPa"


SIDES = ("before", "after")


def state_label(label, side=None):
    """A state's label: "initial", or "<σ>MPa_before|after" from (0.4, "after"),
    ("0.4MPa", "after"), "0.4MPa_after" or "0.400MPa_after"."""
    if side is None:
        if isinstance(label, str) and "_" in label:
            stress, _, side = label.rpartition("_")
            if side in SIDES:
                return f"{wetting_label(stress)}_{side}"
        if isinstance(label, (int, float)) and not isinstance(label, bool):
            raise KeyError(f"state {label!r}: give the side too, e.g. ({label}, \"after\")")
        return label
    if side not in SIDES:
        raise KeyError(f"state side {side!r}: use 'before' or 'after'")
    return f"{wetting_label(label)}_{side}"


def compression(results, reference=False, order=()):
    """The compression curve (or the reference curve): one row per ramp level."""
    name = "reference_compression" if reference else "compression"
    return _frame(_pick(results.curves, "curve", name, list(results.curves)), order)


def wetting(results, sigma, order=()):
    """The equilibrium checks while wetting at σv = sigma [MPa] (or a label such as
    "0.400MPa"): step, round, e, sigma_v_mpa, sigma_h_mpa, k0, coordination,
    n_particles, unbalanced."""
    group = results.curves.get("wetting") or {}
    return _frame(_pick(group, "wetting stress", wetting_label(sigma), list(group)), order)


def particles(results, label, units="si"):
    """The disks of a stored state: x, y, r [m], vx, vy [m/s], omega [rad/s]; with
    units="mm" x_mm, y_mm, r_mm, vx_mm_s, vy_mm_s, omega (the specs' unit)."""
    st = _pick(results.states, "state", label, list(results.states))
    cols = {k: st[k] for k in ("x", "y", "r", "vx", "vy", "omega")}
    if units == "mm":
        cols = {"x_mm": cols["x"] * 1e3, "y_mm": cols["y"] * 1e3, "r_mm": cols["r"] * 1e3,
                "vx_mm_s": cols["vx"] * 1e3, "vy_mm_s": cols["vy"] * 1e3,
                "omega": cols["omega"]}
    elif units != "si":
        raise ValueError(f"units {units!r}: use 'si' or 'mm'")
    return _frame(cols, list(cols))


def contacts(results, label, units="si"):
    """The disk–disk contacts of a stored state: i, j, fn, ft [N], nx, ny; with
    units="kn" fn_kn, ft_kn (the summary's unit)."""
    st = _pick(results.states, "state", label, list(results.states))
    cols = {k: st["contacts"][k] for k in ("i", "j", "fn", "ft", "nx", "ny")}
    if units == "kn":
        cols = {"i": cols["i"], "j": cols["j"], "fn_kn": np.asarray(cols["fn"]) / 1e3,
                "ft_kn": np.asarray(cols["ft"]) / 1e3, "nx": cols["nx"], "ny": cols["ny"]}
    elif units != "si":
        raise ValueError(f"units {units!r}: use 'si' or 'kn'")
    return _frame(cols, list(cols))


BREAKAGE_ONLY = ("n_breakage_events", "fractal_A", "fractal_B", "fractal_r2",
                 "fractal_cutoff_mm")
_NESTED = {"fabric_fit_after": "_after", "fabric_fit_before": "_before"}


def _number(v):
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return v if math.isfinite(v) else math.nan
    return math.nan if v is None else v


def summary_frame(results):
    """One row per wetting stress: sigma_v_mpa, kind and every number of the summary's
    wetting entry (the fits as a_kn_after, c_abs_kn_before, …, the fractal fit as
    fractal_A, fractal_B, fractal_r2, fractal_cutoff_mm), units in the names as the
    summary has them; NaN where a value is missing (the breakage-only numbers of a
    lubrication run)."""
    import pandas as pd

    rows = []
    for w in results.summary.get("wetting") or []:
        row = {}
        for k, v in w.items():
            if k in _NESTED and isinstance(v, dict):
                row.update({f"{kk}{_NESTED[k]}": _number(vv) for kk, vv in v.items()})
            elif k == "fractal_after":
                for kk in ("A", "B", "r2", "cutoff_mm"):
                    row[f"fractal_{kk}"] = _number((v or {}).get(kk))
            elif not isinstance(v, (list, dict)):
                row[k] = _number(v)
        if row.get("kind") == "lubrication":
            row.update({k: math.nan for k in BREAKAGE_ONLY})
        rows.append(row)
    df = pd.DataFrame(rows)
    for c in df.columns:
        if c not in ("kind", "converged") and df[c].dtype == object:
            converted = pd.to_numeric(df[c], errors="coerce")
            if converted.notna().sum() == df[c].notna().sum():
                df[c] = converted.astype(float)
    return df


def _states(results, label, side):
    if label is None:
        return list(results.analysis)
    return [state_label(label, side)]


def _long(results, label, side, part, order):
    """One analysis table per state, stacked with a `state` column first."""
    import pandas as pd

    frames = []
    for lab in _states(results, label, side):
        an = _pick(results.analysis, "state", lab, list(results.analysis))
        df = _frame({k: v for k, v in an[part].items() if np.ndim(v) == 1}, order)
        df.insert(0, "state", lab)
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def gsd(results, label=None, side=None):
    """Grain-size distributions: state, diameter_mm, count, percent_finer_by_mass,
    percent_finer_by_number (every state, or one: gsd(0.4, "after"))."""
    return _long(results, label, side, "gsd", ("diameter_mm", "count",
                                                 "percent_finer_by_mass",
                                                 "percent_finer_by_number"))


def fabric(results, label=None, side=None):
    """Contact orientations per 10° bin: state, theta_deg, count, density, mean_fn,
    mean_ft [N] (every state, or one)."""
    return _long(results, label, side, "fabric", ("theta_deg", "count", "density",
                                                   "mean_fn", "mean_ft"))


def fractal(results, label=None, side=None):
    """The fractal points N(d ≥ D) against D: state, D_mm, N (every state, or one)."""
    import pandas as pd

    frames = []
    for lab in _states(results, label, side):
        an = _pick(results.analysis, "state", lab, list(results.analysis))
        pts = np.asarray(an["fractal"]["points"], float).reshape(-1, 2)
        frames.append(pd.DataFrame({"state": lab, "D_mm": pts[:, 0],
                                    "N": pts[:, 1].astype(np.int64)}))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _state_order(label):
    """initial first, then by stress, before ahead of after."""
    if label == "initial":
        return (0, 0.0, 0)
    stress, _, side = label.rpartition("_")
    try:
        return (1, float(stress.removesuffix("MPa")), SIDES.index(side))
    except ValueError:
        return (2, 0.0, 0)


def describe(results):
    """A readable one-look summary of a results file (Results.__repr__)."""
    spec, s = results.spec, results.summary
    sp = spec.get("specimen", {})
    kind = ((spec.get("protocol") or {}).get("wetting") or {}).get("kind", "none")
    stresses = ", ".join(f"{w['sigma_v_mpa']:g}" for w in s.get("wetting") or [])
    lines = [f"<Results {str(s.get('spec_hash', ''))[:12]}: {sp.get('count', '?')} disks, "
             f"seed {sp.get('seed')}, {kind} wetting at {stresses or 'no stress'} MPa"]
    for w in s.get("wetting") or []:
        lines.append(f"  {w['sigma_v_mpa']:g} MPa: e {w.get('e_before', math.nan):.4g} → "
                     f"{w.get('e_after', math.nan):.4g} (Δe {w.get('delta_e', math.nan):+.4g}),"
                     f" K0 {w.get('k0_before', math.nan):.3f} → "
                     f"{w.get('k0_after', math.nan):.3f}")
    lines.append(f"  states: {', '.join(sorted(results.states, key=_state_order))}>")
    return "\n".join(lines)
