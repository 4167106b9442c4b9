"""Kernel forces and steps against the plain-Python twin in tests/naive.py."""

import numpy as np
import pytest

import engine
import naive
from conftest import paper_material


def _small_scene(seed):
    # 20 disks on a jittered grid, squeezed so that neighbours and walls overlap
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(5), np.arange(4))
    x = 0.004 + 0.0075 * gx.ravel() + rng.uniform(-5e-4, 5e-4, 20)
    y = 0.004 + 0.0075 * gy.ravel() + rng.uniform(-5e-4, 5e-4, 20)
    r = rng.uniform(3.4e-3, 4.2e-3, 20)
    s = engine.Scene(x, y, r, vx=rng.normal(0, 0.05, 20), vy=rng.normal(0, 0.05, 20),
                     omega=rng.normal(0, 10, 20), box=(0.0, 0.038, 0.0, 0.030))
    return s


def _naive_state(s, mat):
    st = dict(x=s.x.tolist(), y=s.y.tolist(), vx=s.vx.tolist(), vy=s.vy.tolist(),
              w=s.omega.tolist(), r=s.r.tolist(), box=s.box, hist={}, wall_hist={})
    fx, fy, tq, hist, wall_hist, _ = naive.forces(
        st["x"], st["y"], st["vx"], st["vy"], st["w"], st["r"], st["box"], mat.kn, mat.kt,
        mat.friction, mat.wall_friction, 0.0, {}, {})
    st.update(fx=fx, fy=fy, tq=tq, hist=hist, wall_hist=wall_hist)
    return st


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_forces_equal_python_reference_on_20_disks(seed):
    mat = paper_material(0.3, wall_friction=0.2)
    s = _small_scene(seed)
    ref = _naive_state(s, mat)
    engine.advance(s, mat, 0)  # forces of the initial state, no history yet
    assert len(engine.contacts(s, mat)["i"]) > 15
    assert len(engine.wall_contacts(s, mat)["p"]) >= 3
    np.testing.assert_allclose(s.fx, ref["fx"], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(s.fy, ref["fy"], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(s.torque, ref["tq"], rtol=1e-12, atol=1e-12)


def test_trajectory_equals_python_reference_with_friction_and_walls():
    # 200 steps with sliding, sticking, wall friction and contacts opening and closing
    mat = paper_material(0.3, wall_friction=0.2)
    s = _small_scene(4)
    ref = _naive_state(s, mat)
    dt = engine.safe_dt(s, mat)
    for _ in range(200):
        naive.step(ref, mat, dt)
    engine.advance(s, mat, 200, dt=dt)
    scale_f = np.abs(ref["fx"]).max()
    np.testing.assert_allclose(s.x, ref["x"], rtol=0, atol=1e-13)
    np.testing.assert_allclose(s.vx, ref["vx"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.omega, ref["w"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(s.fx, ref["fx"], rtol=0, atol=1e-7 * scale_f)
    np.testing.assert_allclose(s.torque, ref["tq"], rtol=0, atol=1e-7 * scale_f * 4e-3)
    c = engine.contacts(s, mat)
    ft_ref = np.array([ref["hist"][(i, j)] for i, j in zip(c["i"].tolist(), c["j"].tolist())])
    np.testing.assert_allclose(c["ft"], ft_ref, rtol=0, atol=1e-7 * scale_f)
    # the comparison covered sliding contacts
    assert np.sum(np.abs(c["ft"]) >= mat.friction * c["fn"] * (1 - 1e-9)) >= 1
