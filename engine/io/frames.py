"""pandas views of a results file (engine.io.results.Results): one DataFrame per curve,
wetting series, particle state or contact table. pandas is imported here only, when a
view is asked for, so that `import engine` stays light."""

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
    """"0.400MPa" from 0.4 (MPa) or from the label itself."""
    if isinstance(sigma, str):
        return sigma
    return f"{float(sigma):.3f}MPa"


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


def particles(results, label):
    """The disks of a stored state: x, y, r [m], vx, vy [m/s], omega [rad/s]."""
    st = _pick(results.states, "state", label, list(results.states))
    return _frame({k: st[k] for k in ("x", "y", "r", "vx", "vy", "omega")})


def contacts(results, label):
    """The disk–disk contacts of a stored state: i, j, fn, ft [N], nx, ny."""
    st = _pick(results.states, "state", label, list(results.states))
    return _frame({k: st["contacts"][k] for k in ("i", "j", "fn", "ft", "nx", "ny")})
