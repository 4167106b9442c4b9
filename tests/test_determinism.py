"""Same input, same numbers: bitwise, however the run is chunked."""

import numpy as np

import engine
from conftest import paper_material

FIELDS = ("x", "y", "vx", "vy", "omega", "fx", "fy", "torque")


def _run(p, mat, chunks):
    s = engine.Scene(p.x, p.y, p.r, box=p.box)
    s.vx[:] = 0.02 * np.sin(s.y * 300.0)
    for k in chunks:
        engine.advance(s, mat, k, servo=engine.Servo(6e5))
    return s


def test_same_input_gives_bitwise_identical_output(packing_400):
    p, mat = packing_400
    a = _run(p, mat, [3000])
    b = _run(p, mat, [3000])
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.box == b.box and a.t == b.t


def test_chunked_run_equals_one_call_bitwise(packing_400):
    # what a worker does (advance in chunks, read the state between) changes nothing
    p, mat = packing_400
    a = _run(p, mat, [3000])
    b = _run(p, mat, [1, 999, 500, 1500])
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.box == b.box
    np.testing.assert_array_equal(engine.contacts(a, mat)["ft"], engine.contacts(b, mat)["ft"])


def test_dense_packing_is_seeded():
    mat = paper_material(0.5)
    args = ([3e-3, 2e-3], [0.5, 0.5], 60, 0.04, mat)
    a = engine.dense_packing(*args, seed=5, sigma_v=1e5, tolerance=1e-2)
    b = engine.dense_packing(*args, seed=5, sigma_v=1e5, tolerance=1e-2)
    c = engine.dense_packing(*args, seed=6, sigma_v=1e5, tolerance=1e-2)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.r, b.r)
    assert a.box == b.box
    assert not np.array_equal(a.x, c.x)
