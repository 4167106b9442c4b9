"""specimen.compaction_friction and a specimen preparation that does not depend on the
ramp increment or the equilibrium tolerance (docs/model.md §8)."""

import json

import numpy as np
import pytest

from engine.protocol import stages as protocol
from engine.analysis import void_ratio
from engine.io.spec import SpecError, canonical_json, load_spec, spec_hash


def _spec(**kw):
    spec = {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 60,
                         "width_mm": 40.0, "seed": 4},
            "material": {"friction": 1.482},
            "protocol": {"wet_at_mpa": [0.2], "ramp_increment_mpa": 0.05}}
    for path, value in kw.items():
        node = spec
        *head, last = path.split("__")
        for k in head:
            node = node.setdefault(k, {})
        node[last] = value
    return load_spec(spec)


def test_unset_compaction_friction_is_absent_from_the_canonical_json():
    plain = _spec()
    assert "compaction_friction" not in json.loads(canonical_json(plain))["specimen"]
    assert plain.specimen.compaction_friction is None
    set_ = _spec(specimen__compaction_friction=0.2)
    assert json.loads(canonical_json(set_))["specimen"]["compaction_friction"] == 0.2
    assert spec_hash(set_) != spec_hash(plain)
    # a spec read back from its canonical JSON has the same hash
    assert spec_hash(load_spec(canonical_json(plain))) == spec_hash(plain)
    assert spec_hash(load_spec(canonical_json(set_))) == spec_hash(set_)


@pytest.mark.parametrize("value,msg", [(-0.1, "greater than or equal to 0"),
                                       ("a", "valid number")])
def test_bad_compaction_friction_is_named(value, msg):
    with pytest.raises(SpecError) as exc:
        _spec(specimen__compaction_friction=value)
    assert any(p == "specimen.compaction_friction" and msg in m for p, m in exc.value.errors)


def test_compaction_friction_with_a_csv_is_refused():
    with pytest.raises(SpecError) as exc:
        load_spec({"specimen": {"particles_csv": "x_mm,y_mm,r_mm\n5,5,2\n",
                                "compaction_friction": 0.2}})
    assert "compaction_friction" in str(exc.value)


def test_compaction_friction_packs_denser():
    mat = protocol.dry_material(_spec())
    loose = protocol.make_specimen(_spec(), mat)
    dense = protocol.make_specimen(_spec(specimen__compaction_friction=0.2), mat)
    e = [void_ratio(s.r, s.width, s.height) for s in (loose, dense)]
    assert e[1] < e[0] - 0.01


def test_preparation_ignores_ramp_increment_and_tighter_tolerance():
    mat = protocol.dry_material(_spec())
    ref = protocol.make_specimen(_spec(), mat)
    for variant in (_spec(protocol__ramp_increment_mpa=0.1),
                    _spec(protocol__equilibrium={"tolerance": 1e-4})):
        assert spec_hash(variant) != spec_hash(_spec())
        other = protocol.make_specimen(variant, mat)
        for k in ("x", "y", "r", "vx", "vy"):
            np.testing.assert_array_equal(getattr(other, k), getattr(ref, k))
        assert other.box == ref.box
