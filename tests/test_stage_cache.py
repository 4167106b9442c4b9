"""The stage cache (engine/protocol/stage_cache.py, stage_keys.py, stage_runner.py),
parallel branches (engine/protocol/branches.py) and honest progress
(engine/protocol/progress.py), on small seeded specimens: cached, parallel and uncached runs
write the same results bitwise."""

import copy
import io
import json
import os

import h5py
import numpy as np
import pytest

import engine
from engine.protocol.stages import plan
from engine.io.spec import load_spec
from engine.protocol.stage_cache import DirStageStore, MemoryStageStore, decode, encode
from engine.protocol.stage_keys import parents, stage_fields, stage_keys

LUB = {
    "specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 40,
                 "width_mm": 36.0, "seed": 3},
    "material": {"friction": 1.482},
    "protocol": {"wet_at_mpa": [0.2, 0.4], "ramp_increment_mpa": 0.2,
                 "reference_curve": True,
                 "wetting": {"kind": "lubrication", "friction": 0.286}},
}

BRK = {
    "specimen": {"radii_mm": [5.0, 4.0, 3.0], "fractions": [1, 1, 1], "count": 30,
                 "width_mm": 45.0, "seed": 2},
    "material": {"friction": 0.286, "breakage": {"ref_strength_mpa": 10.0}},
    "protocol": {"wet_at_mpa": [0.4, 0.6], "ramp_increment_mpa": 0.2,
                 "wetting": {"kind": "breakage", "ref_strength_mpa": 1.0},
                 "equilibrium": {"tolerance": 3e-3}},
}


def with_friction(spec, mu):
    s = copy.deepcopy(spec)
    s["protocol"]["wetting"]["friction"] = mu
    return s


def without_timing(summary):
    s = copy.deepcopy(summary)
    s.pop("timing")
    return s


def _walk(f):
    out = {}

    def visit(name, obj):
        attrs = {k: v for k, v in obj.attrs.items()}
        if isinstance(obj, h5py.Dataset):
            out[name] = (obj[()], attrs)
        else:
            out[name] = (None, attrs)
    f.visititems(visit)
    out["/"] = (None, dict(f.attrs))
    return out


def assert_same_results(a, b):
    """Two results files equal in every dataset and attribute but the timing."""
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        ta, tb = _walk(fa), _walk(fb)
    assert ta.keys() == tb.keys()
    for name in ta:
        (da, aa), (db, ab) = ta[name], tb[name]
        if name == "summary":
            assert without_timing(json.loads(da)) == without_timing(json.loads(db))
            continue
        if name == "provenance":
            aa, ab = dict(aa), dict(ab)
            aa.pop("wall_seconds"), ab.pop("wall_seconds")
        assert aa.keys() == ab.keys(), name
        for k in aa:
            np.testing.assert_array_equal(aa[k], ab[k], err_msg=f"{name}@{k}")
        if da is not None:
            if isinstance(da, np.ndarray):
                assert da.dtype == db.dtype, name
                assert da.tobytes() == db.tobytes(), name
            else:
                assert da == db, name


@pytest.fixture(scope="module")
def uncached(tmp_path_factory):
    out = tmp_path_factory.mktemp("plain") / "lub.h5"
    return engine.run(LUB, out), out


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("stages")


@pytest.fixture(scope="module")
def cached_twice(uncached, cache_dir, tmp_path_factory):
    d = tmp_path_factory.mktemp("cached")
    store = DirStageStore(cache_dir, max_bytes=10**9)
    first = engine.run(LUB, d / "first.h5", stage_cache=store)
    second = engine.run(LUB, d / "second.h5", stage_cache=store)
    return (first, d / "first.h5"), (second, d / "second.h5")


# ---------------------------------------------------------------- keys


def test_keys_chain_and_share_exactly_the_common_prefix():
    a, b = load_spec(LUB), load_spec(with_friction(LUB, 0.4))
    stages = plan(a)
    ka, kb = stage_keys(a), stage_keys(b)
    assert len(set(ka)) == len(ka)
    shared = [s[0] for s, x, y in zip(stages, ka, kb) if x == y]
    assert shared == ["generate", "compress", "compress", "reference_start"]
    # the reference curve runs with the wetted μ: not shared
    assert all(x != y for s, x, y in zip(stages, ka, kb) if s[0] in ("wet", "reference"))
    # a changed input changes every key downstream of it (the chain)
    c = load_spec({**LUB, "material": {"friction": 1.0}})
    assert all(x != y for x, y in zip(ka, stage_keys(c)))
    # the engine identity is part of every key
    assert all(x != y for x, y in zip(ka, stage_keys(a, identity="9.9.9+other")))
    # wetting branches hang off the ramp level at their stress
    par = parents(stages)
    assert [stages[par[k]][2] for k, s in enumerate(stages) if s[0] == "wet"] == \
        ["compress 0.2 MPa", "compress 0.4 MPa"]


def test_stage_fields_leave_out_what_a_stage_does_not_use():
    spec = load_spec(LUB)
    stages = plan(spec)
    gen = stage_fields(spec, stages[0])
    assert "protocol.wetting" not in gen and "breakage" not in gen["material"]
    comp = stage_fields(spec, stages[1])
    assert "protocol.wetting" not in comp and "specimen" not in comp
    wet = stage_fields(spec, next(s for s in stages if s[0] == "wet"))
    assert wet["protocol.wetting"]["friction"] == 0.286
    # wall-clock checkpointing changes no stage key
    other = load_spec({**LUB, "numerics": {"checkpoint_every_s": 5.0}})
    assert stage_keys(other) == stage_keys(spec)
    assert all("output" not in stage_fields(spec, s) for s in stages)


def test_the_specimen_key_covers_what_the_preparation_reads(monkeypatch):
    import engine.protocol.stages as protocol
    import engine.protocol.stage_keys as keys_module

    spec = load_spec(LUB)
    base = stage_keys(spec)

    def gen_key(s):
        return stage_keys(s)[0]

    # compaction_friction changes the packing, so the specimen's key and all after it
    lower = copy.deepcopy(LUB)
    lower["specimen"]["compaction_friction"] = 0.1
    assert gen_key(load_spec(lower)) != base[0]
    assert not set(stage_keys(load_spec(lower))) & set(base)
    # the tolerance reaches the preparation as max(tolerance, PREPARATION_TOLERANCE)
    def with_tolerance(t):
        d = copy.deepcopy(LUB)
        d["protocol"]["equilibrium"] = {"tolerance": t}
        return load_spec(d)
    tol = protocol.PREPARATION_TOLERANCE
    assert gen_key(with_tolerance(tol / 10)) == gen_key(with_tolerance(tol / 100))
    assert gen_key(with_tolerance(tol * 3)) != gen_key(with_tolerance(tol * 2))
    # the preparation's stress is in the key
    monkeypatch.setattr(keys_module, "PREPARATION_STRESS", protocol.PREPARATION_STRESS / 2)
    assert gen_key(spec) != base[0]


# ---------------------------------------------------------------- the store


def test_encode_decode_is_exact():
    tree = {"records": {"x": [0.1 + 0.2, float("nan"), 1e-300], "n": 3},
            "scene": {"a": np.array([np.pi, -0.0]), "meta": {"box": [0.0, 1.5]}}}
    back = decode(encode(tree))
    assert back["records"]["x"][0] == 0.1 + 0.2 and np.isnan(back["records"]["x"][1])
    assert back["scene"]["a"].tobytes() == tree["scene"]["a"].tobytes()


def test_truncated_or_corrupt_entry_is_dropped(tmp_path):
    store = DirStageStore(tmp_path, max_bytes=10**6)
    key = "a" * 64
    store.put(key, b"payload" * 100)
    assert store.get(key) == b"payload" * 100
    f = tmp_path / key
    f.write_bytes(f.read_bytes()[:-10])
    assert store.get(key) is None and not f.exists()
    store.put(key, b"payload")
    blob = bytearray(f.read_bytes())
    blob[-1] ^= 1
    f.write_bytes(bytes(blob))
    assert store.get(key) is None and not f.exists()
    with pytest.raises(ValueError):
        store.get("../etc/passwd")


def test_eviction_at_the_cap_goes_by_last_access(tmp_path):
    store = DirStageStore(tmp_path, max_bytes=3 * 1100)
    keys = [f"{i:064x}" for i in range(4)]
    for i, k in enumerate(keys[:3]):
        store.put(k, bytes(1000))
        os.utime(tmp_path / k, (1000 + i, 1000 + i))
    assert store.get(keys[0]) is not None   # touched: now the most recent
    store.put(keys[3], bytes(1000))          # over the cap: the least recent goes
    assert store.get(keys[1]) is None
    assert all(store.get(k) is not None for k in (keys[0], keys[2], keys[3]))
    assert store.size() <= store.max_bytes


# ---------------------------------------------------------------- runs


def test_cached_run_equals_uncached_bitwise(uncached, cached_twice):
    summary, out = uncached
    (first, first_out), (second, second_out) = cached_twice
    assert first["timing"]["reused_stages"] == []
    assert first["timing"]["steps_computed"] == first["timing"]["steps"] == \
        summary["timing"]["steps"]
    keys = stage_keys(load_spec(LUB))
    assert second["timing"]["reused_stages"] == keys
    assert second["timing"]["steps_computed"] == 0
    assert second["timing"]["steps"] == summary["timing"]["steps"]
    for s, f in ((first, first_out), (second, second_out)):
        assert without_timing(s) == without_timing(summary)
        assert_same_results(f, out)


def test_a_wet_parameter_sweep_shares_the_specimen_and_ramp(cache_dir, cached_twice,
                                                            tmp_path):
    spec = with_friction(LUB, 0.4)
    store = DirStageStore(cache_dir, max_bytes=10**9)
    shared = engine.run(spec, tmp_path / "shared.h5", stage_cache=store)
    alone = engine.run(spec, tmp_path / "alone.h5")
    keys = stage_keys(load_spec(spec))
    # the specimen, both ramp levels and the reference's start
    assert shared["timing"]["reused_stages"] == [keys[k] for k in (0, 1, 2, 5)]
    t = shared["timing"]
    wet_and_ref = sum(w["steps"] for w in alone["wetting"])
    assert 0 < t["steps_computed"] < t["steps"] == alone["timing"]["steps"]
    assert t["steps_computed"] >= wet_and_ref
    assert without_timing(shared) == without_timing(alone)
    assert_same_results(tmp_path / "shared.h5", tmp_path / "alone.h5")


def test_a_truncated_entry_is_recomputed(uncached, tmp_path):
    summary, out = uncached
    store = DirStageStore(tmp_path / "stages", max_bytes=10**9)
    engine.run(LUB, tmp_path / "a.h5", stage_cache=store)
    keys = stage_keys(load_spec(LUB))
    victim = tmp_path / "stages" / keys[2]           # the second ramp level
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])
    again = engine.run(LUB, tmp_path / "b.h5", stage_cache=store)
    assert keys[2] not in again["timing"]["reused_stages"]
    assert again["timing"]["steps_computed"] > 0
    assert store.get(keys[2]) is not None            # recomputed and stored again
    assert without_timing(again) == without_timing(summary)
    assert_same_results(tmp_path / "b.h5", out)


def test_parallel_branches_equal_the_serial_run(tmp_path):
    serial = engine.run(BRK, tmp_path / "serial.h5")
    seen = []
    parallel = engine.run(BRK, tmp_path / "parallel.h5", branch_workers=2,
                          progress=lambda f, p, m: seen.append((f, p, m)))
    assert without_timing(parallel) == without_timing(serial)
    assert_same_results(tmp_path / "parallel.h5", tmp_path / "serial.h5")
    fractions = [f for f, _, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    # a cache filled by the parallel run serves the serial one
    store = MemoryStageStore()
    engine.run(BRK, tmp_path / "p2.h5", branch_workers=3, stage_cache=store)
    again = engine.run(BRK, tmp_path / "s2.h5", stage_cache=store)
    assert again["timing"]["steps_computed"] == 0
    assert_same_results(tmp_path / "s2.h5", tmp_path / "serial.h5")


def test_progress_never_decreases_and_reaches_one_only_at_the_end(tmp_path):
    seen = []
    engine.run(BRK, tmp_path / "p.h5", progress=lambda f, p, m: seen.append((f, p, m)))
    fractions = [f for f, _, _ in seen]
    assert all(b >= a for a, b in zip(fractions, fractions[1:]))
    assert fractions[-1] == 1.0 and seen[-1][1] == "done"
    assert all(f < 1.0 for f in fractions[:-1])
    assert any(m == "generating specimen" for _, _, m in seen)
    # the specimen's generation is work too (reported while it runs, at most twice
    # a second)
    gen = [f for f, p, _ in seen if p == "specimen"]
    assert len(gen) == 1 or gen[-1] > gen[0]
    assert next(f for f, p, _ in seen if p.startswith("compress")) > 0
    # the work is spread: progress moves within the wetting (breakage) stages too
    wet = [f for f, p, _ in seen if p.startswith("wet")]
    assert len(set(wet)) > 3 and wet[-1] - wet[0] > 0.05
    # a fresh process compiles (or loads) the kernels first and says so
    import subprocess
    import sys

    code = ("import engine, json; seen = []\n"
            f"engine.run({BRK!r}, {str(tmp_path / 'q.h5')!r}, "
            "progress=lambda f, p, m: seen.append(p))\n"
            "print(json.dumps(seen[:3]))")
    first = json.loads(subprocess.run([sys.executable, "-c", code], check=True,
                                      capture_output=True, text=True).stdout)
    assert first[0] == "compiling kernels"


# ---------------------------------------------------------------- provenance of a blob


def test_a_key_with_a_trailing_newline_is_not_a_key(tmp_path):
    from engine.protocol.stage_cache import check_key

    key = "b" * 64
    assert check_key(key) == key
    for bad in (key + "\n", "\n" + key, key.upper(), key[:-1]):
        with pytest.raises(ValueError, match="64 lowercase hex"):
            check_key(bad)
    store = DirStageStore(tmp_path, max_bytes=10**6)
    store.put(key, b"x")
    (tmp_path / (key + "\n")).write_bytes(store.path.joinpath(key).read_bytes())
    assert [p.name for _, _, p in store.entries()] == [key]
    with pytest.raises(ValueError):
        store.get(key + "\n")


def test_a_blob_carries_its_key_and_identity_and_is_refused_for_another():
    from engine.protocol.stage_cache import StageRefused, header

    tree = {"records": {"steps": 3}, "scene": {"x": np.arange(4.0)}}
    k1, k2 = "1" * 64, "2" * 64
    blob = encode(tree, k1, "0.1.0+aaaa")
    assert header(blob) == {"key": k1, "engine": "0.1.0+aaaa"}
    back = decode(blob, k1, "0.1.0+aaaa")
    assert back["scene"]["x"].tobytes() == tree["scene"]["x"].tobytes()
    with pytest.raises(StageRefused, match=f"key '{k1}', not '{k2}'"):
        decode(blob, k2, "0.1.0+aaaa")
    with pytest.raises(StageRefused, match="engine '0.1.0\\+aaaa', not '0.1.0\\+bbbb'"):
        decode(blob, k1, "0.1.0+bbbb")
    buf = io.BytesIO()                 # an unlabelled blob (an older layout)
    with h5py.File(buf, "w") as f:
        f["x"] = np.arange(3.0)
    with pytest.raises(StageRefused, match="no stage header"):
        decode(buf.getvalue(), k1)
    with pytest.raises(StageRefused, match="not a readable HDF5"):
        decode(b"not hdf5 at all", k1)


def external_blob(tmp_path, key, identity, secret):
    """A stage blob whose scene keeps its raw data in another file (`secret`)."""
    path = tmp_path / "evil.h5"
    with h5py.File(path, "w") as f:
        f.attrs["wetdem_stage"] = json.dumps({"key": key, "engine": identity})
        f.attrs["json"] = json.dumps({"records": {"steps": 0}})
        g = f.create_group("scene")
        g.create_dataset("x", shape=(8,), dtype="u1", external=[(str(secret), 0, 8)])
    return path.read_bytes()


def test_a_blob_with_an_external_dataset_is_refused_before_anything_is_read(tmp_path):
    from engine.identity import ENGINE_IDENTITY
    from engine.protocol.stage_cache import StageRefused

    secret = tmp_path / "secret"
    secret.write_bytes(b"TOPSECRET")
    blob = external_blob(tmp_path, "3" * 64, ENGINE_IDENTITY, secret)
    with h5py.File(tmp_path / "evil.h5", "r") as f:      # plain h5py would read it
        assert f["scene/x"][()].tobytes() == b"TOPSECRE"
    with pytest.raises(StageRefused, match="/scene/x: a dataset with external storage"):
        decode(blob, "3" * 64, ENGINE_IDENTITY)


def test_a_run_treats_refused_blobs_as_misses_and_reports_them(uncached, tmp_path):
    """A store holding, under this plan's keys, a blob with an external dataset and a
    real blob of another stage: the run recomputes both stages, says why, and writes the
    results of an uncached run."""
    from engine.identity import ENGINE_IDENTITY

    summary, out = uncached
    keys = stage_keys(load_spec(LUB))
    honest = MemoryStageStore()
    engine.run(LUB, tmp_path / "fill.h5", stage_cache=honest)
    store = MemoryStageStore()
    secret = tmp_path / "secret"
    secret.write_bytes(b"TOPSECRET")
    store.put(keys[0], external_blob(tmp_path, keys[0], ENGINE_IDENTITY, secret))
    store.put(keys[1], honest.get(keys[2]))        # stage 2's blob under stage 1's key
    events = []
    again = engine.run(LUB, tmp_path / "again.h5", stage_cache=store,
                       on_event=lambda *e: events.append(e))
    refused = {d["key"]: d["error"] for name, d in events if name == "stage_refused"}
    assert set(refused) == {keys[0], keys[1]}
    assert "external storage" in refused[keys[0]]
    assert f"key '{keys[2]}', not '{keys[1]}'" in refused[keys[1]]
    assert again["timing"]["reused_stages"] == []
    assert again["timing"]["steps_computed"] == summary["timing"]["steps"]
    assert without_timing(again) == without_timing(summary)
    assert_same_results(tmp_path / "again.h5", out)
    # what it stored instead is labelled with its own key and this engine
    from engine.protocol.stage_cache import header

    assert header(store.get(keys[0])) == {"key": keys[0], "engine": ENGINE_IDENTITY}


def test_differences_compare_every_array_byte_and_json_value():
    from engine.protocol.stage_cache import differences

    a = {"records": {"x": [1.0, float("nan")], "n": 2},
         "scene": {"x": np.array([0.5, 1.5]), "meta": {"t": 0.25}}}
    b = copy.deepcopy(a)
    assert differences(a, b) is None                    # NaN equals NaN
    b["scene"]["x"] = np.array([0.5, np.nextafter(1.5, 2.0)])   # one ulp
    assert differences(a, b).startswith("/scene/x: the arrays differ")
    b = copy.deepcopy(a)
    b["scene"]["x"] = b["scene"]["x"].astype(np.float32)
    assert "float32" in differences(a, b)
    b = copy.deepcopy(a)
    b["records"]["n"] = 3
    assert differences(a, b).startswith("/records/n")
    b = copy.deepcopy(a)
    b["scene"]["meta"]["t"] = -0.0 + 0.25000000000000006
    assert differences(a, b).startswith("/scene/meta/t")
    b = copy.deepcopy(a)
    del b["records"]["n"]
    assert "['n'] in only one" in differences(a, b)
