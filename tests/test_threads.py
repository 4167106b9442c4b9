"""Threads for one specimen: 1, 2 and 3 threads give bitwise the numbers the engine gave
before it had threads (tests/golden/bitwise.json), and the thread count is no part of a
spec's identity."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import engine
from engine.physics import threads as thr
from engine.physics.kernels.ranges import plan_ranges
from engine.spec import SpecError, canonical_json, load_spec, spec_hash
from engine.stage_keys import stage_keys

_path = Path(__file__).parent / "golden" / "bitwise.py"
_spec = importlib.util.spec_from_file_location("golden_bitwise", _path)
bitwise = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bitwise)
STORED = json.loads(bitwise.GOLDEN.read_text())


@pytest.mark.parametrize("name, threads", [
    (name, t) for t in (None, 2) for name in ("core", "dense", "free_fall", "overflow")]
    + [("dense", 3), ("rolling", None)])
def test_runs_are_bitwise_those_recorded_before_threads(name, threads):
    assert bitwise.RUNS[name](threads) == STORED[name]


@pytest.mark.parametrize("threads", [2, 3])
def test_rolling_resistance_on_threads_is_bitwise_the_one_thread_run(threads, monkeypatch):
    # the 1,500 dense disks spinning with rolling resistance, forced rebuilds: the
    # parallel step itself runs it (rolling moments on the disks two ranges share kept
    # back and replayed like the forces), equal to the digest one thread recorded
    seen = []
    threaded = thr.run_steps

    def run_steps(threads, st, args, rolling=False):
        seen.append((threads, rolling))
        return threaded(threads, st, args, rolling)

    monkeypatch.setattr(thr, "run_steps", run_steps)
    assert bitwise.rolling(threads) == STORED["rolling"]
    assert set(seen) == {(threads, True)}


@pytest.mark.parametrize("threads", [None, 2])
def test_breakage_run_is_bitwise_the_recorded_one(threads):
    assert bitwise.breakage(threads) == STORED["breakage"]


def test_two_ranges_share_disks_so_the_replay_is_exercised():
    # the dense packing of the golden runs, its list split in two: the second range's
    # first rows reach disks the first range also adds to
    mat = engine.Material(friction=0.5, **bitwise.MAT)
    s = bitwise.packing(1500, 0.25, 7, 1.2e6, 0.2)
    engine.contacts(s, mat)
    st = s._contacts
    bounds, hlims = np.zeros(3, np.int64), np.zeros(2, np.int64)
    assert plan_ranges(st.row_start, st.pair_j, 2, bounds, hlims) == 2
    assert 0 < bounds[1] < s.n and hlims[0] == -1
    assert hlims[1] >= bounds[1] + 20       # a halo of at least 20 shared disks
    n_pairs = int(st.counters[0])
    assert abs(int(st.row_start[bounds[1]]) - n_pairs / 2) < 10  # pairs split evenly


def test_too_few_disks_for_the_ranges_fall_back_to_one():
    s = engine.Scene([0.01, 0.0205, 0.031], [0.01, 0.01, 0.01], [0.005] * 3,
                     box=(0, 0.05, 0, 0.04))
    mat = engine.Material(friction=0.5, **bitwise.MAT)
    engine.contacts(s, mat)
    st = s._contacts
    bounds, hlims = np.zeros(9, np.int64), np.zeros(8, np.int64)
    assert plan_ranges(st.row_start, st.pair_j, 8, bounds, hlims) == 1
    a = engine.advance(engine.Scene(s.x, s.y, s.r, box=s.box), mat, 200, threads=8)
    b = engine.advance(engine.Scene(s.x, s.y, s.r, box=s.box), mat, 200)
    np.testing.assert_array_equal(a.x, b.x)


def test_threads_are_no_part_of_the_spec_identity():
    base = {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 80,
                         "width_mm": 45.0, "seed": 4},
            "protocol": {"wet_at_mpa": [0.2], "ramp_increment_mpa": 0.1}}
    two = {**base, "numerics": {"threads": 2}}
    a, b = load_spec(base), load_spec(two)
    assert b.numerics.threads == 2 and a.numerics.threads == 1
    assert spec_hash(a) == spec_hash(b)
    assert canonical_json(a) == canonical_json(b)
    assert "threads" not in canonical_json(b)
    assert stage_keys(a) == stage_keys(b)


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2", True, 257])
def test_bad_thread_counts_are_refused_naming_the_field(bad):
    spec = {"specimen": {"radii_mm": [3.0], "fractions": [1], "count": 10,
                         "width_mm": 30.0, "seed": 1}, "numerics": {"threads": bad}}
    with pytest.raises(SpecError, match="numerics.threads"):
        load_spec(spec)


@pytest.mark.parametrize("bad", [0, -2, 1.0, True, "1"])
def test_advance_refuses_bad_thread_counts(bad):
    s = engine.Scene([0.01], [0.01], [0.005], box=(0, 0.04, 0, 0.04))
    mat = engine.Material(friction=0.5, **bitwise.MAT)
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        engine.advance(s, mat, 1, threads=bad)


def test_run_uses_the_spec_thread_count_and_an_explicit_one_over_it(tmp_path, monkeypatch):
    seen = []
    threaded = thr.run_steps

    def run_steps(threads, st, args, rolling=False):
        seen.append(threads)
        return threaded(threads, st, args, rolling)

    monkeypatch.setattr(thr, "run_steps", run_steps)
    spec = {"specimen": {"radii_mm": [3.0, 2.0], "fractions": [1, 1], "count": 24,
                         "width_mm": 25.0, "seed": 9},
            "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1,
                         "wetting": {"kind": "lubrication", "friction": 0.286},
                         "equilibrium": {"tolerance": 0.02}},
            "numerics": {"threads": 2}}
    a = engine.run(spec, tmp_path / "a.h5")
    assert set(seen) == {2}            # every advance of the stages: 2 threads
    seen.clear()
    b = engine.run(spec, tmp_path / "b.h5", threads=1)
    assert not seen                    # one thread: the serial step, never the parallel one
    a.pop("timing"), b.pop("timing")
    assert a == b
    assert thr._default == [1]  # the run's setting does not outlive it


_PROBE = """
import sys
import numba.np.ufunc.parallel as P
import engine
from engine.physics.kernels import stepper
s = engine.Scene([0.01, 0.0205], [0.01, 0.01], [0.005, 0.005], box=(0, 0.04, 0, 0.04))
m = engine.Material(friction=0.5, kn=3e8, kt=1e8, density=2.7e6, damping=5.0)
engine.advance(s, m, 5)
one = ("engine.physics.kernels.parallel" in sys.modules, P._is_initialized,
       len(stepper.run_steps.signatures))
engine.advance(s, m, 5, threads=2)
from engine.physics.kernels import parallel
print(one, ("engine.physics.kernels.parallel" in sys.modules, P._is_initialized,
            len(parallel.run_steps_parallel.signatures)))
"""


def test_one_thread_never_loads_the_parallel_kernels_or_starts_numba_threads():
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                         text=True, timeout=600, check=True).stdout.strip()
    # one thread: the serial step compiled, the parallel module never imported and
    # numba's threading layer never started; the first 2-thread call brings both
    assert out == "(False, False, 1) (True, True, 1)", out
