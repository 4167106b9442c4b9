"""The paper's Fig. 13 and Fig. 14 claims: the GSD's breadth (Einav's Br) and breakage by
size class and by generation with the coordination number by size class.

    python bench/breakage_sizes.py [--results-dir DIR]   measure the results files, write
                                                         bench/campaigns/breakage_sizes.json
    python bench/breakage_sizes.py                       print from that JSON, run nothing

Br per seed comes from the committed campaign records (the disk count per diameter of the
initial state and of each state after wetting); the lineage needs the exact radii, so it
is measured once from the breakage jobs' results files (`--results-dir`, the campaigns'
data directory's results/, one `<job id>.h5` per job) and the per-seed numbers are
committed, so the tables print again without them. Columns as bench/paper_verdicts.py:
the lowest equivalent damping tried, the paper's 5 /s and the highest. The verdicts are
sign claims by the 95 % CI of the mean over seeds (bench/stats.py direction_verdict):
inconclusive whenever the CI crosses 0.

Br (engine.analysis.breakage_measures.relative_breakage): mass = area ∝ count·d², on a
log size axis from d_min = (min_radius_mm)/3 — the diameter of the smallest fragment
breakage can make (R/6 of the smallest breakable disk) — to the largest initial diameter,
against the fractal ultimate GSD with area-finer exponent 0.5 (B_u = 1.5; Einav's 3D
choice 3 − 2.5 carried to the area of 2D disks) truncated at d_min (docs/model-choices.md).
"""

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import numpy as np  # noqa: E402

import paper_verdicts  # noqa: E402
import stats  # noqa: E402

CAMPAIGNS = ROOT / "bench" / "campaigns"
OUT = CAMPAIGNS / "breakage_sizes.json"
EXPONENT = 0.5
SIGMAS = (0.4, 1.2)


def _br(rec, sigma):
    from engine.analysis.breakage_measures import relative_breakage

    st = rec.get("states", {})
    ini, aft = (st.get("initial") or {}).get("sizes"), \
        (st.get(f"{sigma:.3f}MPa_after") or {}).get("sizes")
    if not ini or not aft:
        return None
    d0, c0 = np.asarray(ini["diameter_mm"]), np.asarray(ini["count"], float)
    d, c = np.asarray(aft["diameter_mm"]), np.asarray(aft["count"], float)
    d_min = rec["spec"]["material"]["breakage"]["min_radius_mm"] / 3.0
    return relative_breakage(d, c * d * d, d0, c0 * d0 * d0, float(d0.max()), d_min,
                             EXPONENT)[2]


def lineage_numbers(h5_path, min_radius_mm, n_events):
    """Per state after wetting: the Fig. 14 numbers of one results file."""
    from engine.analysis.breakage_measures import coordination_by_class, lineage
    from engine.io.results import load

    res = load(h5_path)
    r0 = np.asarray(res.states["initial"]["r"], float)
    out = {}
    for label, st in res.states.items():
        if not label.endswith("_after"):
            continue
        sigma = round(float(label.split("MPa")[0]), 6)
        r = np.asarray(st["r"], float)
        L = lineage(r, r0)
        if n_events.get(sigma) is not None and int(L["broke"].sum()) != n_events[sigma]:
            raise ValueError(f"{h5_path}: {label}: the lineage counts {L['broke'].sum()} "
                             f"breakages, the summary {n_events[sigma]}")
        c, w = st["contacts"], st["wall_contacts"]
        on, won = np.asarray(c["fn"]) > 0, np.asarray(w["fn"]) > 0
        nc = coordination_by_class(r.size, np.asarray(c["i"])[on], np.asarray(c["j"])[on],
                                   np.asarray(w["p"])[won], L["class_of"], L["radius"].size)
        rho_mm = np.round(1e3 * L["radius"], 6)
        g, E, K, S = L["generation"], L["existed"], L["broke"], L["survived"]
        breakable = rho_mm >= min_radius_mm * (1 - 1e-6)
        frag = breakable & (g >= 1)
        size_rows = []
        for x in sorted(set(rho_mm.tolist()), reverse=True):
            m = rho_mm == x
            s = int(S[m].sum())
            size_rows.append({"radius_mm": x, "existed": int(E[m].sum()),
                              "broke": int(K[m].sum()), "survived": s,
                              "mean_coordination": float(np.nansum(nc[m] * S[m]) / s)
                              if s else None})
        gen_rows = [{"generation": k, "existed": int(E[g == k].sum()),
                     "broke": int(K[g == k].sum()),
                     "broke_breakable": int(K[(g == k) & breakable].sum()),
                     "existed_breakable": int(E[(g == k) & breakable].sum())}
                    for k in range(int(g.max()) + 1)]
        orig, fines = g == 0, ~breakable
        out[sigma] = {
            "sizes": size_rows, "generations": gen_rows,
            "broken_fraction_original": float(K[orig].sum() / E[orig].sum()),
            "broken_fraction_fragments": float(K[frag].sum() / E[frag].sum())
            if E[frag].sum() else None,
            "nc_original": float(np.nansum(nc[orig] * S[orig]) / S[orig].sum())
            if S[orig].sum() else None,
            "nc_fines": float(np.nansum(nc[fines] * S[fines]) / S[fines].sum())
            if S[fines].sum() else None,
            "n_events": int(K.sum())}
    return out


def measure(results_dir):
    """{α: {seed: {σ: numbers}}} over the breakage records of the damping and density
    campaigns whose results file is in results_dir."""
    groups = {}
    seen = set()
    for path in (CAMPAIGNS / "convergence_damping.json", CAMPAIGNS / "convergence_density.json"):
        for rec in json.loads(path.read_text())["jobs"]:
            if rec.get("state") != "succeeded" or rec["spec_hash"] in seen or \
                    rec["spec"]["protocol"]["wetting"]["kind"] != "breakage":
                continue
            seen.add(rec["spec_hash"])
            h5 = Path(results_dir) / f"{rec['id']}.h5"
            if not h5.exists():
                continue
            alpha = round(paper_verdicts.equivalent_damping(rec["spec"]), 2)
            events = {round(w["sigma_v_mpa"], 6): w["n_breakage_events"]
                      for w in rec["summary"]["wetting"]}
            nums = lineage_numbers(h5, rec["spec"]["material"]["breakage"]["min_radius_mm"],
                                   events)
            for sigma in nums:
                nums[sigma]["br"] = _br(rec, sigma)
            groups.setdefault(str(alpha), {})[str(rec["spec"]["specimen"]["seed"])] = \
                {f"{s:g}": v for s, v in nums.items()}
    return groups


def per_seed(groups, alpha, fn):
    seeds = groups.get(str(alpha), {})
    return [fn(seeds[s]) for s in sorted(seeds, key=int)]


def _get(d, sigma, key):
    v = (d.get(f"{sigma:g}") or {}).get(key)
    return v


CLAIMS = [
    ("breakage broadens the GSD (Fig. 13): Br after wetting at 1.2 MPa > 0",
     lambda d: _get(d, 1.2, "br"), +1, "Br@1.2"),
    ("the GSD is broader at the higher stress (Fig. 13, 0.8 → 1.2 MPa; here 0.4 → 1.2 MPa): "
     "Br(1.2) − Br(0.4) > 0",
     lambda d: None if _get(d, 0.4, "br") is None or _get(d, 1.2, "br") is None else
     _get(d, 1.2, "br") - _get(d, 0.4, "br"), +1, "Br trend"),
    ("fines protect the large grains (Fig. 14, 1.2 MPa): breakable fragments break more "
     "often than the original grains",
     lambda d: None if _get(d, 1.2, "broken_fraction_fragments") is None else
     _get(d, 1.2, "broken_fraction_fragments") - _get(d, 1.2, "broken_fraction_original"),
     +1, "broken fraction, fragments − original grains"),
    ("tiny particles have fewer contacts (Fig. 14, 1.2 MPa): mean Nc of the surviving "
     "original grains − of the unbreakable fines > 0",
     lambda d: None if _get(d, 1.2, "nc_fines") is None or _get(d, 1.2, "nc_original")
     is None else _get(d, 1.2, "nc_original") - _get(d, 1.2, "nc_fines"), +1,
     "Nc original − Nc fines"),
]


def verdict_table(groups, alphas):
    head = ["claim of the paper (sizes)"] + [
        f"α = {a:g} /s" + (" (the paper's)" if a == paper_verdicts.PAPER_DAMPING else "")
        for a in alphas]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for claim, fn, sign, what in CLAIMS:
        cells = [claim]
        for a in alphas:
            v, ev = stats.direction_verdict(per_seed(groups, a, fn), sign, what)
            cells.append(f"{v}: {ev}")
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def _ci(vals, d=3):
    m, h, n = stats.mean_ci(vals)
    if n == 0:
        return "—"
    return f"{m:.{d}f}" + (f" ± {h:.{d}f}" if math.isfinite(h) else "")


def size_table(groups, alpha, sigma, min_radius_mm=0.5):
    """Fig. 14 at one setting: by size class (ρ ≥ the breakable radius, generations
    merged) and by generation, the fraction broken (mean ± 95 % CI over seeds) and the
    survivors' mean coordination number."""
    seeds = groups.get(str(alpha), {})
    by_size, by_gen = {}, {}
    for s in seeds.values():
        d = s.get(f"{sigma:g}") or {}
        for row in d.get("sizes", []):
            by_size.setdefault(row["radius_mm"], []).append(row)
        for row in d.get("generations", []):
            by_gen.setdefault(row["generation"], []).append(row)
    lines = [f"By size class (α = {alpha:g} /s, {sigma:g} MPa, {len(seeds)} seeds; "
             "fraction broken = broke/existed per seed):", "",
             "| radius [mm] | existed (mean) | broke (mean) | fraction broken | "
             "survivors' mean Nc |", "|---|---|---|---|---|"]
    fines = [r for x, rows in by_size.items() if x < min_radius_mm for r in rows]
    for x in sorted(by_size, reverse=True):
        if x < min_radius_mm:
            continue
        rows = by_size[x]
        lines.append(f"| {x:.4g} | {np.mean([r['existed'] for r in rows]):.1f} | "
                     f"{np.mean([r['broke'] for r in rows]):.1f} | "
                     f"{_ci([r['broke'] / r['existed'] for r in rows if r['existed']])} | "
                     f"{_ci([r['mean_coordination'] for r in rows])} |")
    if fines:
        per = {}
        for s in seeds.values():
            rows = [r for r in (s.get(f"{sigma:g}") or {}).get("sizes", [])
                    if r["radius_mm"] < min_radius_mm and r["survived"]]
            n = sum(r["survived"] for r in rows)
            if n:
                per.setdefault("nc", []).append(
                    sum(r["mean_coordination"] * r["survived"] for r in rows) / n)
                per.setdefault("n", []).append(n)
        lines.append(f"| < {min_radius_mm:g} (unbreakable) | {np.mean(per.get('n', [0])):.1f} "
                     f"| 0 | — | {_ci(per.get('nc', []))} |")
    lines += ["", "By generation (0 = the original grains; breakable = radius ≥ "
              f"{min_radius_mm:g} mm):", "",
              "| generation | existed (mean) | of them breakable | broke (mean) | "
              "fraction of the breakable broken |", "|---|---|---|---|---|"]
    for g in sorted(by_gen):
        rows = by_gen[g]
        lines.append(f"| {g} | {np.mean([r['existed'] for r in rows]):.1f} | "
                     f"{np.mean([r['existed_breakable'] for r in rows]):.1f} | "
                     f"{np.mean([r['broke'] for r in rows]):.1f} | "
                     f"{_ci([r['broke_breakable'] / r['existed_breakable'] for r in rows if r['existed_breakable']])} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results-dir", default=None,
                    help="measure these results files and rewrite the committed JSON")
    args = ap.parse_args(argv)
    if args.results_dir:
        groups = measure(args.results_dir)
        OUT.write_text(json.dumps(groups, indent=0, sort_keys=True) + "\n")
    groups = json.loads(OUT.read_text())
    alphas = sorted(float(a) for a in groups)
    chosen = [alphas[0], paper_verdicts.PAPER_DAMPING, alphas[-1]]
    print(verdict_table(groups, chosen))
    print()
    for sigma in SIGMAS:
        print(size_table(groups, paper_verdicts.PAPER_DAMPING, sigma))
        print()


if __name__ == "__main__":
    main()
