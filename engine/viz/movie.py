"""Movies of a run's snapshots (`[output]`): one frame per snapshot of a group, drawn
with matplotlib (Agg) on one figure whose artists are updated in place, and encoded as
raw RGBA frames piped to ffmpeg (libx264) for .mp4, or collected by pillow for .gif.

Each frame shows the disks to scale in the oedometer box, coloured by `color_by`
(size = diameter [mm], speed = |v| [mm/s], omega [rad/s]), optionally the force chains
(normal forces as lines between centres, width ∝ Fn), and in the corner σv, e, the
particle count, the breakage round and the simulated time. The colour scale and the
axes are fixed over the movie, so frames compare. The fixed parts (axes, ticks, title,
colour bar) are drawn once; each frame restores them and draws on top (blitting) the
disks (by `engine.viz.disks`, straight into the pixels, as matplotlib would draw them),
the chains and box (Agg) and the text (pillow).

    python -m engine.viz.movie RESULTS.h5 --stage wet --sigma 1.2 --out collapse.mp4

writes OUT.tmp and renames it when complete (so a reader never sees half a movie).
"""

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from ..io import h5gate, snapshots
from . import disks

COLOR_BY = ("size", "speed", "omega")
FORMATS = (".mp4", ".gif")
WIDTH_PX = 640
DPI = 100
DISK_EDGE, DISK_EDGE_PT = "0.2", 0.2     # the disks' outline: colour, width [pt]
_FIELDS = ("x", "y", "r", "vx", "vy", "omega", "contacts")


def _extent(path, group, color_by):
    """(number of frames, box limits [mm] over the movie, colour range), in one pass."""
    n, xmin, xmax, ymin, ymax = 0, np.inf, -np.inf, np.inf, -np.inf
    lo, hi = np.inf, -np.inf
    fields = ("r", "box") if color_by == "size" else ("r", "box", "vx", "vy", "omega")
    for fr in snapshots.iterate(path, group, fields=fields):
        n += 1
        b = 1e3 * np.asarray(fr["box"], float)
        xmin, xmax = min(xmin, b[0]), max(xmax, b[1])
        ymin, ymax = min(ymin, b[2]), max(ymax, b[3])
        v, _ = _field(fr, color_by)
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    if color_by == "size":
        clim = (lo, hi)
    elif color_by == "omega":
        m = max(abs(lo), abs(hi), 1e-12)
        clim = (-m, m)
    else:
        clim = (0.0, max(hi, 1e-12))
    return n, (xmin, xmax, ymin, ymax), clim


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


class _Canvas:
    """The figure of a movie, its fixed background and the artists updated per frame."""

    def __init__(self, path, group, color_by, force_chains):
        from matplotlib.collections import EllipseCollection, PathCollection
        from matplotlib.patches import Rectangle

        if color_by not in COLOR_BY:
            raise ValueError(f"color_by must be one of {', '.join(COLOR_BY)}, "
                             f"not {color_by!r}")
        self.n, limits, self.clim = _extent(path, group, color_by)
        if self.n == 0:
            raise ValueError(f"no snapshots in group {group!r} of {path}")
        self.color_by, self.force_chains = color_by, force_chains
        self.fig, self.ax, self.cax = _figure(limits)
        ax = self.ax
        self.disks = EllipseCollection([], [], [], units="xy", offsets=np.zeros((0, 2)),
                                       offset_transform=ax.transData, cmap="viridis",
                                       edgecolors=DISK_EDGE, linewidths=DISK_EDGE_PT,
                                       alpha=0.6 if force_chains else 1.0, animated=True)
        self.disks.set_array(np.zeros(0))
        self.disks.set_clim(*self.clim)
        ax.add_collection(self.disks)
        self.chains = PathCollection([], facecolors="none", edgecolors="k",
                                     capstyle="round", zorder=3, animated=True,
                                     transform=ax.transData)
        ax.add_collection(self.chains)
        self.box = Rectangle((0, 0), 1, 1, fill=False, ec="k", lw=1.2, zorder=4,
                             animated=True)
        ax.add_patch(self.box)
        # σv, e, the particle count (and round, time) in the top left corner: drawn by
        # pillow with matplotlib's own monospace font (Agg's text costs 10 ms a frame)
        self.font = _font(8 * DPI / 72)
        title = group.replace("_", " ").replace("MPa", " MPa")
        ax.set_title(f"{title} — {self.n} snapshots", fontsize=9, loc="right")
        self.fig.colorbar(self.disks, cax=self.cax, label=_field(
            {"r": np.zeros(0), "vx": np.zeros(0), "vy": np.zeros(0),
             "omega": np.zeros(0)}, color_by)[1])
        self.fig.canvas.draw()      # the fixed parts, once
        self.background = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        self.size = self.fig.canvas.get_width_height()


def _draw(cv, fr):
    """Draw snapshot `fr`: the fixed background, then this frame's artists on top."""
    x, y, r = (1e3 * np.asarray(fr[key], float) for key in ("x", "y", "r"))
    values, _ = _field(fr, cv.color_by)
    d = cv.disks     # the colour bar's mappable; its disks are drawn by viz.disks
    if cv.force_chains:
        paths, widths = _chains(fr, x, y)
        cv.chains.set_paths(paths)
        cv.chains.set_linewidths(widths)
    b = 1e3 * np.asarray(fr["box"], float)
    cv.box.set_bounds(b[0], b[2], b[1] - b[0], b[3] - b[2])
    text = (f"σv {fr['sigma_v_mpa']:.3f} MPa   e {fr['e']:.4f}\n"
            f"N {fr['n_particles']} particles   round {fr['round']}\n"
            f"t {fr['t']:.4f} s   check {fr['check']}")
    canvas = cv.fig.canvas
    canvas.restore_region(cv.background)
    disks.draw(canvas, cv.ax, x, y, r, d.to_rgba(values), DISK_EDGE, DISK_EDGE_PT,
               d.get_alpha() or 1.0)
    if cv.force_chains:
        cv.ax.draw_artist(cv.chains)
    cv.ax.draw_artist(cv.box)
    return _with_text(canvas.buffer_rgba(), text, cv.font)


def _font(px):
    from matplotlib.font_manager import FontProperties, findfont
    from PIL import ImageFont

    return ImageFont.truetype(findfont(FontProperties(family="monospace")), px)


def _with_text(rgba, text, font):
    """The frame's pixels (H×W×4, the canvas' own buffer) with `text` in the top left
    corner (as fig.text at (0.015, 0.99), top-aligned, line spacing 1.2), drawn by
    pillow into the rows the three lines can reach only."""
    from PIL import Image, ImageDraw

    img = np.asarray(rgba)
    h, w = img.shape[:2]
    at = (round(0.015 * w), round(0.01 * h))
    spacing = round(0.2 * font.size)
    ascent, descent = font.getmetrics()
    rows = min(h, at[1] + 3 * (ascent + descent + spacing) + 4)
    top = Image.fromarray(img[:rows])
    ImageDraw.Draw(top).multiline_text(at, text, font=font, fill=(0, 0, 0, 255),
                                       spacing=spacing)
    img[:rows] = np.asarray(top)
    return img


class _Mp4:
    """Raw RGBA frames piped to ffmpeg (libx264, yuv420p)."""

    def __init__(self, out, size, fps):
        ffmpeg = shutil.which("ffmpeg")
        if ffmpeg is None:
            raise RuntimeError("ffmpeg is needed for .mp4 movies (Debian: apt-get install "
                               "ffmpeg); .gif needs only pillow")
        w, h = size
        self.proc = subprocess.Popen(
            [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-vcodec", "rawvideo",
             "-pix_fmt", "rgba", "-s", f"{w}x{h}", "-r", str(fps), "-i", "pipe:",
             "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4", os.fspath(out)],
            stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def add(self, img):
        self.proc.stdin.write(memoryview(img))

    def close(self, ok):
        self.proc.stdin.close()
        if not ok:
            self.proc.kill()
        err = self.proc.stderr.read().decode(errors="replace")
        code = self.proc.wait()
        if ok and code != 0:
            raise RuntimeError(f"ffmpeg failed ({code}): {err.strip()[-500:]}")


class _Gif:
    """Frames collected as pillow images, saved as one looping GIF (as PillowWriter)."""

    def __init__(self, out, size, fps):
        self.out, self.size, self.fps, self.frames = out, size, fps, []

    def add(self, img):
        from PIL import Image

        self.frames.append(Image.fromarray(img.copy()))

    def close(self, ok):
        if ok and self.frames:
            self.frames[0].save(self.out, save_all=True, append_images=self.frames[1:],
                                duration=int(1000 / self.fps), loop=0)


def render(path, out, group, color_by="size", force_chains=False, fps=12,
           progress=None):
    """Render the snapshots of `group` (e.g. "wet_1.200MPa") of the results file `path`
    into `out` (.mp4 or .gif), one frame per snapshot; returns the number of frames.
    progress(done, total) is called after each frame. Writes out.tmp<suffix>, renamed
    when complete."""
    out = Path(out)
    if out.suffix not in FORMATS:
        raise ValueError(f"the movie must end in {' or '.join(FORMATS)}, not {out.name!r}")
    if out.suffix == ".mp4" and shutil.which("ffmpeg") is None:
        _Mp4(out, (2, 2), fps)      # raises the message
    cv = _Canvas(path, group, color_by, force_chains)
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)
    sink = (_Mp4 if out.suffix == ".mp4" else _Gif)(tmp, cv.size, fps)
    ok = False
    try:
        for k, fr in enumerate(snapshots.iterate(path, group, fields=_FIELDS)):
            sink.add(_draw(cv, fr))
            if progress is not None:
                progress(k + 1, cv.n)
        ok = True
    finally:
        sink.close(ok)
    os.replace(tmp, out)
    return cv.n


def still(path, out_png, group, k, color_by="size", force_chains=False):
    """Frame k of the movie of `group` as a PNG (the same drawing as render)."""
    cv = _Canvas(path, group, color_by, force_chains)
    if not 0 <= k < cv.n:
        raise IndexError(f"group {group!r} has {cv.n} snapshots, no snapshot {k}")
    for j, fr in enumerate(snapshots.iterate(path, group, fields=_FIELDS)):
        if j == k:
            from PIL import Image

            Image.fromarray(_draw(cv, fr)).save(out_png)
            break


def _chains(fr, x, y):
    """The force chains as one path per line width (∝ Fn, in steps of 0.05 pt: one path
    of many segments draws much faster than a path per contact) and those widths."""
    from matplotlib.path import Path as MplPath

    c = fr["contacts"]
    fn = np.asarray(c["fn"], float)
    if not fn.size:
        return [], []
    i, j = np.asarray(c["i"], np.int64), np.asarray(c["j"], np.int64)
    level = np.round((0.1 + 1.6 * fn / fn.max()) / 0.05).astype(np.int64)
    paths, widths = [], []
    for lv in np.unique(level):
        k = level == lv
        v = np.empty((2 * int(k.sum()), 2))
        v[0::2, 0], v[0::2, 1], v[1::2, 0], v[1::2, 1] = x[i[k]], y[i[k]], x[j[k]], y[j[k]]
        codes = np.tile(np.array([MplPath.MOVETO, MplPath.LINETO], np.uint8), int(k.sum()))
        paths.append(MplPath(v, codes))
        widths.append(0.05 * lv)
    return paths, widths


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
