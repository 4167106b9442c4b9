"""How honest a run's progress is: record the progress tracker's inputs, replay them.

    python bench/progress_replay.py record SPEC OUT.pkl
    python bench/progress_replay.py replay SPEC OUT.pkl [--tracker path/to/progress.py ...]

`record` runs SPEC once (the engine on PYTHONPATH), keeping every stage report the
tracker hears (steps, particles, message, wall time) and the particle-steps actually
done at each, counted at every call of `advance`. `replay` feeds those reports, at their
recorded times, through each tracker given (default: this checkout's
engine/protocol/progress.py) and prints: the share of the wall time and of the work left
once the fraction first reads 99 %, the fraction at half the particle-steps, the largest
gap between the fraction and the work done, the largest ETA growth from one report to
the next, and the longest time the fraction moved less than 0.5 %. One long breakage run
recorded compares estimates in seconds (docs/results.md, Progress and ETA).
"""

import argparse
import importlib.util
import pickle
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def record(spec, out):
    import engine
    import engine.physics.equilibrium as equilibrium_mod
    import engine.physics.specimen as specimen_mod
    import engine.protocol.progress as progress_mod
    import engine.protocol.stages as stages_mod

    done = [0.0]
    real = stages_mod.advance

    def advance(scene, material, k, *a, **kw):
        done[0] += float(k) * scene.n
        return real(scene, material, k, *a, **kw)

    for mod in (stages_mod, specimen_mod, equilibrium_mod):
        mod.advance = advance
    log, t0 = [], time.perf_counter()
    heard = progress_mod.Tracker.update_from_stage

    def listen(self, *args):
        log.append((time.perf_counter() - t0, done[0], args))
        return heard(self, *args)

    progress_mod.Tracker.update_from_stage = listen
    engine.run(spec, Path(out).with_suffix(".h5"), progress=lambda *a: None)
    wall = time.perf_counter() - t0
    with open(out, "wb") as f:
        pickle.dump({"log": log, "wall": wall, "work": done[0]}, f)
    print(f"{wall:.1f} s, {done[0]:.3g} particle-steps, {len(log)} reports -> {out}")


def _tracker_module(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def replay(spec_path, rec, path, name):
    from engine.io.spec import load_spec
    from engine.protocol.stages import plan

    mod = _tracker_module(path, name)
    clock, work, out = [0.0], [0.0], []
    mod.time.perf_counter = lambda: clock[0]

    def heard(fraction, phase, message):
        out.append((clock[0], work[0], fraction, mod.split_eta(message)[1]))

    spec = load_spec(spec_path)
    stages = plan(spec)
    tracker = mod.Tracker(spec, stages, list(range(len(stages))), heard)
    for t, w, args in rec["log"]:
        clock[0], work[0] = t, w
        tracker.update_from_stage(*args)
    clock[0], work[0] = rec["wall"], rec["work"]
    tracker.done("done")
    return out


def stats(out, wall, work):
    high = next((r for r in out if r[2] >= 0.99), out[-1])
    half = next(r[2] for r in out if r[1] >= 0.5 * work)
    gap = max(abs(f - w / work) for _, w, f, _ in out)
    etas = [e for *_, e in out if e is not None]
    jump = max((b / max(a, 1.0) for a, b in zip(etas, etas[1:])), default=0.0)
    hold, since, level = 0.0, out[0][0], out[0][2]
    for t, _, f, _ in out:
        if f - level > 0.005:
            since, level = t, f
        hold = max(hold, t - since)
    return (f"at >= 99 %: {100 * (wall - high[0]) / wall:.1f} % of the wall time, "
            f"{100 * (work - high[1]) / work:.1f} % of the work; at half the work "
            f"{100 * half:.0f} %; largest gap {100 * gap:.0f} points; ETA grew at most "
            f"x{jump:.1f}; longest hold {hold:.0f} s of {wall:.0f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("spec")
    r.add_argument("out")
    p = sub.add_parser("replay")
    p.add_argument("spec")
    p.add_argument("recording")
    p.add_argument("--tracker", action="append",
                   help="a progress.py to replay through (repeatable)")
    args = ap.parse_args(argv)
    if args.cmd == "record":
        record(args.spec, args.out)
        return
    with open(args.recording, "rb") as f:
        rec = pickle.load(f)
    for i, path in enumerate(args.tracker or [ROOT / "engine/protocol/progress.py"]):
        out = replay(args.spec, rec, path, f"tracker{i}")
        print(f"{path}: {stats(out, rec['wall'], rec['work'])}")


if __name__ == "__main__":
    sys.exit(main())
