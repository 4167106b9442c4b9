"""bench/paper_verdicts.py: the paper's single numbers judged on the committed campaigns,
checked against the campaign records read independently."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
scipy_stats = pytest.importorskip("scipy.stats")

import paper_verdicts as pv  # noqa: E402
import stats  # noqa: E402


def _records(name):
    return json.loads((ROOT / "bench" / "campaigns" / name).read_text())["jobs"]


def test_equivalent_damping_folds_the_density_onto_the_damping_axis():
    spec = {"material": {"damping_per_s": 5.0, "density_kg_m3": 2.7e5}}
    assert pv.equivalent_damping(spec) == pytest.approx(5.0 * math.sqrt(0.1))
    groups = pv.settings([ROOT / "bench/campaigns/convergence_damping.json",
                          ROOT / "bench/campaigns/convergence_density.json"])
    assert sorted({a for _, a in groups}) == [1.58, 2.74, 5.0, 15.0, 50.0, 150.0]
    # the paper's settings are in both campaigns, counted once: seeds 1–5 and 1–3
    assert sorted(groups[("lubrication", 5.0)]) == [1, 2, 3, 4, 5]
    assert sorted(groups[("breakage", 5.0)]) == [1, 2, 3]


def test_state_f_a_and_the_particle_count_match_the_records_read_directly():
    # a after lubrication at 1.2 MPa and the particles after breakage at 1.2 MPa, from
    # the summaries of the α = 5 /s, ρ = 2.7e6 jobs
    a, n = [], []
    for rec in _records("convergence_damping.json"):
        m = rec["spec"]["material"]
        if rec["state"] != "succeeded" or m["damping_per_s"] != 5.0:
            continue
        wet = next(w for w in rec["summary"]["wetting"] if w["sigma_v_mpa"] == 1.2)
        if wet["kind"] == "lubrication":
            a.append(wet["fabric_fit_after"]["a_kn"])
        else:
            n.append(wet["n_particles_after"])
    assert (len(a), len(n)) == (5, 3)
    groups = pv.settings([ROOT / "bench/campaigns/convergence_damping.json"])
    col = pv.verdict_columns(groups, [5.0])[5.0]
    rows = {c[1]: r for c, r in zip(pv.CLAIMS, col)}
    for key, vals, paper in (("lubrication.a_after@1.2", a, 4.5),
                             ("breakage.n_particles_after@1.2", n, 2500.0)):
        x = np.asarray(vals, float)
        k = x.size
        half = scipy_stats.t.ppf(0.975, k - 1) * x.std(ddof=1) * math.sqrt(1 + 1 / k)
        r = rows[key]
        assert r["n"] == k and r["mean"] == pytest.approx(x.mean(), rel=1e-12)
        assert (r["low"], r["high"]) == pytest.approx((x.mean() - half, x.mean() + half))
        t = (paper - x.mean()) / (x.std(ddof=1) * math.sqrt(1 + 1 / k))
        assert r["p"] == pytest.approx(2 * scipy_stats.t.sf(abs(t), k - 1))
    # Holm across the ten claims of the column: each adjusted p at least the raw one
    assert len(col) == len(pv.CLAIMS) == 10
    assert all(r["p_holm"] >= r["p"] for r in col)
    assert [r["verdict"] == stats.OUTSIDE for r in col] == [r["p_holm"] < 0.05 for r in col]


def test_the_printed_table_has_a_row_per_claim_and_a_column_per_setting(capsys):
    pv.main([])
    single, fabric = capsys.readouterr().out.strip().split("\n\n")
    out = single.splitlines()
    assert len(out) == 2 + len(pv.CLAIMS)
    assert "α = 5 /s (the paper's settings)" in out[0] and "α = 150 /s" in out[0]
    assert all(row.count(" | ") == 4 for row in out[2:])
    assert len(fabric.splitlines()) == 2 + len(pv.FABRIC_CLAIMS) + 1


def test_fabric_claims_use_the_unbiased_components_of_the_records():
    # −2⟨cos 2θ⟩ of the dry state at 1.2 MPa (state e) and its change, read directly
    lub_e, lub_d, brk_d = [], [], []
    for rec in _records("convergence_damping.json"):
        if rec["state"] != "succeeded" or rec["spec"]["material"]["damping_per_s"] != 5.0:
            continue
        before = rec["states"]["1.200MPa_before"]["harmonics"]["cos2"]
        after = rec["states"]["1.200MPa_after"]["harmonics"]["cos2"]
        if rec["spec"]["protocol"]["wetting"]["kind"] == "lubrication":
            lub_e.append(-2 * before)
            lub_d.append(-2 * after + 2 * before)
        else:
            brk_d.append(-2 * after + 2 * before)
    groups = pv.settings([ROOT / "bench/campaigns/convergence_damping.json"])
    rows = pv.fabric_rows(groups, 5.0)
    assert len(rows) == len(pv.FABRIC_CLAIMS) + 1
    m, h, n = stats.mean_ci(lub_e)
    assert rows[0][1] == "reproduced" and f"{m:+.4g} ± {h:.2g}" in rows[0][2] and n == 5
    m, h, n = stats.mean_ci(lub_d)
    assert f"{m:+.4g} ± {h:.2g}" in rows[1][2]
    # conclusion (2): Welch's interval of |Δ| breakage − |Δ| lubrication, by scipy
    res = scipy_stats.ttest_ind(np.abs(brk_d), np.abs(lub_d), equal_var=False)
    lo, hi = res.confidence_interval(0.95)
    d = np.abs(brk_d).mean() - np.abs(lub_d).mean()
    assert f"{d:+.4g} ± {(hi - lo) / 2:.2g}" in rows[-1][2]
    assert rows[-1][1] == ("reproduced" if lo > 0 else "not reproduced" if hi < 0 else
                           "inconclusive at n = 3, 5")


def test_the_fractal_r2_trend_is_the_paired_change_of_the_records_r2():
    trend = []
    for rec in _records("convergence_damping.json"):
        if (rec["state"] != "succeeded" or rec["spec"]["material"]["damping_per_s"] != 5.0
                or rec["spec"]["protocol"]["wetting"]["kind"] != "breakage"):
            continue
        r2 = {w["sigma_v_mpa"]: w["fractal_after"]["r2"] for w in rec["summary"]["wetting"]}
        trend.append(r2[1.2] - r2[0.4])
    row = pv.fabric_rows(pv.settings([ROOT / "bench/campaigns/convergence_damping.json"]),
                         5.0)[4]
    assert row[0].startswith("the grain numbers come closer to a fractal")
    assert (row[1], row[2]) == stats.direction_verdict(trend, +1, "fractal_r2_trend")
    assert len(trend) == 3
