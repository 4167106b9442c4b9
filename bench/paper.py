"""Reproduce the paper: run both examples and compare, stress by stress, with its numbers.

    python bench/paper.py [--out DIR] [--json FILE]
    python bench/paper.py --replicates [--sensitivity] [--workers 2] [--json FILE]

With --replicates it starts `wetdem up` (two workers) on a temporary data directory,
submits examples/paper_replicates.toml (and, with --sensitivity, every
examples/sensitivity_*.toml after it, reusing the stored replicate results), waits, and
prints the README's tables: mean ± 95 % CI half-width over the seeds (Student's t,
scipy.stats.t) and a verdict per claim of the paper (bench/paper_report.py,
bench/sensitivity_report.py), then its run time.

Runs examples/paper_lubrication.toml and examples/paper_breakage.toml (sequentially, one
thread each), writes their results files to DIR (default bench-out/), and prints Δe,
K0 before/after, particle counts, the fractal B, the fabric fits a, b, c and eq.-10 K0
beside what the paper reports, then the wall times. The paper gives numbers only in its
text (the figures are not digitised): those are quoted; "—" means the paper has none.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# numbers the paper states in its text (paper.txt, sections 2 and 3)
PAPER = {
    "lubrication": {1.2: {"k0_after": 0.60, "a_kn": 4.5, "b_kn": 9.0, "c_kn": 0.96,
                          "k0_eq10": 0.67}},
    "breakage": {0.4: {"n_after": 90}, 0.8: {"n_after": 1500}, 1.2: {"n_after": 2500},
                 "B": 1.36},
}


def fmt(v, spec=".3f"):
    return "—" if v is None else format(v, spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "bench-out"))
    ap.add_argument("--json", default=None, help="also write the table as JSON here")
    ap.add_argument("--replicates", action="store_true",
                    help="run examples/paper_replicates.toml through the service")
    ap.add_argument("--sensitivity", action="store_true",
                    help="with --replicates: the examples/sensitivity_*.toml sweeps too")
    ap.add_argument("--replicates-file", default=str(ROOT / "examples" /
                                                     "paper_replicates.toml"))
    ap.add_argument("--sensitivity-files", nargs="*", default=None,
                    help="these sweep files instead of examples/sensitivity_*.toml")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--from-json", default=None,
                    help="print the tables from a --json file of an earlier --replicates "
                         "run (its sensitivity tables too, if it ran them); runs nothing")
    ap.add_argument("--data-dir", default=None,
                    help="keep the service's data here (default: a temporary directory)")
    args = ap.parse_args()
    if args.replicates or args.from_json:
        return replicates_main(args)
    os.makedirs(args.out, exist_ok=True)

    import engine

    runs, walls = {}, {}
    for name in ("lubrication", "breakage"):
        t0 = time.perf_counter()
        runs[name] = engine.run(ROOT / "examples" / f"paper_{name}.toml",
                                Path(args.out) / f"paper_{name}.h5")
        walls[name] = time.perf_counter() - t0
        print(f"{name}: {walls[name]:.1f} s, {runs[name]['timing']['steps']} steps",
              flush=True)

    lub = {w["sigma_v_mpa"]: w for w in runs["lubrication"]["wetting"]}
    brk = {w["sigma_v_mpa"]: w for w in runs["breakage"]["wetting"]}
    rows = []
    print()
    print("lubrication (mu 1.482 -> 0.286), 400 disks, width 150 mm")
    print(f"{'sigma_v':>7} | {'delta_e':>8} | {'K0 before':>9} {'K0 after':>8} (paper) | "
          f"{'a kN':>6} {'b kN':>6} {'c kN':>6} (paper) | {'K0 eq10':>7} (paper)")
    for s, w in sorted(lub.items()):
        p = PAPER["lubrication"].get(s, {})
        f = w["fabric_fit_after"]
        print(f"{s:>7.2f} | {w['delta_e']:>8.4f} | {w['k0_before']:>9.3f} "
              f"{w['k0_after']:>8.3f} ({fmt(p.get('k0_after'), '.2f')}) | "
              f"{f['a_kn']:>6.2f} {f['b_kn']:>6.2f} {f['c_kn']:>6.3f} "
              f"({fmt(p.get('a_kn'), '.1f')}, {fmt(p.get('b_kn'), '.1f')}, "
              f"{fmt(p.get('c_kn'), '.2f')}) | {fmt(w['k0_eq10_after'])} "
              f"({fmt(p.get('k0_eq10'), '.2f')})")
        rows.append({"experiment": "lubrication", "sigma_v_mpa": s, **{
            k: w[k] for k in ("delta_e", "e_before", "e_after", "k0_before", "k0_after",
                              "k0_eq10_after", "fabric_fit_after", "fabric_fit_before",
                              "mean_abs_ft_before_kn", "mean_abs_ft_after_kn")}})
    print()
    print("breakage (Tr 10 -> 1 MPa), 90 grains, width 75 mm, mu 0.286")
    print(f"{'sigma_v':>7} | {'delta_e':>8} | {'K0 before':>9} {'K0 after':>8} | "
          f"{'n before':>8} {'n after':>8} (paper) | {'events':>6} {'rounds':>6} | "
          f"{'B':>5} (paper) | {'strain':>6} {'area lost':>9} | {'a kN':>5} {'b kN':>5} "
          f"{'c kN':>6} | {'K0 eq10':>7}")
    for s, w in sorted(brk.items()):
        p = PAPER["breakage"].get(s, {})
        f = w["fabric_fit_after"]
        print(f"{s:>7.2f} | {w['delta_e']:>8.4f} | {w['k0_before']:>9.3f} "
              f"{w['k0_after']:>8.3f} | {w['n_particles_before']:>8} "
              f"{w['n_particles_after']:>8} ({fmt(p.get('n_after'), 'd')}) | "
              f"{w['n_breakage_events']:>6} {w['breakage_rounds']:>6} | "
              f"{fmt((w['fractal_after'] or {}).get('B'), '.2f'):>5} ({PAPER['breakage']['B']}) | "
              f"{w['vertical_strain']:>6.3f} {w['solid_area_lost_fraction']:>9.3f} | "
              f"{f['a_kn']:>5.2f} {f['b_kn']:>5.2f} {f['c_kn']:>6.3f} | "
              f"{fmt(w['k0_eq10_after'])}")
        rows.append({"experiment": "breakage", "sigma_v_mpa": s, **{
            k: w[k] for k in ("delta_e", "e_before", "e_after", "k0_before", "k0_after",
                              "n_particles_before", "n_particles_after",
                              "n_breakage_events", "breakage_rounds", "vertical_strain",
                              "solid_area_lost_fraction", "k0_eq10_after",
                              "fabric_fit_after")}, "B": (w["fractal_after"] or {}).get("B")})
    total = sum(walls.values())
    qs = {k: runs[k]["quasi_static"] for k in runs}
    print()
    for k, q in qs.items():
        print(f"{k}: max kinetic/elastic {q['max_kinetic_to_elastic']:.3g}, "
              f"max inertial number {q['max_inertial_number']:.3g}")
    print(f"wall time: lubrication {walls['lubrication']:.1f} s, breakage "
          f"{walls['breakage']:.1f} s, total {total:.1f} s (target < 600 s)")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "wall_seconds": walls,
                                               "quasi_static": qs}, indent=2))


def replicates_main(args):
    sys.path.insert(0, str(ROOT / "bench"))
    from paper_report import replicate_report
    from replicates import run_campaign

    t0 = time.perf_counter()
    files = [Path(args.replicates_file)]
    if args.sensitivity:
        files += [Path(f) for f in args.sensitivity_files] if args.sensitivity_files else \
            sorted((ROOT / "examples").glob("sensitivity_*.toml"))
    if args.from_json:
        saved = json.loads(Path(args.from_json).read_text())
        results, wall = saved["results"], saved["wall_seconds"]
        files = [Path(f) for f in results]
        args.sensitivity = len(files) > 1   # the tables of whatever that run ran
    else:
        results = run_campaign(files, workers=args.workers, data_dir=args.data_dir)
        wall = time.perf_counter() - t0
        if args.json:
            Path(args.json).write_text(json.dumps({"results": results,
                                                   "wall_seconds": wall}, indent=1))
    rep = results[str(files[0])]
    failed = [j for jobs in results.values() for j in jobs if j["state"] != "succeeded"]
    print(f"## Replicates ({Path(files[0]).name}, {len(rep)} jobs)\n")
    print(replicate_report(rep))
    if args.sensitivity:
        from sensitivity_report import sensitivity_report

        print("\n## Sensitivity\n")
        print(sensitivity_report(rep, {f: j for f, j in results.items() if f != str(files[0])}))
    for j in failed:
        print(f"job {j['id']} {j['state']}: {j['error']}")
    cpu = sum(j["seconds"] or 0 for jobs in results.values() for j in jobs
              if j["reused_from"] is None)
    print(f"\nrun time: {wall:.0f} s wall with {args.workers} workers; the jobs ran "
          f"{cpu:.0f} s in total ({cpu / 3600:.2f} worker-hours)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
