"""The README's tables and verdicts from replicate jobs (bench/paper.py --replicates).

Every cell is mean ± 95 % CI half-width over the seeds (Student's t, n − 1 degrees of
freedom, scipy.stats.t). Trends across stresses are judged on per-seed paired
differences; like is compared with like (the paper's state f is the state after wetting
at 1.2 MPa, compared with wetdem's state after wetting at 1.2 MPa). A single number of
the paper (one specimen) is judged by the 95 % prediction interval of one new wetdem
specimen, Holm-adjusted across those claims (bench/stats.py single_value_family).
"""

import math

import numpy as np

import stats
from replicates import PAPER, STRESSES, ci, column, fmt_ci, group_jobs, paired
from stats import direction_verdict  # "inconclusive at n = k" where the CI crosses 0

HEADER = ("mean ± 95 % CI half-width over n seeds (Student's t, n − 1 dof, "
          "scipy.stats.t)")


def _row(cells):
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def _table(head, rows):
    lines = [_row(head), _row(["---"] * len(head))]
    lines += [_row(r) for r in rows]
    return "\n".join(lines)


def lubrication_table(g):
    head = ["σv [MPa]", "n", "Δe", "K0 before", "K0 after", "K0 on the μ = 0.286 curve",
            "a after [kN]", "b after [kN]", "b/a after", "c after, signed [kN]",
            "c after, |Ft| [kN]", "K0 eq. 10 after, signed c", "K0 eq. 10 after, |Ft| c",
            "mean |Ft| before → after [kN]", "mean Fn before → after [kN]"]
    rows = []
    for s in STRESSES:
        c = lambda k, d=3: fmt_ci(column(g, s, k), d)  # noqa: E731
        rows.append([f"{s}", str(ci(column(g, s, "delta_e"))[2]), c("delta_e", 4),
                     c("k0_before"), c("k0_after"), c("k0_ref"), c("a_after", 2),
                     c("b_after", 2), c("b_over_a_after", 2), c("c_after"),
                     c("c_abs_after"), c("k0_eq10_after"), c("k0_eq10_abs_after"),
                     f"{c('mean_abs_ft_before_kn', 2)} → {c('mean_abs_ft_after_kn', 2)}",
                     f"{c('mean_fn_before_kn', 2)} → {c('mean_fn_after_kn', 2)}"])
    p = PAPER["lub_f"]
    rows.append(["paper, state f (1.2)", "1", "—", "—", f"≈ {p['k0_after']}", "—",
                 f"{p['a_kn']}", f"{p['b_kn']}", f"{p['b_over_a']}", "—",
                 f"{p['c_kn']} (its rose, read by wetdem as |Ft|)", "—", f"{p['k0_eq10']}", "—", "—"])
    return _table(head, rows)


def breakage_table(g):
    head = ["σv [MPa]", "n", "Δe", "K0 before", "K0 after", "particles before → after",
            "breakage events", "rounds", "fractal B", "vertical strain",
            "solid area lost", "a, b after [kN]", "c after signed, |Ft| [kN]",
            "K0 eq. 10 after signed, |Ft|", "max inertial number"]
    rows = []
    for s in STRESSES:
        c = lambda k, d=3: fmt_ci(column(g, s, k), d)  # noqa: E731
        rows.append([f"{s}", str(ci(column(g, s, "delta_e"))[2]), c("delta_e", 4),
                     c("k0_before"), c("k0_after"),
                     f"{c('n_particles_before', 0)} → {c('n_particles_after', 0)}",
                     c("n_breakage_events", 0), c("breakage_rounds", 1), c("B", 2),
                     c("vertical_strain"), c("solid_area_lost_fraction"),
                     f"{c('a_after', 2)}, {c('b_after', 2)}",
                     f"{c('c_after')}, {c('c_abs_after')}",
                     f"{c('k0_eq10_after')}, {c('k0_eq10_abs_after')}",
                     c("max_inertial_number", 3)])
    rows.append(["paper", "1", "—", "—", "—", "90 → 90 / ≈ 1500 / ≈ 2500", "0 at 0.4",
                 "—", f"{PAPER['brk_B']}", "—", "—", "—", "—", "—", "—"])
    return _table(head, rows)


def threshold_table(g):
    head = ["σv [MPa]", "n", "grains meeting eqs. 2–4 at Tr = 1 MPa in the dry state",
            "of", "largest Tr that breaks a grain there [MPa]", "max over seeds",
            "events", "particles after"]
    rows = []
    for s in STRESSES:
        tr = [v for v in column(g, s, "tr_max_breaking_mpa") if v is not None]
        rows.append([f"{s}", str(len(tr)), fmt_ci(column(g, s, "n_meeting_first"), 1),
                     fmt_ci(column(g, s, "n_particles_before"), 0),
                     fmt_ci(tr, 2), f"{max(tr):.2f}" if tr else "—",
                     fmt_ci(column(g, s, "n_breakage_events"), 0),
                     fmt_ci(column(g, s, "n_particles_after"), 0)])
    return _table(head, rows)


def fractal_table(g):
    head = ["σv [MPa]", "n", "B as implemented (d ≥ D, each size ≥ 0.5 mm)",
            "strict N(d > D)", "10 log-spaced D from 0.5 mm", "cutoff 1 mm", "r²"]
    rows = []
    for s in STRESSES:
        rows.append([f"{s}", str(ci(column(g, s, "B_as_implemented"))[2])]
                    + [fmt_ci(column(g, s, k), 2) for k in
                       ("B_as_implemented", "B_strict", "B_log_grid", "B_cutoff_1mm")]
                    + ["—"])
    return _table(head[:-1], [r[:-1] for r in rows])


def _v(claims, claim, verdict):
    claims.append((claim, *verdict))


def verdicts(lub, brk):
    """(claim, verdict, evidence) for each claim of the paper; the single numbers
    (one specimen) by the prediction interval, Holm-adjusted across them."""
    out, single = [], []
    if lub is not None:
        for s in STRESSES:
            _v(out, f"lubrication compacts at {s} MPa (Δe < 0)",
               direction_verdict(column(lub, s, "delta_e"), -1, "Δe"))
        _v(out, "lubrication: |Δe| grows with σv, 0.4 → 1.2 MPa",
           direction_verdict(paired(lub, 0.4, 1.2, "delta_e"), -1, "Δe(1.2) − Δe(0.4)"))
        _v(out, "lubrication: |Δe| grows with σv, 0.4 → 0.8 MPa",
           direction_verdict(paired(lub, 0.4, 0.8, "delta_e"), -1, "Δe(0.8) − Δe(0.4)"))
        _v(out, "lubrication: |Δe| grows with σv, 0.8 → 1.2 MPa",
           direction_verdict(paired(lub, 0.8, 1.2, "delta_e"), -1, "Δe(1.2) − Δe(0.8)"))
        for s in STRESSES:
            _v(out, f"lubrication raises σh (K0) at {s} MPa",
               direction_verdict(column(lub, s, "dk0"), +1, "K0 after − before"))
        _v(out, "state after lubrication is off the μ = 0.286 compression curve (1.2 MPa)",
           _nonzero(column(lub, 1.2, "e_after_minus_ref"), "e_after − e on the curve"))
        _v(out, "its K0 is off the μ = 0.286 stress path (1.2 MPa)",
           _nonzero(column(lub, 1.2, "k0_after_minus_ref"), "K0 after − K0 on the path"))
        _v(out, "lubrication: fewer contacts within [45°, 135°] (1.2 MPa)",
           direction_verdict(column(lub, 1.2, "dvert"), -1, "change of that fraction"))
        _v(out, "lubrication: mean |Ft| drops abruptly (1.2 MPa)",
           direction_verdict([r - 1 for r in column(lub, 1.2, "ft_ratio")], -1,
                             "mean |Ft| after/before − 1"))
        _v(out, "lubrication: mean Fn changes only slightly (within ±10 %, 1.2 MPa)",
           _within(column(lub, 1.2, "fn_ratio"), 1.0, 0.10, "mean Fn after/before"))
        p = PAPER["lub_f"]
        single += [
            ("state f: a = 4.5 kN", column(lub, 1.2, "a_after"), p["a_kn"], "a after"),
            ("state f: b = 9.0 kN", column(lub, 1.2, "b_after"), p["b_kn"], "b after"),
            ("state f: b/a = 2.0", column(lub, 1.2, "b_over_a_after"), p["b_over_a"],
             "b/a after"),
            ("state f: c = 0.96 kN (its rose read as |Ft|)", column(lub, 1.2, "c_abs_after"),
             p["c_kn"], "c from |Ft| after"),
            ("state f: K0 (walls) ≈ 0.60", column(lub, 1.2, "k0_after"), p["k0_after"],
             "K0 after"),
            ("state f: K0 by eq. 10 ≈ 0.67 (|Ft|-based c)",
             column(lub, 1.2, "k0_eq10_abs_after"), p["k0_eq10"], "K0 eq. 10 with |Ft| c")]
        out += [None] * 6
    if brk is not None:
        loading = [brk["seeds"][k][1.2]["loading_breakage_events"] for k in brk["seeds"]
                   if 1.2 in brk["seeds"][k]]
        _v(out, "no breakage while loading at Tr = 10 MPa", _zero(loading, "events"))
        single.append(("no breakage at 0.4 MPa (the threshold)",
                       column(brk, 0.4, "n_breakage_events"), 0.0, "events at 0.4 MPa"))
        out.append(None)
        for s in STRESSES:
            _v(out, f"breakage compacts at {s} MPa (Δe < 0)",
               direction_verdict(column(brk, s, "delta_e"), -1, "Δe"))
        _v(out, "breakage: the compaction (Δe) grows with σv, 0.8 → 1.2 MPa",
           direction_verdict(paired(brk, 0.8, 1.2, "delta_e"), -1, "Δe(1.2) − Δe(0.8)"))
        _v(out, "breakage: the compaction (Δe) grows with σv, 0.4 → 1.2 MPa",
           direction_verdict(paired(brk, 0.4, 1.2, "delta_e"), -1, "Δe(1.2) − Δe(0.4)"))
        _v(out, "breakage: the vertical strain grows with σv, 0.8 → 1.2 MPa",
           direction_verdict(paired(brk, 0.8, 1.2, "vertical_strain"), +1,
                             "strain(1.2) − strain(0.8)"))
        for s in STRESSES:
            _v(out, f"breakage raises σh at {s} MPa",
               direction_verdict(column(brk, s, "dsigma_h_mpa"), +1, "σh after − before"))
        _v(out, "more particles at 1.2 than at 0.8 MPa",
           direction_verdict(paired(brk, 0.8, 1.2, "n_particles_after"), +1,
                             "n(1.2) − n(0.8)"))
        for s in (0.8, 1.2):
            single.append((f"≈ {PAPER['brk_n_after'][s]} particles after breakage at {s} MPa",
                           column(brk, s, "n_particles_after"), PAPER["brk_n_after"][s],
                           "particles after"))
            out.append(None)
        for s in (0.8, 1.2):
            _v(out, f"breakage lowers the mean Fn at {s} MPa",
               direction_verdict(column(brk, s, "dfn_kn"), -1, "mean Fn after − before"))
            _v(out, f"breakage lowers the mean |Ft| at {s} MPa",
               direction_verdict(column(brk, s, "dft_kn"), -1, "mean |Ft| after − before"))
        _v(out, "breakage makes the fabric more isotropic (1.2 MPa)",
           direction_verdict(column(brk, 1.2, "daniso"), -1, "anisotropy after − before"))
        lo, hi = PAPER["brk_B_range"]
        for s in (0.8, 1.2):
            _v(out, f"fractal B within {lo}–{hi} ({s} MPa; the paper: 1.36)",
               _within(column(brk, s, "B"), 0.5 * (lo + hi), 0.5 * (hi - lo), "B",
                       absolute=True))
    if lub is not None and brk is not None:
        for s in STRESSES:
            _v(out, f"breakage compacts more than lubrication at {s} MPa",
               _two_sample(column(brk, s, "delta_e"), column(lub, s, "delta_e"),
                           "Δe(breakage) − Δe(lubrication)"))
    rows = iter(zip(single, stats.single_value_family([(v, p) for _, v, p, _ in single])))
    return [item if item is not None else _one_specimen(*next(rows)) for item in out]


def _one_specimen(claim_item, row):
    claim, _, paper, what = claim_item
    if row["n"] < 2:
        return claim, stats.INCONCLUSIVE, f"{what}: too few seeds"
    return claim, row["verdict"], (
        f"{what} = {row['mean']:.4g}, 95 % prediction interval [{row['low']:.4g}, "
        f"{row['high']:.4g}] (n = {row['n']}) against the paper's {paper:g}; "
        f"p = {row['p']:.2g}, Holm {row['p_holm']:.2g}")


def _nonzero(values, what):
    m, h, n = ci(values)
    if n < 2:
        return f"inconclusive at n = {n}", f"{what}: too few seeds"
    v = "reproduced" if abs(m) > h else f"inconclusive at n = {n}"
    return v, f"{what} = {m:+.4g} ± {h:.2g}"


def _zero(values, what):
    vals = [v for v in values if v is not None]
    k = sum(1 for v in vals if v == 0)
    m, h, n = ci(vals)
    if k == len(vals):
        return "reproduced", f"{what}: 0 in all {n} seeds"
    if k == 0 and math.isfinite(h) and m - h > 0:
        return "not reproduced", f"{what} = {m:.4g} ± {h:.2g}, none of {n} seeds has 0"
    return f"inconclusive at n = {n}", f"{what}: 0 in {k} of {n} seeds"


def _within(values, centre, tol, what, absolute=False):
    m, h, n = ci(values)
    if n < 2:
        return f"inconclusive at n = {n}", f"{what}: too few seeds"
    lo, hi = centre - tol, centre + tol
    band = f"[{lo:.3g}, {hi:.3g}]"
    if m - h >= lo and m + h <= hi:
        return "reproduced", f"{what} = {m:.4g} ± {h:.2g}, within {band}"
    if m + h < lo or m - h > hi:
        return "not reproduced", f"{what} = {m:.4g} ± {h:.2g}, outside {band}"
    return f"inconclusive at n = {n}", f"{what} = {m:.4g} ± {h:.2g}, overlaps the edge of {band}"


def _two_sample(x, y, what):
    """Welch's 95 % CI of mean(x) − mean(y); the claim is that it is negative."""
    from scipy import stats

    x = np.asarray([v for v in x if v is not None], float)
    y = np.asarray([v for v in y if v is not None], float)
    if x.size < 2 or y.size < 2:
        return f"inconclusive at n = {x.size}, {y.size}", f"{what}: too few seeds"
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    d = x.mean() - y.mean()
    dof = (vx + vy) ** 2 / (vx**2 / (x.size - 1) + vy**2 / (y.size - 1)) if vx + vy > 0 \
        else x.size + y.size - 2
    h = stats.t.ppf(0.975, dof) * math.sqrt(vx + vy)
    v = ("reproduced" if d + h < 0 else "not reproduced" if d - h > 0 else
         f"inconclusive at n = {x.size}, {y.size}")
    return v, f"{what} = {d:+.4g} ± {h:.2g} (Welch)"


def replicate_report(jobs):
    """The README's replicate tables and verdicts as Markdown text."""
    groups = group_jobs(jobs)
    lub = next((g for (k, _), g in groups.items() if k == "lubrication"), None)
    brk = next((g for (k, _), g in groups.items() if k == "breakage"), None)
    lines = [f"Every cell: {HEADER}.", ""]
    if lub is not None:
        lines += [f"Lubrication (μ 1.482 → 0.286), seeds {sorted(lub['seeds'])}:", "",
                  lubrication_table(lub), ""]
    if brk is not None:
        lines += [f"Breakage (Tr 10 → 1 MPa), seeds {sorted(brk['seeds'])}:", "",
                  breakage_table(brk), "",
                  "Breakage threshold, from the dry state before wetting (GET "
                  "/v1/jobs/{id}/hdf5; eqs. 2–4 on its contacts):", "",
                  threshold_table(brk), "",
                  "Fractal B of eq. 11 after breakage, fitted four ways to the same "
                  "grains (GET /v1/jobs/{id}/results/fractal):", "",
                  fractal_table(brk), ""]
    lines += ["Verdicts (reproduced: the CI excludes the opposite; not reproduced: the CI "
              "excludes the paper's value or direction; inconclusive at n = k: neither, whatever "
              "the seeds' signs; a single number of the paper: by the prediction interval):", "",
              _table(["claim of the paper", "verdict", "evidence"], verdicts(lub, brk)), ""]
    per_seed_lines = []
    for name, g in (("lubrication", lub), ("breakage", brk)):
        if g is None:
            continue
        for s in STRESSES:
            de = ", ".join(f"{v:+.4f}" for v in column(g, s, "delta_e") if v is not None)
            k0 = ", ".join(f"{a:.2f}→{b:.2f}" for a, b in
                           zip(column(g, s, "k0_before"), column(g, s, "k0_after"))
                           if a is not None and b is not None)
            if not de:
                continue
            per_seed_lines.append(f"- {name} {s} MPa: Δe per seed {de}; K0 {k0}")
        if g["seconds"]:
            per_seed_lines.append(f"- {name}: {len(g['seconds'])} jobs run, "
                                  f"{np.mean(g['seconds']):.0f} s each on average "
                                  f"(max {max(g['seconds']):.0f} s)")
    lines += ["Per seed:", ""] + per_seed_lines
    return "\n".join(lines)
