"""The sensitivity tables (bench/paper.py --replicates --sensitivity).

For each examples/sensitivity_*.toml: the default case (the replicate specs, seeds 1-3)
against the alternative, per quantity: both means ± 95 % CI half-widths and the effect,
alternative − default, as the mean of per-seed paired differences with its CI (Welch's
two-sample CI for the specimen size, where a seed gives unrelated specimens). An effect
whose CI excludes 0 is marked "moves" — one test of ~100 at 95 %, so each row also gets
its p-value and the Holm and Benjamini–Hochberg adjusted p across the whole table
(bench/stats.py; BH by scipy.stats.false_discovery_control). A "moves" is a lead until
fresh seeds, never used to find it, confirm it: none of the table's has been (the 10-seed
K0 sweeps reuse seeds 1-3), so every one is marked "not confirmed".

    python bench/sensitivity_report.py [docs/paper.md]   the adjusted table from the
                                                         committed full table, run nothing
From the committed table the p-values are recomputed from each effect's mean, 95 % CI
half-width and n (t with n − 1 degrees of freedom; for the Welch rows, whose degrees of
freedom the table does not keep, the conservative min(n) − 1 = 2), to the table's three
decimals (an effect printed as ±0.000 counts as p = 1).
"""

import json
import math
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from replicates import ci, fmt_ci, group_jobs  # noqa: E402
from stats import benjamini_hochberg, holm  # noqa: E402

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
    """(mean, half-width, kind, two-sided p of no effect) of alt − default."""
    from scipy import stats

    if pair:
        d = [alt[s] - default[s] for s in sorted(set(default) & set(alt))]
        m, h, n = ci(d)
        return m, h, f"paired, n = {n}", _p(m, h, n - 1)
    x, y = np.array(list(alt.values())), np.array(list(default.values()))
    if x.size < 2 or y.size < 2:
        return float("nan"), float("nan"), "too few seeds", float("nan")
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    dof = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1)) if vx + vy > 0 \
        else x.size + y.size - 2
    h = float(stats.t.ppf(0.975, dof) * math.sqrt(vx + vy))
    m = float(x.mean() - y.mean())
    return m, h, "Welch", _p(m, h, dof)


def _p(mean, half, dof):
    """Two-sided p of "no effect" from a mean and its 95 % t half-width: t = mean/se,
    se = half/t(0.975, dof). p = 1 where there is no spread and no effect."""
    from scipy import stats

    if not (math.isfinite(mean) and math.isfinite(half)) or dof < 1:
        return float("nan")
    if half == 0:
        return 1.0 if mean == 0 else 0.0
    se = half / stats.t.ppf(0.975, dof)
    return float(2 * stats.t.sf(abs(mean) / se, dof))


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
                    m, h, how, pv = _effect(dv, av, pair=choice != "size")
                    moves = math.isfinite(h) and abs(m) > h
                    rows.append((choice, kind, label, name, fmt_ci(dv.values(), 3),
                                 fmt_ci(av.values(), 3),
                                 f"{m:+.3f} ± {h:.3f} ({how})", moves,
                                 np.mean(alt["seconds"]) if alt["seconds"] else None, pv))
    return rows


def adjusted(pvalues):
    """(Holm, BH) adjusted p-values across the whole table (NaN stays NaN)."""
    return holm(pvalues), benjamini_hochberg(pvalues)


def _adjusted_cells(p, ph, pb, moves):
    if not math.isfinite(p):
        return ["—", "—", "—", "—"]
    state = "—" if not moves else (
        "not confirmed (lead; moves after Holm)" if ph < 0.05 else
        "not confirmed (lead; moves after BH only)" if pb < 0.05 else
        "not confirmed (not after adjustment)")
    return [f"{p:.2g}", f"{ph:.2g}", f"{pb:.2g}", state]


ADJ_HEAD = ["p", "Holm", "BH", "moves? (fresh seeds)"]


def sensitivity_report(replicate_jobs, sweep_jobs):
    rows = sensitivity_rows(replicate_jobs, sweep_jobs)
    ph, pb = adjusted([r[9] for r in rows])
    head = ["choice", "experiment", "alternative", "quantity", "default",
            "alternative", "effect (alt − default)", "CI excludes 0"] + ADJ_HEAD
    esc = lambda c: str(c).replace("|", "\\|")  # noqa: E731
    lines = ["Each cell: mean ± 95 % CI half-width over the seeds (Student's t, "
             "scipy.stats.t); the effect from per-seed paired differences (Welch for the "
             "size). \"moves\": the effect's CI excludes 0.", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r, h, b in zip(rows, ph, pb):
        cells = (*r[:7], "moves" if r[7] else "—", *_adjusted_cells(r[9], h, b, r[7]))
        lines.append("| " + " | ".join(esc(c) for c in cells) + " |")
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


_EFFECT = re.compile(r"([+-]?\d+\.\d+) ± (\d+\.\d+) \((paired, n = (\d+)|Welch)\)")


def rows_from_markdown(text):
    """The committed full table (docs/paper.md, "The full table"): [(cells, mean,
    half-width, dof)], dof n − 1 for paired rows and 2 for Welch rows (3 seeds each)."""
    out = []
    for line in text.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
        if len(cells) < 8 or cells[0] in ("choice", "---"):
            continue
        m = _EFFECT.fullmatch(cells[6])
        if m is None:
            continue
        dof = int(m.group(4)) - 1 if m.group(4) else 2
        out.append((cells, float(m.group(1)), float(m.group(2)), dof))
    return out


def adjusted_table(text):
    """Markdown: the committed full table with p, Holm, BH and the fresh-seed column."""
    rows = rows_from_markdown(text)
    p = [_p(m, h, dof) for _, m, h, dof in rows]
    ph, pb = adjusted(p)
    head = ["choice", "experiment", "alternative", "quantity", "default", "alternative",
            "effect (alt − default)", "moves?"] + ADJ_HEAD
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for (cells, *_), pv, h, b in zip(rows, p, ph, pb):
        moves = cells[7] == "moves"
        lines.append("| " + " | ".join(cells[:8] + _adjusted_cells(pv, h, b, moves)) + " |")
    n_m = sum(c[7] == "moves" for c, *_ in rows)
    lines += ["", f"{len(rows)} effects; {n_m} with a CI excluding 0; "
              f"{int(np.sum(ph < 0.05))} after Holm, {int(np.sum(pb < 0.05))} after BH "
              "(5 %); none confirmed on fresh seeds."]
    return "\n".join(lines)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    path = Path(argv[0]) if argv else Path(__file__).resolve().parent.parent / "docs" / \
        "paper.md"
    print(adjusted_table(path.read_text()))


if __name__ == "__main__":
    main()
