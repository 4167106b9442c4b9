"""Tangential springs, the Coulomb cap, rolling and history across rebuilds."""

import math

import numpy as np
import pytest

import engine


def test_disk_sliding_on_frictional_floor_ends_rolling_at_two_thirds():
    # Given a disk resting on a frictional floor under gravity, sliding without spin
    r, v0, g = 3e-3, 0.5, 9.81
    mat = engine.Material(kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=0.0,
                          wall_friction=0.3, gravity=g)
    m = mat.density * math.pi * r * r
    y0 = r - m * g / mat.kn  # resting overlap
    s = engine.Scene([0.05], [y0], [r], vx=[v0], box=(0.0, 10.0, 0.0, 1.0))
    # When friction has acted for much longer than the sliding time v0/(3 μ g)
    t_slide = v0 / (3 * mat.wall_friction * g)
    dt = engine.safe_dt(s, mat)
    engine.advance(s, mat, int(3 * t_slide / dt), dt=dt)
    # Then it rolls without slipping at 2/3 of its initial speed (I = m r²/2); the stuck
    # tangential spring oscillates undamped, so average over many of its periods
    vx, spin = [], []
    for _ in range(500):
        engine.advance(s, mat, 3, dt=dt)
        vx.append(s.vx[0])
        spin.append(-s.omega[0] * r)
    assert np.mean(vx) == pytest.approx(2 / 3 * v0, rel=0.01)
    assert np.mean(spin) == pytest.approx(np.mean(vx), rel=0.01)
    # and the energy lost equals the friction dissipation (energy budget)
    e = engine.energy(s, mat)
    ke0 = 0.5 * m * v0 ** 2
    lost = ke0 - e["kinetic"] - e["rotational"]
    assert lost == pytest.approx(ke0 / 3, rel=0.02)
    assert e["friction_dissipated"] == pytest.approx(lost, rel=0.02)


def test_coulomb_cap_holds_at_every_contact_after_shearing(packing_400):
    scene0, mat = packing_400
    s = engine.Scene(scene0.x, scene0.y, scene0.r, box=scene0.box)
    # Given a packed specimen sheared by an imposed velocity field, then free
    rng = np.random.default_rng(7)
    s.vx[:] = 0.05 * (s.y - s.y.mean()) / s.height  # simple shear
    s.omega[:] = rng.normal(0.0, 2.0, s.n)
    engine.advance(s, mat, 300, servo=engine.Servo(2e5))
    c = engine.contacts(s, mat)
    w = engine.wall_contacts(s, mat)
    # Then |ft| <= μ fn at every disk contact and at every wall contact, and many sit on it
    assert np.all(np.abs(c["ft"]) <= mat.friction * c["fn"] * (1 + 1e-12))
    assert np.all(np.abs(w["ft"]) <= mat.wall_friction * w["fn"] * (1 + 1e-12) + 0.0)
    sliding = np.abs(c["ft"]) >= mat.friction * c["fn"] * (1 - 1e-9)
    assert sliding.sum() > 10
    assert np.all(c["fn"] > 0)


def test_tangential_history_survives_forced_neighbour_rebuilds(packing_400):
    scene0, mat = packing_400
    runs = []
    for rebuild_every in (0, 1, 7):
        s = engine.Scene(scene0.x, scene0.y, scene0.r, box=scene0.box)
        s.vx[:] = 0.02 * (s.y - s.y.mean()) / s.height
        engine.advance(s, mat, 400, servo=engine.Servo(2e5), rebuild_every=rebuild_every)
        runs.append((s, engine.contacts(s, mat)))
    base, cb = runs[0]
    assert np.count_nonzero(cb["ft"]) > 100  # history matters in this run
    for s, c in runs[1:]:
        # the same forces, bitwise, whether or not the list was rebuilt every step
        assert s._contacts.counters[2] > base._contacts.counters[2] + 50
        np.testing.assert_array_equal(c["ft"], cb["ft"])
        np.testing.assert_array_equal(s.fx, base.fx)
        np.testing.assert_array_equal(s.x, base.x)


def test_history_is_lost_without_carrying_it(packing_400):
    # Control for the test above: zeroing the history at each rebuild changes the forces,
    # so equality there is not an accident.
    scene0, mat = packing_400
    out = []
    for wipe in (False, True):
        s = engine.Scene(scene0.x, scene0.y, scene0.r, box=scene0.box)
        s.vx[:] = 0.02 * (s.y - s.y.mean()) / s.height
        for _ in range(4):
            engine.advance(s, mat, 100)
            if wipe:
                s._contacts.pair_ft[:] = 0.0
        out.append(s.x.copy())
    assert np.max(np.abs(out[0] - out[1])) > 1e-7
