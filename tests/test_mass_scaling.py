"""Mass scaling is damping: with gravity off and the servo limited per step, scaling the
density by s at damping α gives the run at the density with damping α·√s.

The time step is Δt = dt_safety·√(m_min/kn) ∝ √ρ, so eq. (1)'s displacement per step,
v⁺Δt = [(1 − αΔt/2)·vΔt + F·Δt²/m] / (1 + αΔt/2), depends on ρ only through αΔt (Δt²/m
does not change), and so do the servo (its speed cap and gain act per step) and the
friction slip (a displacement per step). With s = 1/4 every rescaling is by a power of
two, exact in floating point, so the two runs agree bit for bit; for other factors they
agree in exact arithmetic, and round-off then grows as in any granular packing."""

import copy

import numpy as np

import engine
from engine.physics.dynamics import advance
from engine.physics.material import Material, Servo
from engine.physics.specimen import dense_packing


def _material(density, damping):
    return Material(kn=3e8, kt=1e8, friction=0.5, density=density, damping=damping,
                    mass_floor_radius=5e-4)


def test_quarter_density_is_half_damping_bitwise():
    light, heavy = _material(2.7e6 / 4, 5.0), _material(2.7e6, 2.5)
    s = dense_packing([4e-3, 3e-3, 2e-3], [1, 1, 1], 60, 0.05, heavy, seed=3)
    a, b = copy.deepcopy(s), copy.deepcopy(s)
    b.vx, b.vy, b.omega = 2 * b.vx, 2 * b.vy, 2 * b.omega   # same displacement per step
    advance(a, heavy, 5000, servo=Servo(sigma_v=4e5))
    advance(b, light, 5000, servo=Servo(sigma_v=4e5))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.y, b.y)
    assert np.array_equal(2 * a.vx, b.vx) and np.array_equal(a.box_array(), b.box_array())
    # whereas the same density at the other damping is another trajectory
    c = copy.deepcopy(s)
    advance(c, _material(2.7e6, 5.0), 5000, servo=Servo(sigma_v=4e5))
    assert np.abs(c.x - a.x).max() > 1e-9


def test_whole_run_depends_on_density_and_damping_only_through_their_product(tmp_path):
    spec = {"specimen": {"radii_mm": [4.0, 3.0, 2.0], "fractions": [1, 1, 1], "count": 40,
                         "width_mm": 40.0, "seed": 2},
            "material": {"friction": 1.482, "density_kg_m3": 2.7e6, "damping_per_s": 2.5},
            "protocol": {"wet_at_mpa": [0.3], "ramp_increment_mpa": 0.15,
                         "wetting": {"kind": "lubrication", "friction": 0.286}}}
    light = copy.deepcopy(spec)
    light["material"].update(density_kg_m3=2.7e6 / 4, damping_per_s=5.0)
    a = engine.run(spec, tmp_path / "a.h5")
    b = engine.run(light, tmp_path / "b.h5")
    wa, wb = a["wetting"][0], b["wetting"][0]
    for k in ("e_before", "e_after", "k0_before", "k0_after", "steps", "mean_fn_after_kn"):
        assert wa[k] == wb[k], k
    assert a["compression"] == b["compression"]
    assert a["quasi_static"]["max_inertial_number"] == \
        b["quasi_static"]["max_inertial_number"]
