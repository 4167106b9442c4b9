"""engine.analysis.breakage_measures: Einav's Br against hand-computed values, the
lineage of fragments (by size class and generation) and the coordination per class on
hand-built specimens."""

import math

import numpy as np
import pytest

from engine.analysis.breakage_measures import (
    coordination_by_class,
    lineage,
    relative_breakage,
    ultimate_fraction,
)
from engine.physics.breakage import FRAGMENT_R, RADIUS_SHRINK


def test_br_single_initial_size_linear_ultimate():
    # initial: all mass at d = 10; now 1/4 of it at d = 5. On [1, 10], F = 1/4 on [5, 10):
    # Bp = ln(2)/4. Ultimate with k = 1: F_u = (d − 1)/9, ∫ F_u d(ln d) = (9 − ln 10)/9.
    bp, bt, br = relative_breakage([5, 10], [1, 3], [10], [1], d_max=10, d_min=1,
                                   exponent=1.0)
    assert bp == pytest.approx(math.log(2) / 4, rel=1e-12)
    assert bt == pytest.approx(1 - math.log(10) / 9, rel=1e-12)
    assert br == pytest.approx(0.232863, abs=1e-6)


def test_br_two_initial_sizes_root_ultimate():
    # initial 1:1 at d = 5, 10 (F0 = 1/2 on [5, 10)); now 1:1:2 at 2, 5, 10
    # (F = 1/4 on [2, 5), 1/2 on [5, 10)): Bp = ln(5/2)/4.
    # k = 1/2 on [1, 10]: ∫ F_u = (2(√10 − 1) − ln 10)/(√10 − 1); Bt = that − ln(2)/2.
    bp, bt, br = relative_breakage([2, 5, 10], [1, 1, 2], [5, 10], [1, 1], d_max=10,
                                   d_min=1, exponent=0.5)
    s = math.sqrt(10) - 1
    assert bp == pytest.approx(math.log(2.5) / 4, rel=1e-12)
    assert bt == pytest.approx((2 * s - math.log(10)) / s - math.log(2) / 2, rel=1e-12)
    assert br == pytest.approx(0.389223, abs=1e-6)


def test_br_mass_below_the_cutoff_counts_at_the_cutoff_and_unbroken_is_zero():
    # all mass below d_min: F = 1 on the whole range, Bp = ∫ (1 − F0) = ln 10 here
    bp, _, _ = relative_breakage([0.1], [1], [10], [1], d_max=10, d_min=1)
    assert bp == pytest.approx(math.log(10), rel=1e-12)
    assert relative_breakage([6, 8, 10], [1, 2, 3], [6, 8, 10], [1, 2, 3], 10, 0.5)[2] == 0
    assert ultimate_fraction([0.5, 1, 10, 20], 10, 1, 0.5).tolist() == [0, 0, 1, 1]
    with pytest.raises(ValueError, match="d_min < d_max"):
        relative_breakage([1], [1], [1], [1], d_max=1, d_min=2)


def _frag(r):
    """The eight fragments of a disk of radius r as engine.physics.breakage makes them."""
    return (np.outer([r], FRAGMENT_R) * RADIUS_SHRINK).ravel()


def _classes(out):
    return {(round(1e3 * rho, 6), int(g)): (int(e), int(k), int(s)) for rho, g, e, k, s in
            zip(out["radius"], out["generation"], out["existed"], out["broke"],
                out["survived"])}


def test_lineage_counts_breakage_by_size_class_and_generation():
    mm = 1e-3
    initial = np.array([3, 3, 4]) * mm
    f3 = _frag(3 * mm)            # one 3 mm grain breaks: 1.5, 1.5, 1, 1, 0.5 ×4
    f15 = _frag(f3[0])            # one of its 1.5 mm halves breaks: 0.75 ×2, 0.5 ×2, 0.25 ×4
    f4 = _frag(4 * mm)            # the 4 mm grain breaks: 2 ×2, 4/3 ×2, 2/3 ×4
    f2 = _frag(f4[0])             # one 2 mm half breaks: 1 ×2 (generation 2), ...
    r = np.concatenate(([3 * mm], f3[1:], f15, f4[1:], f2))
    out = lineage(r, initial)
    c = _classes(out)
    assert c[(3.0, 0)] == (2, 1, 1) and c[(4.0, 0)] == (1, 1, 0)
    assert c[(1.5, 1)] == (2, 1, 1) and c[(2.0, 1)] == (2, 1, 1)
    # 1 mm disks of two generations: two thirds of a 3 mm grain (g = 1) and halves of a
    # 2 mm half of the 4 mm grain (g = 2) are different classes
    assert c[(1.0, 1)] == (2, 0, 2) and c[(1.0, 2)] == (2, 0, 2)
    assert c[(0.5, 1)] == (4, 0, 4) and c[(0.5, 2)] == (2, 0, 2)
    assert c[(0.25, 2)] == (4, 0, 4) and c[(round(1 / 3, 6), 2)] == (4, 0, 4) and c[(round(2 / 3, 6), 2)] == (2, 0, 2)
    assert out["broke"].sum() == 4 and out["survived"].sum() == r.size
    gens = [out["broke"][out["generation"] == g].sum() for g in range(3)]
    assert gens == [2, 2, 0]
    # every disk's class holds its radius (up to the shrink of its generation)
    rho = out["radius"][out["class_of"]]
    g = out["generation"][out["class_of"]]
    assert np.allclose(r, rho * RADIUS_SHRINK ** g, rtol=1e-14, atol=0)


def test_lineage_refuses_what_breakage_cannot_make():
    mm = 1e-3
    with pytest.raises(ValueError, match="not fragments"):
        lineage(np.array([3 * mm, 0.7 * mm]), np.array([3 * mm]))
    # three 1.5 mm fragments of one 3 mm grain: only two exist per breakage
    f = _frag(3 * mm)
    with pytest.raises(ValueError, match="3 survivors of 2"):
        lineage(np.concatenate((f, [f[0]])), np.array([3 * mm]))
    # one 3 mm grain gone with no fragment of it: its breakage is never accounted for
    with pytest.raises(ValueError, match="beyond generation 5"):
        lineage(np.array([3 * mm]), np.array([3 * mm, 3 * mm]), max_generation=5)
    # a 1.5 mm fragment although its 3 mm parent is still whole
    with pytest.raises(ValueError, match="no breakage made"):
        lineage(np.array([3 * mm, f[0]]), np.array([3 * mm]))


def test_coordination_by_class_counts_disk_and_wall_contacts():
    # disks 0, 1 in class 0; disk 2 in class 1; class 2 has no survivor
    # contacts 0–1, 0–2, 1–2 and disk 0 on a wall: Nc = 3, 2, 2
    nc = coordination_by_class(3, [0, 0, 1], [1, 2, 2], [0], np.array([0, 0, 1]), 3)
    assert nc[:2].tolist() == [2.5, 2.0] and math.isnan(nc[2])
