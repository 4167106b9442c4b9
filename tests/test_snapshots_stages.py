"""[output] snapshots with the stage runner: recording stages get their own stage keys
(the stages after them keep theirs), are never taken from the cache, and a cached run
with parallel branches records bitwise the snapshots of an uncached serial run."""

import copy

import numpy as np
import pytest

import engine
from engine.io import results, snapshots
from engine.protocol.stages import plan
from engine.io.spec import load_spec
from engine.protocol.stage_cache import MemoryStageStore
from engine.protocol.stage_keys import stage_keys

SPEC = {
    "specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 40,
                 "width_mm": 30.0, "seed": 4},
    "material": {"friction": 1.482},
    "protocol": {"wet_at_mpa": [0.2], "ramp_increment_mpa": 0.2,
                 "wetting": {"kind": "lubrication", "friction": 0.286}},
    "output": {"snapshot_every_checks": 4, "snapshot_stages": ["wet", "compress"]},
}


def recording(stages):
    s = copy.deepcopy(SPEC)
    s["output"]["snapshot_stages"] = stages
    return s


def plain():
    s = copy.deepcopy(SPEC)
    s.pop("output")
    return s


def without_timing(summary):
    s = copy.deepcopy(summary)
    s.pop("timing")
    s.pop("spec_hash")
    return s


def assert_same_snapshots(a, b):
    assert snapshots.groups(a) == snapshots.groups(b) != {}
    for group in snapshots.groups(b):
        for fa, fb in zip(snapshots.read(a, group), snapshots.read(b, group), strict=True):
            assert fa.keys() == fb.keys()
            for k, v in fb.items():
                if isinstance(v, dict):
                    for kk in v:
                        assert np.array_equal(fa[k][kk], v[kk]), (group, k, kk)
                else:
                    assert np.array_equal(fa[k], v), (group, k)


def assert_same_states(a, b):
    ra, rb = results.load(a), results.load(b)
    assert ra.states.keys() == rb.states.keys()
    for label in rb.states:
        for k in ("x", "y", "r", "vx", "vy", "omega"):
            assert np.array_equal(ra.states[label][k], rb.states[label][k]), (label, k)


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """A stage cache filled by the run without [output]."""
    store = MemoryStageStore()
    engine.run(plain(), tmp_path_factory.mktemp("plain") / "plain.h5", stage_cache=store)
    return store


def test_recording_stages_have_their_own_keys_the_others_keep_theirs():
    stages = plan(load_spec(SPEC))
    base = stage_keys(load_spec(plain()))
    wet_only = stage_keys(load_spec(recording(["wet"])))
    both = stage_keys(load_spec(SPEC))
    for (kind, _, label), k0, k1, k2 in zip(stages, base, wet_only, both):
        assert (k1 != k0) == (kind == "wet"), label
        assert (k2 != k0) == (kind in ("wet", "compress")), label
    # and every recording stage's key differs from every other stage's
    assert len(set(both)) == len(both)


@pytest.mark.parametrize("stages", [["wet", "compress"], ["wet"]])
def test_cached_parallel_run_records_the_snapshots_of_a_serial_uncached_run(
        filled, tmp_path, stages):
    spec = recording(stages)
    serial = engine.run(spec, tmp_path / "serial.h5")
    store = copy.deepcopy(filled)
    run = engine.run(spec, tmp_path / "cached.h5", stage_cache=store, branch_workers=2)
    assert without_timing(run) == without_timing(serial)
    assert_same_states(tmp_path / "cached.h5", tmp_path / "serial.h5")
    assert_same_snapshots(tmp_path / "cached.h5", tmp_path / "serial.h5")
    # the stages that record snapshots were computed, those that do not were reused
    kinds = [k for k, _, _ in plan(load_spec(spec))]
    keys = stage_keys(load_spec(spec))
    reused = {kinds[keys.index(k)] for k in run["timing"]["reused_stages"]}
    assert reused == {k for k in kinds if k not in stages}
    assert run["timing"]["steps_computed"] < run["timing"]["steps"]
    assert not (tmp_path / "cached.h5.snapshots.tmp").exists()
