"""The sensitivity tables (bench/paper.py --replicates --sensitivity).

For each examples/sensitivity_*.toml: the default case (the replicate specs, seeds 1-3)
against the alternative, per quantity: both means ± 95 % CI half-widths and the effect,
alternative − default, as the mean of per-seed paired differences with its CI (Welch's
two-sample CI for the specimen size, where a seed gives unrelated specimens). An effect
whose CI excludes 0 is marked "moves".
"""

import json
import math
from pathlib import Path

import numpy as np

from replicates import ci, column, fmt_ci, group_jobs

# (label, experiment, stress, per-seed quantity)
QUANTITIES = [
    ("K0 after lubrication, 1.2 MPa", "lubrication", 1.2, "k0_after"),
    ("K0 before lubrication, 1.2 MPa", "lubrication", 1.2, "k0_before"),
    ("b/a after lubrication, 1.2 MPa", "lubrication", 1.2, "b_over_a_after"),
    ("c from |Ft| after lubrication, 1.2 MPa [kN]", "lubrication", 1.2, "c_abs_after"),
    ("Δe lubrication, 0.4 MPa", "lubrication", 0.4, "delta_e"),
    ("Δe lubrication, 1.2 MPa", "lubrication", 1.2, "delta_e"),
    ("Δe(1.2) − Δe(0.4) lubrication", "lubrication", None, "delta_e_trend"),
    ("largest Tr that breaks a grain, 0.4 MPa [MPa]", "breakage", 0.4,
     "tr_max_breaking_mpa"),
    ("breakage events per grain, 0.4 MPa", "breakage", 0.4, "events_per_grain"),
    ("particles after / before, 0.4 MPa", "breakage", 0.4, "n_ratio"),
    ("fractal B, 0.4 MPa", "breakage", 0.4, "B"),
    ("Δe breakage, 0.4 MPa", "breakage", 0.4, "delta_e"),
    ("particles after breakage, 0.8 MPa", "breakage", 0.8, "n_particles_after"),
    ("particles after breakage, 1.2 MPa", "breakage", 1.2, "n_particles_after"),
    ("fractal B, 1.2 MPa", "breakage", 1.2, "B"),
    ("Δe breakage, 1.2 MPa", "breakage", 1.2, "delta_e"),
    ("K0 after breakage, 0.4 MPa", "breakage", 0.4, "k0_after"),
    ("K0 after breakage, 1.2 MPa", "breakage", 1.2, "k0_after"),
]


def _values(group, sigma, key):
    """{seed: value} of one quantity (the Δe trend is a per-seed difference)."""
    out = {}
    for seed, d in group["seeds"].items():
        if key == "delta_e_trend":
            if 0.4 in d and 1.2 in d:
                out[seed] = d[1.2]["delta_e"] - d[0.4]["delta_e"]
        elif sigma in d and d[sigma].get(key) is not None:
            out[seed] = d[sigma][key]
    return out


def _effect(default, alt, pair):
    """(mean, half-width, kind) of alt − default."""
    from scipy import stats

    if pair:
        d = [alt[s] - default[s] for s in sorted(set(default) & set(alt))]
        m, h, n = ci(d)
        return m, h, f"paired, n = {n}"
    x, y = np.array(list(alt.values())), np.array(list(default.values()))
    if x.size < 2 or y.size < 2:
        return float("nan"), float("nan"), "too few seeds"
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    dof = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1)) if vx + vy > 0 \
        else x.size + y.size - 2
    return float(x.mean() - y.mean()), float(stats.t.ppf(0.975, dof) * math.sqrt(vx + vy)), \
        "Welch"


def _flat(tree, prefix=""):
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _label(group, default):
    a, b = _flat(group["spec"]), _flat(default["spec"])
    diff = [k for k in sorted(set(a) | set(b)) if k != "specimen.seed"
            and k != "protocol.reference_curve" and a.get(k) != b.get(k)]
    return ", ".join(f"{k.split('.')[-1]} = {json.dumps(a.get(k))}" for k in diff) or "default"


def sensitivity_rows(replicate_jobs, sweep_jobs):
    """[(choice, experiment, alternative label, quantity, default, alternative,
    effect, moves)] for every sensitivity sweep."""
    rep_hashes = {j["spec_hash"] for j in replicate_jobs}
    rows = []
    for path, jobs in sweep_jobs.items():
        choice = Path(path).stem.removeprefix("sensitivity_")
        groups = group_jobs(jobs)
        for kind in ("lubrication", "breakage"):
            mine = [g for (k, _), g in groups.items() if k == kind]
            # the default case: the one made of replicate specs (more seeds may follow)
            default = max(mine, key=lambda g: len(g["hashes"] & rep_hashes), default=None)
            if default is None or not default["hashes"] & rep_hashes:
                continue
            for alt in (g for g in mine if g is not default):
                label = _label(alt, default)
                for name, exp, sigma, key in QUANTITIES:
                    if exp != kind:
                        continue
                    dv, av = _values(default, sigma, key), _values(alt, sigma, key)
                    if not av or not dv:
                        continue
                    m, h, how = _effect(dv, av, pair=choice != "size")
                    moves = math.isfinite(h) and abs(m) > h
                    rows.append((choice, kind, label, name, fmt_ci(dv.values(), 3),
                                 fmt_ci(av.values(), 3),
                                 f"{m:+.3f} ± {h:.3f} ({how})", moves,
                                 np.mean(alt["seconds"]) if alt["seconds"] else None))
    return rows


def sensitivity_report(replicate_jobs, sweep_jobs):
    rows = sensitivity_rows(replicate_jobs, sweep_jobs)
    head = ["choice", "experiment", "alternative", "quantity", "default",
            "alternative", "effect (alt − default)", "moves?"]
    esc = lambda c: str(c).replace("|", "\\|")  # noqa: E731
    lines = ["Each cell: mean ± 95 % CI half-width over the seeds (Student's t, "
             "scipy.stats.t); the effect from per-seed paired differences (Welch for the "
             "size). \"moves\": the effect's CI excludes 0.", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join(esc(c) for c in (*r[:7], "moves" if r[7] else "—"))
                     + " |")
    lines += ["", "Which choice moves which quantity (effects whose CI excludes 0):", ""]
    for r in rows:
        if r[7]:
            lines.append(f"- {r[0]} ({r[2]}): {r[3]} by {r[6]}")
    times = {}
    for r in rows:
        if r[8] is not None:
            times[(r[0], r[1], r[2])] = r[8]
    lines += ["", "Mean run time per new job (s): " + "; ".join(
        f"{c} {k} ({lab}) {t:.0f}" for (c, k, lab), t in times.items())]
    return "\n".join(lines)
