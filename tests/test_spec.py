"""Experiment specs: validation that names the field, canonical JSON and identity."""

import json

import pytest

from engine.io.spec import SpecError, canonical_json, load_spec, spec_hash

BASE = {"specimen": {"radii_mm": [4.0, 3.0, 2.0], "fractions": [1, 1, 1], "count": 400,
                     "width_mm": 150.0, "seed": 1}}


def with_(path, value, base=BASE):
    d = json.loads(json.dumps(base))
    node = d
    keys = path.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return d


@pytest.mark.parametrize("path, value, message", [
    ("specimen.radii_mm", [4.0, -3.0, 2.0], "specimen.radii_mm.1: Input should be greater than 0"),
    ("specimen.count", "many", "specimen.count: Input should be a valid integer"),
    ("material.friction", float("nan"), "material.friction: Input should be a finite number"),
    ("material.kn_n_per_m", -1.0, "material.kn_n_per_m: Input should be greater than 0"),
    ("material.frction", 0.3, "material.frction: unknown field"),
    ("protocol.wetting.kind", "flood", "protocol.wetting.kind: Input should be 'none'"),
    ("protocol.wet_at_mpa", [], "protocol.wet_at_mpa: Value error, wet_at_mpa must list"),
    ("protocol.equilibrium.tolerance", 0.0, "protocol.equilibrium.tolerance: Input should be greater than 0"),
    ("numerics.dt_safety", 0.9, "numerics.dt_safety: Input should be less than or equal to 0.5"),
    ("specimen.fractions", [1, 1], "specimen: fractions has 2 entries, radii_mm has 3"),
])
def test_bad_field_is_named_by_its_path(path, value, message):
    with pytest.raises(SpecError) as exc:
        load_spec(with_(path, value))
    assert message.replace("Value error, ", "") in str(exc.value)


def test_breakage_wetting_needs_a_breakage_criterion():
    bad = with_("protocol.wetting", {"kind": "breakage", "ref_strength_mpa": 1.0})
    with pytest.raises(SpecError, match="needs material.breakage"):
        load_spec(bad)
    ok = with_("material.breakage", {}, bad)
    assert load_spec(ok).material.breakage.ref_strength_mpa == 10.0


def test_specimen_is_either_generated_or_inlined():
    with pytest.raises(SpecError, match="not both"):
        load_spec(with_("specimen.particles_csv", "x_mm,y_mm,r_mm\n1,1,1\n"))
    with pytest.raises(SpecError, match="missing seed"):
        load_spec({"specimen": {k: v for k, v in BASE["specimen"].items() if k != "seed"}})
    inlined = load_spec({"specimen": {"particles_csv": "x_mm,y_mm,r_mm\n1,1,1\n"}})
    assert inlined.specimen.count is None


def test_canonical_json_fills_defaults_and_the_hash_is_the_identity():
    a = load_spec(BASE)
    explicit = with_("protocol.equilibrium.tolerance", 1e-3)
    explicit = with_("material.friction", 1.482, explicit)
    b = load_spec(explicit)
    assert canonical_json(a) == canonical_json(b) and spec_hash(a) == spec_hash(b)
    assert json.loads(canonical_json(a))["protocol"]["wetting"] == {
        "kind": "lubrication", "friction": 0.286, "ref_strength_mpa": None}
    c = load_spec(with_("protocol.equilibrium.tolerance", 1e-4))
    assert spec_hash(c) != spec_hash(a)  # results depend on the tolerance
    assert len(spec_hash(a)) == 64


def test_toml_and_json_files_give_the_same_spec(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('[specimen]\nradii_mm = [4.0, 3.0, 2.0]\nfractions = [1, 1, 1]\n'
                    'count = 400\nwidth_mm = 150.0\nseed = 1\n')
    js = tmp_path / "s.json"
    js.write_text(json.dumps(BASE))
    assert spec_hash(load_spec(toml)) == spec_hash(load_spec(js)) == spec_hash(load_spec(BASE))
    with pytest.raises(SpecError, match="not valid TOML"):
        load_spec("[specimen\n")
    with pytest.raises(SpecError, match="no such spec file"):
        load_spec(tmp_path / "missing.toml")


def test_examples_validate():
    from pathlib import Path

    ex = Path(__file__).resolve().parent.parent / "examples"
    lub = load_spec(ex / "paper_lubrication.toml")
    brk = load_spec(ex / "paper_breakage.toml")
    assert lub.protocol.reference_curve and lub.protocol.wetting.friction == 0.286
    assert brk.material.breakage.ref_strength_mpa == 10.0
    assert brk.protocol.wetting.ref_strength_mpa == 1.0 and brk.specimen.count == 90
