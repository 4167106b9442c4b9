"""The optional spec fields (material.platen_friction, material.rolling_friction,
numerics.servo_gain, numerics.servo_speed_cap, protocol.equilibrium.relax_steps): out
of the canonical JSON at their defaults, in the stage keys of the stages they change, and
the relaxation check they add to the summary."""

import copy
import json

import numpy as np
import pytest

import engine
from engine.io.spec import SpecError, canonical_json, load_spec, spec_hash
from engine.protocol.stage_keys import stage_keys
from engine.protocol.stages import dry_material, plan, servo

BASE = {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 40,
                     "width_mm": 40.0, "seed": 2},
        "protocol": {"wet_at_mpa": [0.2], "ramp_increment_mpa": 0.1}}
# computed by the code before these fields existed (the commit before them)
BASE_HASH = "19f222b06c39821ee6951acdf9ae13f79cc30f39a3b1a61f7f250d1518d5d97a"

DEFAULTS = [("material", "platen_friction", None), ("material", "rolling_friction", 0.0),
            ("numerics", "servo_gain", 0.5), ("numerics", "servo_speed_cap", 1e-3),
            ("protocol.equilibrium", "relax_steps", 0)]


def with_field(section, name, value, base=BASE):
    spec = copy.deepcopy(base)
    node = spec
    for key in section.split("."):
        node = node.setdefault(key, {})
    node[name] = value
    return spec


def test_defaults_keep_the_canonical_json_and_the_hash():
    assert spec_hash(load_spec(BASE)) == BASE_HASH
    for section, name, value in DEFAULTS:
        spec = load_spec(with_field(section, name, value))
        assert spec_hash(spec) == BASE_HASH, name
        assert name not in canonical_json(spec)


@pytest.mark.parametrize("section, name, value", [
    ("material", "platen_friction", 0.0), ("material", "rolling_friction", 0.1),
    ("numerics", "servo_gain", 0.15), ("numerics", "servo_speed_cap", 1e-4),
    ("protocol.equilibrium", "relax_steps", 2000)])
def test_a_set_field_is_in_the_canonical_json(section, name, value):
    spec = load_spec(with_field(section, name, value))
    node = json.loads(canonical_json(spec))
    for key in section.split("."):
        node = node[key]
    assert node[name] == value
    assert spec_hash(spec) != BASE_HASH


def test_stage_keys_change_only_for_the_stages_a_field_changes():
    base = stage_keys(load_spec(BASE), identity="x")
    kinds = [k for k, _, _ in plan(load_spec(BASE))]
    assert kinds == ["generate", "compress", "compress", "wet"]

    def changed(section, name, value):
        keys = stage_keys(load_spec(with_field(section, name, value)), identity="x")
        return [kind for kind, a, b in zip(kinds, base, keys) if a != b]

    # the material reaches the preparation, so every stage changes
    assert changed("material", "rolling_friction", 0.1) == kinds
    assert changed("material", "platen_friction", 0.0) == kinds
    # the servo is the protocol's (the preparation keeps its own): not the specimen
    assert changed("numerics", "servo_gain", 0.15) == kinds[1:]
    assert changed("numerics", "servo_speed_cap", 1e-4) == kinds[1:]
    # the relaxation runs after the wetting equilibrium only
    assert changed("protocol.equilibrium", "relax_steps", 500) == ["wet"]


def test_the_fields_reach_the_material_and_the_servo():
    spec = load_spec(with_field("numerics", "servo_gain", 0.2, with_field(
        "material", "platen_friction", 0.1, with_field("material", "rolling_friction",
                                                       0.05))))
    mat = dry_material(spec)
    assert (mat.platen_friction, mat.rolling_friction, mat.wall_friction) == (0.1, 0.05, 0.0)
    s = servo(spec, 1e5)
    assert (s.gain, s.speed_cap, s.max_speed) == (0.2, 1e-3, None)


@pytest.mark.parametrize("section, name, value, message", [
    ("numerics", "servo_gain", 1.0, "less than 1"),
    ("numerics", "servo_gain", 0.0, "greater than 0"),
    ("numerics", "servo_speed_cap", 0.5, "less than or equal to 0.1"),
    ("material", "rolling_friction", -0.1, "greater than or equal to 0"),
    ("material", "platen_friction", "0.2", "valid number"),
    ("protocol.equilibrium", "relax_steps", 1.5, "valid integer")])
def test_bad_values_name_the_field(section, name, value, message):
    with pytest.raises(SpecError) as exc:
        load_spec(with_field(section, name, value))
    paths = [p for p, _ in exc.value.errors]
    assert paths == [f"{section}.{name}"]
    assert message in exc.value.errors[0][1]


def without_timing(summary):
    return {k: v for k, v in summary.items() if k != "timing"}


def test_relax_steps_reports_e_and_k0_past_equilibrium_and_changes_nothing_else(tmp_path):
    plain = engine.run(BASE, tmp_path / "a.h5")
    relaxed = engine.run(with_field("protocol.equilibrium", "relax_steps", 700),
                         tmp_path / "b.h5")
    a, b = plain["wetting"][0], relaxed["wetting"][0]
    # the equilibrium state itself is the same, bitwise
    for key in ("e_before", "e_after", "k0_after", "k0_lw_after", "steps", "delta_e"):
        assert a[key] == b[key], key
    assert "e_relaxed" not in a and "relax_steps" not in a
    assert b["relax_steps"] == 700
    assert relaxed["timing"]["steps"] == plain["timing"]["steps"] + 700
    # and the relaxed state is another one (the specimen keeps creeping a little)
    assert b["e_relaxed"] != b["e_after"] and abs(b["e_relaxed"] - b["e_after"]) < 0.01
    assert abs(b["k0_relaxed"] - b["k0_after"]) < 0.2
    # and the dry ramp is untouched
    assert plain["compression"] == relaxed["compression"]


def test_a_lubrication_run_reports_the_love_weber_k0_and_no_fractal_fit(tmp_path):
    from engine.io.results import load

    summary = engine.run(BASE, tmp_path / "a.h5")
    res = load(tmp_path / "a.h5")
    wet = summary["wetting"][0]
    for when in ("before", "after"):
        an = res.analysis[f"0.200MPa_{when}"]
        lw = an["love_weber"]
        assert an["k0_lw"] == wet[f"k0_lw_{when}"]
        assert wet[f"k0_lw_{when}"] == pytest.approx(lw[0][0] / lw[1][1], rel=1e-12)
        assert 0.2 < wet[f"k0_lw_{when}"] < 2.0
    # no grain broke: no fit in the summary, none in the results file
    assert wet["fractal_after"] is None
    for label, an in res.analysis.items():
        assert np.isnan(an["fractal"]["B"]), label


def test_a_run_stopped_while_relaxing_resumes_to_the_same_numbers(tmp_path):
    from engine.io.state_io import load
    from engine.protocol.stages import Interrupted

    spec = with_field("protocol.equilibrium", "relax_steps", 200_000)
    straight = engine.run(spec, tmp_path / "a.h5")
    spec["numerics"] = {"checkpoint_every_s": 0.1}
    ckpt = tmp_path / "run.ckpt"

    def stop_while_relaxing(fraction, phase, message):
        if message.startswith("relaxing") and ckpt.exists() and \
                "relax" in load(ckpt)["cursor"]["sub"]:
            raise Interrupted("stopped by the test")

    with pytest.raises(Interrupted):
        engine.run(spec, tmp_path / "b.h5", progress=stop_while_relaxing, checkpoint=ckpt)
    # the checkpoint is inside the relaxation, past the equilibrium
    relax = load(ckpt)["cursor"]["sub"]["relax"]
    assert 0 < relax["taken"] < 200_000
    resumed = engine.run(spec, tmp_path / "b.h5", checkpoint=ckpt)
    a, b = without_timing(resumed), without_timing(straight)
    a.pop("spec_hash"), b.pop("spec_hash")
    assert a == b and a["wetting"][0]["relax_steps"] == 200_000
