"""What the stage cache and parallel branches save, with real components.

    python bench/sweep_cost.py [--skip-a] [--skip-b] [--frictions 0.2 0.286 0.4 0.6 0.8]

(a) examples/paper_lubrication.toml swept over protocol.wetting.friction, one seed, two
    workers (one slot each), the stage cache on vs off (`force`), with
    reference_curve = false and = true: Σ steps_computed, Σ steps, CPU seconds of the
    workers and their job processes, wall time from submission to the last job's end.
(b) examples/paper_breakage.toml on one worker with 1 slot vs 2 slots (its wetting
    branches in parallel): wall time.
(c) every variant's summaries equal apart from `timing`.

Each variant runs on a fresh service (uvicorn, SQLite file, empty stage cache) in a
temporary directory; the workers run in burst mode (drain the queue, exit), so the CPU
time of them and their children is what resource.getrusage reports for our children.
"""

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from service_harness import Service  # noqa: E402

from engine.io.spec import load_spec  # noqa: E402


def children_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def chain_work(svc, job_id, path):
    """Particle-steps of the dry chain up to each wetting stress and of each wetting
    branch, from the job's results file: [(dry work until σ, branch work)]."""
    import engine

    path.write_bytes(svc.get(f"/v1/jobs/{job_id}/hdf5").content)
    r = engine.io.results.load(path)
    comp = r.curves["compression"]
    out = []
    for w in r.summary["wetting"]:
        k = int(np.argmin(np.abs(comp["target_mpa"] - w["sigma_v_mpa"])))
        dry = float(np.sum(np.diff(np.concatenate([[0.0], comp["steps"][:k + 1]]))
                           * comp["n_particles"][:k + 1]))
        out.append((dry, w["steps"] * 0.5 * (w["n_particles_before"] +
                                              w["n_particles_after"])))
    return out


def estimated_speedup(chains, workers):
    """Serial work over the makespan of the branch scheduler (engine/protocol/branches.py:
    the dry chain in one process, each wetting branch started in plan order once its input
    exists and a process is free) with `workers` processes and no overheads."""
    dry_total = max(d for d, _ in chains)
    serial = dry_total + sum(b for _, b in chains)
    free = [dry_total] + [0.0] * (workers - 1)   # when each process is next free
    end = dry_total
    for dry, branch in chains:
        i = min(range(workers), key=lambda j: max(free[j], dry))
        start = max(free[i], dry)
        free[i] = start + branch
        end = max(end, free[i])
    return serial / end


def run_variant(spec, grid, workers, concurrency, force, timeout=7200, keep=None):
    """Submit `spec` (swept over `grid`, or alone) to a fresh service and drain it.
    Returns (summaries, wall seconds, CPU seconds); keep(svc, ids) before the service
    goes."""
    with tempfile.TemporaryDirectory() as tmp:
        svc = Service(tmp).start()
        try:
            cpu0, t0 = children_cpu(), time.perf_counter()
            if grid:
                r = svc.post("/v1/sweeps", {"name": "bench", "base": spec, "grid": grid,
                                            "force": force})
                assert r.status_code == 201, r.text
                ids = r.json()["job_ids"]
            else:
                r = svc.post("/v1/jobs", {"spec": spec, "force": force})
                assert r.status_code == 201, r.text
                ids = [r.json()["id"]]
            procs = [svc.start_worker(concurrency=concurrency, burst=True)
                     for _ in range(workers)]
            jobs = [svc.wait_job(j, timeout=timeout) for j in ids]
            for p in procs:
                p.wait(timeout)
            wall = time.perf_counter() - t0
            cpu = children_cpu() - cpu0
            bad = [j for j in jobs if j["state"] != "succeeded"]
            if bad:
                raise RuntimeError(f"jobs failed: {[(j['id'], j['error']) for j in bad]}")
            summaries = [svc.get(f"/v1/jobs/{j}/results").json() for j in ids]
            if keep is not None:
                keep(svc, ids)
        finally:
            svc.stop()
    return summaries, wall, cpu


def without_timing(summaries):
    return [json.dumps({k: v for k, v in s.items() if k != "timing"}, sort_keys=True)
            for s in summaries]


def sweep_costs(frictions):
    base = load_spec(ROOT / "examples" / "paper_lubrication.toml").model_dump(mode="json")
    grid = {"protocol.wetting.friction": frictions}
    rows, equal = [], True
    for reference in (False, True):
        spec = json.loads(json.dumps(base))
        spec["protocol"]["reference_curve"] = reference
        results = {}
        for cache in (False, True):
            summaries, wall, cpu = run_variant(spec, grid, workers=2, concurrency=1,
                                               force=not cache)
            computed = sum(s["timing"]["steps_computed"] for s in summaries)
            steps = sum(s["timing"]["steps"] for s in summaries)
            results[cache] = summaries
            rows.append((reference, cache, computed, steps, cpu, wall))
            print(f"  reference_curve={str(reference).lower():5} cache={'on ' if cache else 'off'}"
                  f"  Σ steps_computed {computed:>10,}  Σ steps {steps:>10,}"
                  f"  CPU {cpu:7.1f} s  wall {wall:7.1f} s", flush=True)
        same = without_timing(results[True]) == without_timing(results[False])
        equal &= same
        off = next(r for r in rows if r[0] == reference and not r[1])
        on = next(r for r in rows if r[0] == reference and r[1])
        print(f"  → reference_curve={str(reference).lower()}: cache on computes "
              f"{100 * on[2] / off[2]:.1f} % of the steps, {100 * on[4] / off[4]:.1f} % of "
              f"the CPU time, {100 * on[5] / off[5]:.1f} % of the wall time "
              f"(target ≤ 40 % of the steps with reference_curve = false); "
              f"summaries equal: {same}", flush=True)
    return equal


def branch_speedup():
    spec = load_spec(ROOT / "examples" / "paper_breakage.toml").model_dump(mode="json")
    walls, results, chains = {}, {}, []

    def keep(svc, ids):
        if not chains:
            chains.extend(chain_work(svc, ids[0], Path(svc.data_dir) / "b.h5"))

    for slots in (1, 2):
        summaries, wall, cpu = run_variant(spec, None, workers=1, concurrency=slots,
                                           force=True, keep=keep)
        walls[slots], results[slots] = wall, summaries
        print(f"  {slots} slot{'s' if slots > 1 else ' '}: wall {wall:7.1f} s, CPU {cpu:7.1f} s, "
              f"steps {summaries[0]['timing']['steps']:,}", flush=True)
    same = without_timing(results[1]) == without_timing(results[2])
    print(f"  → speed-up {walls[1] / walls[2]:.2f}× (target ≥ 1.3× on 2 cores); "
          f"summaries equal: {same}", flush=True)
    print("  expected from the particle-steps of each chain (no overheads): " +
          ", ".join(f"{n} processes {estimated_speedup(chains, n):.2f}×" for n in (2, 3, 4)),
          flush=True)
    return same


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frictions", type=float, nargs="+",
                    default=[0.2, 0.286, 0.4, 0.6, 0.8])
    ap.add_argument("--skip-a", action="store_true")
    ap.add_argument("--skip-b", action="store_true")
    args = ap.parse_args()
    print(f"sweep_cost on {os.cpu_count()} cores", flush=True)
    equal = True
    if not args.skip_a:
        print("(a) lubrication sweep over protocol.wetting.friction, 2 workers × 1 slot",
              flush=True)
        equal &= sweep_costs(args.frictions)
    if not args.skip_b:
        print("(b) breakage example, 1 worker, 1 slot vs 2 slots", flush=True)
        equal &= branch_speedup()
    print(f"(c) summaries equal across variants apart from timing: {equal}", flush=True)
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
