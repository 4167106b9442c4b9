"""Breakage: fragment geometry (docs/model.md §3) and the criterion of eqs. (2)–(4)."""

import math

import numpy as np
import pytest

import engine
from engine.physics import breakage as brk
from conftest import paper_material


@pytest.mark.parametrize("angle", [0.0, 0.7, math.pi / 2, 2.5])
def test_eight_fragments_inside_parent_without_overlap_with_five_sixths_of_its_area(angle):
    R = 3e-3
    x, y, r, *_ = brk.fragments(np.array([0.01]), np.array([0.02]), np.array([R]),
                                np.zeros(1), np.zeros(1), np.zeros(1),
                                np.array([math.cos(angle)]), np.array([math.sin(angle)]))
    assert len(r) == 8
    # inside the parent, each touching its outline
    reach = np.hypot(x - 0.01, y - 0.02) + r
    assert np.all(reach <= R * (1 + 1e-12))
    np.testing.assert_allclose(reach, R, rtol=1e-8)
    # no overlaps; 13 exact tangencies (gaps of the 1e-9 shrink only)
    gap = np.hypot(x[:, None] - x, y[:, None] - y) - r[:, None] - r
    iu = np.triu_indices(8, 1)
    assert np.all(gap[iu] > 0)
    assert np.sum(gap[iu] < 1e-8 * R) == 13
    # 5/6 of the parent's area; sizes R/2 ×2, R/3 ×2, R/6 ×4
    assert np.sum(r ** 2) == pytest.approx(5 / 6 * R ** 2, rel=1e-8)
    np.testing.assert_allclose(np.sort(r / R),
                               np.sort([0.5, 0.5, 1 / 3, 1 / 3] + [1 / 6] * 4), rtol=1e-8)
    # the R/3 disks sit at the loading points, along F1
    thirds = np.flatnonzero(np.isclose(r, R / 3, rtol=1e-6))
    d = np.array([x[thirds] - 0.01, y[thirds] - 0.02])
    np.testing.assert_allclose(np.abs(d.T @ [math.cos(angle), math.sin(angle)]), 2 * R / 3,
                               rtol=1e-9)


def test_fragments_inherit_rigid_body_motion():
    x, y, r, vx, vy, w = brk.fragments(np.array([0.0]), np.array([0.0]), np.array([1e-3]),
                                       np.array([0.1]), np.array([-0.2]), np.array([3.0]),
                                       np.array([1.0]), np.array([0.0]))
    np.testing.assert_allclose(vx, 0.1 - 3.0 * y)
    np.testing.assert_allclose(vy, -0.2 + 3.0 * x)
    np.testing.assert_allclose(w, 3.0)


def _squeezed_disk(R, overlap):
    # one disk between the floor and a platen, each overlapping it by `overlap`
    return engine.Scene([0.05], [R - overlap], [R], box=(0.0, 0.1, 0.0, 2 * R - 2 * overlap))


@pytest.mark.parametrize("R", [3e-3, 5e-3])
def test_single_disk_loaded_diametrically_breaks_above_threshold_and_not_below(R):
    mat = paper_material(0.286)
    overlap = 2e-5
    s = _squeezed_disk(R, overlap)
    f1 = mat.kn * overlap
    nc, F1, e1x, e1y = brk.particle_loads(s, mat)
    assert nc[0] == 2 and F1[0] == pytest.approx(f1)
    assert abs(e1y[0]) == pytest.approx(1.0)  # F1 is vertical
    # eq. (2) with Nc = 2: T = F1/(π L R); eq. (4): T_cr = Tr (Rr/R)^b
    t = f1 / (math.pi * R)
    tr_threshold = t / (1e-3 / R)          # b = 1, Rr = 1 mm
    for factor, breaks in ((0.99, True), (1.01, False)):
        crit = brk.Criterion(a=1.0, b=1.0, ref_radius=1e-3, strength=factor * tr_threshold,
                             min_radius=0.5e-3)
        mask, e1x, e1y = brk.breakable(s, mat, crit)
        assert mask[0] == breaks
    crit = brk.Criterion(1.0, 1.0, 1e-3, 0.99 * tr_threshold, 0.5e-3)
    mask, e1x, e1y = brk.breakable(s, mat, crit)
    out = brk.break_disks(s, mask, e1x, e1y)
    assert out.n == 8
    assert np.sum(out.r ** 2) == pytest.approx(5 / 6 * R ** 2, rel=1e-8)
    # the loading points carry the R/3 fragments: both still loaded by the platens
    top, bottom = engine.wall_forces(out, mat)[3], engine.wall_forces(out, mat)[2]
    assert top == pytest.approx(f1, rel=1e-4) and bottom == pytest.approx(f1, rel=1e-4)


def test_coordination_discount_and_minimum_radius():
    mat = paper_material(0.286)
    s = _squeezed_disk(3e-3, 2e-5)
    nc, f1, *_ = brk.particle_loads(s, mat)
    t = brk.tensile_stress(nc, f1, s.r, a=1.0)
    # fc = (2/Nc)^a: with four contacts of the same F1, half the stress
    assert brk.tensile_stress(np.array([4]), f1, s.r, a=1.0)[0] == pytest.approx(t[0] / 2)
    assert brk.tensile_stress(np.array([1]), f1, s.r, a=1.0)[0] == 0.0
    weak = brk.Criterion(1.0, 1.0, 1e-3, 1.0, min_radius=3.1e-3)
    assert not brk.breakable(s, mat, weak)[0][0]   # below the minimum breakable radius
    exact = brk.Criterion(1.0, 1.0, 1e-3, 1.0, min_radius=3e-3 / (1 - 1e-9))
    assert brk.breakable(s, mat, exact)[0][0]      # on it, within the tolerance


def test_breaking_keeps_survivor_history_and_drops_the_parents(packing_400):
    p, mat = packing_400
    s = engine.Scene(p.x, p.y, p.r, box=p.box)
    s.vx[:] = 0.02 * (s.y - s.y.mean()) / s.height
    engine.advance(s, mat, 300)
    c = engine.contacts(s, mat)
    mask = np.zeros(s.n, bool)
    mask[[10, 200, 333]] = True
    out = brk.break_disks(s, mask, np.ones(s.n), np.zeros(s.n))
    assert out.n == s.n + 3 * 7
    co = engine.contacts(out, mat)
    # map surviving pairs by position: their shear history is unchanged
    key = {(round(s.x[i], 12), round(s.x[j], 12)): ft for i, j, ft
           in zip(c["i"], c["j"], c["ft"]) if not mask[i] and not mask[j]}
    found = 0
    for i, j, ft in zip(co["i"], co["j"], co["ft"]):
        k = (round(out.x[i], 12), round(out.x[j], 12))
        k2 = (k[1], k[0])
        if k in key or k2 in key:
            assert ft == (key[k] if k in key else key[k2])
            found += 1
    assert found > 0.9 * len(key)
    # fragments start without history
    old = set(zip(np.round(s.x, 12).tolist(), np.round(s.y, 12).tolist()))
    frag = np.array([xy not in old for xy in zip(np.round(out.x, 12).tolist(),
                                                  np.round(out.y, 12).tolist())])
    assert frag.sum() == 24
    touching_frag = frag[co["i"]] | frag[co["j"]]
    assert np.all(co["ft"][touching_frag] == 0.0)
