"""Conservation laws: Newton's third law, energy, weight, the energy budget."""

import math

import numpy as np
import pytest

import engine
from conftest import paper_material, random_disks


def test_newtons_third_law_momentum_and_angular_momentum(packing_400):
    # Given a compressed packing released into free space (no walls) with random motion
    p, _ = packing_400
    rng = np.random.default_rng(2)
    s = engine.Scene(p.x, p.y, p.r, vx=rng.normal(0, 0.05, p.n),
                     vy=rng.normal(0, 0.05, p.n), omega=rng.normal(0, 5, p.n))
    mat = paper_material(0.4, damping=0.0)
    for _ in range(5):
        engine.advance(s, mat, 4)
        # Then internal forces cancel pairwise; their moments about the origin cancel
        # up to the lever gap of each contact: the two contact points lie δ apart along
        # n, so Σ(x × f + τ) = −Σ δ·ft exactly
        scale = np.abs(s.fx).max()
        assert scale > 0
        assert abs(s.fx.sum()) < 1e-12 * scale * s.n
        assert abs(s.fy.sum()) < 1e-12 * scale * s.n
        c = engine.contacts(s, mat)
        delta = c["fn"] / mat.kn
        moment = np.sum(s.x * s.fy - s.y * s.fx + s.torque) + np.sum(delta * c["ft"])
        assert abs(moment) < 1e-12 * scale * s.n * 0.05
        assert np.sum(np.abs(delta * c["ft"])) > 1e3 * abs(moment)  # the term matters
    assert len(c["i"]) > 20


def _gas_energy_error(safety, steps, seed=5):
    """Worst relative drift of the total energy of 100 disks bouncing in a rigid box."""
    x, y, r = random_disks(100, seed=seed, width=0.08, rmin=2e-3, rmax=4e-3)
    rng = np.random.default_rng(seed)
    s = engine.Scene(x, y, r, vx=rng.normal(0, 0.3, 100), vy=rng.normal(0, 0.3, 100),
                     box=(0.0, 0.08, 0.0, 0.08))
    mat = engine.Material(kn=3e8, kt=1e8, friction=0.0, density=2.7e6, damping=0.0)
    dt = safety * engine.critical_dt(s, mat)

    def total():
        e = engine.energy(s, mat)
        return e["kinetic"] + e["rotational"] + e["elastic"]

    engine.advance(s, mat, 1, dt=dt)
    e0 = total()
    worst = 0.0
    for _ in range(100):
        engine.advance(s, mat, steps // 100, dt=dt)
        worst = max(worst, abs(total() - e0) / e0)
    assert s._contacts.counters[2] > 10  # the disks moved through many neighbour lists
    return worst


def test_energy_conserved_without_damping_or_friction_over_1e5_steps():
    # Given 100 disks bouncing in a rigid box for 1e5 steps of 0.05·√(m_min/kn)
    # Then the total energy (kinetic + rotational + springs) stays within 0.1 %
    assert _gas_energy_error(0.05, 100_000) < 1e-3


def test_energy_error_is_second_order_in_dt():
    # Each contact onset between two steps costs O((ω dt)²) of the collision energy:
    # halving dt must cut the drift by about four (leap-frog is second order)
    coarse = _gas_energy_error(0.1, 25_000)
    fine = _gas_energy_error(0.05, 50_000)
    assert coarse / fine > 3.0


def test_energy_budget_closes_with_damping_friction_and_servo():
    # Given a sheared packing with damping, friction and a moving platen
    mat = paper_material(0.5)
    x, y, r = random_disks(80, seed=9, width=0.06, rmin=2e-3, rmax=3.5e-3)
    s = engine.Scene(x, y, r, vx=np.full(80, 0.1), vy=np.zeros(80),
                     box=(0.0, 0.06, 0.0, 0.06))
    engine.advance(s, mat, 1, track_energy=True)
    e0 = engine.energy(s, mat)
    engine.advance(s, mat, 20000, servo=engine.Servo(2e5), track_energy=True)
    e1 = engine.energy(s, mat)
    mech0 = e0["kinetic"] + e0["rotational"] + e0["elastic"]
    mech1 = e1["kinetic"] + e1["rotational"] + e1["elastic"]
    spent = (e1["damping_dissipated"] - e0["damping_dissipated"]
             + e1["friction_dissipated"] - e0["friction_dissipated"])
    work = e1["platen_work"] - e0["platen_work"]
    # Then mechanical energy change = platen work − dissipation, within 1 % of the flows
    assert e1["friction_dissipated"] > 0 and e1["damping_dissipated"] > 0 and work > 0
    assert mech1 - mech0 == pytest.approx(work - spent, abs=0.01 * (work + spent + mech0))


def test_settled_column_presses_the_floor_with_its_weight():
    # Given disks settling under gravity in a narrow frictionless-walled box
    g = 9.81
    mat = engine.Material(kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=20.0,
                          gravity=g)
    rng = np.random.default_rng(4)
    n = 30
    r = rng.uniform(2e-3, 3e-3, n)
    x = 0.02 + rng.uniform(-3e-3, 3e-3, n)
    y = 0.004 + np.arange(n) * 6.5e-3
    s = engine.Scene(x, y, r, box=(0.0, 0.04, 0.0, 0.5))
    settled = engine.settle(s, mat, tolerance=1e-4, max_steps=400_000)
    assert settled.converged
    left, right, bottom, top = engine.wall_forces(s, mat)
    weight = np.sum(mat.density * math.pi * r * r) * g
    # Then the floor carries the whole weight (side walls frictionless), nothing on top
    assert bottom == pytest.approx(weight, rel=1e-3)
    assert top == 0.0
    assert left > 0 or right > 0
