"""K0 from the specimen's own average stress (summary k0_lw_before/after) and no fractal
fit for grains that never broke."""

import math

import numpy as np
import pytest

from engine.analysis.summary import analyze_state, drop_unbroken_fractals


def two_disks_on_the_floor(fn=1000.0, ft=200.0, fn_wall=500.0, ft_wall=50.0):
    th = math.radians(60)
    ri, rj = 0.01, 0.008
    xi, yi = 0.03, 0.01
    n = (math.cos(th), math.sin(th))
    xj, yj = xi + (ri + rj) * n[0], yi + (ri + rj) * n[1]
    return {"x": np.array([xi, xj]), "y": np.array([yi, yj]), "r": np.array([ri, rj]),
            "box": np.array([0.0, 0.1, 0.0, 0.05]),
            "contacts": {"i": np.array([0]), "j": np.array([1]), "fn": np.array([fn]),
                         "ft": np.array([ft]), "nx": np.array([n[0]]),
                         "ny": np.array([n[1]])},
            "wall_contacts": {"p": np.array([0]), "wall": np.array([2]),
                              "fn": np.array([fn_wall]), "ft": np.array([ft_wall]),
                              "nx": np.array([0.0]), "ny": np.array([1.0])}}


def test_k0_lw_is_the_love_weber_stress_of_a_hand_built_contact():
    s = two_disks_on_the_floor()
    # σ = (1/A) Σ f ⊗ l: f the force on the second body, l the branch vector to it
    th = math.radians(60)
    f_pair = (1000 * math.cos(th) - 200 * math.sin(th), 1000 * math.sin(th) + 200 * math.cos(th))
    l_pair = (0.018 * math.cos(th), 0.018 * math.sin(th))
    f_wall, l_wall = (-50.0, 500.0), (0.0, 0.01)   # floor → disk, contact point → centre
    area = 0.1 * 0.05
    sxx = (f_pair[0] * l_pair[0] + f_wall[0] * l_wall[0]) / area
    syy = (f_pair[1] * l_pair[1] + f_wall[1] * l_wall[1]) / area
    sxy = 0.5 * (f_pair[0] * l_pair[1] + f_pair[1] * l_pair[0]
                 + f_wall[0] * l_wall[1] + f_wall[1] * l_wall[0]) / area
    an = analyze_state(s)
    np.testing.assert_allclose(an["love_weber"], [[sxx, sxy], [sxy, syy]], rtol=1e-12)
    assert an["k0_lw"] == pytest.approx(sxx / syy, rel=1e-12)
    assert an["k0_lw"] == pytest.approx(588.2308546 / 4011.769145, rel=1e-8)
    # the walls' K0 is another measure: no platen force here, so it is undefined
    assert math.isnan(an["k0_walls"])


def test_k0_lw_is_nan_without_vertical_stress():
    s = two_disks_on_the_floor(fn=0.0, ft=0.0, fn_wall=0.0, ft_wall=0.0)
    assert math.isnan(analyze_state(s)["k0_lw"])


def _an(n_disks, B=1.5):
    return {"gsd": {"count": np.array([n_disks])},
            "fractal": {"A": 10.0, "B": B, "r2": 0.9, "cutoff_mm": 0.5,
                        "points": [[1.0, float(n_disks)]]}}


def test_no_fractal_fit_where_nothing_broke():
    analyses = {"initial": _an(90), "0.400MPa_before": _an(90), "0.400MPa_after": _an(90),
                "1.200MPa_after": _an(846, B=1.27)}
    drop_unbroken_fractals(analyses)
    for label in ("initial", "0.400MPa_before", "0.400MPa_after"):
        f = analyses[label]["fractal"]
        assert all(math.isnan(f[k]) for k in ("A", "B", "r2")), label
        assert f["points"] == [[1.0, 90.0]] and f["cutoff_mm"] == 0.5
    assert analyses["1.200MPa_after"]["fractal"]["B"] == 1.27
    # without the initial state nothing is known to be unbroken: left as it is
    only = {"0.400MPa_after": _an(90)}
    assert drop_unbroken_fractals(only)["0.400MPa_after"]["fractal"]["B"] == 1.5
