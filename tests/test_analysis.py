"""Tests of engine.analysis: fabric fits, K0 eqs (9)–(10), Love–Weber stress, GSD, fractal fit."""

import json
import math

import numpy as np
import pytest

from engine.analysis import (
    contact_angles,
    fabric_fits,
    fit_abs_tangential_rose,
    fit_normal_ellipse,
    fit_tangential_rose,
    fractal_fit,
    gsd,
    k0_eq9_quadrature,
    k0_eq10,
    k0_eq10_abs,
    love_weber_stress,
    polar_histogram,
)

# ---------------------------------------------------------------- K0, eqs (9)–(10)

X_NEAR_1 = [1.0, 1 + 1e-12, 1 - 1e-12, 1 + 1e-9, 1 - 1e-9, 1 + 1e-6, 1 - 1e-6,
            1 + 4.9e-4, 1 - 4.9e-4, 1 + 5.1e-4, 1 - 5.1e-4, 1 + 1e-2, 1 - 1e-2]
X_GRID = sorted(set(np.linspace(0.3, 5.0, 48).tolist() + X_NEAR_1))
Y_GRID = np.linspace(0.0, 0.5, 11)


def test_eq10_equals_eq9_quadrature_on_grid():
    worst = 0.0
    for x in X_GRID:
        for y in Y_GRID:
            a = 2.0
            closed = k0_eq10(a, x * a, y * a)
            quad = k0_eq9_quadrature(a, x * a, y * a)
            assert np.isfinite(closed)
            worst = max(worst, abs(closed - quad))
    assert worst < 1e-9, worst


def test_eq10_limits_at_x_equal_1():
    assert k0_eq10(4.5, 4.5, 0.0) == pytest.approx(1.0, abs=1e-15)
    for y in Y_GRID:
        expect = (3 - 2 * y) / (3 + 2 * y)
        assert k0_eq10(1.0, 1.0, y) == pytest.approx(expect, abs=1e-14)
        for eps in (1e-12, -1e-12, 1e-9, -1e-9):
            assert k0_eq10(1.0, 1.0 + eps, y) == pytest.approx(expect, abs=1e-8)


def test_eq10_smooth_across_series_switch():
    # the series is used for |x² − 1| < 1e-3 (both formulas' arguments); no jump there
    for u0 in (1e-3, -1e-3):
        lo = k0_eq10(1.0, math.sqrt(1 + u0 * (1 - 1e-9)), 0.2)
        hi = k0_eq10(1.0, math.sqrt(1 + u0 * (1 + 1e-9)), 0.2)
        assert abs(lo - hi) < 1e-12


def test_eq10_paper_value_and_table():
    # eq. (10) with the paper's numbers: a, b, c = 4.5, 9.0, 0.96 kN -> 0.668649; table row x = 2
    assert k0_eq10(4.5e3, 9.0e3, 0.96e3) == pytest.approx(0.668649, abs=1e-6)
    row = k0_eq10(1.0, 2.0, np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5]))
    np.testing.assert_allclose(row, [0.8075, 0.7396, 0.6767, 0.6182, 0.5636, 0.5125], atol=6e-5)


def test_eq9_density_argument():
    # a = b (isotropic F̄n), c = 0, f = (1 + α cos 2θ)/π  ->  K0 = (3 + α)/(3 − α)
    alpha = 0.5
    f = lambda t: (1 + alpha * np.cos(2 * t)) / np.pi  # noqa: E731
    assert k0_eq9_quadrature(3.0, 3.0, 0.0, density=f) == pytest.approx((3 + alpha) / (3 - alpha), abs=1e-10)
    uni = lambda t: np.full_like(t, 1 / np.pi)  # noqa: E731
    assert k0_eq9_quadrature(4.5, 9.0, 0.96, density=uni) == pytest.approx(k0_eq10(4.5, 9.0, 0.96), abs=1e-10)


# ---------------------------------------------------------------- fabric, eqs (5)–(6)

def _synthetic_contacts(a, b, c, n, seed, noise=0.1):
    rng = np.random.default_rng(seed)
    th = rng.uniform(0.0, 2 * np.pi, n)  # both orientations of each normal
    fbar = np.sqrt((a * np.cos(th)) ** 2 + (b * np.sin(th)) ** 2)
    fn = fbar * (1 + noise * rng.standard_normal(n))
    ft = c * np.sin(2 * th) + noise * c * rng.standard_normal(n)
    return np.cos(th), np.sin(th), fn, ft


@pytest.mark.parametrize("a,b,c", [(4.5e3, 9.0e3, 0.96e3), (6.0e3, 4.0e3, -0.5e3), (5.0e3, 5.0e3, 1.0e3)])
def test_fabric_fits_recover_abc(a, b, c):
    nx, ny, fn, ft = _synthetic_contacts(a, b, c, 400_000, seed=1)
    fit = fabric_fits(nx, ny, fn, ft)
    assert set(fit) == {"a", "b", "c", "c_abs"}
    assert fit["a"] == pytest.approx(a, rel=5e-3)
    assert fit["b"] == pytest.approx(b, rel=5e-3)
    assert fit["c"] == pytest.approx(c, rel=2e-2)


@pytest.mark.parametrize("c", [0.96e3, 2.5e3])
def test_abs_fit_recovers_c_when_shear_signs_cancel(c):
    # |Ft| follows |c sin 2θ| but each contact's sign is random: the signed fit of eq. (6)
    # sees ~0, the |Ft| fit (the paper's rose) recovers c
    rng = np.random.default_rng(7)
    n = 200_000
    th = rng.uniform(0.0, 2 * np.pi, n)
    mag = np.abs(c * np.sin(2 * th)) * (1 + 0.1 * rng.standard_normal(n))
    ft = np.where(rng.random(n) < 0.5, -1.0, 1.0) * np.abs(mag)
    fn = np.full(n, 5e3)
    fit = fabric_fits(np.cos(th), np.sin(th), fn, ft)
    assert fit["c_abs"] == pytest.approx(c, rel=1e-2)
    assert abs(fit["c"]) < 0.02 * c
    h = polar_histogram(np.cos(th), np.sin(th), fn, ft)
    # bin [40°, 50°): the mean of |sin 2θ| over it is sin(10°)/(10° in rad) = 0.99493
    assert h["mean_abs_ft"][4] == pytest.approx(c * 0.99493, rel=1e-2)
    assert np.all(h["mean_abs_ft"] >= np.abs(h["mean_ft"]))


def test_abs_fit_equals_signed_fit_when_signs_agree():
    # one-signed shear (the signed eq. 6 data): both fits give the same |c|
    nx, ny, fn, ft = _synthetic_contacts(4.5e3, 9.0e3, -0.8e3, 200_000, seed=3, noise=0.0)
    fit = fabric_fits(nx, ny, fn, ft)
    assert fit["c"] == pytest.approx(-0.8e3, rel=1e-2)
    assert fit["c_abs"] == pytest.approx(0.8e3, rel=1e-2)
    th = np.deg2rad(np.arange(5.0, 180.0, 10.0))
    exact = np.abs(1.5 * np.sin(2 * th))
    assert fit_abs_tangential_rose(th, exact) == pytest.approx(1.5, rel=1e-12)
    assert np.isnan(fit_abs_tangential_rose(th, np.full(th.size, np.nan)))


def test_eq10_abs_uses_the_magnitude():
    # the paper's pair: a, b, c = 4.5, 9.0, 0.96 kN -> 0.6686 whatever the sign given
    assert k0_eq10_abs(4.5e3, 9.0e3, 0.96e3) == pytest.approx(0.668649, abs=1e-6)
    assert k0_eq10_abs(4.5e3, 9.0e3, -0.96e3) == pytest.approx(0.668649, abs=1e-6)
    assert k0_eq10(4.5e3, 9.0e3, -0.96e3) > 0.8


def test_fits_on_exact_bin_values():
    th = np.deg2rad(np.arange(5.0, 180.0, 10.0))
    fnb = np.sqrt((3.0 * np.cos(th)) ** 2 + (7.0 * np.sin(th)) ** 2)
    ftb = 1.25 * np.sin(2 * th)
    fnb[4] = ftb[4] = np.nan  # an empty bin is ignored
    a, b = fit_normal_ellipse(th, fnb)
    assert (a, b) == (pytest.approx(3.0, rel=1e-12), pytest.approx(7.0, rel=1e-12))
    assert fit_tangential_rose(th, ftb) == pytest.approx(1.25, rel=1e-12)
    w = np.arange(1.0, 19.0)
    assert fit_tangential_rose(th, ftb, weights=w) == pytest.approx(1.25, rel=1e-12)


def test_polar_histogram_density_and_uniform():
    rng = np.random.default_rng(7)
    n = 180_000
    th = rng.uniform(0, 2 * np.pi, n)
    fn = rng.uniform(1.0, 2.0, n)
    fn[:1000] = 0.0  # not counted
    h = polar_histogram(np.cos(th), np.sin(th), fn, np.zeros(n))
    np.testing.assert_allclose(h["theta_deg"], np.arange(5.0, 180.0, 10.0))
    assert h["count"].sum() == n - 1000
    assert h["count"].dtype.kind == "i"
    dth = np.deg2rad(10.0)
    assert np.sum(h["density"]) * dth == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(h["density"], 1 / np.pi, rtol=0.05)
    np.testing.assert_allclose(h["mean_fn"], 1.5, rtol=0.02)


def test_polar_histogram_bins_and_empty_bins():
    # two vertical contacts and one at 20°, bins of 30°
    deg = np.array([90.0, 270.0, 20.0])
    nx, ny = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    h = polar_histogram(nx, ny, [2.0, 4.0, 1.0], [0.5, -1.5, 3.0], bin_deg=30.0)
    np.testing.assert_array_equal(h["count"], [1, 0, 0, 2, 0, 0])
    assert h["mean_fn"][3] == pytest.approx(3.0)
    assert h["mean_ft"][3] == pytest.approx(-0.5)  # signed mean
    assert h["mean_ft"][0] == pytest.approx(3.0)
    assert np.isnan(h["mean_fn"][1]) and np.isnan(h["mean_ft"][5])
    assert h["density"][3] == pytest.approx(2 / (3 * np.deg2rad(30.0)))


def test_contact_angle_folding():
    rng = np.random.default_rng(3)
    th = rng.uniform(-np.pi, np.pi, 1000)
    nx, ny = np.cos(th), np.sin(th)
    a, b = contact_angles(nx, ny), contact_angles(-nx, -ny)
    assert np.all((a >= 0) & (a < np.pi)) and np.all((b >= 0) & (b < np.pi))
    np.testing.assert_allclose(a, b, atol=1e-12)
    # opposite normals land in the same bin
    ones = np.ones(1000)
    h1 = polar_histogram(nx, ny, ones, ones)
    h2 = polar_histogram(-nx, -ny, ones, ones)
    np.testing.assert_array_equal(h1["count"], h2["count"])
    # edge cases: horizontal both ways (incl. −0.0), vertical both ways
    e = contact_angles(np.array([1.0, -1.0, -1.0, 0.0, 0.0, 1.0]),
                       np.array([0.0, 0.0, -0.0, 1.0, -1.0, -1e-18]))
    np.testing.assert_allclose(e, [0, 0, 0, np.pi / 2, np.pi / 2, 0], atol=1e-15)
    assert np.all(e < np.pi) and not np.any(np.signbit(e))


# ---------------------------------------------------------------- Love–Weber stress

def test_love_weber_single_vertical_pair():
    ri, rj, fn, area = 2e-3, 3e-3, 100.0, 1e-4
    x = np.array([0.0, 0.0])
    y = np.array([0.0, 4.9e-3])  # overlapping: lever arms are the radii, not the distance
    r = np.array([ri, rj])
    s = love_weber_stress(x, y, r, [0], [1], [fn], [0.0], [0.0], [1.0], area)
    assert s.shape == (2, 2)
    np.testing.assert_allclose(s, [[0.0, 0.0], [0.0, fn * (ri + rj) / area]], atol=1e-12)
    # swapping i and j flips n (and t, f): same tensor
    s2 = love_weber_stress(x, y, r, [1], [0], [fn], [0.0], [0.0], [-1.0], area)
    np.testing.assert_allclose(s2, s, atol=1e-12)


def test_love_weber_tangential_and_swap():
    ri, rj, fn, ft, area = 1e-3, 2e-3, 50.0, 10.0, 2e-4
    r = np.array([ri, rj])
    x = np.zeros(2)
    y = np.array([0.0, ri + rj])
    s = love_weber_stress(x, y, r, [0], [1], [fn], [ft], [0.0], [1.0], area)
    # F on j = fn (0,1) + ft (−1,0); σ = (ri+rj)/A · sym(F ⊗ n)
    k = (ri + rj) / area
    np.testing.assert_allclose(s, [[0.0, -0.5 * ft * k], [-0.5 * ft * k, fn * k]], atol=1e-9)
    s2 = love_weber_stress(x, y, r, [1], [0], [fn], [ft], [0.0], [-1.0], area)
    np.testing.assert_allclose(s2, s, atol=1e-9)


def test_love_weber_matches_branch_vector_formula_for_touching_disks():
    rng = np.random.default_rng(11)
    m = 50
    r = rng.uniform(1e-3, 3e-3, m)
    x = rng.uniform(0, 0.1, m)
    y = rng.uniform(0, 0.1, m)
    i = rng.integers(0, m, 200)
    j = (i + rng.integers(1, m, 200)) % m
    th = rng.uniform(0, 2 * np.pi, 200)
    nx, ny = np.cos(th), np.sin(th)
    # place j so that each listed pair just touches (positions only matter through r, n)
    fn = rng.uniform(0, 10, 200)
    ft = rng.uniform(-3, 3, 200)
    area = 0.01
    s = love_weber_stress(x, y, r, i, j, fn, ft, nx, ny, area)
    l = (r[i] + r[j])[:, None] * np.stack([nx, ny], 1)  # branch vectors of touching pairs
    f = fn[:, None] * np.stack([nx, ny], 1) + ft[:, None] * np.stack([-ny, nx], 1)
    ref = np.einsum("ca,cb->ab", f, l) / area
    np.testing.assert_allclose(s, 0.5 * (ref + ref.T), rtol=1e-12)
    np.testing.assert_allclose(s, s.T)


def test_love_weber_walls_column_equilibrium():
    # two stacked touching disks between bottom and top walls, load F; box W × H with
    # H = column height: σyy = F/W, σxx = 0
    r1, r2, F, W = 2e-3, 3e-3, 80.0, 0.02
    H = 2 * (r1 + r2)
    r = np.array([r1, r2])
    x = np.array([0.01, 0.01])
    y = np.array([r1, 2 * r1 + r2])
    s = love_weber_stress(
        x, y, r, [0], [1], [F], [0.0], [0.0], [1.0], W * H,
        wall_p=[0, 1], wall_fn=[F, F], wall_ft=[0.0, 0.0], wall_nx=[0.0, 0.0], wall_ny=[1.0, -1.0],
    )
    np.testing.assert_allclose(s, [[0.0, 0.0], [0.0, F / W]], atol=1e-9)
    # a single side-wall contact with friction: r_p·sym(F ⊗ n)/A
    s = love_weber_stress(x, y, r, [], [], [], [], [], [], 1e-3,
                          wall_p=[1], wall_fn=[5.0], wall_ft=[2.0], wall_nx=[1.0], wall_ny=[0.0])
    k = r2 / 1e-3
    np.testing.assert_allclose(s, [[5.0 * k, 1.0 * k], [1.0 * k, 0.0]], atol=1e-12)


# ---------------------------------------------------------------- GSD and fractal fit

def test_gsd_percentages():
    r = np.array([1e-3, 1e-3, 1e-3 * (1 + 1e-9), 2e-3, 4e-3 * (1 - 1e-8), 4e-3])
    g = gsd(r)
    np.testing.assert_allclose(g["diameter_mm"], [2.0, 4.0, 8.0], rtol=1e-7)
    np.testing.assert_array_equal(g["count"], [3, 1, 2])
    assert g["percent_finer_by_mass"][-1] == 100.0
    assert g["percent_finer_by_number"][-1] == 100.0
    np.testing.assert_allclose(g["percent_finer_by_number"], [50.0, 200 / 3, 100.0])
    np.testing.assert_allclose(g["percent_finer_by_mass"], [300 / 39, 700 / 39, 100.0], rtol=1e-6)
    assert not np.allclose(g["percent_finer_by_mass"], g["percent_finer_by_number"])
    assert np.all(np.diff(g["percent_finer_by_mass"]) > 0)


def _fractal_sample(rng, jitter=0.0):
    # N(d ≥ D) = 4096·D^−1.5 at D = 1, 4, 16 mm: N = 4096, 512, 64
    counts = {1.0: 4096 - 512, 4.0: 512 - 64, 16.0: 64, 0.3: 1000}  # 0.3 mm: below cutoff
    d = np.concatenate([np.full(k, dd) for dd, k in counts.items()])
    d = d * (1 + jitter * rng.uniform(-1, 1, d.size))
    return rng.permutation(d) / 2e3  # radii [m]


def test_fractal_fit_recovers_B_and_respects_cutoff():
    rng = np.random.default_rng(5)
    r = _fractal_sample(rng)
    f = fractal_fit(r)
    assert f["B"] == pytest.approx(1.5, rel=1e-10)
    assert f["A"] == pytest.approx(4096.0, rel=1e-10)
    assert f["r2"] == pytest.approx(1.0, abs=1e-12)
    assert f["cutoff_mm"] == 0.5
    assert f["points"] == [[1.0, 4096], [4.0, 512], [16.0, 64]]
    json.dumps(f["points"])
    # lower cutoff includes the 0.3 mm size: N(d ≥ 0.3) = 5096, off the power law
    g = fractal_fit(r, cutoff_mm=0.2)
    assert len(g["points"]) == 4 and g["points"][0][1] == 5096
    assert g["B"] != pytest.approx(1.5, rel=1e-3) and g["r2"] < 1.0
    # cutoff above all but one size: too few points
    h = fractal_fit(r, cutoff_mm=10.0)
    assert h["points"] == [[16.0, 64]]
    assert math.isnan(h["A"]) and math.isnan(h["B"]) and math.isnan(h["r2"])


def test_fractal_fit_tolerance_merging():
    rng = np.random.default_rng(6)
    r = _fractal_sample(rng, jitter=1e-8)  # tiny scatter: still three sizes
    f = fractal_fit(r)
    assert len(f["points"]) == 3
    assert [p[1] for p in f["points"]] == [4096, 512, 64]
    assert f["B"] == pytest.approx(1.5, rel=1e-6)
    # the cutoff uses the same tolerance: 1 mm grains 1e-8 below 1 mm still count for cutoff 1.0
    r1 = _fractal_sample(rng)
    r1 = np.where(np.isclose(r1, 0.5e-3), 0.5e-3 * (1 - 1e-8), r1)
    f1 = fractal_fit(r1, cutoff_mm=1.0)
    assert len(f1["points"]) == 3 and f1["points"][0][1] == 4096
    assert len(fractal_fit(r1, cutoff_mm=1.0, rel_tol=1e-10)["points"]) == 2
    # scatter beyond the tolerance splits sizes
    r2 = _fractal_sample(rng, jitter=1e-3)
    assert len(fractal_fit(r2)["points"]) > 3


def test_fabric_fits_weight_bins_by_count():
    # anisotropic fabric and bin means off the model: count weighting changes the result
    rng = np.random.default_rng(9)
    th = np.concatenate([rng.uniform(0, np.pi, 20000), rng.normal(np.pi / 2, 0.5, 10000) % np.pi])
    fn = np.sqrt(np.cos(th) ** 2 + 4 * np.sin(th) ** 2) * (1 + 0.2 * np.cos(4 * th))
    ft = np.sin(2 * th) + 0.5 * np.sin(4 * th)
    nx, ny = np.cos(th), np.sin(th)
    fit = fabric_fits(nx, ny, fn, ft)
    h = polar_histogram(nx, ny, fn, ft)
    tc = np.deg2rad(h["theta_deg"])
    w = h["count"].astype(float)
    assert (fit["a"], fit["b"]) == pytest.approx(fit_normal_ellipse(tc, h["mean_fn"], w), rel=1e-12)
    assert fit["c"] == pytest.approx(fit_tangential_rose(tc, h["mean_ft"], w), rel=1e-12)
    assert fit["a"] != pytest.approx(fit_normal_ellipse(tc, h["mean_fn"])[0], rel=1e-3)
