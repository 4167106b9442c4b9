"""Errors that help: the field an unknown one may mean, a likely unit mistake named as
such, and a sweep's error once on the sweep's own path (engine/io/spec_hints.py,
service/sweeps/expansion.py)."""

import pytest

from engine.io.spec import SpecError, load_spec
from engine.protocol import budget
from service.sweeps.expansion import SweepError, expand

BASE = {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 30,
                     "width_mm": 30.0, "seed": 1},
        "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1}}


def errors_of(spec):
    with pytest.raises(SpecError) as exc:
        budget.enforce(load_spec(spec))
    return exc.value.errors


def with_(**parts):
    spec = {k: dict(v) for k, v in BASE.items()}
    for table, values in parts.items():
        spec.setdefault(table, {}).update(values)
    return spec


def test_an_unknown_field_names_the_field_it_may_mean():
    errs = errors_of(with_(material={"frition": 0.3}))
    assert errs == [("material.frition", "unknown field (did you mean 'friction' or "
                                         "'wall_friction'?)")]
    errs = errors_of(with_(protocol={"wetting": {"kind": "lubrication", "frition": 0.2}}))
    assert ("protocol.wetting.frition", "unknown field (did you mean 'friction'?)") in errs
    assert errors_of(with_(specimen={"sed": 2})) == [
        ("specimen.sed", "unknown field (did you mean 'seed'?)")]
    # nothing close: no guess
    assert errors_of(with_(material={"colour": "red"})) == [("material.colour",
                                                             "unknown field")]
    assert errors_of({**BASE, "protokol": {}})[0] == (
        "protokol", "unknown field (did you mean 'protocol'?)")


def test_radii_in_metres_are_named_as_such_first():
    errs = errors_of(with_(specimen={"radii_mm": [0.003, 0.002]}))
    assert errs[0] == ("specimen.radii_mm",
                       "0.003 looks like metres; radii_mm is in mm (0.003 m = 3 mm)")
    assert errs[1][0] == "specimen.width_mm"       # what it broke, after the cause
    errs = errors_of(with_(specimen={"width_mm": 0.03}))
    assert errs[0] == ("specimen.width_mm",
                       "0.03 looks like metres; width_mm is in mm (0.03 m = 30 mm)")


def test_stresses_in_kpa_are_named_as_such_not_blamed_on_the_increment():
    errs = errors_of(with_(protocol={"wet_at_mpa": [400, 800, 1200],
                                     "ramp_increment_mpa": 0.05}))
    assert errs[0] == ("protocol.wet_at_mpa",
                       "1200 looks like kPa; wet_at_mpa is in MPa (1200 kPa = 1.2 MPa)")
    errs = errors_of(with_(protocol={"wet_at_mpa": [400, 800], "ramp_increment_mpa": 0.05}))
    assert errs[0][1].startswith("800 looks like kPa") and \
        errs[1][0] == "protocol.ramp_increment_mpa"      # the budget it broke, second
    errs = errors_of(with_(material={"frition": 1}, protocol={"ramp_increment_mpa": 50}))
    assert errs[0] == ("protocol.ramp_increment_mpa", "50 looks like kPa; "
                       "ramp_increment_mpa is in MPa (50 kPa = 0.05 MPa)")
    # a valid spec is never refused for a hint
    assert load_spec(with_(protocol={"wet_at_mpa": [60.0], "ramp_increment_mpa": 30.0}))


def sweep_errors(**axes):
    with pytest.raises(SweepError) as exc:
        expand(BASE, **axes)
    return exc.value.errors


def test_a_sweep_error_is_reported_once_on_the_sweeps_own_path():
    # an unknown grid field: once on the axis, with the field it may mean
    assert sweep_errors(grid={"specimen.sed": [1, 2, 3, 4, 5, 6]}) == [
        (["body", "grid", "specimen.sed"], "unknown field (did you mean 'seed'?)")]
    # one bad value of an axis: on that value's index
    [(loc, msg)] = sweep_errors(grid={"material.friction": [0.3, -1.0],
                                      "specimen.seed": [1, 2, 3]})
    assert loc == ["body", "grid", "material.friction", 1]
    assert msg == "Input should be greater than or equal to 0 (for material.friction = -1.0)"
    # the same on a zip axis
    [(loc, _)] = sweep_errors(zip_={"specimen.count": [30, 0], "specimen.seed": [1, 2]})
    assert loc == ["body", "zip", "specimen.count", 1]
    # an override's own field: on the override
    [(loc, _)] = sweep_errors(overrides=[{"material": {"friction": 0.3}},
                                         {"material": {"frition": 0.3}}],
                              grid={"specimen.seed": [1, 2]})
    assert loc == ["body", "overrides", 1, "material", "frition"]


def test_an_error_of_the_base_is_reported_once_on_the_base():
    bad = {**BASE, "material": {"friction": -2.0}}
    with pytest.raises(SweepError) as exc:
        expand(bad, grid={"specimen.seed": [1, 2, 3, 4]})
    assert exc.value.errors == [(["body", "base", "material", "friction"],
                                 "Input should be greater than or equal to 0")]
