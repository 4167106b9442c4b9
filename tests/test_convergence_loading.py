"""bench/convergence.py for the loading-rate and relaxation sweeps: a field left out of
the canonical JSON at its default reads as that default (the x1 jobs are the damping
campaign's), and the relaxation check's per-seed change against its margin."""

import copy
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
pytest.importorskip("scipy.stats")

import convergence  # noqa: E402
import stats  # noqa: E402


def _lubrication_records(n):
    doc = json.loads((ROOT / "bench/campaigns/convergence_damping.json").read_text())
    recs = [r for r in doc["jobs"] if r["spec"]["material"]["damping_per_s"] == 5.0
            and r["spec"]["protocol"]["wetting"]["kind"] == "lubrication"]
    return sorted(recs, key=lambda r: r["spec"]["specimen"]["seed"])[:n]


def test_a_servo_field_at_its_default_reads_as_the_default():
    rec = _lubrication_records(1)[0]
    assert "servo_gain" not in rec["spec"]["numerics"]
    assert convergence._get(rec["spec"], "numerics.servo_gain") == 0.5
    assert convergence._get(rec["spec"], "numerics.servo_speed_cap") == 1e-3
    assert convergence._get(rec["spec"], "material.damping_per_s") == 5.0
    assert convergence._get(rec["spec"], "material.no_such_field") is None


def test_the_relaxation_rows_are_the_relaxed_minus_the_equilibrium_state():
    recs = []
    # made-up relaxed states: e lower by 0.001, 0.0012, 0.0008; K0 higher by 0.1 each
    for rec, de in zip(_lubrication_records(3), (-0.001, -0.0012, -0.0008)):
        r = copy.deepcopy(rec)
        w = next(w for w in r["summary"]["wetting"] if w["sigma_v_mpa"] == pytest.approx(1.2))
        w.update(e_relaxed=w["e_after"] + de, k0_relaxed=w["k0_after"] + 0.1,
                 relax_steps=500000)
        recs.append(r)
    doc = {"study": {"kind": "relaxation", "settings": [500000],
                     "margins": {"lubrication.de_relaxed@1.2": 0.002,
                                 "lubrication.dk0_relaxed@1.2": 0.035}},
           "jobs": recs}
    (k1, m1, e1), (k2, m2, e2) = convergence.relaxation_rows(doc)
    assert e1["n"] == 3 and e1["mean"] == pytest.approx(-0.001, abs=1e-12)
    assert e1["verdict"] == stats.EQUIVALENT          # 90 % CI inside ±0.002
    assert e2["mean"] == pytest.approx(0.1, abs=1e-12)
    assert e2["verdict"] == stats.DIFFERENT           # no spread, wholly beyond 0.035
    text = convergence.relaxation_report(doc)
    assert "converged (the state stays)" in text and "not converged (it drifts)" in text
