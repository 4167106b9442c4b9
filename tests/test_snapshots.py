"""[output] snapshots: the spec section (hash unchanged when off), what a run records,
that recording changes no number, and that a resumed run records bitwise the same."""

import copy
import json
import shutil
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

import engine
from engine.io import results, snapshots
from engine.io.output_spec import stage_key
from engine.protocol.stages import Interrupted
from engine.io.spec import SpecError, canonical_json, load_spec, spec_hash

ROOT = Path(__file__).resolve().parent.parent
EVERY = 4
SPEC = {
    "specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 40,
                 "width_mm": 30.0, "seed": 4},
    "material": {"friction": 1.482},
    "protocol": {"wet_at_mpa": [0.2], "ramp_increment_mpa": 0.2,
                 "wetting": {"kind": "lubrication", "friction": 0.286}},
    "output": {"snapshot_every_checks": EVERY, "snapshot_stages": ["wet", "compress"]},
}


def plain(spec):
    s = copy.deepcopy(spec)
    s.pop("output")
    return s


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A run that writes its snapshots out every ~20 kB (many small files)."""
    out = tmp_path_factory.mktemp("snap") / "snap.h5"
    default, snapshots.FLUSH_BYTES = snapshots.FLUSH_BYTES, 20_000
    try:
        return engine.run(SPEC, out), out
    finally:
        snapshots.FLUSH_BYTES = default


# ---------------------------------------------------------------- the spec section


def example_hashes():
    from service.sweeps.expansion import expand

    out = {}
    for p in sorted((ROOT / "examples").glob("*.toml")):
        d = tomllib.loads(p.read_text())
        if "specimen" in d:
            out[p.name] = [spec_hash(load_spec(d))]
        else:
            out[p.name] = [h for *_, h in expand(d.get("base", {}), d.get("grid"),
                                                 d.get("zip"), d.get("overrides"))]
    return out


def test_example_hashes_are_those_of_main_before_the_output_section():
    # Given the hashes of every examples/*.toml spec computed on main before [output]
    golden = json.loads((ROOT / "tests/golden/spec_hashes.json").read_text())["hashes"]
    # Then the same specs (output absent = off) hash the same (examples added since
    # have no hash from before [output])
    hashes = example_hashes()
    assert set(golden) <= set(hashes)
    assert {name: hashes[name] for name in golden} == golden


def test_output_is_hashed_only_when_it_records():
    base = plain(SPEC)
    h = spec_hash(load_spec(base))
    assert "output" not in canonical_json(load_spec(base))
    off = {**base, "output": {"snapshot_every_checks": 0, "snapshot_stages": ["compress"]}}
    assert spec_hash(load_spec(off)) == h
    on = load_spec(SPEC)
    assert spec_hash(on) != h
    assert json.loads(canonical_json(on))["output"] == {
        "snapshot_every_checks": EVERY, "snapshot_stages": ["compress", "wet"]}
    # the order of snapshot_stages does not matter
    other = copy.deepcopy(SPEC)
    other["output"]["snapshot_stages"] = ["compress", "wet"]
    assert spec_hash(load_spec(other)) == spec_hash(on)


def test_stage_key_is_empty_for_stages_that_record_nothing():
    out = load_spec(SPEC).output
    assert stage_key(out, "wet") == {"snapshot_every_checks": EVERY}
    assert stage_key(out, "compress") == {"snapshot_every_checks": EVERY}
    for kind in ("generate", "reference_start", "reference"):
        assert stage_key(out, kind) == {}
    assert stage_key(load_spec(plain(SPEC)).output, "wet") == {}


@pytest.mark.parametrize("output, path", [
    ({"snapshot_every_checks": -1}, "output.snapshot_every_checks"),
    ({"snapshot_every_checks": 2.5}, "output.snapshot_every_checks"),
    ({"snapshot_every_checks": True}, "output.snapshot_every_checks"),
    ({"snapshot_every_checks": "10"}, "output.snapshot_every_checks"),
    ({"snapshot_stages": ["dry"]}, "output.snapshot_stages.0"),
    ({"snapshot_stages": ["wet", "wet"]}, "output.snapshot_stages"),
    ({"snapshot_stages": "wet"}, "output.snapshot_stages"),
    ({"every": 3}, "output.every"),
])
def test_bad_output_fields_are_named(output, path):
    with pytest.raises(SpecError) as exc:
        load_spec({**plain(SPEC), "output": output})
    assert path in [p for p, _ in exc.value.errors]


# ---------------------------------------------------------------- what a run records


def test_snapshots_at_every_nth_check_and_at_each_equilibrium(recorded):
    summary, out = recorded
    assert snapshots.groups(out).keys() == {"compress", "wet_0.200MPa"}
    res = results.load(out)
    for group in ("compress", "wet_0.200MPa"):
        frames = snapshots.read(out, group)
        steps = [f["steps"] for f in frames]
        assert steps == sorted(steps) and len(set(steps)) == len(steps)   # time order
        checks = [f["check"] for f in frames]
        assert checks[0] == 1
        for f in frames:
            assert (f["check"] - 1) % EVERY == 0 or f["stable"]
            assert len(f["x"]) == len(f["r"]) == f["n_particles"] == 40
            c = f["contacts"]
            assert c["i"].shape == c["j"].shape == c["fn"].shape == c["ft"].shape
            assert np.all(c["fn"] > 0) and np.all(c["i"] < c["j"])
        # every check of the group was counted: the wetting curve has one row per check
        if group.startswith("wet"):
            n_checks = len(res.curves["wetting"]["0.200MPa"]["step"])
            assert checks[-1] == n_checks
            assert [f["steps"] for f in frames] == [
                int(s) for k, s in enumerate(res.curves["wetting"]["0.200MPa"]["step"])
                if k + 1 in checks]
    # the last wetting snapshot is the state after wetting, bitwise
    last = snapshots.read(out, "wet_0.200MPa")[-1]
    after = res.states["0.200MPa_after"]
    assert last["stable"]
    for k in ("x", "y", "r", "vx", "vy", "omega", "box"):
        assert np.array_equal(last[k], after[k]), k
    assert np.array_equal(last["contacts"]["fn"], after["contacts"]["fn"])
    assert np.array_equal(last["contacts"]["ft"], after["contacts"]["ft"])
    assert last["e"] == pytest.approx(summary["wetting"][0]["e_after"])
    assert last["sigma_v_mpa"] == pytest.approx(0.2, rel=0.02)
    # the working directory of the snapshots is gone
    assert not Path(str(out) + ".snapshots.tmp").exists()


def test_recording_changes_no_number(recorded, tmp_path):
    summary, out = recorded
    bare = engine.run(plain(SPEC), tmp_path / "bare.h5")
    a, b = copy.deepcopy(summary), copy.deepcopy(bare)
    for s in (a, b):
        s.pop("timing"), s.pop("spec_hash")
    assert a == b
    ra, rb = results.load(out), results.load(tmp_path / "bare.h5")
    for label in rb.states:
        for k in ("x", "y", "vx", "omega"):
            assert np.array_equal(ra.states[label][k], rb.states[label][k])
    assert snapshots.groups(tmp_path / "bare.h5") == {}
    with h5py.File(tmp_path / "bare.h5") as f:
        assert "snapshots" not in f


def test_resumed_run_records_bitwise_the_same_snapshots(recorded, tmp_path, monkeypatch):
    _, out = recorded
    spec = copy.deepcopy(SPEC)
    ckpt = tmp_path / "run.ckpt"
    side = Path(str(ckpt) + ".snapshots")
    record = snapshots.at_check

    def killed_in_wetting(ctx, material, round_, last):
        # Given a run that checkpoints after every check (as checkpoint_every_s does on
        # a slow machine), killed right after its 6th wetting snapshot, before the
        # checkpoint that would count it (so that snapshot is lost with the process)
        record(ctx, material, round_, last)
        counts = ctx.records.get("snapshots", {}).get("wet_0.200MPa", {})
        if counts.get("taken") == 6:
            raise Interrupted("stopped by the test")
        if not last:   # the check that ends a settling is followed by no checkpoint
            ctx.maybe_checkpoint(force=True)

    monkeypatch.setattr(snapshots, "at_check", killed_in_wetting)
    with pytest.raises(Interrupted):
        engine.run(spec, tmp_path / "a.h5", checkpoint=ckpt)
    monkeypatch.setattr(snapshots, "at_check", record)
    assert ckpt.exists() and side.is_dir()
    from engine.io.state_io import load

    taken = load(ckpt)["records"]["snapshots"]["wet_0.200MPa"]["taken"]
    assert taken == 5
    wet = side / "wet_0.200MPa"
    on_disk = sum(k1 - k0 for k0, k1 in (map(int, f.stem.split("-"))
                                         for f in wet.glob("*.h5")))
    assert on_disk == taken
    # and files as a kill after the checkpoint would leave: a flush, a half-written one
    any_file = next(wet.glob("*.h5"))
    shutil.copy(any_file, wet / f"{taken}-{taken + 3}.h5")
    (wet / f"{taken + 3}-{taken + 4}.tmp").write_bytes(b"half")
    resumed_summary = engine.run(spec, tmp_path / "a.h5", checkpoint=ckpt)
    assert not ckpt.exists() and not side.exists()
    assert resumed_summary["wetting"][0]["e_after"] == recorded[0]["wetting"][0]["e_after"]
    assert snapshots.groups(tmp_path / "a.h5") == snapshots.groups(out)
    for group in snapshots.groups(out):
        for fa, fb in zip(snapshots.read(tmp_path / "a.h5", group),
                          snapshots.read(out, group), strict=True):
            assert fa.keys() == fb.keys()
            for k, v in fb.items():
                if isinstance(v, dict):
                    for kk in v:
                        assert np.array_equal(fa[k][kk], v[kk]), (group, k, kk)
                else:
                    assert np.array_equal(fa[k], v), (group, k)
