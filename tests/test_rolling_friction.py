"""Rolling resistance (material.rolling_friction) against its closed forms, and the
platen friction (material.platen_friction) acting on the bottom and top walls only."""

import dataclasses
import math

import numpy as np
import pytest

import engine
from engine.io.state_io import scene_from_dict, scene_to_dict

R, G = 3e-3, 9.81


def disk_on_floor(mu_r, omega0):
    """A frictionless disk resting on the floor under gravity, spinning at omega0."""
    mat = engine.Material(kn=3e8, kt=1e8, friction=0.0, density=2.7e6, damping=0.0,
                          gravity=G, rolling_friction=mu_r)
    m = mat.density * math.pi * R * R
    s = engine.Scene([0.05], [R - m * G / mat.kn], [R], omega=[omega0],
                     box=(0.0, 0.1, 0.0, 1.0))
    inertia = 0.5 * m * R * R
    return s, mat, inertia, mat.kt * R * R  # kr = kt·R*², R* = r at a wall


def test_below_the_cap_the_rolling_spring_stops_the_spin_after_a_quarter_period():
    # Given a slow spin: the peak moment ω0·√(kr·I) stays below μr·R·Fn
    s, mat, inertia, kr = disk_on_floor(0.5, 1.0)
    cap = 0.5 * R * engine.wall_contacts(s, mat)["fn"][0]
    amplitude = 1.0 * math.sqrt(kr * inertia)
    assert amplitude < 0.6 * cap
    big_omega = math.sqrt(kr / inertia)
    dt = 1e-6
    # When it turns, the moment is the torsional spring's: M = −(ω0/Ω)·kr·sin(Ωt)
    moments, spins = [], []
    for _ in range(2000):
        engine.advance(s, mat, 1, dt=dt)
        moments.append(s.torque[0])
        spins.append(s.omega[0])
    t = dt * np.arange(1, 2001)
    expected = -amplitude * np.sin(big_omega * t)
    assert np.max(np.abs(np.array(moments) - expected)) < 3e-3 * amplitude
    # Then the spin first stops at t = π/(2Ω) and nothing was dissipated
    first_stop = t[np.argmax(np.array(spins) <= 0.0)]
    assert first_stop == pytest.approx(math.pi / (2 * big_omega), abs=3 * dt)
    assert engine.energy(s, mat)["friction_dissipated"] == 0.0
    assert abs(s.vx[0]) < 1e-12  # no friction: the floor exerts no tangential force


def test_above_the_cap_a_constant_moment_decelerates_the_spin_at_mu_r_R_Fn_over_I():
    # Given a fast spin: the moment saturates at μr·R·Fn at once
    omega0, mu_r = 20.0, 0.1
    s, mat, inertia, kr = disk_on_floor(mu_r, omega0)
    fn = engine.wall_contacts(s, mat)["fn"][0]
    cap = mu_r * R * fn
    dt = 2e-6
    engine.advance(s, mat, 50, dt=dt)
    # When it spins down, the moment stays exactly at −cap and ω falls linearly
    assert s.torque[0] == pytest.approx(-cap, rel=1e-9)
    w1, t1 = s.omega[0], s.t
    engine.advance(s, mat, 5000, dt=dt)
    assert s.torque[0] == pytest.approx(-cap, rel=1e-9)
    assert (w1 - s.omega[0]) / (s.t - t1) == pytest.approx(cap / inertia, rel=1e-6)
    # Then it stops at t = I·ω0/cap (plus half the short elastic phase)
    steps = 0
    while s.omega[0] > 0.0:
        engine.advance(s, mat, 1, dt=dt)
        steps += 1
        assert steps < 100_000
    t_stop = inertia * omega0 / cap + 0.5 * (cap / kr) / omega0
    assert s.t == pytest.approx(t_stop, rel=1e-3)
    # and stays stopped: the spring only rocks it, at most cap/√(kr·I) either way
    spins = []
    for _ in range(3000):
        engine.advance(s, mat, 1, dt=dt)
        spins.append(abs(s.omega[0]))
    assert max(spins) <= 1.01 * cap / math.sqrt(kr * inertia)
    # and the energy lost to the plastic rolling is the spin energy less what is left
    e = engine.energy(s, mat)
    spring = 0.5 * s.torque[0] ** 2 / kr
    lost = 0.5 * inertia * omega0 ** 2 - e["rotational"] - spring
    assert e["friction_dissipated"] == pytest.approx(lost, rel=1e-3)


def pair(mu_r, w0, w1):
    mat = engine.Material(kn=3e8, kt=1e8, friction=0.0, density=2.7e6, damping=0.0,
                          rolling_friction=mu_r)
    r0, r1 = 3e-3, 2e-3
    s = engine.Scene([0.0, r0 + r1 - 1e-5], [0.0, 0.0], [r0, r1], omega=[w0, w1])
    return s, mat, r0 * r1 / (r0 + r1)


def test_disk_pair_moment_opposes_the_relative_rotation_with_stiffness_kt_R_star_squared():
    # Given two touching disks turning at different rates (no sliding friction)
    s, mat, reff = pair(0.5, 2.0, 12.0)
    dt = 1e-6
    # When one step turns them
    engine.advance(s, mat, 1, dt=dt)
    # Then the moments are ∓kt·R*²·(ω1 − ω0)·dt, equal and opposite
    expected = -mat.kt * reff ** 2 * (12.0 - 2.0) * dt
    assert s.torque[1] == pytest.approx(expected, rel=1e-12)
    assert s.torque[0] == -s.torque[1]
    # and with a small μr the moment is capped at μr·R*·Fn of the contact
    s, mat, reff = pair(1e-4, 2.0, 12.0)
    engine.advance(s, mat, 1, dt=dt)
    fn = engine.contacts(s, mat)["fn"][0]
    assert s.torque[1] == pytest.approx(-1e-4 * reff * fn, rel=1e-12)


def test_rolling_history_survives_rebuilds_and_a_saved_state(packing_400):
    scene0, mat0 = packing_400
    mat = dataclasses.replace(mat0, rolling_friction=0.2)
    runs = []
    for every in (0, 7):
        s = engine.Scene(scene0.x, scene0.y, scene0.r, box=scene0.box)
        s.omega[:] = 50.0 * np.sin(np.arange(s.n))
        engine.advance(s, mat, 600, servo=engine.Servo(2e5), rebuild_every=every)
        runs.append(s)
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    np.testing.assert_array_equal(runs[0].torque, runs[1].torque)
    st = runs[0]._contacts
    assert np.count_nonzero(st.pair_mr) > 100
    # a state saved mid-run continues bitwise (the rolling moments are in it)
    copy = scene_from_dict(scene_to_dict(runs[0]))
    for s in (runs[0], copy):
        engine.advance(s, mat, 300, servo=engine.Servo(2e5))
    np.testing.assert_array_equal(runs[0].omega, copy.omega)
    # and without rolling resistance the moments are dropped, not applied
    engine.advance(copy, mat0, 1)
    assert not copy._contacts.pair_mr.any() and not copy._contacts.wall_mr.any()


def four_wall_scene():
    """One disk pressed into each wall, sliding along it."""
    r, h = 0.01, 1e-4
    x = [r - h, 0.1 - r + h, 0.05, 0.05]
    y = [0.05, 0.05, r - h, 0.1 - r + h]
    return engine.Scene(x, y, [r] * 4, vx=[0.0, 0.0, 0.1, -0.1], vy=[0.1, -0.1, 0.0, 0.0],
                        box=(0.0, 0.1, 0.0, 0.1))


def wall_ft_after_a_step(**kw):
    mat = engine.Material(kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=0.0, **kw)
    s = four_wall_scene()
    engine.advance(s, mat, 1, dt=1e-6)
    w = engine.wall_contacts(s, mat)
    return dict(zip(w["wall"].tolist(), w["ft"].tolist())), s


def test_platen_friction_acts_on_the_bottom_and_top_walls_only():
    both, s_both = wall_ft_after_a_step(wall_friction=0.3)
    sides, _ = wall_ft_after_a_step(wall_friction=0.3, platen_friction=0.0)
    platens, _ = wall_ft_after_a_step(wall_friction=0.0, platen_friction=0.3)
    same, s_same = wall_ft_after_a_step(wall_friction=0.3, platen_friction=0.3)
    assert all(both[w] != 0.0 for w in range(4))
    # the side walls (0, 1) keep their friction, the platens (2, 3) lose it, and back
    assert [sides[w] for w in (0, 1)] == [both[w] for w in (0, 1)]
    assert [sides[w] for w in (2, 3)] == [0.0, 0.0]
    assert [platens[w] for w in (2, 3)] == [both[w] for w in (2, 3)]
    assert [platens[w] for w in (0, 1)] == [0.0, 0.0]
    # platen_friction equal to wall_friction is the unset default, bitwise
    assert same == both
    np.testing.assert_array_equal(s_same.x, s_both.x)


def test_material_keeps_its_positional_arguments_and_checks_the_new_ones():
    m = engine.Material(3e8, 1e8, 0.5, 2.7e6, 5.0, 0.3)
    assert (m.wall_friction, m.platen, m.rolling_friction) == (0.3, 0.3, 0.0)
    assert engine.Material(3e8, 1e8, 0.5, 2.7e6, 5.0, 0.3, platen_friction=0.1).platen == 0.1
    with pytest.raises(TypeError):
        engine.Material(3e8, 1e8, 0.5, 2.7e6, 5.0, 0.3, 0.0, 0.0, 0.1)
    with pytest.raises(ValueError, match="rolling_friction"):
        engine.Material(3e8, 1e8, 0.5, 2.7e6, 5.0, rolling_friction=-1.0)
    with pytest.raises(ValueError, match="platen_friction"):
        engine.Material(3e8, 1e8, 0.5, 2.7e6, 5.0, platen_friction=float("nan"))
    with pytest.raises(ValueError, match="speed_cap"):
        engine.Servo(1e5, speed_cap=0.0)
