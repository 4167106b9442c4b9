"""The slow twin of the neighbour search: cell-list/Verlet pairs equal brute force."""

import numpy as np

import engine
from engine.kernels.neighbors import brute_force_pairs
from conftest import paper_material, random_disks


def _listed_pairs(s):
    st = s._contacts
    n = int(st.counters[0])
    return set(zip(st.pair_i[:n].tolist(), st.pair_j[:n].tolist()))


def test_verlet_pairs_equal_brute_force_for_polydisperse_disks():
    # sizes spanning 40x, as after breakage, and a dense cluster
    rng = np.random.default_rng(11)
    n = 1500
    r = np.where(rng.random(n) < 0.2, rng.uniform(2e-3, 4e-3, n), rng.uniform(1e-4, 1e-3, n))
    x = rng.uniform(0.0, 0.2, n)
    y = rng.uniform(0.0, 0.2, n)
    s = engine.Scene(x, y, r)
    s.skin = 2e-4
    mat = paper_material()
    engine.contacts(s, mat)  # builds the list
    assert _listed_pairs(s) == brute_force_pairs(x, y, r, skin=2e-4)
    # and the touching subset is what contacts() reports
    c = engine.contacts(s, mat)
    assert set(zip(c["i"].tolist(), c["j"].tolist())) == brute_force_pairs(x, y, r)
    # rows are sorted by j (the history merge relies on it)
    st = s._contacts
    for i in range(0, n, 97):
        row = st.pair_j[st.row_start[i]:st.row_start[i + 1]]
        assert np.all(np.diff(row.astype(np.int64)) > 0)


def test_touching_pairs_stay_complete_while_disks_move(packing_400):
    p, mat = packing_400
    s = engine.Scene(p.x, p.y, p.r, box=p.box)
    rng = np.random.default_rng(1)
    s.vx[:] = rng.normal(0.0, 0.3, s.n)
    s.vy[:] = rng.normal(0.0, 0.3, s.n)
    rebuilds = s._contacts.counters[2] if s._contacts else 0
    for _ in range(20):
        engine.advance(s, mat, 50)
        touching = set(zip(*(a.tolist() for a in (engine.contacts(s, mat)[k] for k in "ij"))))
        assert touching == brute_force_pairs(s.x, s.y, s.r)
    assert s._contacts.counters[2] > rebuilds + 5


def test_wall_candidates_hold_every_disk_near_a_wall(packing_400):
    p, mat = packing_400
    s = engine.Scene(p.x, p.y, p.r, box=p.box)
    engine.advance(s, mat, 10)
    w = engine.wall_contacts(s, mat)
    xmin, xmax, ymin, ymax = s.box
    gaps = np.stack([s.x - xmin, xmax - s.x, s.y - ymin, ymax - s.y], axis=1)
    expected = {(int(p_), int(m)) for p_, m in zip(*np.nonzero(gaps < s.r[:, None]))}
    assert set(zip(w["p"].tolist(), w["wall"].tolist())) == expected
    assert len(expected) > 20
