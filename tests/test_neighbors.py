"""The slow twin of the neighbour search: cell-list/Verlet pairs equal brute force."""

import numpy as np

import engine
from engine.physics.kernels.neighbors import brute_force_pairs
from conftest import paper_material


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


def test_buffer_overflow_grows_and_changes_nothing(packing_400):
    # Given a contact table far too small for the packing
    p, mat = packing_400
    runs = []
    for tiny in (False, True):
        s = engine.Scene(p.x, p.y, p.r, box=p.box)
        s.vx[:] = 0.2 * np.sin(s.y * 400.0)
        engine.advance(s, mat, 0)
        if tiny:
            from engine.physics.scene import ContactState
            st = ContactState(s.n, s._contacts.skin)
            st.pair_i, st.pair_j, st.pair_ft = (a[:8] for a in (st.pair_i, st.pair_j,
                                                                  st.pair_ft))
            st._alloc_tmp(8)
            st.wc_p, st.wc_w = st.wc_p[:2], st.wc_w[:2]
            s._contacts = st
        engine.advance(s, mat, 2000)
        runs.append(s)
    # Then the buffers grew and the run is bitwise the same as with room to spare
    assert runs[1]._contacts.pair_j.shape[0] > 400
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    np.testing.assert_array_equal(runs[0].fx, runs[1].fx)


def test_walls_moved_between_calls_push_the_disks(packing_400):
    p, mat = packing_400
    s = engine.Scene(p.x, p.y, p.r, box=p.box)
    engine.advance(s, mat, 100)
    left0 = engine.wall_forces(s, mat)[0]
    xmin, xmax, ymin, ymax = s.box
    # When the left wall is moved 0.5 mm inwards (more than the Verlet skin)
    s.box = (xmin + 5e-4, xmax, ymin, ymax)
    left1 = engine.wall_forces(s, mat)[0]
    # Then its contacts are found at once and it is pushed back harder
    w = engine.wall_contacts(s, mat)
    gaps = s.x - s.box[0]
    assert set(w["p"][w["wall"] == 0].tolist()) == set(np.flatnonzero(gaps < s.r).tolist())
    assert left1 > left0 + 5 * 5e-4 * mat.kn  # at least five disks squeezed by 0.5 mm
    engine.advance(s, mat, 2000)
    assert np.all(s.x > s.box[0])
