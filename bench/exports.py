"""Snapshots, exports and movies of the breakage example: what they cost.

    python bench/exports.py [--every 10] [--out DIR] [--frame docs/img/breakage_movie.png]
    python bench/exports.py --results RUN.h5 [--group wet_0.400MPa] [--json F] [--movie-only]

Runs examples/paper_breakage.toml twice, without snapshots and with
`[output] snapshot_every_checks = EVERY` (stages ["wet"]), and prints: both wall times
and the overhead (also the time spent recording, measured inside the run, which the
machine's load disturbs less), the number and size of the snapshots and of the results
files; then the time to export the largest wetting stress for ParaView and OVITO, and to
render its movie (MP4, force chains). With --results, only the exports (every format)
and the movie of an existing results file, timed in frames per second (the engine
imported is the one on PYTHONPATH, so the same bench times another checkout). With --frame, one frame of that movie late in the
collapse (snapshot 30) is saved as a PNG (the README shows it).
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.append(str(ROOT))   # PYTHONPATH first: the bench can time another checkout


def mib(n):
    return n / 2**20


def tree_size(path):
    return sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--spec", default=str(ROOT / "examples" / "paper_breakage.toml"),
                    help="another breakage spec (for a quick trial)")
    ap.add_argument("--out", default=str(ROOT / "bench-out" / "exports"))
    ap.add_argument("--frame", default=None, help="save one movie frame here (PNG)")
    ap.add_argument("--json", default=None, help="also write the figures as JSON here")
    ap.add_argument("--no-baseline", action="store_true",
                    help="skip the run without snapshots (the overhead is then the time "
                         "spent recording only)")
    ap.add_argument("--no-movie", action="store_true", help="skip the exports and the movie")
    ap.add_argument("--results", default=None,
                    help="an existing results file with snapshots: time only its exports "
                         "and movie")
    ap.add_argument("--movie-only", action="store_true",
                    help="with --results: time the movie only, not the exports")
    ap.add_argument("--group", default=None, help="with --results: the snapshot group "
                                                  "(default the largest wetting stress)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.results:
        from engine.io import snapshots

        groups = snapshots.groups(args.results)
        if args.group:
            groups = {args.group: groups[args.group]}
        figures = _exports_and_movie(Path(args.results), groups, out, args.frame,
                                     exports=not args.movie_only)
        if args.json:
            Path(args.json).write_text(json.dumps(figures, indent=1))
        return 0

    import engine
    from engine.io import snapshots
    from engine.io.spec import load_spec

    base = load_spec(Path(args.spec)).model_dump()
    with_snaps = {**base, "output": {"snapshot_every_checks": args.every,
                                     "snapshot_stages": ["wet"]}}

    # time spent recording, inside the run: the snapshot writes and the final copy
    spent = {"record": 0.0, "copy": 0.0}
    at_check, copy_into = snapshots.at_check, snapshots.copy_into

    def timed_at_check(*a, **kw):
        t = time.perf_counter()
        try:
            return at_check(*a, **kw)
        finally:
            spent["record"] += time.perf_counter() - t

    def timed_copy_into(ctx):
        extend = copy_into(ctx)

        def run(f):
            t = time.perf_counter()
            extend(f)
            spent["copy"] += time.perf_counter() - t
        return run

    snapshots.at_check, snapshots.copy_into = timed_at_check, timed_copy_into
    runs = {}
    todo = [("with", with_snaps)] if args.no_baseline else [("without", base),
                                                             ("with", with_snaps)]
    for name, spec in todo:
        path = out / f"breakage_{name}.h5"
        print(f"running the breakage example {name} snapshots …", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        summary = engine.run(spec, path)
        runs[name] = {"wall_s": time.perf_counter() - t0, "path": path,
                      "run_s": summary["timing"]["wall_seconds"],
                      "bytes": path.stat().st_size}
    snapshots.at_check, snapshots.copy_into = at_check, copy_into

    groups = snapshots.groups(runs["with"]["path"])
    snap_bytes = _stored_bytes(runs["with"]["path"])
    n_snap = sum(groups.values())
    s = runs["with"]
    rec = spent["record"] + spent["copy"]
    figures = {"every_checks": args.every, "wall_with_s": round(s["wall_s"], 1),
               "recording_s": round(rec, 1),
               "recording_percent_of_run": round(100 * rec / s["wall_s"], 1),
               "snapshots": groups, "snapshots_total": n_snap,
               "results_with_mib": round(mib(s["bytes"]), 1),
               "snapshots_mib": round(mib(snap_bytes), 1),
               "kib_per_snapshot": round(snap_bytes / max(n_snap, 1) / 1024, 1)}
    print(f"breakage example, snapshot_every_checks = {args.every} (stages: wet)")
    if "without" in runs:
        w = runs["without"]
        figures.update(wall_without_s=round(w["wall_s"], 1),
                       overhead_percent=round(100 * (s["wall_s"] - w["wall_s"]) / w["wall_s"],
                                              1),
                       results_without_mib=round(mib(w["bytes"]), 1))
        print(f"  run without snapshots      {w['wall_s']:8.1f} s   results "
              f"{mib(w['bytes']):7.1f} MiB")
    print(f"  run with snapshots         {s['wall_s']:8.1f} s   results "
          f"{mib(s['bytes']):7.1f} MiB" + (f"   overhead {figures['overhead_percent']:+.1f} %"
                                          if "without" in runs else ""))
    print(f"  time spent recording       {rec:8.1f} s   "
          f"({figures['recording_percent_of_run']:.1f} % of the run)")
    print(f"  snapshots                  {n_snap:8d}     {mib(snap_bytes):7.1f} MiB "
          f"({figures['kib_per_snapshot']:.0f} KiB each): "
          + ", ".join(f"{g} {n}" for g, n in groups.items()))
    if not args.no_movie:
        figures.update(_exports_and_movie(runs["with"]["path"], groups, out, args.frame))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


def _stored_bytes(path):
    """Bytes of the datasets under /snapshots."""
    import h5py

    total = [0]

    def visit(_, obj):
        if isinstance(obj, h5py.Dataset):
            total[0] += obj.id.get_storage_size()

    with h5py.File(path, "r") as f:
        f["snapshots"].visititems(visit)
    return total[0]


def _exports_and_movie(path, groups, out, frame_png, exports=True):
    import shutil

    from engine.viz import export, movie

    top = sorted(groups, key=lambda g: float(g[4:-3]) if g.startswith("wet_") else -1)[-1]
    fig = {"export_group": top, "frames": groups[top]}
    for fmt in export.FORMATS if exports else ():
        target = out / fmt
        shutil.rmtree(target, ignore_errors=True)
        t0 = time.perf_counter()
        written = export.export(path, target, fmt, only=[top])
        dt = time.perf_counter() - t0
        fig[f"export_{fmt}_s"] = round(dt, 2)
        fig[f"export_{fmt}_files"] = len(written)
        fig[f"export_{fmt}_mib"] = round(mib(tree_size(target)), 1)
        print(f"  export {top} {fmt:<12} {dt:8.1f} s   {fig[f'export_{fmt}_mib']:7.1f} MiB "
              f"in {len(written)} files")
    import resource

    mp4 = out / f"{top}.mp4"
    # wall time, and CPU time (of this process, and of ffmpeg): the machine's load
    # stretches the first much more than the second
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0, c0 = time.perf_counter(), time.process_time()
    frames = movie.render(path, mp4, top, force_chains=True)
    t_movie, c_movie = time.perf_counter() - t0, time.process_time() - c0
    kids2 = resource.getrusage(resource.RUSAGE_CHILDREN)
    c_ffmpeg = (kids2.ru_utime + kids2.ru_stime) - (kids.ru_utime + kids.ru_stime)
    if frame_png:
        # snapshot 30: early in the collapse (the first breakage round at 1.2 MPa)
        Path(frame_png).parent.mkdir(parents=True, exist_ok=True)
        movie.still(path, frame_png, top, min(30, frames - 1), force_chains=True)
    fig.update({"movie_frames": frames, "movie_s": round(t_movie, 1),
                "movie_s_per_frame": round(t_movie / frames, 4),
                "movie_fps": round(frames / t_movie, 1),
                "movie_cpu_s": round(c_movie, 1), "movie_ffmpeg_cpu_s": round(c_ffmpeg, 1),
                "movie_fps_cpu": round(frames / c_movie, 1),
                "load_average": round(os.getloadavg()[0], 1),
                "movie_mib": round(mib(mp4.stat().st_size), 2)})
    print(f"  movie {top} (mp4, force chains) {frames} frames in {t_movie:.1f} s "
          f"({fig['movie_fps']:.1f} frames/s, {fig['movie_s_per_frame']:.3f} s/frame), "
          f"{fig['movie_mib']:.2f} MiB")
    print(f"    CPU: rendering {c_movie:.1f} s ({fig['movie_fps_cpu']:.1f} frames per CPU "
          f"second), ffmpeg {c_ffmpeg:.1f} s; load average {fig['load_average']}")
    return fig


if __name__ == "__main__":
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    sys.exit(main())
