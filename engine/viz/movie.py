"""Movies of a run's snapshots (`[output]`): one frame per snapshot of a group, drawn
with matplotlib and encoded by its animation writers — FFMpegWriter (ffmpeg, libx264)
for .mp4, PillowWriter for .gif.

Each frame shows the disks to scale in the oedometer box, coloured by `color_by`
(size = diameter [mm], speed = |v| [mm/s], omega [rad/s]), optionally the force chains
(normal forces as lines between centres, width ∝ Fn), and in the corner σv, e, the
particle count, the breakage round and the simulated time. The colour scale and the
axes are fixed over the movie, so frames compare.

    python -m engine.viz.movie RESULTS.h5 --stage wet --sigma 1.2 --out collapse.mp4

writes OUT.tmp and renames it when complete (so a reader never sees half a movie).
"""

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from ..io import h5gate, snapshots

COLOR_BY = ("size", "speed", "omega")
FORMATS = (".mp4", ".gif")
WIDTH_PX = 640
DPI = 100


def _extent(path, group):
    """(number of frames, box limits [mm] over the movie, colour range of sizes)."""
    n, xmin, xmax, ymin, ymax = 0, np.inf, -np.inf, np.inf, -np.inf
    rmin, rmax = np.inf, 0.0
    for fr in snapshots.iterate(path, group, fields=("r", "box")):
        n += 1
        b = 1e3 * np.asarray(fr["box"], float)
        xmin, xmax = min(xmin, b[0]), max(xmax, b[1])
        ymin, ymax = min(ymin, b[2]), max(ymax, b[3])
        if len(fr["r"]):
            rmin, rmax = min(rmin, float(fr["r"].min())), max(rmax, float(fr["r"].max()))
    return n, (xmin, xmax, ymin, ymax), (2e3 * rmin, 2e3 * rmax)


def _field(fr, color_by):
    if color_by == "size":
        return 2e3 * np.asarray(fr["r"], float), "diameter [mm]"
    if color_by == "speed":
        return 1e3 * np.hypot(fr["vx"], fr["vy"]), "speed [mm/s]"
    return np.asarray(fr["omega"], float), "ω [rad/s]"


def _figure(limits):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    xmin, xmax, ymin, ymax = limits
    pad = 0.03 * max(xmax - xmin, ymax - ymin)
    aspect = (ymax - ymin + 2 * pad) / (xmax - xmin + 2 * pad)
    # axes 75 % of the width (colour bar beside it); even pixel sizes for yuv420p
    h_px = int(round(WIDTH_PX * 0.72 * aspect / 0.81 / 2)) * 2
    h_px = max(240, min(h_px, 1600))
    fig = Figure(figsize=(WIDTH_PX / DPI, h_px / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.1, 0.07, 0.72, 0.81))
    cax = fig.add_axes((0.86, 0.07, 0.03, 0.81))
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    return fig, ax, cax


def _writer(out, fps):
    from matplotlib import animation

    if out.suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if not animation.FFMpegWriter.isAvailable():
        raise RuntimeError("ffmpeg is needed for .mp4 movies (Debian: apt-get install "
                           "ffmpeg); .gif needs only pillow")
    return animation.FFMpegWriter(fps=fps, codec="libx264",
                                  extra_args=["-pix_fmt", "yuv420p"])


class _Canvas:
    """The figure of a movie and the artists of its current frame (plain data; the
    functions below draw on it)."""

    def __init__(self, path, group, color_by, force_chains):
        from matplotlib.patches import Rectangle

        if color_by not in COLOR_BY:
            raise ValueError(f"color_by must be one of {', '.join(COLOR_BY)}, "
                             f"not {color_by!r}")
        self.n, limits, size_range = _extent(path, group)
        if self.n == 0:
            raise ValueError(f"no snapshots in group {group!r} of {path}")
        self.clim = size_range if color_by == "size" else _clim(path, group, color_by)
        self.color_by, self.force_chains = color_by, force_chains
        self.fig, self.ax, self.cax = _figure(limits)
        self.box = Rectangle((0, 0), 1, 1, fill=False, ec="k", lw=1.2, zorder=4)
        self.ax.add_patch(self.box)
        # σv, e, the particle count (and round, time) in the top left corner
        self.text = self.fig.text(0.015, 0.99, "", va="top", ha="left", fontsize=8,
                                  family="monospace")
        title = group.replace("_", " ").replace("MPa", " MPa")
        self.ax.set_title(f"{title} — {self.n} snapshots", fontsize=9, loc="right")
        self.artists, self.bar = [], None


def _draw(cv, fr):
    """Draw snapshot `fr` on the canvas, replacing the previous frame's disks."""
    from matplotlib.collections import EllipseCollection

    for a in cv.artists:
        a.remove()
    x, y, r = (1e3 * np.asarray(fr[key], float) for key in ("x", "y", "r"))
    values, label = _field(fr, cv.color_by)
    disks = EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy",
                              offsets=np.column_stack([x, y]),
                              offset_transform=cv.ax.transData, cmap="viridis",
                              edgecolors="0.2", linewidths=0.2,
                              alpha=0.6 if cv.force_chains else 1.0)
    disks.set_array(values)
    disks.set_clim(*cv.clim)
    cv.ax.add_collection(disks)
    cv.artists = [disks]
    if cv.force_chains:
        cv.artists += _chains(cv.ax, fr, x, y)
    if cv.bar is None:
        cv.bar = cv.fig.colorbar(disks, cax=cv.cax, label=label)
    b = 1e3 * np.asarray(fr["box"], float)
    cv.box.set_bounds(b[0], b[2], b[1] - b[0], b[3] - b[2])
    cv.text.set_text(f"σv {fr['sigma_v_mpa']:.3f} MPa   e {fr['e']:.4f}\n"
                     f"N {fr['n_particles']} particles   round {fr['round']}\n"
                     f"t {fr['t']:.4f} s   check {fr['check']}")


def render(path, out, group, color_by="size", force_chains=False, fps=12,
           progress=None):
    """Render the snapshots of `group` (e.g. "wet_1.200MPa") of the results file `path`
    into `out` (.mp4 or .gif), one frame per snapshot; returns the number of frames.
    progress(done, total) is called after each frame. Writes out.tmp<suffix>, renamed
    when complete."""
    out = Path(out)
    if out.suffix not in FORMATS:
        raise ValueError(f"the movie must end in {' or '.join(FORMATS)}, not {out.name!r}")
    cv = _Canvas(path, group, color_by, force_chains)
    writer = _writer(out, fps)
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)
    with writer.saving(cv.fig, os.fspath(tmp), DPI):
        for k, fr in enumerate(snapshots.iterate(path, group)):
            _draw(cv, fr)
            writer.grab_frame()
            if progress is not None:
                progress(k + 1, cv.n)
    os.replace(tmp, out)
    return cv.n


def still(path, out_png, group, k, color_by="size", force_chains=False):
    """Frame k of the movie of `group` as a PNG (the same drawing as render)."""
    cv = _Canvas(path, group, color_by, force_chains)
    if not 0 <= k < cv.n:
        raise IndexError(f"group {group!r} has {cv.n} snapshots, no snapshot {k}")
    for j, fr in enumerate(snapshots.iterate(path, group)):
        if j == k:
            _draw(cv, fr)
            break
    cv.fig.savefig(out_png, dpi=DPI)


def _clim(path, group, color_by):
    lo, hi = np.inf, -np.inf
    for fr in snapshots.iterate(path, group, fields=("vx", "vy", "omega", "r")):
        v, _ = _field(fr, color_by)
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    if color_by == "omega":
        m = max(abs(lo), abs(hi), 1e-12)
        return -m, m
    return 0.0, max(hi, 1e-12)


def _chains(ax, fr, x, y):
    from matplotlib.collections import LineCollection

    c = fr["contacts"]
    fn = np.asarray(c["fn"], float)
    if not fn.size:
        return []
    i, j = np.asarray(c["i"], np.int64), np.asarray(c["j"], np.int64)
    segs = np.stack([np.column_stack([x[i], y[i]]), np.column_stack([x[j], y[j]])], axis=1)
    lines = LineCollection(segs, linewidths=0.1 + 1.6 * fn / fn.max(), colors="k",
                           capstyle="round", zorder=3)
    ax.add_collection(lines)
    return [lines]


# ---------------------------------------------------------------- python -m
# engine.viz.movie


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m engine.viz.movie", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", type=Path)
    p.add_argument("--stage", default="wet", choices=("compress", "wet", "reference"))
    p.add_argument("--sigma", type=float, default=None, help="wetting stress [MPa]")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--color-by", default="size", choices=COLOR_BY)
    p.add_argument("--force-chains", action="store_true")
    p.add_argument("--fps", type=int, default=12)
    p.add_argument("--error-file", type=Path, default=None,
                   help="on failure, write the message here (for the service)")
    a = p.parse_args(argv)
    try:
        h5gate.check(a.results)   # the service runs this on files that came over HTTP
        group = snapshots.resolve(a.stage, a.sigma)
        n = render(a.results, a.out, group, a.color_by, a.force_chains, a.fps)
    except Exception as exc:  # report it where the caller looks, then fail
        if a.error_file is not None:
            a.error_file.write_text(f"{type(exc).__name__}: {exc}")
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{n} frames in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
