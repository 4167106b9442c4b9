"""Golden regression of the engine core: a small seeded run whose key numbers are stored.

The numbers in engine_core.json were computed by this code (never typed in); a silent
physics change moves them beyond the stored tolerances. Regenerate deliberately with

    python tests/golden/engine_core.py --update
"""

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

import engine  # noqa: E402
from engine.analysis import coordination, void_ratio, wall_stresses  # noqa: E402

GOLDEN = HERE / "engine_core.json"
# granular dynamics is chaotic: tolerances admit last-bit differences between machines
# grown over the run, not a change of physics (measured by perturbing the input, below)
TOLERANCE = {"e": 2e-4, "sigma_h_mpa": 0.02, "k0": 0.02, "coordination": 0.03,
             "height_mm": 1e-4, "mean_abs_ft_n": 0.03}


def compute(perturb=0.0):
    mat = engine.Material(kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=5.0)
    s = engine.dense_packing([4e-3, 3e-3, 2e-3], [1, 1, 1], 150, 0.08, mat, seed=11,
                             sigma_v=2e5, tolerance=1e-2)
    s.x *= 1.0 + perturb
    engine.advance(s, mat, 4000, servo=engine.Servo(6e5))
    sv, sh, k0 = wall_stresses(engine.wall_forces(s, mat), s.width, s.height)
    c = engine.contacts(s, mat)
    w = engine.wall_contacts(s, mat)
    return {
        "e": void_ratio(s.r, s.width, s.height),
        "sigma_h_mpa": sh / 1e6,
        "k0": k0,
        "coordination": coordination(c["i"], c["j"], s.n, w["p"]),
        "height_mm": s.height * 1e3,
        "mean_abs_ft_n": float(np.mean(np.abs(c["ft"]))),
    }


if __name__ == "__main__":
    if "--update" in sys.argv:
        GOLDEN.write_text(json.dumps(compute(), indent=2) + "\n")
        print(GOLDEN.read_text())
    else:
        a, b = compute(), compute(1e-15)
        for k in a:
            print(f"{k:>20} {a[k]:.8g} perturbed {b[k]:.8g} rel {abs(a[k]-b[k])/abs(a[k]):.2e}"
                  f" tol {TOLERANCE[k]:.0e}")
