"""Two-disk collisions against closed forms (eq. 1, docs/model.md §2)."""

import math

import numpy as np
import pytest

import engine

KN = 3e8


def head_on(r1, r2, v1, v2, damping=0.0, dt_fraction=1e-3):
    mat = engine.Material(kn=KN, kt=1e8, friction=0.0, density=2.7e6, damping=damping)
    m1, m2 = (mat.density * math.pi * r * r for r in (r1, r2))
    m_eff = m1 * m2 / (m1 + m2)
    t_contact = math.pi * math.sqrt(m_eff / KN)
    dt = dt_fraction * t_contact
    gap = 1e-6
    s = engine.Scene([0.0, r1 + r2 + gap], [0.0, 0.0], [r1, r2], vx=[v1, v2])
    steps_in_contact = 0
    before = after = None
    for _ in range(20000):
        was = len(engine.contacts(s, mat)["i"]) > 0
        if not was and steps_in_contact == 0:
            before = (s.vx.copy(), engine.energy(s, mat))
        engine.advance(s, mat, 1, dt=dt)
        now = len(engine.contacts(s, mat)["i"]) > 0
        steps_in_contact += now
        if steps_in_contact and not now:
            after = (s.vx.copy(), engine.energy(s, mat))
            break
    assert after is not None, "the disks never separated"
    return mat, (m1, m2), t_contact, steps_in_contact * dt, before, after


def test_elastic_equal_disks_exchange_velocities_and_last_pi_sqrt_m_over_k():
    # Given two equal disks meeting head on, no damping, no friction
    mat, _, t_c, duration, before, after = head_on(3e-3, 3e-3, 0.1, -0.05)
    # Then they exchange velocities, keep their kinetic energy, and touch for π√(m_eff/kn)
    np.testing.assert_allclose(after[0], [-0.05, 0.1], rtol=1e-3)
    assert after[1]["kinetic"] == pytest.approx(before[1]["kinetic"], rel=1e-4)
    assert duration == pytest.approx(t_c, rel=0.01)


def test_elastic_unequal_disks_conserve_momentum_and_energy():
    mat, (m1, m2), t_c, duration, before, after = head_on(4e-3, 2e-3, 0.2, 0.0)
    v1, v2 = after[0]
    # closed-form 1D elastic collision
    assert v1 == pytest.approx((m1 - m2) / (m1 + m2) * 0.2, rel=1e-3)
    assert v2 == pytest.approx(2 * m1 / (m1 + m2) * 0.2, rel=1e-3)
    assert after[1]["kinetic"] == pytest.approx(before[1]["kinetic"], rel=1e-4)
    assert duration == pytest.approx(t_c, rel=0.01)


def test_restitution_under_global_damping_matches_damped_oscillator():
    # eq. (1) damps absolute velocities at rate α; for equal disks the relative motion is
    # a damped oscillator x'' = -ω² x - α x', so the contact lasts π/ω_d and the relative
    # velocity shrinks by e = exp(-α π / (2 ω_d)).
    alpha = 400.0  # large, so that the effect is measurable within one contact
    r = 3e-3
    mat, (m1, _), _, duration, before, after = head_on(r, r, 0.1, -0.1, damping=alpha,
                                                        dt_fraction=2e-4)
    omega = math.sqrt(KN / (m1 / 2))
    omega_d = math.sqrt(omega ** 2 - alpha ** 2 / 4)
    e_expected = math.exp(-alpha * math.pi / (2 * omega_d))
    e = (after[0][1] - after[0][0]) / (before[0][0] - before[0][1])
    assert e == pytest.approx(e_expected, rel=0.01)
    assert duration == pytest.approx(math.pi / omega_d, rel=0.01)
    assert e < 0.9  # the test sees damping at all
