"""Issue 8, items 1 and 2 (and strict types of item 5) at the spec level: particles_csv is
text only and checked row by row, the work budget, documented ranges and limits, and a
non-finite state failing the run at once, naming the stage."""

import glob
import json
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

import engine
from engine.protocol import budget as work_budget
from engine.io import spec_limits
from engine.protocol.budget import Budget
from engine.physics.equilibrium import NonFiniteState
from engine.protocol.stages import Context, run_stage, stage_generate
from engine.io.spec import SpecError, load_spec
from service.sweeps.expansion import SweepError, expand

ROOT = Path(__file__).resolve().parent.parent
PROTOCOL = {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1}
GEN = {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 30, "width_mm": 30.0, "seed": 1}


def errors_of(spec):
    with pytest.raises(SpecError) as exc:
        load_spec(spec)
    return exc.value.errors


def csv_spec(text):
    return {"specimen": {"particles_csv": text}, "protocol": PROTOCOL}


def gen_spec(**over):
    spec = {"specimen": dict(GEN), "protocol": dict(PROTOCOL)}
    for path, value in over.items():
        node = spec
        keys = path.split("__")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return spec


# ---------------------------------------------------------------- 1. particles_csv


@pytest.mark.parametrize("path", ["/dev/zero", "/etc", "/etc/passwd", "/no/such/file"])
def test_particles_csv_naming_a_server_path_is_refused_as_text(path):
    errs = errors_of(csv_spec(path))
    assert errs == [("specimen.particles_csv",
                     "the first line must be the header 'x_mm,y_mm,r_mm' (particles_csv "
                     "is the CSV text itself, not a file name)")]


def test_a_server_file_starting_with_the_header_is_never_read(tmp_path):
    secret = tmp_path / "secret.csv"
    secret.write_text("x_mm,y_mm,r_mm\nTOPSECRET,1,1\n")
    errs = errors_of(csv_spec(str(secret)))
    assert [p for p, _ in errs] == ["specimen.particles_csv"]
    assert "TOPSECRET" not in json.dumps(errs)
    with pytest.raises(ValueError, match="header"):  # a str is text for load_csv too
        engine.load_csv(str(secret))
    with pytest.raises(ValueError, match="row 1, line 2: not a number"):
        engine.load_csv(secret)  # a pathlib.Path is a file, for scripts


@pytest.mark.parametrize("text, message", [
    ("", "the first line must be the header"),
    ("x_mm,y_mm,r_mm\n", "no disks: give at least one row"),
    ("x_mm,y_mm,r_mm\n\n  \n", "no disks: give at least one row"),
    ("1,2,3\n", "the first line must be the header"),
    ("x_mm,y_mm,r_mm\n1,2,3\n4,5,-1\n", "row 2, line 3: r_mm must be positive"),
    ("x_mm,y_mm,r_mm\n1,2,0\n", "row 1, line 2: r_mm must be positive"),
    ("x_mm,y_mm,r_mm\n1,nan,3\n", "row 1, line 2: not finite (y_mm)"),
    ("x_mm,y_mm,r_mm\n1,2,inf\n", "row 1, line 2: not finite (r_mm)"),
    ("x_mm,y_mm,r_mm\n1e400,2,3\n", "row 1, line 2: not finite (x_mm)"),
    ("x_mm,y_mm,r_mm\n1,2\n", "row 1, line 2: expected 3 values"),
    ("x_mm,y_mm,r_mm\n1,2,3,4\n", "row 1, line 2: expected 3 values"),
    ("x_mm,y_mm,r_mm\n1,2,3\n\n1,abc,3\n", "row 2, line 4: not a number (y_mm)"),
    ("\x00" * 1000, "the first line must be the header"),
])
def test_every_csv_row_is_checked_and_named(text, message):
    errs = errors_of(csv_spec(text))
    assert all(p == "specimen.particles_csv" for p, _ in errs)
    assert any(message in m for _, m in errs), errs


@pytest.mark.parametrize("row, message", [
    ("1_0,2,3", "not a number (x_mm)"), ("0x10,1,1", "not a number (x_mm)"),
    ("1,,3", "not a number (y_mm)"), ("# 1,2,3", "not a number (x_mm)"),
    ("1;2;3", "expected 3 values (x_mm,y_mm,r_mm), got 1")])
def test_only_plain_numbers_are_numbers(row, message):
    errs = errors_of(csv_spec(f"x_mm,y_mm,r_mm\n{row}\n"))
    assert errs == [("specimen.particles_csv", f"row 1, line 2: {message}")]


def test_whitespace_and_crlf_are_fine():
    exp = load_spec(csv_spec("x_mm, y_mm, r_mm\r\n 10 , 10 , 2 \r\n\r\n+20,1e1,2.\r\n"))
    assert exp.specimen.geometry == (2, 2.0, 2.0, 14.0, 4.0)


def test_many_bad_rows_name_the_first_five():
    text = "x_mm,y_mm,r_mm\n" + "".join(f"{k},1,-1\n" for k in range(100))
    errs = errors_of(csv_spec(text))
    assert len(errs) == 6 and "row 5, line 6" in errs[4][1] and "first 5" in errs[5][1]


def test_particle_count_comes_from_the_rows():
    text = "x_mm,y_mm,r_mm\n\n10,10,2\n20,10,2\n\n30,10,2\n\n\n"
    exp = load_spec(csv_spec(text))
    assert exp.specimen.n_particles == 3
    assert work_budget.check(exp, Budget(max_particles=3)) == []
    [(path, msg)] = work_budget.check(exp, Budget(max_particles=2))
    assert path == "specimen.particles_csv" and "3 particles" in msg and "limit of 2" in msg
    # a long string of few rows is few particles; a few-line string of many is many
    padded = "x_mm,y_mm,r_mm\n10,10,2\n" + "\n" * 10_000
    assert load_spec(csv_spec(padded)).specimen.n_particles == 1


def test_the_csv_box_is_the_bounding_box_and_its_grid_is_bounded():
    exp = load_spec(csv_spec("x_mm,y_mm,r_mm\n0,0,1\n10,4,2\n"))
    assert exp.specimen.geometry == (2, 1.0, 2.0, 13.0, 7.0)
    far = "x_mm,y_mm,r_mm\n0,0,1\n20000,20000,1\n"
    errs = errors_of(csv_spec(far))
    assert errs[0][0] == "specimen.particles_csv" and "cell grid" in errs[0][1]


def test_a_csv_spec_runs_and_reads_no_file(tmp_path, monkeypatch):
    """The protocol builds the inlined specimen from the text: with no file around."""
    monkeypatch.chdir(tmp_path)
    scene = engine.dense_packing([3e-3, 2e-3], [1, 1], 20, 0.03, engine.Material(
        kn=3e8, kt=1e8, friction=0.5, density=2.7e6, damping=5.0), seed=1, sigma_v=5e4,
        tolerance=1e-2)
    text = engine.save_csv(scene)
    exp = load_spec({**csv_spec(text), "protocol": {
        "wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1,
        "equilibrium": {"tolerance": 1e-2, "max_steps": 20_000}}})
    ctx = Context(exp, None, None)
    stage_generate(ctx, {})
    assert ctx.scene.n == 20
    np.testing.assert_allclose(np.sort(ctx.scene.r), np.sort(scene.r), rtol=1e-15)


# ---------------------------------------------------------------- 2. the work budget


def test_a_billion_ramp_levels_are_refused_at_once_naming_the_field_and_limit():
    exp = load_spec(gen_spec(protocol__wet_at_mpa=[1000.0], protocol__ramp_increment_mpa=1e-9))
    t0 = time.perf_counter()
    [(path, msg)] = work_budget.check(exp, Budget())
    assert time.perf_counter() - t0 < 0.1
    assert path == "protocol.ramp_increment_mpa"
    assert "1e+12 ramp levels" in msg and "limit of 2000" in msg
    assert "WETDEM_MAX_RAMP_LEVELS" in msg


def test_engine_run_checks_the_budget_before_any_work(tmp_path, monkeypatch):
    out = tmp_path / "o.h5"
    spec = gen_spec(protocol__wet_at_mpa=[1000.0], protocol__ramp_increment_mpa=1e-9)
    with pytest.raises(SpecError, match="protocol.ramp_increment_mpa: .*limit of 2000"):
        engine.run(spec, out)
    # the limits follow the WETDEM_* settings, as the service's do
    two_levels = gen_spec(protocol__wet_at_mpa=[0.2])
    monkeypatch.setenv("WETDEM_MAX_RAMP_LEVELS", "1")
    with pytest.raises(SpecError, match="2 ramp levels, more than the limit of 1 "):
        engine.run(two_levels, out, checkpoint=tmp_path / "c.ckpt")
    monkeypatch.delenv("WETDEM_MAX_RAMP_LEVELS")
    with pytest.raises(SpecError, match="limit of 1 "):  # an explicit budget
        engine.run(two_levels, out, budget=Budget(max_ramp_levels=1))
    assert not out.exists() and not (tmp_path / "c.ckpt").exists()
    monkeypatch.setenv("WETDEM_MAX_RAMP_LEVELS", "lots")
    with pytest.raises(ValueError, match="WETDEM_MAX_RAMP_LEVELS must be a number"):
        Budget.from_env()


def test_budget_from_env_reads_every_setting():
    env = {"WETDEM_MAX_PARTICLES": "7", "WETDEM_MAX_RAMP_LEVELS": "8",
           "WETDEM_MAX_WETTING_STRESSES": "9", "WETDEM_MAX_PARTICLE_STEPS": "1e13"}
    assert Budget.from_env(env) == Budget(7, 8, 9, 1e13)
    assert Budget.from_env({}) == Budget() == Budget(200_000, 2000, 200, 2e12)


def test_twenty_thousand_wetting_stresses_are_refused():
    stresses = [round(0.01 * k, 2) for k in range(1, 20_001)]
    exp = load_spec(gen_spec(protocol__wet_at_mpa=stresses, protocol__ramp_increment_mpa=1.0))
    [(path, msg)] = work_budget.check(exp, Budget())
    assert path == "protocol.wet_at_mpa"
    assert "20000 wetting stresses" in msg and "limit of 200" in msg


def big(max_steps):
    return load_spec(gen_spec(specimen__count=200_000, specimen__width_mm=3000.0,
                              protocol__equilibrium={"max_steps": max_steps}))


def test_particle_steps_pass_at_the_documented_size_and_not_beyond():
    assert work_budget.check(big(5_000_000), Budget()) == []
    [(path, msg)] = work_budget.check(big(10**10), Budget())
    assert path == "protocol.equilibrium.max_steps"
    assert "2e+15 particle steps" in msg and "WETDEM_MAX_PARTICLE_STEPS" in msg


def test_a_sweep_checks_every_job_against_the_budget():
    base = gen_spec()
    with pytest.raises(SweepError) as exc:
        expand(base, grid={"protocol.ramp_increment_mpa": [0.05, 1e-9]})
    [(loc, msg)] = exc.value.errors
    # on the grid's value that breaks it (index 1), not on an expanded job
    assert loc == ["body", "grid", "protocol.ramp_increment_mpa", 1] and "2000" in msg
    assert msg.endswith("(for protocol.ramp_increment_mpa = 1e-09)")
    with pytest.raises(SweepError):
        expand(base, budget=Budget(max_ramp_levels=0.5))
    assert len(expand(base, budget=Budget(max_ramp_levels=1))) == 1


def _jobs_of(path):
    data = tomllib.loads(Path(path).read_text())
    if "base" in data:
        return [exp for _, exp, _, _ in expand(data["base"], data.get("grid"),
                                               data.get("zip"), data.get("overrides"))]
    return [load_spec(data)]


EXAMPLES = sorted(glob.glob(str(ROOT / "examples" / "*.toml")))


@pytest.mark.parametrize("path", EXAMPLES, ids=[Path(p).name for p in EXAMPLES])
def test_every_example_passes_the_budget_with_a_wide_margin(path):
    """Within a tenth of every budget limit and of every geometry limit."""
    tenth = Budget(max_particles=20_000, max_ramp_levels=200, max_wetting_stresses=20,
                   max_particle_steps=2e11)
    jobs = _jobs_of(path)
    assert jobs
    for exp in jobs:
        assert work_budget.check(exp, tenth) == []
        n, rmin, rmax, width, height = exp.specimen.geometry
        assert rmax / rmin <= spec_limits.MAX_SIZE_RATIO / 10
        assert max(width, height) / rmin <= spec_limits.MAX_BOX_TO_RADIUS / 10
        assert (width / (2 * rmax) + 1) * (height / (2 * rmax) + 1) \
            <= spec_limits.MAX_GRID_CELLS / 10
        m = exp.material
        dt = spec_limits.time_step(rmin, m.density_kg_m3, m.kn_n_per_m,
                                   exp.numerics.dt_safety, exp.numerics.mass_floor_radius_mm)
        assert m.damping_per_s * dt <= spec_limits.MAX_DAMPING_PER_STEP / 10


# ---------------------------------------------------------------- grid, time step, ranges


def test_tiny_radii_in_a_huge_box_are_refused_naming_the_width_and_the_limits():
    errs = errors_of(gen_spec(specimen__radii_mm=[1e-4], specimen__fractions=[1],
                              specimen__width_mm=1e5))
    assert {p for p, _ in errs} == {"specimen.width_mm"}
    text = " ".join(m for _, m in errs)
    assert "limit of 1e+06" in text and "limit of 4000000" in text


@pytest.mark.parametrize("over, path, message", [
    ({"specimen__radii_mm": [300.0, 2.0], "specimen__width_mm": 3000.0,
      "specimen__count": 1000}, "specimen.radii_mm", "size ratio of 150"),
    ({"specimen__radii_mm": [1e-9], "specimen__fractions": [1],
      "specimen__width_mm": 1e-8}, "specimen.radii_mm", "below the limit of 1e-06 mm"),
    ({"specimen__width_mm": 20000.0}, "specimen.width_mm", "less than the largest diameter"),
    ({"material__kn_n_per_m": 1e300}, "material.kn_n_per_m", "less than or equal to 1000000000000"),
    ({"material__kt_n_per_m": 1e9}, "material.kt_n_per_m", "must not exceed"),
    ({"material__density_kg_m3": 1e300}, "material.density_kg_m3", "less than or equal"),
    ({"material__damping_per_s": 1e7}, "material.damping_per_s", "less than or equal"),
    ({"material__damping_per_s": 1e5}, "material.damping_per_s", "limit of 1 per step"),
    ({"material__friction": 1e300}, "material.friction", "less than or equal to 100"),
    ({"material__breakage": {"min_radius_mm": 0.0}}, "material.breakage.min_radius_mm",
     "at least the largest radius / 100"),
    ({"material__breakage": {"ref_strength_mpa": 1e300}},
     "material.breakage.ref_strength_mpa", "less than or equal"),
    ({"numerics__dt_safety": 1e-9}, "numerics.dt_safety", "greater than or equal to 0.001"),
    ({"numerics__checkpoint_every_s": 1e-300}, "numerics.checkpoint_every_s",
     "greater than or equal to 0.1"),
    ({"numerics__mass_floor_radius_mm": 1e300}, "numerics.mass_floor_radius_mm",
     "less than or equal"),
    ({"protocol__equilibrium": {"tolerance": 1e300}}, "protocol.equilibrium.tolerance",
     "less than 1"),
    ({"protocol__equilibrium": {"check_interval_steps": 10**9}},
     "protocol.equilibrium.check_interval_steps", "less than or equal"),
    ({"specimen__fractions": [1, float("inf")]}, "specimen.fractions.1", "finite"),
])
def test_out_of_range_constants_are_refused_by_name(over, path, message):
    errs = errors_of(gen_spec(**over))
    assert any(p == path and message in m for p, m in errs), errs


def test_huge_fractions_are_normalised_without_overflow():
    exp = load_spec(gen_spec(specimen__fractions=[1e308, 1e308]))
    assert np.isfinite(exp.specimen.geometry[4])
    assert engine.counts_from_fractions([1e308, 1e308], 30).tolist() == [15, 15]
    assert engine.counts_from_fractions([1e308, 1e308, 1], 7).tolist() == [4, 3, 0]
    assert engine.counts_from_fractions([5e-324, 5e-324], 30).tolist() == [15, 15]
    # ordinary fractions keep their counts exactly
    assert engine.counts_from_fractions([0.3334, 0.3333, 0.3333], 400).tolist() == \
        [134, 133, 133]


# ---------------------------------------------------------------- strict types


@pytest.mark.parametrize("value", ["20", True, 20.0, [20], "1e3"])
def test_count_must_be_an_integer_not_a_string_bool_or_float(value):
    errs = errors_of(gen_spec(specimen__count=value))
    assert any(p == "specimen.count" for p, _ in errs), errs


@pytest.mark.parametrize("path, value", [
    ("material__friction", "0.3"), ("material__friction", True),
    ("protocol__reference_curve", 1), ("protocol__reference_curve", "true"),
    ("specimen__seed", "1"), ("protocol__wet_at_mpa", ["0.1"]),
])
def test_no_coercion_of_strings_and_bools(path, value):
    errs = errors_of(gen_spec(**{path: value}))
    assert any(p.startswith(path.replace("__", ".")) for p, _ in errs), errs


def test_ints_are_fine_where_floats_are_expected_and_toml_files_still_work(tmp_path):
    exp = load_spec(gen_spec(specimen__width_mm=30, material__friction=1,
                             protocol__wet_at_mpa=[1], protocol__ramp_increment_mpa=1))
    assert exp.specimen.width_mm == 30.0 and isinstance(exp.material.friction, float)
    f = tmp_path / "s.toml"
    f.write_text('[specimen]\nradii_mm = [3, 2]\nfractions = [1, 1]\ncount = 30\n'
                 'width_mm = 30\nseed = 1\n[protocol]\nwet_at_mpa = [0.1]\n'
                 'ramp_increment_mpa = 0.1\nreference_curve = true\n')
    assert load_spec(f).protocol.reference_curve is True


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_nan_and_infinity_in_json_are_refused_by_name(literal):
    text = json.dumps(gen_spec()).replace('"width_mm": 30.0', f'"width_mm": {literal}')
    errs = errors_of(text)
    assert errs == [("specimen.width_mm", "Input should be a finite number")]


# ---------------------------------------------------------------- a non-finite state


def _blowing_up(advance, after_calls):
    """advance, but a NaN appears inside the chunk of call number `after_calls`."""
    calls = {"n": 0}

    def wrapped(scene, *args, **kw):
        out = advance(scene, *args, **kw)
        calls["n"] += 1
        if calls["n"] == after_calls:
            scene.vx[3] = np.nan
        return out
    return wrapped, calls


def test_a_nan_in_the_state_fails_the_run_at_once_naming_the_stage(monkeypatch):
    import engine.protocol.stages as protocol

    exp = load_spec(gen_spec(protocol__equilibrium={"tolerance": 1e-2}))
    ctx = Context(exp, None, None)
    stage_generate(ctx, {})
    ctx.cursor = {"stage": 1, "sub": {}}
    wrapped, calls = _blowing_up(engine.advance, after_calls=2)
    monkeypatch.setattr(protocol, "advance", wrapped)
    with pytest.raises(NonFiniteState, match=r"stage 'compress 0.1 MPa': the state is "
                                             r"not finite at step \d+: vx\[3\] = nan"):
        run_stage(ctx)  # the stage at the cursor (engine/protocol/stage_runner.py runs the plan)
    assert calls["n"] == 2  # caught at the check right after the chunk, not later


def test_engine_settle_stops_on_a_non_finite_state(packing_400, monkeypatch):
    import engine.physics.equilibrium as equilibrium

    scene, mat = packing_400
    s = engine.Scene(scene.x.copy(), scene.y.copy(), scene.r.copy(), box=scene.box)
    wrapped, calls = _blowing_up(engine.advance, after_calls=1)
    monkeypatch.setattr(equilibrium, "advance", wrapped)
    with pytest.raises(NonFiniteState, match=r"vx\[3\] = nan"):
        engine.settle(s, mat, check_interval=10, max_steps=10_000)
    assert calls["n"] == 1 and s.steps == 10
