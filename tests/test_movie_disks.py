"""The movie's disks (engine.viz.disks) against matplotlib's own drawing of the same
disks (an EllipseCollection on the same axes, as the movie drew them before)."""

import numpy as np
import pytest

from engine.viz import disks


def scene(n=400, seed=4):
    """Disks of 0.5 to 30 px radius, overlapping, some across the axes' border."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-4, 104, n), rng.uniform(-4, 104, n)
    r = rng.choice([0.09, 0.3, 1.0, 1.5, 2.0, 2.5, 4.0, 5.0], n) * rng.uniform(0.9, 1.1, n)
    return x, y, r, 2 * r


def axes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 6.1), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.1, 0.07, 0.72, 0.81))
    ax.set_xlim(-3, 103)
    ax.set_ylim(-3, 103)
    ax.set_aspect("equal", adjustable="box")
    fig.canvas.draw()
    return fig, ax, fig.canvas.copy_from_bbox(fig.bbox)


def by_matplotlib(alpha, shift=0.0):
    from matplotlib.collections import EllipseCollection

    x, y, r, v = scene()
    v[::50] = np.nan          # no value: matplotlib draws the outline only
    fig, ax, bg = axes()
    c = EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy",
                          offsets=np.column_stack([x + shift, y]),
                          offset_transform=ax.transData, cmap="viridis", edgecolors="0.2",
                          linewidths=0.2, alpha=alpha, animated=True)
    c.set_array(v)
    ax.add_collection(c)
    fig.canvas.restore_region(bg)
    ax.draw_artist(c)
    return np.asarray(fig.canvas.buffer_rgba()).astype(float), c


def by_disks(alpha, mappable):
    x, y, r, v = scene()
    v[::50] = np.nan
    fig, ax, bg = axes()
    fig.canvas.restore_region(bg)
    disks.draw(fig.canvas, ax, x, y, r, mappable.to_rgba(v), "0.2", 0.2, alpha)
    return np.asarray(fig.canvas.buffer_rgba()).astype(float)


@pytest.mark.parametrize("alpha", [1.0, 0.6])
def test_disks_look_as_matplotlib_draws_them(alpha):
    ref, mappable = by_matplotlib(alpha)
    ours = by_disks(alpha, mappable)
    diff = np.abs(ours - ref)[..., :3]
    # the same picture: a fraction of a grey level on average, a few pixels of the thin
    # outlines differ where disks cross
    assert diff.mean() < 0.4
    assert (diff.max(axis=-1) > 16).mean() < 0.01
    # nothing drawn outside the axes (the clip), and all of it opaque still
    assert (ours[..., 3] == 255).all()
    x0, y0, x1, y1 = axes()[1].bbox.extents
    h = ref.shape[0]
    outside = np.ones(ref.shape[:2], bool)
    outside[int(h - y1) - 1:int(h - y0) + 2, int(x0) - 1:int(x1) + 2] = False
    assert (np.abs(ours - 255) > 0)[~outside].any()   # and something drawn inside
    assert np.array_equal(ours[outside], ref[outside])
    # disks displaced by half a pixel differ much more: the test resolves that
    shifted, _ = by_matplotlib(alpha, shift=0.5 * 106 / 460)
    assert diff.mean() < 0.35 * np.abs(shifted - ref)[..., :3].mean()


def test_disks_are_deterministic_and_drawn_in_order():
    _, mappable = by_matplotlib(1.0)
    a, b = by_disks(1.0, mappable), by_disks(1.0, mappable)
    assert np.array_equal(a, b)
    # the last disk drawn covers the ones before it: its centre has its own colour
    x, y, r, v = scene()
    fig, ax, bg = axes()
    fig.canvas.restore_region(bg)
    disks.draw(fig.canvas, ax, [50.0, 50.0], [50.0, 50.0], [5.0, 2.0],
               [(1, 0, 0, 1), (0, 0, 1, 1)], "0.2", 0.2, 1.0)
    px = ax.transData.transform((50.0, 50.0))
    img = np.asarray(fig.canvas.buffer_rgba())
    h = img.shape[0]
    assert tuple(img[int(h - px[1]), int(px[0])]) == (0, 0, 255, 255)
    ring = ax.transData.transform((53.5, 50.0))
    assert tuple(img[int(h - ring[1]), int(ring[0])]) == (255, 0, 0, 255)
    # no disks, nothing drawn
    before = img.copy()
    disks.draw(fig.canvas, ax, [], [], [], np.zeros((0, 4)), "0.2", 0.2, 1.0)
    assert np.array_equal(before, np.asarray(fig.canvas.buffer_rgba()))
