"""engine.viz.plots: names, PNG rendering and write_all on small real results files."""

import io

import matplotlib.image as mpimg
from matplotlib.collections import LineCollection
import numpy as np
import pytest

import engine
from engine.viz import plots
from engine.io.results import load

BREAKAGE_SPEC = {
    "specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 40,
                 "width_mm": 35.0, "seed": 2},   # seed 1 breaks nothing since the fixed
    "material": {"friction": 0.5, "breakage": {"ref_strength_mpa": 10.0}},  # preparation
    "protocol": {"wet_at_mpa": [0.3], "ramp_increment_mpa": 0.15, "reference_curve": True,
                 "wetting": {"kind": "breakage", "ref_strength_mpa": 1.0},
                 "equilibrium": {"tolerance": 1e-2}},
}

LUBRICATION_SPEC = {
    "specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 40,
                 "width_mm": 35.0, "seed": 2},
    "material": {"friction": 1.0},
    "protocol": {"wet_at_mpa": [0.2], "ramp_increment_mpa": 0.1, "reference_curve": False,
                 "wetting": {"kind": "lubrication", "friction": 0.3},
                 "equilibrium": {"tolerance": 1e-2}},
}


@pytest.fixture(scope="module")
def brk(tmp_path_factory):
    path = tmp_path_factory.mktemp("plots") / "brk.h5"
    engine.run(BREAKAGE_SPEC, path)
    return load(path)


@pytest.fixture(scope="module")
def lub(tmp_path_factory):
    path = tmp_path_factory.mktemp("plots") / "lub.h5"
    engine.run(LUBRICATION_SPEC, path)
    return load(path)


def _decode(png):
    assert isinstance(png, bytes)
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    return mpimg.imread(io.BytesIO(png), format="png")


def _check_image(results, name, png):
    img = _decode(png)
    w, h = plots.size_px(results, name)
    assert img.shape[:2] == (h, w), name
    # something was drawn: not a blank canvas
    assert float(np.std(img[..., :3])) > 0.02, name


def test_fixture_breaks_grains(brk):
    w = brk.summary["wetting"][0]
    assert w["n_particles_after"] > w["n_particles_before"]
    assert "reference_compression" in brk.curves


def test_breakage_plot_names(brk):
    names = plots.plot_names(brk)
    assert names == [
        "compression", "stress_path", "fabric_0.300MPa", "forces_0.300MPa",
        "wetting_0.300MPa", "gsd", "fractal", "specimen_initial", "specimen_0.300MPa_before",
        "specimen_0.300MPa_after", "forcechains_initial", "forcechains_0.300MPa_before",
        "forcechains_0.300MPa_after"]
    assert plots.plot_names(brk) == names  # stable


def test_figures_as_svg_and_pdf_and_write_all_formats(brk, tmp_path):
    assert plots.render(brk, "wetting_0.300MPa", "svg").startswith(b"<?xml")
    assert plots.render(brk, "compression", "pdf").startswith(b"%PDF")
    # no date inside: the same results give the same bytes
    assert plots.render(brk, "compression", "svg") == plots.render(brk, "compression", "svg")
    with pytest.raises(ValueError, match="unknown figure format"):
        plots.render(brk, "compression", "gif")
    paths = plots.write_all(brk, tmp_path, formats=("png", "pdf"))
    assert {p.suffix for p in paths} == {".png", ".pdf"}
    assert len(paths) == 2 * len(plots.plot_names(brk))


def test_every_breakage_plot_renders(brk):
    for name in plots.plot_names(brk):
        _check_image(brk, name, plots.render(brk, name))


def test_fixed_sizes(brk):
    # 6 × 4.5 in at 110 dpi
    img = _decode(plots.render(brk, "compression"))
    assert img.shape[:2] == (495, 660)
    img = _decode(plots.render(brk, "gsd"))
    assert img.shape[:2] == (495, 660)
    # a map is 6 in wide, its height follows the box
    img = _decode(plots.render(brk, "specimen_initial"))
    assert img.shape[1] == 660
    xmin, xmax, ymin, ymax = brk.states["initial"]["box"]
    h_in = img.shape[0] / plots.DPI
    assert 3.5 <= h_in <= 7.0
    assert h_in > 0.5 * 6.0 * (ymax - ymin) / (xmax - xmin)


def test_maps_follow_box_aspect(brk):
    # the after-breakage box is lower (compaction), so its map is not taller
    before = _decode(plots.render(brk, "specimen_0.300MPa_before"))
    after = _decode(plots.render(brk, "specimen_0.300MPa_after"))
    assert after.shape[0] <= before.shape[0]


def test_unknown_name_raises_key_error(brk):
    with pytest.raises(KeyError, match="no_such_plot"):
        plots.render(brk, "no_such_plot")
    with pytest.raises(KeyError, match="available"):
        plots.render(brk, "fabric_9.999MPa")


def test_write_all(brk, tmp_path):
    out = tmp_path / "figs" / "nested"
    paths = plots.write_all(brk, out)
    names = plots.plot_names(brk)
    assert [p.name for p in paths] == [f"{n}.png" for n in names]
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{n}.png" for n in names)
    for p, n in zip(paths, names):
        _check_image(brk, n, p.read_bytes())


def test_lubrication_has_no_gsd_or_fractal(lub):
    names = plots.plot_names(lub)
    assert "gsd" not in names and "fractal" not in names
    for n in ("compression", "stress_path", "fabric_0.200MPa", "forces_0.200MPa",
              "specimen_initial", "specimen_0.200MPa_after", "forcechains_0.200MPa_after"):
        assert n in names
    with pytest.raises(KeyError):
        plots.render(lub, "gsd")
    for name in names:
        _check_image(lub, name, plots.render(lub, name))


def test_jumps_drawn_on_compression(brk):
    """The compression plot changes when the wetting jumps are removed from the summary
    (they are drawn), and the reference curve is drawn when present."""
    full = _decode(plots.render(brk, "compression"))

    class Stripped:
        pass

    s = Stripped()
    s.spec, s.curves, s.states, s.analysis = brk.spec, brk.curves, brk.states, brk.analysis
    s.summary = {**brk.summary, "wetting": []}
    no_jumps = _decode(plots.render(s, "compression"))
    assert full.shape == no_jumps.shape
    assert np.abs(full - no_jumps).max() > 0.1
    # without wetting there are no per-wetting plots
    assert not any(n.startswith(("fabric_", "forces_")) for n in plots.plot_names(s))


def test_gsd_starts_at_zero_below_the_smallest_grain(brk):
    fig = plots.figure(brk, "gsd")
    (ax,) = fig.axes
    for line in ax.lines:
        d, p = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
        assert p[0] == 0.0 and d[0] == d[1]      # the vertical step up at the smallest D
        assert p[-1] == pytest.approx(100.0)
    g = brk.analysis["initial"]["gsd"]
    first = ax.lines[0]
    assert list(first.get_ydata())[1:] == list(np.asarray(g["percent_finer_by_mass"], float))


def test_wetting_figure_has_no_flat_particle_panel(lub, brk):
    label = next(iter(lub.curves["wetting"]))
    n = np.asarray(lub.curves["wetting"][label]["n_particles"])
    assert np.all(n == n[0])
    fig = plots.figure(lub, f"wetting_{label}")
    (ax,) = fig.axes                      # e alone: nothing broke
    assert f"{int(n[0])} particles throughout" in ax.get_title()
    blabel = next(iter(brk.curves["wetting"]))
    assert len(plots.figure(brk, f"wetting_{blabel}").axes) == 2   # particles change


def test_force_chain_panels_share_one_scale(brk):
    names = [n for n in plots.plot_names(brk) if n.startswith("forcechains_")]
    assert len(names) >= 3
    top = max(float(np.max(st["contacts"]["fn"])) for st in brk.states.values()
              if len(st["contacts"]["fn"])) / 1e3
    for n in names:
        fig = plots.figure(brk, n)
        (lines,) = [c for c in fig.axes[0].collections
                    if isinstance(c, LineCollection) and c.get_array() is not None]
        assert lines.get_clim() == pytest.approx((0.0, top), rel=1e-12)
        assert f"0–{top:.2f} kN" in fig.axes[0].get_title()


def test_size_dpi_and_style_options(lub):
    png = plots.render(lub, "compression", "png", size=(3.0, 2.0), dpi=100)
    assert _decode(png).shape[:2] == (200, 300)
    default = plots.render(lub, "compression", "png")
    assert _decode(default).shape[:2] == (round(4.5 * plots.DPI), round(6.0 * plots.DPI))
    talk = plots.figure(lub, "compression", style="talk")
    assert talk.axes[0].xaxis.label.get_fontsize() > \
        plots.figure(lub, "compression").axes[0].xaxis.label.get_fontsize()
    for kw, word in (({"size": (0.5, 2.0)}, "size"), ({"dpi": 5}, "dpi"),
                     ({"style": "neon"}, "style")):
        with pytest.raises(ValueError, match=word):
            plots.render(lub, "compression", "png", **kw)
