"""The paper's single-specimen numbers against wetdem's spread, from the committed campaigns.

    python bench/paper_verdicts.py [--json FILE]

The paper reports one specimen per experiment, so each of its single numbers (state f's
a, b, b/a, c and K0; the particle count, the fractal B and the absence of breakage at
0.4 MPa) is judged by where ONE new wetdem specimen would fall: the 95 % prediction
interval mean ± t(n − 1)·s·√(1 + 1/n) over the seeds (bench/stats.py), with the
two-sided p-values Holm-adjusted across the claims of each column: *outside wetdem's
spread* where the adjusted p < 0.05, else *consistent with one specimen*.

Reads bench/campaigns/convergence_damping.json and convergence_density.json (the same
jobs at the paper's settings; the density ×100 is α = 1.58 /s at the paper's density,
see README "Convergence in the numerical settings") and runs nothing. Columns: the
lowest equivalent damping tried (1.58 /s), the paper's 5 /s and the highest (150 /s).
A second table judges the paper's fabric claims on the unbiased harmonics (the per-seed
changes of −2⟨cos 2θ⟩ and 2⟨cos 4θ⟩) by the 95 % CI of the mean, as sign claims.
"""

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import convergence  # noqa: E402
import stats  # noqa: E402

CAMPAIGNS = ROOT / "bench" / "campaigns"
PAPER_DENSITY, PAPER_DAMPING = 2.7e6, 5.0

# (claim, quantity of bench/convergence.py, the paper's value)
CLAIMS = [
    ("state f: a = 4.5 kN", "lubrication.a_after@1.2", 4.5),
    ("state f: b = 9.0 kN", "lubrication.b_after@1.2", 9.0),
    ("state f: b/a = 2.0", "lubrication.b_over_a_after@1.2", 2.0),
    ("state f: c = 0.96 kN (read as the |Ft| rose's)", "lubrication.c_abs_after@1.2", 0.96),
    ("state f: K0 ≈ 0.60, wetdem's wall K0", "lubrication.k0_after@1.2", 0.60),
    ("state f: K0 ≈ 0.60, wetdem's Love–Weber K0", "lubrication.k0_lw_after@1.2", 0.60),
    ("state f: K0 by eq. 10 ≈ 0.67 (|Ft|-based c)", "lubrication.k0_eq10_abs_after@1.2",
     0.67),
    ("no breakage at 0.4 MPa", "breakage.n_breakage_events@0.4", 0.0),
    ("≈ 2500 particles after breakage at 1.2 MPa", "breakage.n_particles_after@1.2",
     2500.0),
    ("fractal B = 1.36 (1.2 MPa)", "breakage.B@1.2", 1.36),
]


# fabric claims on the unbiased harmonics (bench/stats.py): −2⟨cos 2θ⟩ is the vertical
# preference, 2⟨cos 4θ⟩ the vertical–horizontal one; (claim, quantity, sign claimed)
FABRIC_CLAIMS = [
    ("state e (before lubrication, 1.2 MPa) prefers vertical contacts (Fig. 5a)",
     "lubrication.a2v_before@1.2", +1),
    ("lubrication lowers the vertical preference (1.2 MPa)", "lubrication.da2v@1.2", -1),
    ("breakage lowers the vertical preference (1.2 MPa)", "breakage.da2v@1.2", -1),
    ("breakage lowers the vertical–horizontal preference (Fig. 11, 1.2 MPa)",
     "breakage.da4c@1.2", -1),
    ("the grain numbers come closer to a fractal as breakage proceeds (Fig. 15): r² of "
     "the fit at 1.2 minus at 0.4 MPa", "breakage.fractal_r2_trend", +1),
]
DISTURBS_MORE = ("breakage disturbs the fabric more than lubrication (conclusion 2): "
                 "|Δ(−2⟨cos 2θ⟩)| larger, 1.2 MPa", "da2v@1.2")


def welch(x, y):
    """(mean(x) − mean(y), Welch 95 % CI half-width, dof); NaN with fewer than 2 each."""
    from scipy import stats as st

    x, y = stats._finite(x), stats._finite(y)
    if x.size < 2 or y.size < 2:
        return float("nan"), float("nan"), float("nan")
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    dof = ((vx + vy) ** 2 / (vx ** 2 / (x.size - 1) + vy ** 2 / (y.size - 1))
           if vx + vy > 0 else float(x.size + y.size - 2))
    return float(x.mean() - y.mean()), float(st.t.ppf(0.975, dof) * math.sqrt(vx + vy)), dof


def fabric_rows(groups, alpha):
    """(claim, verdict, evidence) of the fabric claims at one equivalent damping."""
    out = []
    for claim, key, sign in FABRIC_CLAIMS:
        out.append((claim, *stats.direction_verdict(values_of(groups, key, alpha), sign,
                                                    key.split(".", 1)[1])))
    claim, q = DISTURBS_MORE
    brk = [abs(v) for v in values_of(groups, f"breakage.{q}", alpha) if v is not None]
    lub = [abs(v) for v in values_of(groups, f"lubrication.{q}", alpha) if v is not None]
    d, h, _ = welch(brk, lub)
    v = ("reproduced" if d - h > 0 else "not reproduced" if d + h < 0 else
         f"inconclusive at n = {len(brk)}, {len(lub)}")
    out.append((claim, v, f"|Δ| breakage − lubrication = {d:+.4g} ± {h:.2g} (Welch)"))
    return out


def fabric_table(groups, alphas):
    head = ["claim of the paper (fabric: the unbiased measure)"] + [
        f"α = {a:g} /s" + (" (the paper's)" if a == PAPER_DAMPING else "") for a in alphas]
    cols = [fabric_rows(groups, a) for a in alphas]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k in range(len(cols[0])):
        cells = [cols[0][k][0]] + [f"{c[k][1]}: {c[k][2]}" for c in cols]
        lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    return "\n".join(lines)


def equivalent_damping(spec):
    """α·√(ρ/ρ_paper): the damping at the paper's density that runs bit for bit alike
    (α·Δt is what enters eq. 1, Δt ∝ √ρ)."""
    m = spec["material"]
    return m["damping_per_s"] * math.sqrt(m["density_kg_m3"] / PAPER_DENSITY)


def settings(paths):
    """{(experiment, equivalent α): {seed: {σ: {...}}}} over the campaigns (a job at the
    same spec in two campaigns counts once)."""
    out, seen = {}, set()
    for path in paths:
        doc = json.loads(Path(path).read_text())
        for rec in doc["jobs"]:
            if rec.get("state") != "succeeded" or rec["spec_hash"] in seen:
                continue
            seen.add(rec["spec_hash"])
            kind = rec["spec"]["protocol"]["wetting"]["kind"]
            alpha = round(equivalent_damping(rec["spec"]), 2)
            seed = rec["spec"]["specimen"]["seed"]
            out.setdefault((kind, alpha), {})[seed] = convergence.seed_values(rec)
    return out


def values_of(groups, key, alpha):
    kind = key.split(".", 1)[0]
    seeds = groups.get((kind, alpha), {})
    return [convergence.quantity(seeds[s], key) for s in sorted(seeds)]


def verdict_columns(groups, alphas):
    """{α: [row dict of stats.single_value_family, one per CLAIMS entry]}."""
    return {a: stats.single_value_family([(values_of(groups, key, a), paper)
                                          for _, key, paper in CLAIMS]) for a in alphas}


def _cell(r):
    if r["n"] < 2:
        return "—"
    v = "**outside**" if r["verdict"] == stats.OUTSIDE else "consistent"
    return (f"{r['mean']:.4g} [{r['low']:.4g}, {r['high']:.4g}] (n = {r['n']}); "
            f"p = {r['p']:.2g}, Holm {r['p_holm']:.2g}: {v}")


def table(columns):
    alphas = list(columns)
    names = {PAPER_DAMPING: "α = 5 /s (the paper's settings)"}
    head = ["claim of the paper (one specimen)", "paper"] + [
        names.get(a, f"α = {a:g} /s") for a in alphas]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, (claim, _, paper) in enumerate(CLAIMS):
        cells = [claim.replace("|", "\\|"), f"{paper:g}"]
        cells += [_cell(columns[a][k]).replace("|", "\\|") for a in alphas]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="also write the verdicts as JSON here")
    args = ap.parse_args(argv)
    groups = settings([CAMPAIGNS / "convergence_damping.json",
                       CAMPAIGNS / "convergence_density.json"])
    alphas = sorted({a for _, a in groups})
    chosen = [alphas[0], PAPER_DAMPING, alphas[-1]]
    columns = verdict_columns(groups, chosen)
    print(table(columns))
    print()
    print(fabric_table(groups, chosen))
    if args.json:
        Path(args.json).write_text(json.dumps(
            {str(a): [dict(r, claim=c[0], quantity=c[1]) for r, c in zip(rows, CLAIMS)]
             for a, rows in columns.items()}, indent=1, allow_nan=True))


if __name__ == "__main__":
    main()
