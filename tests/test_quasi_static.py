"""The quasi-static measure (docs/model.md §7): the inertial number comes from the disks'
own motion, so a collapse that leaves the platen off contact is flagged."""

import numpy as np
import pytest

from engine.protocol import stages as protocol
from engine.physics.dynamics import advance, critical_dt, wall_forces
from engine.physics.equilibrium import inertial_number
from engine.physics.material import Material, Servo
from engine.physics.scene import Scene
from engine.io.spec import load_spec
from engine.physics.specimen import dense_packing

TARGET = 2e5
MAT = Material(kn=3e8, kt=1e8, friction=0.286, density=2.7e6, damping=5.0,
               mass_floor_radius=0.5e-3)


def _loaded():
    return dense_packing([3e-3, 2e-3], [1, 1], 60, 40e-3, MAT, seed=3, sigma_v=TARGET,
                         tolerance=1e-3)


def _delete_quarter(s):
    keep = np.random.default_rng(0).random(s.n) > 0.25
    return Scene(s.x[keep], s.y[keep], s.r[keep], box=s.box)


def _platen_measure(s, top_before, steps, dt):
    """The former measure: the platen's strain rate, 0 while it touches nothing."""
    sv = wall_forces(s, MAT)[3] / s.width
    rate = abs(s.box[3] - top_before) / (s.height * steps * dt)
    return rate * 2.0 * np.mean(s.r) * np.sqrt(MAT.density / sv) if sv > 0 else 0.0


def test_collapse_after_deleting_grains_is_flagged():
    s = _loaded()
    servo = Servo(TARGET)
    dt = 0.2 * critical_dt(s, MAT)
    advance(s, MAT, 100, dt=dt, servo=servo)
    static = inertial_number(s, MAT.density, TARGET)
    assert static < 1e-4                       # the settled specimen is quasi-static
    s = _delete_quarter(s)
    dt = 0.2 * critical_dt(s, MAT)
    new_off, old_off = [], []
    for _ in range(60):
        top = s.box[3]
        advance(s, MAT, 100, dt=dt, servo=servo)
        if wall_forces(s, MAT)[3] == 0.0:      # the platen is off contact
            new_off.append(inertial_number(s, MAT.density, TARGET))
            old_off.append(_platen_measure(s, top, 100, dt))
    assert len(new_off) >= 5
    assert max(old_off) == 0.0                 # what the platen measure recorded
    assert max(new_off) > 1e-2 > 100 * static  # the collapse, seen by the disks


def test_inertial_number_of_a_uniform_strain_rate():
    # disks moving at vy = −ε̇·y in a box of height H: mean speed ε̇H/2 -> I = ε̇·d̄·√(ρ/σ)
    y = np.linspace(0.005, 0.095, 10)
    s = Scene(np.full(10, 0.02), y, np.full(10, 0.002), vy=-0.3 * y, box=(0, 0.04, 0, 0.1))
    expect = 0.3 * 0.004 * np.sqrt(2.7e6 / 1e5) * (np.mean(y) / 0.05)
    assert inertial_number(s, 2.7e6, 1e5) == pytest.approx(expect, rel=1e-12)
    assert inertial_number(s, 2.7e6, 0.0) == 0.0


def test_protocol_records_the_collapse():
    spec = load_spec({"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 60,
                                   "width_mm": 40.0, "seed": 3},
                      "material": {"friction": 0.286},
                      "protocol": {"wet_at_mpa": [0.2], "ramp_increment_mpa": 0.1}})
    ctx = protocol.Context(spec, None, None)
    ctx.cursor["stage"] = next(i for i, st in enumerate(ctx.stages) if st[0] == "wet")
    ctx.scene = _delete_quarter(_loaded())
    protocol.settle(ctx, {}, protocol.wet_material(spec), TARGET)
    qs = ctx.records["quasi_static"]["wetting_0.200MPa"]
    assert qs["max_inertial_number"] > 1e-2
