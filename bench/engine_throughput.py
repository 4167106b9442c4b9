"""Engine throughput: ns per particle-step while a servo holds σv = 1.2 MPa.

Dense packings of N = 1,000, 4,000 and 16,000 disks (radii 2, 3, 4 mm in equal numbers,
μ = 0.5, the paper's kn, kt, ρ and damping) in a square box, compacted at μ = 0.2 (which
gives the 3.3–3.6 contacts per particle of the reference packing; at μ = 0.5 throughout
it would be ~3.1) and servo-compressed to 1.2 MPa, then timed at μ = 0.5 while the servo
holds 1.2 MPa: 20,000 steps (5,000 for 16,000) on one thread, in four equal blocks
(the total is reported, and the fastest block to show the machine's noise). The first-call cost is
measured separately, in a fresh process: with an empty numba cache (a real compile) and
with the cache filled (a load).

    python bench/engine_throughput.py [--sizes 1000 4000 16000] [--steps 20000]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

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


def first_call(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=ROOT)
    out = subprocess.run([sys.executable, "-c", FIRST_CALL], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 16000])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--steps-large", type=int, default=5000,
                    help="steps for N > 8000")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as cache:
        imp, cold = first_call(cache)
        _, warm = first_call(cache)
    print(f"first call: compile {cold:.1f} s with an empty numba cache, "
          f"{warm:.2f} s from the cache (import {imp:.2f} s)")

    import numpy as np

    import engine

    mat = engine.Material(kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=5.0)
    radii = [4e-3, 3e-3, 2e-3]
    mean_area = np.pi * np.mean(np.square(radii))
    print(f"{'N':>6} {'steps':>6} {'seconds':>8} {'ns/particle-step':>17} "
          f"{'(best block)':>12} {'contacts/particle':>18} {'rebuilds':>8} "
          f"{'sigma_v MPa':>11} {'prep s':>7}")
    for n in args.sizes:
        width = float(np.sqrt(n * mean_area / 0.8))
        t0 = time.perf_counter()
        scene = engine.dense_packing(radii, [1, 1, 1], n, width, mat, seed=1,
                                     sigma_v=1.2e6, tolerance=1e-2,
                                     compaction_friction=0.2)
        prep = time.perf_counter() - t0
        servo = engine.Servo(1.2e6)
        engine.advance(scene, mat, 200, servo=servo)  # warm the caches
        steps = args.steps if n <= 8000 else args.steps_large
        rebuilds0 = int(scene._contacts.counters[2])
        blocks = []
        for _ in range(4):
            t0 = time.perf_counter()
            engine.advance(scene, mat, steps // 4, servo=servo)
            blocks.append(time.perf_counter() - t0)
        sec = sum(blocks)
        best = min(blocks) * 4
        c = engine.contacts(scene, mat)
        zc = 2.0 * len(c["i"]) / n
        rebuilds = int(scene._contacts.counters[2]) - rebuilds0
        print(f"{n:>6} {steps:>6} {sec:>8.3f} {sec / (n * steps) * 1e9:>17.1f} "
              f"{best / (n * steps) * 1e9:>12.1f} {zc:>18.2f} {rebuilds:>8} {engine.sigma_v(scene, mat) / 1e6:>11.3f} "
              f"{prep:>7.1f}", flush=True)


if __name__ == "__main__":
    main()
