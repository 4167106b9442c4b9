"""Bad input raises ValueError naming the problem, and changes nothing."""

import math

import numpy as np
import pytest

import engine
from conftest import paper_material


@pytest.mark.parametrize("kw, match", [
    (dict(r=[1e-3, -1e-3]), r"r\[1\].*positive"),
    (dict(r=[1e-3, 0.0]), r"r\[1\].*positive"),
    (dict(r=[1e-3, math.nan]), r"r\[1\].*finite"),
    (dict(x=[0.01, math.nan]), r"x\[1\].*finite"),
    (dict(y=[math.inf, 0.01]), r"y\[0\].*finite"),
    (dict(x=[0.01]), r"x has 1 entries, expected 2"),
    (dict(x=[0.01, 0.2]), r"disk 1 .*outside the box"),
    (dict(y=[-0.001, 0.01]), r"disk 0 .*outside the box"),
    (dict(box=(0.1, 0.0, 0.0, 0.1)), r"xmin < xmax"),
    (dict(box=(0.0, 0.1, 0.0, math.nan)), r"box must be finite"),
])
def test_bad_scene_is_rejected_with_the_problem_named(kw, match):
    args = dict(x=[0.01, 0.03], y=[0.01, 0.01], r=[1e-3, 1e-3], box=(0.0, 0.1, 0.0, 0.1))
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        engine.Scene(**args)


def test_scene_changed_to_bad_values_is_rejected_by_advance_without_stepping():
    s = engine.Scene([0.01, 0.03], [0.01, 0.01], [1e-3, 1e-3], box=(0.0, 0.1, 0.0, 0.1))
    s.r[0] = -1.0
    with pytest.raises(ValueError, match=r"r\[0\]"):
        engine.advance(s, paper_material(), 10)
    assert s.steps == 0 and s.t == 0.0
    s.r[0] = 1e-3
    s.x[1] = 0.5
    with pytest.raises(ValueError, match="outside the box"):
        engine.advance(s, paper_material(), 10)
    assert s.steps == 0


def test_dt_above_stability_limit_is_rejected():
    mat = paper_material()
    s = engine.Scene([0.01, 0.03], [0.01, 0.01], [1e-3, 2e-3], box=(0.0, 0.1, 0.0, 0.1))
    limit = 0.5 * math.sqrt(mat.density * math.pi * 1e-6 / mat.kn)
    assert engine.critical_dt(s, mat) * 0.5 == pytest.approx(limit)
    engine.advance(s, mat, 1, dt=0.99 * limit)
    x = s.x.copy()
    with pytest.raises(ValueError, match="stability limit"):
        engine.advance(s, mat, 1, dt=1.01 * limit)
    with pytest.raises(ValueError, match="dt must be"):
        engine.advance(s, mat, 1, dt=-1.0)
    np.testing.assert_array_equal(s.x, x)
    # the automatic step is 0.2·√(m_min/kn) (docs/model.md §2)
    assert engine.safe_dt(s, mat) == pytest.approx(0.4 * limit)


def test_mass_floor_sets_the_time_step():
    mat = paper_material(mass_floor_radius=0.5e-3)
    s = engine.Scene([0.01], [0.01], [0.1e-3], box=(0.0, 0.1, 0.0, 0.1))
    assert engine.safe_dt(s, mat) == pytest.approx(1.68e-5, rel=0.01)  # docs/model.md §2


@pytest.mark.parametrize("field, value", [("kn", -1.0), ("kt", 0.0), ("friction", -0.1),
                                          ("density", math.nan), ("damping", -1.0),
                                          ("wall_friction", "a")])
def test_bad_material_names_the_field(field, value):
    kw = dict(kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=5.0)
    kw[field] = value
    with pytest.raises(ValueError, match=field):
        engine.Material(**kw)


def test_steps_must_be_a_count():
    s = engine.Scene([0.01], [0.01], [1e-3])
    with pytest.raises(ValueError, match="steps"):
        engine.advance(s, paper_material(), -1)
    with pytest.raises(ValueError, match="steps"):
        engine.advance(s, paper_material(), 1.5)
