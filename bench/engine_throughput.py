"""Engine throughput: ns per particle-step while a servo holds σv = 1.2 MPa, on 1 and 2
threads, side by side with LAMMPS when `lmp` is installed.

Dense packings of N = 1,000, 4,000, 16,000 and 64,000 disks (radii 2, 3, 4 mm in equal
numbers, μ = 0.5, the paper's kn, kt, ρ and damping) in a square box, compacted at
μ = 0.2 (which gives the 3.3–3.6 contacts per particle of the reference packing) and
servo-compressed to 1.2 MPa, then timed at μ = 0.5 while the servo holds 1.2 MPa:
20,000 steps (5,000 above 8,000 disks) per thread count, in four blocks per thread
count, the blocks of 1 and 2 threads alternating on the same specimen (the numbers are
bitwise the same, so the specimen follows one trajectory). The table gives, per thread
count, the fastest block (the machine's noise only slows a block down) as wall time per
particle-step, and for one thread the processor time too (time the process was not
running is not counted: the figure to compare on a loaded machine). LAMMPS runs the same
packing for the same steps (bench/lammps_side.py); its figure is its loop's processor
time. The first-call cost is measured in a fresh process: with an empty numba cache (a
real compile) and with the cache filled (a load).

    python bench/engine_throughput.py [--sizes 1000 4000 16000 64000] [--steps 20000]
        [--steps-large 5000] [--threads 1 2] [--no-lammps] [--lammps-sizes 4000]

--lammps-sizes runs LAMMPS at those sizes only (default: every size).
"""

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

FIRST_CALL = """
import time
t0 = time.perf_counter()
import engine
t1 = time.perf_counter()
mat = engine.Material(3e8, 1e8, 0.5, 2.7e6, 5.0)
s = engine.Scene([0.01, 0.0205], [0.01, 0.01], [0.005, 0.005], box=(0, 0.04, 0, 0.04))
engine.advance(s, mat, 10, servo=engine.Servo(1e5))
engine.contacts(s, mat)
t2 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f}")
"""


def processor():
    """The processor's model name (/proc/cpuinfo), cores and the load average."""
    name = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    name = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return f"{name}, {os.cpu_count()} cores, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}"


def first_call(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=ROOT)
    out = subprocess.run([sys.executable, "-c", FIRST_CALL], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def packing(n, mat):
    import numpy as np

    import engine

    radii = [4e-3, 3e-3, 2e-3]
    width = float(np.sqrt(n * np.pi * np.mean(np.square(radii)) / 0.8))
    return engine.dense_packing(radii, [1, 1, 1], n, width, mat, seed=1, sigma_v=1.2e6,
                                tolerance=1e-2, compaction_friction=0.2)


def time_blocks(scene, mat, steps, threads, blocks=4):
    """Alternating blocks of steps // blocks per thread count; per count the fastest
    block's wall and processor seconds (scaled to `steps`)."""
    import engine

    servo = engine.Servo(1.2e6)
    best = {t: (float("inf"), float("inf")) for t in threads}
    k = steps // blocks
    for _ in range(blocks):
        for t in threads:
            w0, c0 = time.perf_counter(), time.thread_time()
            engine.advance(scene, mat, k, servo=servo, threads=t)
            w, c = time.perf_counter() - w0, time.thread_time() - c0
            best[t] = (min(best[t][0], w * blocks), min(best[t][1], c * blocks))
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 16000, 64000])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--steps-large", type=int, default=5000, help="steps for N > 8000")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--lammps-sizes", type=int, nargs="+", default=None,
                    help="run LAMMPS at these sizes only (default: all)")
    args = ap.parse_args()

    import lammps_side

    lmp = lammps_side.available() and not args.no_lammps
    print(f"processor: {processor()}")
    with tempfile.TemporaryDirectory() as cache:
        imp, cold = first_call(cache)
        _, warm = first_call(cache)
    print(f"first call: compile {cold:.1f} s with an empty numba cache, "
          f"{warm:.2f} s from the cache (import {imp:.2f} s)")

    import copy

    import numba

    import engine

    mat = engine.Material(kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=5.0)
    print(f"numba {numba.__version__}; LAMMPS: "
          f"{lammps_side.version() if lmp else 'not run (lmp not installed or --no-lammps)'}")
    cols = [f"{'N':>6} {'steps':>6} {'z':>5} {'reb':>4}", f"{'1 thr ns':>9} {'cpu ns':>7}"]
    cols += [f"{f'{t} thr ns':>9} {'x':>5}" for t in args.threads if t != 1]
    if lmp:
        cols += [f"{'LAMMPS cpu ns':>13} {'ratio':>6} {'z':>5} {'sigma_yy':>8}"]
    print(" ".join(cols) + f" {'prep s':>7}", flush=True)
    for n in args.sizes:
        t0 = time.perf_counter()
        scene = packing(n, mat)
        prep = time.perf_counter() - t0
        engine.advance(scene, mat, 200, servo=engine.Servo(1.2e6))  # warm the caches
        start = copy.deepcopy(scene)
        steps = args.steps if n <= 8000 else args.steps_large
        rebuilds0 = int(scene._contacts.counters[2])
        best = time_blocks(scene, mat, steps, sorted(set([1] + args.threads)))
        c = engine.contacts(scene, mat)
        z = 2.0 * len(c["i"]) / n
        rebuilds = int(scene._contacts.counters[2]) - rebuilds0
        per = 1e9 / (n * steps)
        row = [f"{n:>6} {steps:>6} {z:>5.2f} {rebuilds:>4}",
               f"{best[1][0] * per:>9.1f} {best[1][1] * per:>7.1f}"]
        row += [f"{best[t][0] * per:>9.1f} {best[1][0] / best[t][0]:>5.2f}"
                for t in args.threads if t != 1]
        if lmp and (args.lammps_sizes is None or n in args.lammps_sizes):
            skin = 0.2 * float(start.r.min())
            res = lammps_side.run(start, mat, engine.safe_dt(start, mat), skin, steps)
            row += [f"{res['cpu_ns']:>13.1f} {res['cpu_ns'] / (best[1][1] * per):>6.2f} "
                    f"{res['coordination']:>5.2f} {res['sigma_yy'] / 1e6:>8.3f}"]
        elif lmp:
            row += [f"{'-':>13} {'-':>6} {'-':>5} {'-':>8}"]
        print(" ".join(row) + f" {prep:>7.1f}", flush=True)
    print("z: contacts per particle at the end; reb: list rebuilds in the timed steps; "
          "x: speed-up over 1 thread (wall); ratio: LAMMPS/wetdem processor time per "
          "particle-step; sigma_yy [MPa]: LAMMPS's pair stress at the end (the engine's "
          "servo holds 1.2 MPa on the platen)")


if __name__ == "__main__":
    main()
