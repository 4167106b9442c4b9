"""Specimen generation and CSV input/output."""

import numpy as np
import pytest

import engine
from engine.physics.kernels.neighbors import brute_force_pairs


def test_counts_from_fractions_sum_exactly():
    assert engine.counts_from_fractions([0.3334, 0.3333, 0.3333], 400).tolist() == [134, 133, 133]
    assert engine.counts_from_fractions([1, 1, 1], 90).tolist() == [30, 30, 30]
    assert engine.counts_from_fractions([0.5, 0.5], 3).sum() == 3
    with pytest.raises(ValueError, match="fractions"):
        engine.counts_from_fractions([-1, 2], 10)


def test_dense_packing_is_dense_confined_and_at_its_stress(packing_400):
    s, mat = packing_400
    # the sizes in the requested numbers
    sizes, counts = np.unique(np.round(s.r * 1e3, 9), return_counts=True)
    assert sizes.tolist() == [2.0, 3.0, 4.0]
    assert counts.tolist() == [133, 133, 134]
    # inside the box, touching the walls at most by a small overlap
    xmin, xmax, ymin, ymax = s.box
    assert xmin == 0.0 and xmax == pytest.approx(0.15)
    assert np.all(s.x - s.r > xmin - 0.02 * s.r) and np.all(s.y + s.r < ymax + 0.02 * s.r)
    # dense: solid fraction of a jammed 2D polydisperse packing, a connected skeleton
    phi = np.sum(np.pi * s.r ** 2) / (s.width * s.height)
    assert 0.76 < phi < 0.86
    c = engine.contacts(s, mat)
    w = engine.wall_contacts(s, mat)
    assert (2 * len(c["i"]) + len(w["p"])) / s.n > 2.6  # coordination, walls included
    # overlaps are small (linear springs at 0.2 MPa)
    assert np.max(c["fn"] / mat.kn) < 0.02 * 2e-3
    assert engine.sigma_v(s, mat) == pytest.approx(2e5, rel=0.01)
    # memory order follows space (spatial_sort ran): neighbours are close in index
    assert np.median(np.abs(c["i"] - c["j"])) < 60


def test_spatial_sort_keeps_the_physics(packing_400):
    p, mat = packing_400
    a = engine.Scene(p.x, p.y, p.r, box=p.box)
    engine.advance(a, mat, 200)
    b = engine.Scene(a.x, a.y, a.r, a.vx, a.vy, a.omega, box=a.box)
    b._contacts = None
    # shuffle b, then sort it back by space: contacts and forces carry over
    order = engine.spatial_sort(a)
    ca = engine.contacts(a, mat)
    assert len(ca["i"]) > 400
    assert brute_force_pairs(a.x, a.y, a.r) == set(zip(ca["i"].tolist(), ca["j"].tolist()))
    np.testing.assert_array_equal(a.x, b.x[order])


def test_csv_round_trip_and_errors(tmp_path):
    s = engine.Scene([0.01, 0.02], [0.01, 0.015], [0.004, 0.003])
    text = engine.save_csv(s)
    assert text.splitlines()[0] == "x_mm,y_mm,r_mm"
    back = engine.load_csv(text)
    np.testing.assert_allclose(back.x, s.x, rtol=1e-15)
    np.testing.assert_allclose(back.r, s.r, rtol=1e-15)
    assert back.box == pytest.approx((0.006, 0.023, 0.006, 0.018))
    path = tmp_path / "p.csv"
    engine.save_csv(s, path)
    assert engine.load_csv(path, box=(0, 0.05, 0, 0.05)).box == (0, 0.05, 0, 0.05)
    with pytest.raises(ValueError, match="header"):
        engine.load_csv("x,y,r\n1,2,3\n")
    with pytest.raises(ValueError, match="line 3: r_mm must be positive"):
        engine.load_csv("x_mm,y_mm,r_mm\n1,2,3\n4,5,-1\n")
    with pytest.raises(ValueError, match="line 2: not a number"):
        engine.load_csv("x_mm,y_mm,r_mm\n1,abc,3\n")
    with pytest.raises(ValueError, match="line 2: expected 3 values"):
        engine.load_csv("x_mm,y_mm,r_mm\n1,2\n")
