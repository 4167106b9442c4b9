"""What the sweep figures share: tidy rows as records, distinct values, display names
and units (built in, overridden by a sweep's study.display), the replicate dimensions,
the axes a figure may use, the fold over replicates against any x, colours and styles."""

import math

import matplotlib

from ...analysis.replicates import aggregate

X = "sigma_v_mpa"
REPLICATE = "specimen.seed"
NOT_METRICS = {"job_id", "state", "sigma_v_mpa", "converged", "n_warnings", "kind"}
# the order of the trend figures: the paper's quantities first, any other metric after
ORDER = ("delta_e", "vertical_strain", "k0_after", "n_particles_after", "fractal_B",
         "b_over_a", "a_kn", "b_kn", "c_kn", "c_abs_kn", "k0_eq10_after",
         "k0_eq10_abs_after", "k0_before", "e_before", "e_after", "sigma_h_before_mpa",
         "sigma_h_after_mpa", "n_particles_before", "n_breakage_events", "fractal_r2",
         "mean_fn_before_kn", "mean_fn_after_kn", "mean_abs_ft_before_kn",
         "mean_abs_ft_after_kn", "coordination_before", "coordination_after")
# built-in names and units; a sweep's study.display overrides them
DISPLAY = {
    X: ("wetting stress σv", "MPa"),
    "delta_e": ("change of void ratio on wetting Δe", ""),
    "e_before": ("void ratio before wetting", ""),
    "e_after": ("void ratio after wetting", ""),
    "vertical_strain": ("vertical strain on wetting", ""),
    "k0_before": ("K0 = σh/σv before wetting", ""),
    "k0_after": ("K0 = σh/σv after wetting", ""),
    "k0_eq10_after": ("K0 by eq. 10 after wetting", ""),
    "k0_eq10_abs_after": ("K0 by eq. 10, c from |Ft|, after wetting", ""),
    "sigma_h_before_mpa": ("σh before wetting", "MPa"),
    "sigma_h_after_mpa": ("σh after wetting", "MPa"),
    "n_particles_before": ("particles before wetting", ""),
    "n_particles_after": ("particles after wetting", ""),
    "n_breakage_events": ("breakage events on wetting", ""),
    "fractal_B": ("fractal dimension B after wetting", ""),
    "fractal_r2": ("r² of the fractal fit after wetting", ""),
    "a_kn": ("a of the normal-force fit after wetting", "kN"),
    "b_kn": ("b of the normal-force fit after wetting", "kN"),
    "c_kn": ("c of the tangential-force fit after wetting", "kN"),
    "c_abs_kn": ("c of the |Ft| fit after wetting", "kN"),
    "b_over_a": ("b/a after wetting", ""),
    "mean_fn_before_kn": ("mean Fn before wetting", "kN"),
    "mean_fn_after_kn": ("mean Fn after wetting", "kN"),
    "mean_abs_ft_before_kn": ("mean |Ft| before wetting", "kN"),
    "mean_abs_ft_after_kn": ("mean |Ft| after wetting", "kN"),
    "coordination_before": ("coordination number before wetting", ""),
    "coordination_after": ("coordination number after wetting", ""),
    "n_warnings": ("warnings", ""),
    "specimen.seed": ("seed", ""),
    "protocol.wetting.friction": ("wet friction μw", ""),
    "material.friction": ("dry friction μ", ""),
    "material.damping_per_s": ("damping α", "1/s"),
    "material.density_kg_m3": ("density", "kg/m³"),
    "material.wall_friction": ("wall friction", ""),
    "protocol.equilibrium.tolerance": ("equilibrium tolerance", ""),
}
LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 3)))
MARKERS = ("o", "s", "^", "D", "v", "P", "X")


class AxisError(ValueError):
    """A figure's x or by that the sweep cannot use: .field ("x" or "by")."""

    def __init__(self, field, message):
        self.field = field
        super().__init__(message)


def records(rows):
    """Tidy rows with a σv, as a list of dicts (a DataFrame's NaN → None)."""
    if hasattr(rows, "to_dict"):
        rows = [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                 for k, v in r.items()} for r in rows.to_dict("records")]
    return [r for r in rows if r.get(X) is not None]


def hashable(v):
    return tuple(hashable(x) for x in v) if isinstance(v, list) else v


def is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def distinct(values):
    """Distinct values, numbers ascending, anything else in order of appearance."""
    seen, keys = [], set()
    for v in values:
        k = hashable(v)
        if k not in keys:
            keys.add(k)
            seen.append(v)
    if seen and all(is_number(v) for v in seen):
        seen.sort()
    return seen


def show(v):
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(show(x) for x in v) + "]"
    return "n/a" if v is None else str(v)


def has(rows, metric):
    return any(is_number(r.get(metric)) for r in rows)


def metrics_of(rows, params):
    """Every numeric tidy metric with a value in these rows: ORDER first, then the
    others in column order."""
    cols = []
    for r in rows[:1] or []:
        cols = [c for c in r if c not in NOT_METRICS and c not in params and "." not in c]
    found = [c for c in cols if has(rows, c)]
    return [m for m in ORDER if m in found] + [m for m in found if m not in ORDER]


class Labels:
    """Names and units: the built-in ones, then the study's display table
    ({key: (name, unit)} or {key: {"name", "unit"}})."""

    def __init__(self, display=None):
        self.table = dict(DISPLAY)
        for k, v in (display or {}).items():
            if isinstance(v, dict):
                v = (v.get("name") or k, v.get("unit", ""))
            elif isinstance(v, str):
                v = (v, "")
            self.table[k] = tuple(v)

    def name(self, key):
        return self.table.get(key, (key, ""))[0]

    def unit(self, key):
        return self.table.get(key, (key, ""))[1]

    def axis(self, key):
        """An axis label: name [unit] ([-] for a dimensionless quantity; none for the
        override labels)."""
        unit = self.unit(key) or ("" if key == "override" else "-")
        return f"{self.name(key)} [{unit}]" if unit else self.name(key)

    def value(self, key, v):
        """key = value unit, as legends and tables show a parameter's value."""
        unit = self.unit(key)
        return f"{self.name(key)} = {show(v)}{' ' + unit if unit and v is not None else ''}"


def replicate_dims(params, replicates=None):
    """The varied paths that are replicate dimensions: `replicates` (default
    specimen.seed) among `params`, in the sweep's order."""
    reps = [REPLICATE] if replicates is None else list(replicates)
    return [p for p in params if p in reps]


def check_axes(params, x=X, by=None):
    """AxisError unless x and by are σv or varied paths (by ≠ x)."""
    allowed = [X, *params]
    listing = ", ".join(allowed)
    if x not in allowed:
        raise AxisError("x", f"x={x} is neither sigma_v_mpa nor varied in this sweep "
                             f"(use one of: {listing})")
    if by is not None and by not in allowed:
        raise AxisError("by", f"by={by} is neither sigma_v_mpa nor varied in this sweep "
                              f"(use one of: {listing})")
    if by is not None and by == x:
        raise AxisError("by", f"by={by} is the x axis too; give another (one of: "
                              f"{', '.join(p for p in allowed if p != x)})")


def series_dims(rows, params, x, reps):
    """The dimensions that tell a figure's lines apart: the varied paths that are
    neither x nor replicates, then σv when x is not σv (only those with several
    values in these rows)."""
    dims = [p for p in params if p != x and p not in reps]
    if x != X:
        dims.append(X)
    return [d for d in dims if len(distinct(r.get(d) for r in rows)) > 1]


REP_KEY = "_replicate"


def fold(rows, params, metric, x=X, reps=()):
    """Aggregate rows of one metric over the replicate dimensions (each job alone when
    there are none), one row per (the other varied paths, σv, x): the numbers a trend
    figure draws, with `kind` where every member shares it."""
    keep = [p for p in params if p != x and p not in reps]
    if x != X:
        keep.append(X)
    tagged = [{**r, REP_KEY: tuple(hashable(r.get(d)) for d in reps) if reps
               else r.get("job_id")} for r in rows]
    out = aggregate(tagged, REP_KEY, [*keep, REP_KEY], [metric], x=x)
    kinds = {}
    for r in tagged:
        key = tuple(hashable(r.get(p)) for p in keep) + (hashable(r.get(x)),)
        kinds.setdefault(key, set()).add(r.get("kind"))
    for a in out:
        a.pop(REP_KEY, None)
        ks = kinds.get(tuple(hashable(a.get(p)) for p in keep) + (hashable(a.get(x)),))
        a["kind"] = next(iter(ks)) if ks and len(ks) == 1 else None
    return out


def color(k, n):
    if n <= 10:
        return matplotlib.colormaps["tab10"](k % 10)
    return matplotlib.colormaps["viridis"](k / max(n - 1, 1))
