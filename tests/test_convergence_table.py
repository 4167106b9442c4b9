"""The convergence table's verdicts (bench/convergence.py) on made-up per-seed values."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
pytest.importorskip("scipy")

import convergence  # noqa: E402

STUDY = {"parameter": "material.damping_per_s", "settings": [5.0, 15.0, 50.0], "paper": 5.0,
         "margins": {"lubrication.delta_e@1.2": 0.002, "lubrication.k0_after@1.2": 0.03,
                     "lubrication.delta_e_trend": 0.001, "breakage.B@1.2": 0.04}}
SHIFT = [0.0010, -0.0008, 0.0005, 0.0002, -0.0004]   # mean +0.00010, sd 0.00071


def _groups(k0_step=0.0, de_paper=0.0):
    """Five lubrication seeds at each setting; Δe(1.2) moves by de_paper from 5 to 15
    and by a small noise from 15 to 50; K0 by k0_step at each step."""
    out = {}
    for k, setting in enumerate(STUDY["settings"]):
        seeds = {}
        for seed in range(1, 6):
            de = -0.01 + (de_paper if k >= 1 else 0.0) + (SHIFT[seed - 1] if k == 2 else 0.0)
            seeds[seed] = {0.4: {"delta_e": -0.006 + 0.0001 * seed},
                           1.2: {"delta_e": de, "k0_after": 0.75 + k * k0_step + 0.01 * seed}}
        out[("lubrication", setting)] = seeds
    return out


def _row(rows, key):
    return next(r for r in rows if r["key"] == key)


def test_converged_at_the_finest_pair_and_the_papers_setting_not():
    rows = convergence.table_rows(STUDY, _groups(de_paper=-0.008))
    de = _row(rows, "lubrication.delta_e@1.2")
    assert (de["pair_from"], de["finest"]) == (15.0, 50.0)
    assert de["pair"]["mean"] == pytest.approx(0.0001)
    assert de["verdict"] == "converged"
    # 50 − 5 = −0.008 + noise, 90 % CI far below −0.002, Holm p < 0.05
    assert de["paper"]["mean"] == pytest.approx(-0.0079)
    assert de["paper_verdict"] == "not converged"
    # a quantity that does not move at all: K0 identical at every setting
    assert _row(rows, "lubrication.k0_after@1.2")["verdict"] == "converged"
    # the trend Δe(1.2) − Δe(0.4) per seed, then paired: the same shift as Δe(1.2)
    assert _row(rows, "lubrication.delta_e_trend")["pair"]["mean"] == pytest.approx(0.0001)
    # no breakage jobs: nothing to judge
    assert _row(rows, "breakage.B@1.2")["verdict"] == "—"


def test_not_converged_at_the_finest_setting_tried():
    rows = convergence.table_rows(STUDY, _groups(k0_step=0.08))
    k0 = _row(rows, "lubrication.k0_after@1.2")
    assert k0["pair"]["mean"] == pytest.approx(0.08)
    assert k0["verdict"] == "not converged at the finest setting tried"
    assert k0["paper"]["mean"] == pytest.approx(0.16)


def test_inconclusive_when_the_ci_straddles_the_margin():
    rows = convergence.table_rows(STUDY, _groups(k0_step=0.0))
    noisy = convergence.table_rows(
        {**STUDY, "margins": {"lubrication.delta_e@1.2": 0.0003}}, _groups())
    r = _row(noisy, "lubrication.delta_e@1.2")
    # mean +0.0001, 90 % CI ±0.00068: crosses +0.0003 and −0.0003
    assert r["verdict"] == "inconclusive at n = 5"
    assert _row(rows, "lubrication.delta_e@1.2")["verdict"] == "converged"


def test_trend_across_all_settings():
    # K0 = 0.75 + 0.08·k + 0.01·seed at log10 of 5, 15, 50: slope 0.08000 / 0.50035
    rows = {r[0]: r for r in convergence.trend_rows(STUDY, _groups(k0_step=0.08))}
    key, margin, m, h, n, p = rows["lubrication.k0_after@1.2"]
    assert (n, margin) == (5, 0.03)
    assert m == pytest.approx(0.15989, abs=1e-5) and h == pytest.approx(0.0, abs=1e-12)
    assert p < 1e-10
    # Δe(1.2) moves only between 15 and 50 (by the noise): no trend distinguishable
    key, margin, m, h, n, p = rows["lubrication.delta_e@1.2"]
    assert abs(m) < h and p > 0.05
