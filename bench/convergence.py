"""Convergence campaigns: examples/convergence_*.toml through the service, and their table.

    python bench/convergence.py [--data-dir DIR] [--workers 2] [FILE ...]
    python bench/convergence.py --from-json [FILE ...]      reprint, running nothing

Runs each sweep (default: examples/convergence_{damping,tolerance,density}.toml) with
bench/campaign.py — resumable: a job whose record is in bench/campaigns/<stem>.json is
not run again — then prints, per campaign and for every quantity of its `study.margins`
table, the mean ± 95 % CI at each setting and two paired effects with their 90 % CIs
against the declared margin: the finest setting − the one before it, and the finest −
the paper's. Verdicts (bench/stats.py): "converged" where the finest pair is equivalent
within the margin (TOST at 5 %, no adjustment: a setting is converged only if every
quantity is, an intersection–union test); "not converged at the finest setting tried"
where that difference exceeds the margin with Holm-adjusted p < 0.05 across the
campaign's table; otherwise "inconclusive at n = k". The paper's setting is judged the
same way against the finest.
"""

import argparse
import math
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import numpy as np  # noqa: E402

import campaign  # noqa: E402
import stats  # noqa: E402
from replicates import per_seed  # noqa: E402

FILES = [ROOT / "examples" / f"convergence_{n}.toml"
         for n in ("damping", "tolerance", "density")]
DATA_DIR = Path("/work/campaign-data/convergence")


def _get(tree, path):
    """A spec's value at a dotted path (left out at its default: that default)."""
    from engine.io.spec import OPTIONAL_DEFAULTS
    node = tree
    for k in path.split("."):
        node = node.get(k) if isinstance(node, dict) else None
    return OPTIONAL_DEFAULTS.get(tuple(path.split(".")), None) if node is None else node


def _harmonic_quantities(states, label):
    h = (states.get(label) or {}).get("harmonics") or {}
    if not h.get("n"):
        return {}
    return {"a2": h["a2_debiased"], "a4": h["a4_debiased"], "a2v": -2.0 * h["cos2"],
            "a4c": 2.0 * h["cos4"], "a2_naive": h["a2"], "n_contacts": h["n"]}


def seed_values(rec):
    """{σ: {quantity: value}} of one record: replicates.per_seed plus the Love–Weber K0
    and the fabric harmonics before/after and their changes."""
    s = dict(rec["summary"])
    comp = dict(s.get("compression") or {})
    comp["breakage_events"] = comp.get("breakage_events_all_levels") or []
    s["compression"] = comp
    states = rec.get("states", {})
    job = {"summary": s, "fractal": rec.get("fractal", {}),
           "threshold": rec.get("threshold", {}),
           "fabric": {lab: st["fabric"] for lab, st in states.items() if "fabric" in st}}
    out = per_seed(job)
    for sig, q in out.items():
        label = f"{sig:.3f}MPa"
        for when in ("before", "after"):
            q[f"k0_lw_{when}"] = (states.get(f"{label}_{when}") or {}).get("k0_lw")
            for k, v in _harmonic_quantities(states, f"{label}_{when}").items():
                q[f"{k}_{when}"] = v
        w = next((w for w in s["wetting"] if round(w["sigma_v_mpa"], 6) == sig), {})
        if w.get("e_relaxed") is not None:  # protocol.equilibrium.relax_steps
            q["de_relaxed"] = w["e_relaxed"] - w["e_after"]
            q["dk0_relaxed"] = w["k0_relaxed"] - w["k0_after"]
        for k in ("a2", "a4", "a2v", "a4c", "k0_lw"):
            b, a = q.get(f"{k}_before"), q.get(f"{k}_after")
            q[f"d{k}"] = a - b if a is not None and b is not None else None
    return out


def quantity(values, key):
    """One quantity of one seed from its {σ: {...}}: "exp.q@σ", "exp.q_trend", "exp.q"."""
    q = key.split(".", 1)[1]
    if "@" in q:
        name, sig = q.split("@")
        return values.get(round(float(sig), 6), {}).get(name)
    if q.endswith("_trend"):
        name = q.removesuffix("_trend")
        lo, hi = values.get(0.4, {}).get(name), values.get(1.2, {}).get(name)
        return hi - lo if lo is not None and hi is not None else None
    return next((v.get(q) for v in values.values() if v.get(q) is not None), None)


def grouped(doc):
    """{(experiment, setting): {seed: {σ: {...}}}} of a campaign's succeeded records."""
    param = doc["study"]["parameter"]
    out = {}
    for rec in doc["jobs"]:
        if rec.get("state") != "succeeded":
            continue
        kind = rec["spec"]["protocol"]["wetting"]["kind"]
        setting = _get(rec["spec"], param)
        out.setdefault((kind, setting), {})[rec["spec"]["specimen"]["seed"]] = seed_values(rec)
    return out


def _paired(groups, kind, s_from, s_to, key):
    a, b = groups.get((kind, s_from), {}), groups.get((kind, s_to), {})
    out = []
    for seed in sorted(set(a) & set(b)):
        x, y = quantity(a[seed], key), quantity(b[seed], key)
        if x is not None and y is not None and math.isfinite(x) and math.isfinite(y):
            out.append(y - x)
    return out


def convergence_rows(doc):
    return table_rows(doc["study"], grouped(doc))


def table_rows(study, groups):
    """One dict per quantity of the study's margins: values per setting (mean, 95 % CI
    half-width, n), the two paired comparisons (stats.equivalence dicts, Holm-adjusted
    p_different beside them) and the verdicts. groups: grouped()'s structure."""
    settings, paper, margins = study["settings"], study["paper"], study["margins"]
    rows = []
    for key, margin in margins.items():
        kind = key.split(".")[0]
        row = {"key": key, "margin": margin, "values": {}}
        for s in settings:
            vals = [quantity(v, key) for v in groups.get((kind, s), {}).values()]
            row["values"][s] = stats.mean_ci([v for v in vals if v is not None])
        done = [s for s in settings if groups.get((kind, s))]
        row["finest"] = done[-1] if done else None
        if len(done) >= 2:
            row["pair_from"] = done[-2]
            row["pair"] = stats.equivalence(_paired(groups, kind, done[-2], done[-1], key),
                                            margin)
            row["paper"] = row["pair"] if paper == done[-2] else stats.equivalence(
                _paired(groups, kind, paper, done[-1], key), margin) if paper in done[:-1] \
                else None
        else:
            row["pair_from"] = row["pair"] = row["paper"] = None
        rows.append(row)
    # Holm across the table's "different" claims (both comparisons of every quantity)
    tests = [(r, w) for r in rows for w in ("pair", "paper")
             if r[w] is not None and not (w == "paper" and r["paper"] is r["pair"])]
    adjusted = stats.holm([r[w]["p_different"] for r, w in tests])
    for (r, w), p in zip(tests, adjusted):
        r[f"{w}_p_holm"] = float(p)
    for r in rows:
        if r["paper"] is not None and r["paper"] is r["pair"]:
            r["paper_p_holm"] = r["pair_p_holm"]
    for r in rows:
        r["verdict"] = _verdict(r, "pair", "not converged at the finest setting tried")
        r["paper_verdict"] = _verdict(r, "paper", "not converged")
    return rows


def _verdict(row, which, different):
    e = row[which]
    if e is None:
        return "—"
    if e["verdict"] == stats.EQUIVALENT:
        return "converged"
    if e["verdict"] == stats.DIFFERENT and row[f"{which}_p_holm"] < 0.05:
        return different
    if e["verdict"] == stats.DIFFERENT:
        return f"inconclusive at n = {e['n']} (beyond the margin, not after Holm)"
    return f"inconclusive at n = {e['n']}"


def _fmt(x, margin):
    d = max(0, 2 - int(math.floor(math.log10(margin)))) if margin > 0 else 3
    return f"{x:+.{d}f}" if math.isfinite(x) else "—"


def _cell(mci, margin):
    m, h, n = mci
    if n == 0:
        return "—"
    d = max(0, 2 - int(math.floor(math.log10(margin))))
    return f"{m:.{d}f}" + (f" ± {h:.{d}f}" if math.isfinite(h) else "")


def _effect(e, margin):
    if e is None:
        return "—"
    return f"{_fmt(e['mean'], margin)} [{_fmt(e['low'], margin)}, {_fmt(e['high'], margin)}]"


def report(doc, name):
    study = doc["study"]
    rows = convergence_rows(doc)
    settings = study["settings"]
    head = (["quantity", "margin"] + [f"{s:g}" for s in settings]
            + ["finest pair, 90 % CI", "verdict", "finest − paper's, 90 % CI",
               "the paper's setting"])
    lines = [f"### {name}: {study['parameter']} (the paper's: {study['paper']:g})", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        pair = f"{r['pair_from']:g} → {r['finest']:g}: " if r["pair"] else ""
        cells = [r["key"], f"{r['margin']:g}"] + [_cell(r["values"][s], r["margin"])
                                                  for s in settings]
        cells += [pair + _effect(r["pair"], r["margin"]), r["verdict"],
                  _effect(r["paper"], r["margin"]), r["paper_verdict"]]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    counts = {}
    for r in rows:
        counts[r["verdict"].split(" (")[0]] = counts.get(r["verdict"].split(" (")[0], 0) + 1
    lines += ["", "Verdicts at the finest pair: " + ", ".join(
        f"{k}: {v}" for k, v in sorted(counts.items())), ""]
    lines += _costs(doc)
    return "\n".join(lines)


def _costs(doc):
    """Mean job wall time and steps per setting and experiment (jobs run here only)."""
    param = doc["study"]["parameter"]
    cells = {}
    for rec in doc["jobs"]:
        if rec.get("state") != "succeeded":
            continue
        key = (rec["spec"]["protocol"]["wetting"]["kind"], _get(rec["spec"], param))
        c = cells.setdefault(key, {"s": [], "steps": [], "inertial": []})
        if rec.get("seconds") and rec.get("reused_from") is None:
            c["s"].append(rec["seconds"])
        c["steps"].append(rec["summary"]["timing"]["steps"])
        c["inertial"].append(rec["summary"]["quasi_static"]["max_inertial_number"] or 0)
    out = ["Cost and quasi-static measures per setting (mean over seeds; wall seconds of "
           "the jobs run in this campaign, on the shared machine):", ""]
    for (kind, s), c in sorted(cells.items(), key=lambda kv: (kv[0][0], str(kv[0][1]))):
        wall = f"{sum(c['s']) / len(c['s']):.0f} s wall" if c["s"] else "reused"
        out.append(f"- {kind} {s:g}: {len(c['steps'])} jobs, "
                   f"{sum(c['steps']) / len(c['steps']) / 1e6:.2f} M steps, {wall}, "
                   f"max inertial number {max(c['inertial']):.3g}")
    return out


def relaxation_rows(doc):
    """[(key, margin, stats.equivalence dict)]: per quantity of the study's margins, the
    per-seed change (relaxed − equilibrium state, the same job) against ±margin."""
    out = []
    for key, margin in doc["study"]["margins"].items():
        kind = key.split(".")[0]
        vals = []
        for rec in doc["jobs"]:
            v = quantity(seed_values(rec), key) if rec.get("state") == "succeeded" and \
                rec["spec"]["protocol"]["wetting"]["kind"] == kind else None
            vals += [v] if v is not None and math.isfinite(v) else []
        out.append((key, margin, stats.equivalence(vals, margin)))
    return out


def relaxation_report(doc):
    steps = doc["study"]["settings"][-1]
    lines = [f"### relaxation: {steps:,} steps past equilibrium", "", "| quantity | margin "
             "| relaxed − equilibrium, mean [90 % CI] (n) | verdict |", "|---|---|---|---|"]
    for key, margin, e in relaxation_rows(doc):
        v = {stats.EQUIVALENT: "converged (the state stays)", stats.DIFFERENT:
             "not converged (it drifts)"}.get(e["verdict"], f"inconclusive at n = {e['n']}")
        lines.append(f"| {key} | {margin:g} | {_effect(e, margin)} ({e['n']}) | {v} |")
    return "\n".join(lines)


def trend_rows(study, groups):
    """Post hoc (not part of the declared test): per quantity, each seed's least-squares
    slope of the value against log10 of the setting over every setting it ran at, and
    the mean slope per decade with its 95 % CI and p-value (stats.t_test) — a test of
    "the value moves with the setting" that uses all settings at once. Returns
    [(key, margin, mean, half-width, n, p)]. groups: grouped()'s structure."""
    out = []
    for key, margin in study["margins"].items():
        kind = key.split(".")[0]
        slopes = []
        seeds = set().union(*[set(groups.get((kind, s), {})) for s in study["settings"]])
        for seed in sorted(seeds):
            pts = [(math.log10(s), quantity(groups[(kind, s)][seed], key))
                   for s in study["settings"] if seed in groups.get((kind, s), {})]
            pts = [(x, y) for x, y in pts if y is not None and math.isfinite(y)]
            if len(pts) >= 3:
                x, y = np.array(pts).T
                slopes.append(float(np.polyfit(x, y, 1)[0]))
        m, h, n, pv = stats.t_test(slopes)
        out.append((key, margin, m, h, n, pv))
    return out


def trend_report(doc):
    head = ["quantity", "margin", "slope per decade of the setting", "n", "p",
            "decades × slope / margin"]
    settings = doc["study"]["settings"]
    span = abs(math.log10(settings[-1]) - math.log10(settings[0]))
    lines = ["Post hoc, all settings at once: each seed's slope of the value against "
             "log10 of the setting (mean ± 95 % CI over seeds, Student's t).", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for key, margin, m, h, n, pv in trend_rows(doc["study"], grouped(doc)):
        if n == 0:
            continue
        lines.append(f"| {key} | {margin:g} | {_fmt(m, margin)} ± {_fmt(h, margin)[1:]} | "
                     f"{n} | {pv:.2g} | {span * m / margin:+.1f} |")
    return "\n".join(lines)


HEADLINE = ("lubrication.delta_e@0.4", "lubrication.delta_e@1.2", "lubrication.k0_before@1.2",
            "lubrication.k0_after@1.2", "lubrication.b_over_a_after@1.2",
            "lubrication.c_abs_after@1.2", "breakage.delta_e@1.2",
            "breakage.n_particles_after@1.2", "breakage.B@1.2", "breakage.k0_after@1.2")


def damping_axis(docs, paper_density=2.7e6):
    """The damping and density campaigns on one axis: with gravity off and the servo
    per step, density ρ at damping α is the run at the paper's density with
    α·√(ρ/ρ_paper) (tests/test_mass_scaling.py). Markdown: headline quantities against
    that equivalent damping."""
    groups = {}
    for doc in docs:
        for (kind, setting), seeds in grouped(doc).items():
            spec = next(r["spec"] for r in doc["jobs"] if r.get("state") == "succeeded"
                        and _get(r["spec"], doc["study"]["parameter"]) == setting
                        and r["spec"]["protocol"]["wetting"]["kind"] == kind)
            m = spec["material"]
            alpha = round(m["damping_per_s"] * math.sqrt(m["density_kg_m3"] / paper_density),
                          2)
            groups.setdefault((kind, alpha), {}).update(seeds)
    alphas = sorted({a for _, a in groups})
    head = (["quantity"] + [f"α = {a:g} /s" for a in alphas]
            + ["slope per decade of α (post hoc)", "p"])
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for key in HEADLINE:
        kind = key.split(".")[0]
        cells = []
        for a in alphas:
            vals = [quantity(v, key) for v in groups.get((kind, a), {}).values()]
            m, h, n = stats.mean_ci([v for v in vals if v is not None])
            cells.append("—" if n == 0 else f"{m:.4g} ± {h:.2g}" if n > 1 else f"{m:.4g}")
        slopes = []
        seeds = set().union(*[set(g) for (k, _), g in groups.items() if k == kind])
        for seed in sorted(seeds):
            pts = [(math.log10(a), quantity(groups[(kind, a)][seed], key)) for a in alphas
                   if seed in groups.get((kind, a), {})]
            pts = [(x, y) for x, y in pts if y is not None and math.isfinite(y)]
            if len(pts) >= 3:
                x, y = np.array(pts).T
                slopes.append(float(np.polyfit(x, y, 1)[0]))
        m, h, n, pv = stats.t_test(slopes)
        cells += ["—", "—"] if n < 2 else [f"{m:+.3g} ± {h:.2g} (n = {n})", f"{pv:.2g}"]
        lines.append("| " + " | ".join([key] + cells) + " |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", default=None)
    ap.add_argument("--json-dir", default=str(ROOT / "bench" / "campaigns"))
    ap.add_argument("--data-dir", default=str(DATA_DIR))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", choices=("lubrication", "breakage"), default=None,
                    help="run only this experiment's jobs (the tables show every record)")
    ap.add_argument("--only-setting", type=float, help="only the jobs at this setting")
    ap.add_argument("--from-json", action="store_true",
                    help="print the tables from the campaign JSON files; run nothing")
    args = ap.parse_args()
    files = [Path(f).resolve() for f in args.files] if args.files else FILES
    if not args.from_json:
        os.environ.setdefault("WETDEM_WORKER_NICE", "19")
        param = campaign.expand_file(files[0])[1]["parameter"]
        where = None if args.only_setting is None else lambda sp: _get(sp, param) == \
            args.only_setting
        campaign.run(files, args.json_dir, args.data_dir, workers=args.workers,
                     only=args.only, where=where)
    for f in files:
        doc = campaign.load(Path(args.json_dir) / f"{f.stem}.json")
        if not doc.get("study"):
            print(f"{f.stem}: no campaign JSON yet\n")
            continue
        if doc["study"].get("kind") == "relaxation":
            print(relaxation_report(doc))
            print()
            continue
        print(report(doc, f.stem.removeprefix("convergence_")))
        print()
        print(trend_report(doc))
        print()
    axis = [campaign.load(Path(args.json_dir) / f"convergence_{n}.json")
            for n in ("damping", "density")]
    axis = [d for d in axis if d.get("study") and d["jobs"]]
    if axis:
        print("### damping and mass scaling on one axis (the equivalent damping at "
              "ρ = 2.7e6 kg/m³)\n")
        print(damping_axis(axis))
    return 0


if __name__ == "__main__":
    sys.exit(main())
