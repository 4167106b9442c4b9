"""Does the disks' order in memory set the step's cost at 16k–64k disks? The packing of
bench/engine_throughput.py run as built and renumbered; and the per-phase profile of
the one-thread step.

The engine keeps its numbering (another one would move the bitwise digests); this bench
renumbers copies of the packing before they run: `none` keeps the order dense_packing
leaves (its spatial_sort: cells of 2·mean r, rows bottom to top), `random` scatters the
disks, `cell` sorts them by the neighbour grid's cells (2·r_max + skin, the order
build_verlet visits them, ascending index within a cell), `morton` by a Morton key of
those cells. The copies start from the same state with the shear history dropped, so
they differ only in their numbering; their blocks of steps alternate (one thread, the
servo at 1.2 MPa), and each gets the fastest block's processor time per particle-step
(time the process was not running is not counted), its rebuilds, its contacts per disk
and the median and 90th percentile of a contact's |i − j|.

--profile times each phase of the step alone on the packing as built (its kernels called
on the step's own arrays, copies where a kernel writes state), rounds interleaved,
fastest round, processor time per particle and call.

    python bench/spatial_order.py [--sizes 4000 16000 64000] [--steps 5000]
        [--blocks 5] [--orders random cell morton] [--profile] [--rounds 7]
"""

import argparse
import copy
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import engine  # noqa: E402
from engine_throughput import packing, processor  # noqa: E402


def cells(scene):
    """Each disk's cell (cx, cy) on the grid build_verlet uses (neighbors.grid_for)."""
    skin = scene.skin if scene.skin is not None else 0.2 * float(scene.r.min())
    cell = 2.0 * float(scene.r.max()) + skin
    cx = ((scene.x - scene.x.min()) / cell).astype(np.int64)
    cy = ((scene.y - scene.y.min()) / cell).astype(np.int64)
    return cx, cy


def morton(cx, cy):
    """The cells' Morton (Z-order) key: the bits of cx and cy interleaved."""
    key = np.zeros(cx.shape, np.int64)
    for b in range(21):
        key |= ((cx >> b) & 1) << (2 * b)
        key |= ((cy >> b) & 1) << (2 * b + 1)
    return key


def order(scene, how):
    """A permutation of the disks: `none` (as stored: dense_packing's spatial_sort),
    `random`, `cell` or `morton`."""
    if how == "none":
        return np.arange(scene.n)
    if how == "random":
        return np.random.default_rng(0).permutation(scene.n)
    cx, cy = cells(scene)
    if how == "cell":
        return np.lexsort((np.arange(scene.n), cx, cy))
    return np.lexsort((np.arange(scene.n), morton(cx, cy)))


def renumbered(scene, perm):
    """A new scene of the disks in the order perm, velocities kept, no history."""
    s = engine.Scene(scene.x[perm], scene.y[perm], scene.r[perm], vx=scene.vx[perm],
                     vy=scene.vy[perm], omega=scene.omega[perm], box=tuple(scene.box))
    s.skin = scene.skin
    return s


def neighbour_span(scene, mat):
    """The median and 90th percentile of |i − j| over the contact list."""
    c = engine.contacts(scene, mat)
    d = np.abs(np.asarray(c["j"], np.int64) - np.asarray(c["i"], np.int64))
    return int(np.median(d)), int(np.percentile(d, 90))


_packings = {}


def packed(n, mat):
    """The bench's packing of n disks after 200 steps at 1.2 MPa (built once, copied)."""
    if n not in _packings:
        s = packing(n, mat)
        engine.advance(s, mat, 200, servo=engine.Servo(1.2e6))
        _packings[n] = s
    return copy.deepcopy(_packings[n])


def compare(n, mat, steps, blocks, orders):
    base = packed(n, mat)
    servo = engine.Servo(1.2e6)
    runs = {}
    for how in ["none"] + orders:
        s = renumbered(base, order(base, how))
        engine.advance(s, mat, 200, servo=servo)  # the list, the history, the caches
        runs[how] = [s, float("inf"), int(s._contacts.counters[2])]
    k = steps // blocks
    for _ in range(blocks):
        for how, run in runs.items():
            c0 = time.thread_time()
            engine.advance(run[0], mat, k, servo=servo)
            run[1] = min(run[1], time.thread_time() - c0)
    out = {}
    for how, (s, best, reb0) in runs.items():
        med, p90 = neighbour_span(s, mat)
        out[how] = (best * 1e9 / (n * k), int(s._contacts.counters[2]) - reb0,
                    2.0 * len(engine.contacts(s, mat)["i"]) / n,
                    med, p90)
    return out


def profile(n, mat, rounds):
    """Per-phase processor time [ns per particle and call] of the one-thread step."""
    from engine.physics.dynamics import masses
    from engine.physics.kernels import neighbors as nb
    from engine.physics.kernels.forces import disk_disk_forces, disk_wall_forces
    from engine.physics.kernels.integrate import damping_work, integrate
    from engine.physics.kernels.stepper import servo_velocity

    s = packed(n, mat)
    st = s._contacts
    dt = engine.safe_dt(s, mat)
    mass, inertia = masses(s.r, mat)
    im, ii = 1.0 / mass, 1.0 / inertia
    box = s.box_array()
    n_pairs = int(st.counters[0])
    ft = st.pair_ft.copy()
    mr = st.pair_mr.copy()
    wft = st.wall_ft.copy()
    wmr = st.wall_mr.copy()
    f = [s.fx.copy(), s.fy.copy(), s.torque.copy()]
    sx = [a.copy() for a in (s.x, s.y, s.vx, s.vy, s.omega)]
    fn, nc = np.zeros(4), np.zeros(4, np.int64)
    row, pi, pj = st.row_tmp.copy(), st.pi_tmp.copy(), st.pj_tmp.copy()
    wcp, wcw, ft2 = st.wc_p.copy(), st.wc_w.copy(), st.ft_tmp.copy()
    g = -mat.gravity
    phases = {
        "disk-disk forces": (20, lambda: disk_disk_forces(
            s.x, s.y, s.vx, s.vy, s.omega, s.r, st.row_start, st.pair_j, ft, mr, mat.kn,
            mat.kt, mat.friction, 0.0, dt, *f)),
        "integration": (20, lambda: integrate(*sx, *f, im, ii, 0.0, g, mat.damping, dt)),
        "displacement check": (20, lambda: nb.max_displacement(s.x, s.y, st.x_build,
                                                                st.y_build)),
        "disk-wall forces": (20, lambda: disk_wall_forces(
            s.x, s.y, s.vx, s.vy, s.omega, s.r, st.wc_p, st.wc_w, st.counters[1], wft, wmr,
            box, mat.kn, mat.kt, mat.wall_friction, mat.platen, 0.0, dt, *f, fn, nc)),
        "servo": (20, lambda: servo_velocity(1.0, 10, 1.2, mat.kn, dt, 0.5, 1.0)),
        "damping work": (20, lambda: damping_work(s.vx, s.vy, s.omega, *f, mass, inertia,
                                                  im, ii, 0.0, g, mat.damping, dt)),
        "rebuild: binning + Verlet list": (3, lambda: nb.build_verlet(
            s.x, s.y, s.r, st.skin, row, pi, pj)),
        "rebuild: wall candidates": (3, lambda: nb.build_wall_candidates(
            s.x, s.y, s.r, st.skin, box, wcp, wcw)),
        "rebuild: history merge": (3, lambda: nb.carry_history(
            st.row_start, st.pair_j, st.pair_ft, row, pj, ft2)),
    }
    step = copy.deepcopy(s)
    servo = engine.Servo(1.2e6)
    best = {name: float("inf") for name in list(phases) + ["whole step"]}
    for name, (reps, fn_) in phases.items():
        fn_()  # compiled before the rounds
    for _ in range(rounds):
        for name, (reps, fn_) in phases.items():
            c0 = time.thread_time()
            for _ in range(reps):
                fn_()
            best[name] = min(best[name], (time.thread_time() - c0) / reps)
        c0 = time.thread_time()
        engine.advance(step, mat, 200, servo=servo)
        best["whole step"] = min(best["whole step"], (time.thread_time() - c0) / 200)
    return {k: v * 1e9 / n for k, v in best.items()}, n_pairs / n


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[4000, 16000, 64000])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--orders", nargs="+", default=["random", "cell", "morton"],
                    choices=["random", "cell", "morton"])
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--no-compare", action="store_true")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    mat = engine.Material(kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=5.0)
    print(f"processor: {processor()}", flush=True)
    if not args.no_compare:
        print(f"{'N':>6} {'order':>7} {'cpu ns':>7} {'reb':>4} {'z':>5} "
              f"{'|i-j| median':>13} {'p90':>6}", flush=True)
        for n in args.sizes:
            for how, (ns, reb, z, med, p90) in compare(n, mat, args.steps, args.blocks,
                                                       args.orders).items():
                print(f"{n:>6} {how:>7} {ns:>7.1f} {reb:>4} {z:>5.2f} {med:>13} {p90:>6}",
                      flush=True)
            print(f"       load: {processor().split('load average ')[1]}", flush=True)
    if args.profile:
        for n in args.sizes:
            res, per = profile(n, mat, args.rounds)
            print(f"profile N = {n} ({per:.2f} listed pairs per disk), ns per particle "
                  f"and call; load {processor().split('load average ')[1]}")
            for name, v in res.items():
                print(f"  {name:<32} {v:8.2f}", flush=True)


if __name__ == "__main__":
    main()
