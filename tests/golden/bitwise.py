"""Bitwise fingerprints of seeded runs: SHA-256 of their final arrays.

bitwise.json holds the digests computed by the engine before its kernels were rewritten
for speed and threads; any change of the arithmetic or of the order of a sum moves them.
Each run can take a thread count, so the same digests check threads = 1 and 2.

    python tests/golden/bitwise.py [--update] [--threads N]
"""

import copy
import functools
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))
sys.path.insert(0, str(HERE.parent))

import engine  # noqa: E402
from engine.physics.scene import ContactState  # noqa: E402

GOLDEN = HERE / "bitwise.json"
SCENE = ("x", "y", "r", "vx", "vy", "omega", "fx", "fy", "torque")
MAT = dict(kn=3e8, kt=1e8, density=2.7e6, damping=5.0)


def digest(scene, material, rolling=False):
    """SHA-256 of the scene's arrays, its active contact table, wall loads and energy
    (and, if `rolling`, the rolling moments)."""
    h = hashlib.sha256()
    for name in SCENE:
        h.update(np.ascontiguousarray(getattr(scene, name), np.float64).tobytes())
    h.update(np.array(scene.box_array()).tobytes())
    st = scene._contacts
    n = int(st.counters[0])
    for a in (st.pair_i[:n], st.pair_j[:n], st.row_start):
        h.update(a.astype(np.int64).tobytes())
    h.update(st.pair_ft[:n].tobytes())
    h.update(np.ascontiguousarray(st.wall_ft).tobytes())
    h.update(st.wall_fn.tobytes())
    h.update(st.wall_nc.astype(np.int64).tobytes())
    h.update(st.energy.tobytes())
    if rolling:
        h.update(st.pair_mr[:n].tobytes())
        h.update(np.ascontiguousarray(st.wall_mr).tobytes())
    c = engine.contacts(scene, material)
    for k in ("i", "j", "fn", "ft", "nx", "ny"):
        h.update(np.asarray(c[k]).tobytes())
    h.update(json.dumps(engine.energy(scene, material), sort_keys=True).encode())
    return h.hexdigest()


def _advance(scene, mat, steps, threads, **kw):
    if threads is None:
        return engine.advance(scene, mat, steps, **kw)
    return engine.advance(scene, mat, steps, threads=threads, **kw)


@functools.lru_cache(maxsize=None)
def _packing(n, width, seed, sigma_v, compaction_friction):
    mat = engine.Material(friction=0.5, **MAT)
    return engine.dense_packing([4e-3, 3e-3, 2e-3], [1, 1, 1], n, width, mat, seed=seed,
                                sigma_v=sigma_v, tolerance=1e-2,
                                compaction_friction=compaction_friction)


def packing(*args):
    """A seeded dense packing (built once per process, handed out as a copy)."""
    return copy.deepcopy(_packing(*args))


def core(threads=None):
    """The golden run of engine_core.py, with energy tracking."""
    mat = engine.Material(friction=0.5, **MAT)
    s = packing(150, 0.08, 11, 2e5, None)
    _advance(s, mat, 4000, threads, servo=engine.Servo(6e5), track_energy=True)
    return digest(s, mat)


def dense(threads=None):
    """1,500 disks at 1.2 MPa, shaken, then held by the servo."""
    mat = engine.Material(friction=0.5, **MAT)
    s = packing(1500, 0.25, 7, 1.2e6, 0.2)
    s.vx += 0.05 * np.sin(s.y * 300.0)
    _advance(s, mat, 3000, threads, servo=engine.Servo(1.2e6), track_energy=True)
    return digest(s, mat)


def rolling(threads=None):
    """The dense packing of dense() with rolling resistance (μr = 0.2), its disks set
    spinning, held by the servo; forced rebuilds carry the rolling moments over. Its
    digest was recorded by the one-thread engine before the parallel step had rolling
    resistance."""
    mat = engine.Material(friction=0.5, rolling_friction=0.2, **MAT)
    s = packing(1500, 0.25, 7, 1.2e6, 0.2)
    s.omega[:] = 50.0 * np.sin(np.arange(s.n))
    _advance(s, mat, 2000, threads, servo=engine.Servo(1.2e6), track_energy=True,
             rebuild_every=250)
    return digest(s, mat, rolling=True)


def free_fall(threads=None):
    """Overlapping polydisperse disks without walls under gravity; forced rebuilds."""
    from conftest import random_disks

    mat = engine.Material(friction=0.3, wall_friction=0.2, **MAT)
    x, y, r = random_disks(300, 5, width=0.12, rmin=5e-4, rmax=4e-3, overlap=0.05)
    s = engine.Scene(x, y, r, vx=np.cos(7 * y), vy=np.sin(5 * x), omega=np.cos(9 * x))
    _advance(s, mat, 1500, threads, rebuild_every=37)
    return digest(s, mat)


def overflow(threads=None):
    """A loose box compressed hard, from a contact table just big enough at the start,
    so that rebuilds during the run overflow and grow it."""
    from conftest import random_disks

    mat = engine.Material(friction=0.4, wall_friction=0.3, **MAT)
    x, y, r = random_disks(250, 9, width=0.1, rmin=1e-3, rmax=3e-3)
    s = engine.Scene(x, y, r, box=(0.0, 0.1, 0.0, 0.1))
    s.skin = 5e-4
    engine.contacts(s, mat)
    st = s._contacts
    n = int(st.counters[0])
    small = ContactState(s.n, st.skin)
    for name in ("pair_i", "pair_j", "pair_ft"):
        setattr(small, name, getattr(st, name)[: n + 1].copy())
    small._alloc_tmp(n + 1)
    for name in ("row_start", "wc_p", "wc_w", "wall_ft", "x_build", "y_build", "r_build",
                 "box_build", "wall_fn", "wall_nc", "counters", "energy"):
        setattr(small, name, getattr(st, name).copy())
    small.built = True
    s._contacts = small
    _advance(s, mat, 4000, threads, servo=engine.Servo(4e6, max_speed=0.5))
    return digest(s, mat)


# summary keys added after bitwise.json was computed (they add numbers, change none)
ADDED_WETTING_KEYS = ("k0_lw_before", "k0_lw_after")


def breakage(threads=None):
    """A small breakage run of the protocol (engine.run), its summary and final states."""
    import tempfile

    import h5py

    spec = {
        "specimen": {"radii_mm": [5.0, 4.0, 3.0], "fractions": [1, 1, 1], "count": 30,
                     "width_mm": 45.0, "seed": 2},
        "material": {"friction": 0.286, "breakage": {"ref_strength_mpa": 10.0}},
        "protocol": {"wet_at_mpa": [0.6], "ramp_increment_mpa": 0.2,
                     "wetting": {"kind": "breakage", "ref_strength_mpa": 1.0},
                     "equilibrium": {"tolerance": 3e-3}},
    }
    kw = {} if threads is None else {"threads": threads}
    h = hashlib.sha256()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "b.h5"
        summary = engine.run(spec, out, **kw)
        summary.pop("timing")
        for wet in summary["wetting"]:  # keys added since the digests: new numbers only
            for key in ADDED_WETTING_KEYS:
                wet.pop(key, None)
        h.update(json.dumps(summary, sort_keys=True).encode())
        with h5py.File(out, "r") as f:
            for label in sorted(f["states"]):
                g = f["states"][label]
                for name in ("x", "y", "r", "vx", "vy", "omega"):
                    h.update(np.asarray(g[name][()], np.float64).tobytes())
                h.update(np.asarray(g["contacts"]["ft"][()]).tobytes())
    return h.hexdigest()


RUNS = {"core": core, "dense": dense, "free_fall": free_fall, "overflow": overflow,
        "breakage": breakage, "rolling": rolling}


def compute(threads=None, names=None):
    return {name: RUNS[name](threads) for name in (names or RUNS)}


if __name__ == "__main__":
    threads = int(sys.argv[sys.argv.index("--threads") + 1]) if "--threads" in sys.argv \
        else None
    now = compute(threads)
    if "--update" in sys.argv:
        GOLDEN.write_text(json.dumps(now, indent=1) + "\n")
    stored = json.loads(GOLDEN.read_text())
    for k, v in now.items():
        print(f"{k:>10} {v} {'same' if stored.get(k) == v else 'DIFFERENT'}")
