"""What every figure shares: the sizes per plot kind, the Agg figure, saving as
PNG/SVG/PDF without dates, the series colours, plain log ticks."""

import io

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

DPI = 110
# figure size [in] per plot kind (the PNG is exactly FIGSIZES[kind] * DPI pixels); the
# specimen and force-chain maps keep the width and fit the height to the box (_map_size)
FIGSIZES = {
    "compression": (6.0, 4.5),
    "stress_path": (6.0, 4.5),
    "fabric": (6.0, 3.4),
    "forces": (6.0, 6.0),
    "wetting": (6.0, 5.0),
    "gsd": (6.0, 4.5),
    "fractal": (6.0, 4.5),
    "specimen": (6.0, 5.0),
    "forcechains": (6.0, 5.0),
}


def _figure(kind, size=None):
    fig = Figure(figsize=size or FIGSIZES[kind], dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


FORMATS = ("png", "svg", "pdf")
# style options of every figure: a name → a matplotlib style; the size [in] and dpi bounds
STYLES = {"default": "default", "paper": "seaborn-v0_8-paper",
          "talk": "seaborn-v0_8-talk", "grayscale": "grayscale"}
SIZE_IN = (1.0, 20.0)
DPI_RANGE = (30, 600)


def check_options(size=None, dpi=None, style=None):
    """ValueError naming the option unless size (w, h) [in], dpi and style are usable."""
    if size is not None:
        w, h = size
        if not all(SIZE_IN[0] <= v <= SIZE_IN[1] for v in (w, h)):
            raise ValueError(f"size {w:g}x{h:g} in: each side must be {SIZE_IN[0]:g} to "
                             f"{SIZE_IN[1]:g} inches")
    if dpi is not None and not DPI_RANGE[0] <= dpi <= DPI_RANGE[1]:
        raise ValueError(f"dpi {dpi}: must be {DPI_RANGE[0]} to {DPI_RANGE[1]}")
    if style is not None and style not in STYLES:
        raise ValueError(f"style {style!r}: use one of {', '.join(STYLES)}")


def styled(draw, size=None, style=None):
    """draw() under a style (STYLES), resized to size (w, h) [in] if given."""
    import matplotlib.style

    with matplotlib.style.context(STYLES[style or "default"]):
        fig = draw()
    if size is not None:
        fig.set_size_inches(*size)
    return fig


# no date and no software version in the files: the same data give the same bytes
_NO_DATE = {"png": {"Software": None}, "svg": {"Date": None, "Creator": None},
            "pdf": {"CreationDate": None, "ModDate": None, "Creator": None,
                    "Producer": None}}


def save(fig, fmt="png", dpi=None):
    """The figure's bytes as PNG (dpi, default DPI), SVG or PDF (without a date, so the
    same data give the same bytes)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown figure format {fmt!r}; use one of {', '.join(FORMATS)}")
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "wetdem"}):  # stable SVG element ids
        fig.savefig(buf, format=fmt, dpi=dpi or DPI, metadata=_NO_DATE.get(fmt))
    return buf.getvalue()


def _series_color(k):
    return matplotlib.colormaps["tab10"](k % 10)


_PLAIN = FuncFormatter(lambda v, _pos: f"{v:g}")


def _plain_log_ticks(axis):
    """Plain numbers (0.5, 1, 2, …) rather than 10^x on a log axis; the minor ticks are
    labelled at 2–5 when the view spans at most ~1.3 decades, at 2 and 5 up to 2.5
    decades, not at all beyond."""
    axis.set_major_formatter(_PLAIN)

    def minor(v, _pos):
        lo, hi = sorted(axis.get_view_interval())
        span = np.log10(hi / lo) if lo > 0 and hi > 0 else np.inf
        digit = f"{v:.1e}"[0]
        if span <= 1.3 and digit in "2345" or span <= 2.5 and digit in "25":
            return f"{v:g}"
        return ""

    axis.set_minor_formatter(FuncFormatter(minor))


def _finite(*values):
    return all(v is not None and np.isfinite(float(v)) for v in values)
