"""engine.run end to end on small seeded specimens: the physics of wetting, determinism,
resumption from a checkpoint, and the results file."""

import copy

import numpy as np
import pytest

import engine
from engine.protocol.stages import Interrupted

LUBRICATION = {
    "specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 80,
                 "width_mm": 45.0, "seed": 4},
    "material": {"friction": 1.482},
    "protocol": {"wet_at_mpa": [0.2, 0.4], "ramp_increment_mpa": 0.1,
                 "reference_curve": True,
                 "wetting": {"kind": "lubrication", "friction": 0.286}},
}

BREAKAGE = {
    "specimen": {"radii_mm": [5.0, 4.0, 3.0], "fractions": [1, 1, 1], "count": 30,
                 "width_mm": 45.0, "seed": 2},
    "material": {"friction": 0.286, "breakage": {"ref_strength_mpa": 10.0}},
    "protocol": {"wet_at_mpa": [0.6], "ramp_increment_mpa": 0.2,
                 "wetting": {"kind": "breakage", "ref_strength_mpa": 1.0},
                 "equilibrium": {"tolerance": 3e-3}},
}


def without_timing(summary):
    s = copy.deepcopy(summary)
    s.pop("timing")
    return s


@pytest.fixture(scope="module")
def lubrication(tmp_path_factory):
    out = tmp_path_factory.mktemp("lub") / "lub.h5"
    return engine.run(LUBRICATION, out), out


@pytest.fixture(scope="module")
def breakage(tmp_path_factory):
    out = tmp_path_factory.mktemp("brk") / "brk.h5"
    return engine.run(BREAKAGE, out), out


def test_lubrication_compacts_and_raises_k0(lubrication):
    summary, _ = lubrication
    assert [w["sigma_v_mpa"] for w in summary["wetting"]] == [0.2, 0.4]
    for w in summary["wetting"]:
        assert w["kind"] == "lubrication"
        assert w["delta_e"] < 0                       # additional compaction
        assert w["delta_e"] == pytest.approx(w["e_after"] - w["e_before"])
        assert w["k0_after"] > w["k0_before"]         # horizontal stress intensifies
        assert w["sigma_h_after_mpa"] > w["sigma_h_before_mpa"]
        assert w["mean_abs_ft_after_kn"] < w["mean_abs_ft_before_kn"]  # μ 1.482 → 0.286
        assert w["n_particles_after"] == w["n_particles_before"] == 80
        assert w["n_breakage_events"] == 0 and w["converged"]
        assert w["vertical_strain"] > 0
    # the compression ramp: 0.1 … 0.4 MPa, one compression serving both wetting stresses
    comp = summary["compression"]
    np.testing.assert_allclose(comp["sigma_v_mpa"], [0.1, 0.2, 0.3, 0.4], rtol=0.01)
    assert all(np.diff(comp["e"]) < 0)
    # the reference curve (μ = 0.286 from the start) is denser than the dry one
    ref = summary["reference_compression"]
    assert len(ref["e"]) == 4 and ref["e"][-1] < comp["e"][-1]
    # a wetting stress's "before" is the compression state at that stress
    assert summary["wetting"][1]["e_before"] == pytest.approx(comp["e"][3])
    qs = summary["quasi_static"]
    assert 0 < qs["max_kinetic_to_elastic"] and 0 < qs["max_inertial_number"]
    assert set(qs["stages"]) >= {"compression", "wetting_0.200MPa", "reference_compression"}


def test_breakage_run_raises_particle_count(breakage):
    summary, _ = breakage
    (w,) = summary["wetting"]
    assert w["kind"] == "breakage"
    assert w["n_breakage_events"] > 0
    assert w["n_particles_after"] == w["n_particles_before"] + 7 * w["n_breakage_events"]
    assert w["delta_e"] < 0
    assert 0 < w["solid_area_lost_fraction"] < 1
    # lost area: 1/6 of each broken parent
    assert w["fractal_after"]["points"] and w["fractal_after"]["B"] > 0
    # loading to 0.6 MPa at Tr = 10 MPa breaks nothing (a result, not an assumption)
    assert summary["compression"]["breakage_events"] == [0, 0, 0]
    assert summary["compression"]["n_particles"] == [30, 30, 30]


def test_results_file_matches_the_summary(lubrication):
    summary, out = lubrication
    r = engine.io.results.load(out)
    assert r.summary == summary
    assert r.spec["specimen"]["count"] == 80
    assert r.provenance["spec_hash"] == summary["spec_hash"]
    assert set(r.states) == {"initial", "0.200MPa_before", "0.200MPa_after",
                             "0.400MPa_before", "0.400MPa_after"}
    np.testing.assert_allclose(r.curves["compression"]["e"], summary["compression"]["e"])
    np.testing.assert_allclose(r.curves["reference_compression"]["e"],
                               summary["reference_compression"]["e"])
    curve = r.curves["wetting"]["0.400MPa"]
    assert curve["e"][-1] == pytest.approx(summary["wetting"][1]["e_after"])
    after = r.analysis["0.400MPa_after"]
    assert after["a"] / 1e3 == pytest.approx(summary["wetting"][1]["fabric_fit_after"]["a_kn"])
    st = r.states["0.400MPa_after"]
    assert len(st["x"]) == 80 and set(st["contacts"]) >= {"i", "j", "fn", "ft", "nx", "ny"}
    assert after["fabric"]["count"].sum() == len(st["contacts"]["fn"])


def test_run_is_deterministic(tmp_path, breakage):
    summary, _ = breakage
    again = engine.run(BREAKAGE, tmp_path / "again.h5")
    assert without_timing(again) == without_timing(summary)


def test_resumed_run_equals_uninterrupted(tmp_path, breakage):
    summary, _ = breakage
    spec = copy.deepcopy(BREAKAGE)
    spec["numerics"] = {"checkpoint_every_s": 0.2}
    ckpt = tmp_path / "run.ckpt"
    seen = []

    def stop_in_wetting(fraction, phase, message):
        seen.append(phase)
        if phase.startswith("wet") and "unbalanced" in message and len(seen) > 3:
            raise Interrupted("stopped by the test")

    with pytest.raises(Interrupted):
        engine.run(spec, tmp_path / "a.h5", progress=stop_in_wetting, checkpoint=ckpt)
    assert ckpt.exists() and not (tmp_path / "a.h5").exists()
    # the checkpoint holds a position inside the wetting stage, not a stage boundary
    from engine.protocol.stages import plan
    from engine.io.spec import load_spec
    from engine.io.state_io import load

    cursor = load(ckpt)["cursor"]
    assert plan(load_spec(spec))[cursor["stage"]][0] == "wet"
    assert cursor["sub"].get("started") and ("settle" in cursor["sub"] or cursor["sub"]["round"])
    resumed = engine.run(spec, tmp_path / "a.h5", checkpoint=ckpt)
    assert not ckpt.exists()
    # checkpoint_every_s is part of the spec and so of its hash; all else is equal
    a, b = without_timing(resumed), without_timing(summary)
    a.pop("spec_hash"), b.pop("spec_hash")
    assert a == b


def test_checkpoint_of_another_spec_is_set_aside_and_the_run_starts_over(tmp_path):
    spec = copy.deepcopy(BREAKAGE)
    ckpt = tmp_path / "run.ckpt"
    with pytest.raises(Interrupted):
        engine.run(spec, tmp_path / "a.h5", checkpoint=ckpt,
                   progress=lambda f, p, m: (_ for _ in ()).throw(Interrupted("x"))
                   if p.startswith("compress") else None)
    theirs = ckpt.read_bytes()
    spec["specimen"]["seed"] = 3
    events = []
    summary = engine.run(spec, tmp_path / "a.h5", checkpoint=ckpt,
                         on_event=lambda *e: events.append(e))
    assert [e[0] for e in events] == ["checkpoint_other_spec"]
    assert "another spec" in events[0][1]["error"]
    assert (tmp_path / "run.ckpt.other-spec").read_bytes() == theirs and not ckpt.exists()
    assert summary["timing"]["steps_computed"] == summary["timing"]["steps"]
    assert without_timing(summary) == without_timing(engine.run(spec, tmp_path / "b.h5"))
