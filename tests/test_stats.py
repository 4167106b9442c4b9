"""The comparison statistics of bench/stats.py against hand-computed values and scipy."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
scipy_stats = pytest.importorskip("scipy.stats")

import stats as st  # noqa: E402


def test_prediction_interval_by_hand():
    # mean 3, s = √2.5 = 1.581139, t(4, 0.975) = 2.776445, √(1 + 1/5) = 1.095445
    lo, hi, m, n = st.prediction_interval([1, 2, 3, 4, 5, None])
    assert (m, n) == (3.0, 5)
    assert lo == pytest.approx(3 - 4.808935, abs=1e-5)
    assert hi == pytest.approx(3 + 4.808935, abs=1e-5)
    # wider than the 95 % CI of the mean (±1.963243) by √(n + 1)
    assert st.mean_ci([1, 2, 3, 4, 5])[1] == pytest.approx(1.963243, abs=1e-5)


def test_single_value_verdict():
    assert st.single_value_verdict([1, 2, 3, 4, 5], 7.5)[0] == st.CONSISTENT
    assert st.single_value_verdict([1, 2, 3, 4, 5], 7.9)[0] == st.OUTSIDE
    assert st.single_value_verdict([1, 2, 3, 4, 5], -1.9)[0] == st.OUTSIDE
    # the README's a after lubrication at 1.2 MPa: 6.11 ± 0.93 (95 % CI of the mean, n = 5)
    # is "not reproduced" against 4.5 by the CI, but one specimen at 4.5 is within spread
    s = 0.93 * math.sqrt(5) / 2.776445
    vals = 6.11 + s * np.array([-1.2649111, -0.6324555, 0.0, 0.6324555, 1.2649111])
    assert np.std(vals, ddof=1) == pytest.approx(s)
    v, ev = st.single_value_verdict(vals, 4.5, "a")
    assert v == st.CONSISTENT and "prediction interval [3.83" in ev


def test_direction_verdict_is_inconclusive_when_the_ci_crosses_zero():
    # all five seeds negative, but the 95 % CI (-0.0054 ± 0.0102) crosses 0
    v, ev = st.direction_verdict([-0.001, -0.02, -0.002, -0.001, -0.003], -1, "Δe")
    assert v == "inconclusive at n = 5"
    assert "5 of 5 seeds < 0" in ev and "-0.0054 ± 0.01" in ev
    assert st.direction_verdict([-0.1, -0.12, -0.09, -0.11, -0.1], -1)[0] == "reproduced"
    assert st.direction_verdict([-0.1, -0.12, -0.09, -0.11, -0.1], +1)[0] == "not reproduced"
    m, h, n, p = st.t_test([-0.1, -0.12, -0.09, -0.11, -0.1])
    assert p == pytest.approx(scipy_stats.ttest_1samp([-0.1, -0.12, -0.09, -0.11, -0.1],
                                                      0.0).pvalue)


def _tost(d, margin):
    lower = scipy_stats.ttest_1samp(d, -margin, alternative="greater").pvalue
    upper = scipy_stats.ttest_1samp(d, margin, alternative="less").pvalue
    return max(lower, upper)


def test_equivalence_by_hand():
    # mean 0.011, s = 0.0074162, se = 0.0033166, t(4, 0.95) = 2.131847: 90 % CI ±0.0070705
    d = [0.01, 0.02, 0.00, 0.01, 0.015]
    r = st.equivalence(d, 0.05)
    assert r["verdict"] == st.EQUIVALENT
    assert r["low"] == pytest.approx(0.011 - 0.0070705, abs=1e-6)
    assert r["high"] == pytest.approx(0.011 + 0.0070705, abs=1e-6)
    assert r["p_equivalent"] == pytest.approx(_tost(d, 0.05))
    assert r["p_equivalent"] < 0.05
    # the same differences against a margin inside the CI's upper end: inconclusive
    assert st.equivalence(d, 0.015)["verdict"] == st.INCONCLUSIVE
    # and against one below its lower end: different
    r = st.equivalence(d, 0.003)
    assert r["verdict"] == st.DIFFERENT
    assert r["p_different"] == pytest.approx(
        scipy_stats.ttest_1samp(d, 0.003, alternative="greater").pvalue)


def test_equivalence_inconclusive_and_negative_side():
    # mean 0.022, s = 0.051186, 90 % CI ±0.048800 = [-0.0268, 0.0708]: crosses +0.05
    r = st.equivalence([0.0, 0.08, -0.05, 0.06, 0.02], 0.05)
    assert r["verdict"] == st.INCONCLUSIVE
    assert (r["low"], r["high"]) == pytest.approx((0.022 - 0.0488, 0.022 + 0.0488), abs=1e-4)
    r = st.equivalence([-0.1, -0.12, -0.11, -0.09, -0.13], 0.05)
    assert r["verdict"] == st.DIFFERENT and r["high"] < -0.05
    assert r["p_different"] == pytest.approx(scipy_stats.ttest_1samp(
        [-0.1, -0.12, -0.11, -0.09, -0.13], -0.05, alternative="less").pvalue)
    assert st.equivalence([0.01], 0.05)["verdict"] == st.INCONCLUSIVE
    with pytest.raises(ValueError, match="margin"):
        st.equivalence([0.0, 0.1], 0.0)


def test_holm_and_benjamini_hochberg_by_hand():
    p = [0.01, 0.04, 0.03, 0.005]
    # sorted 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 → max(0.04, 0.06)
    assert st.holm(p) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    # BH: p·m/rank = 0.02, 0.02, 0.04, 0.04, made monotone from the top
    assert st.benjamini_hochberg(p) == pytest.approx([0.02, 0.04, 0.04, 0.02])
    out = st.holm([0.2, float("nan"), 0.6])
    assert math.isnan(out[1]) and out[[0, 2]] == pytest.approx([0.4, 0.6])


def test_fabric_harmonics_by_hand():
    # three horizontal contacts and one vertical: <e^{2iθ}> = (3 - 1)/4, <e^{4iθ}> = 1
    nx = np.array([1.0, -1.0, 1.0, 0.0])
    ny = np.array([0.0, 0.0, 0.0, -1.0])   # opposite normals fold to the same angle
    h = st.fabric_harmonics(nx, ny)
    assert h["n"] == 4
    assert h["a2"] == pytest.approx(1.0) and h["theta2_deg"] == pytest.approx(0.0, abs=1e-9)
    assert h["a4"] == pytest.approx(2.0)
    # (|Σ|² − n)/(n(n − 1)): (4 − 4)/12 = 0 for k = 2, (16 − 4)/12 = 1 for k = 4
    assert h["a2_sq_unbiased"] == pytest.approx(0.0, abs=1e-12)
    assert h["a4_sq_unbiased"] == pytest.approx(4.0)
    v = st.fabric_harmonics([0.0, 0.0], [1.0, 1.0])
    assert v["a2"] == pytest.approx(2.0) and v["theta2_deg"] == pytest.approx(90.0)
    # evenly spaced angles: every harmonic vanishes
    th = np.arange(36) * np.pi / 36
    e = st.fabric_harmonics(np.cos(th), np.sin(th))
    assert e["a2"] == pytest.approx(0.0, abs=1e-12)
    assert e["a4"] == pytest.approx(0.0, abs=1e-12)
    # contacts with fn = 0 are left out, as in the fabric histogram
    assert st.fabric_harmonics([1.0, 0.0], [0.0, 1.0], fn=[1.0, 0.0])["n"] == 1


def _isotropic(rng, n):
    th = rng.uniform(0, np.pi, n)
    return th, np.cos(th), np.sin(th)


def test_histogram_distance_is_biased_and_the_debiased_harmonic_is_not():
    """An isotropic fabric of 150 contacts against one of 5,000: the histogram distance
    is 0.135 against 0.023 (exact, de Moivre's binomial deviation, checked against the
    brute-force binomial sum and a Monte Carlo); a2 = 2|<e^{2iθ}>| is biased too, as
    √(π/n); the estimate of a2² from (|Σ|² − n)/(n(n − 1)) has mean 0 at both sizes."""
    rng = np.random.default_rng(12345)
    for n, expected in ((150, 0.134842), (5000, 0.023263)):
        exact = st.isotropic_histogram_distance(n)
        assert exact == pytest.approx(expected, abs=2e-6)
        k = np.arange(n + 1)
        brute = 0.5 * 18 * (np.abs(k - n / 18) * scipy_stats.binom.pmf(k, n, 1 / 18)).sum() / n
        assert exact == pytest.approx(brute, rel=1e-9)
        assert exact == pytest.approx(0.5 * math.sqrt(2 / math.pi) * math.sqrt(17 / n),
                                      rel=0.01)
        draws = 400 if n == 5000 else 3000
        hist, a2, a2sq = [], [], []
        for _ in range(draws):
            th, nx, ny = _isotropic(rng, n)
            hist.append(st.histogram_distance(th))
            h = st.fabric_harmonics(nx, ny)
            a2.append(h["a2"])
            a2sq.append(h["a2_sq_unbiased"])
        assert np.mean(hist) == pytest.approx(exact, rel=0.03)
        assert np.mean(a2) == pytest.approx(math.sqrt(math.pi / n), rel=0.04)
        # a2² estimate: mean 0 within 4 standard errors (its sd is about 4/(n − 1))
        assert abs(np.mean(a2sq)) < 4 * np.std(a2sq) / math.sqrt(draws)
    # the bias alone separates the two sizes by 0.112: the old "more isotropic" signal
    assert st.isotropic_histogram_distance(150) - st.isotropic_histogram_distance(5000) \
        == pytest.approx(0.1116, abs=1e-4)


def test_bootstrap_harmonics_seeded_and_covering():
    rng = np.random.default_rng(7)
    # f(θ) = (1 + 0.5 cos 2θ)/π by rejection: a2 = 0.5 at θ2 = 0, a4 = 0
    th = rng.uniform(0, np.pi, 40000)
    th = th[rng.uniform(0, 1.5, th.size) < 1 + 0.5 * np.cos(2 * th)][:5000]
    nx, ny = np.cos(th), np.sin(th)
    ci = st.bootstrap_harmonics(nx, ny, n_boot=500, seed=3)
    assert ci == st.bootstrap_harmonics(nx, ny, n_boot=500, seed=3)
    assert ci != st.bootstrap_harmonics(nx, ny, n_boot=500, seed=4)
    h = st.fabric_harmonics(nx, ny)
    assert ci["a2"][0] < h["a2"] < ci["a2"][1]
    assert ci["a2"][0] < 0.5 < ci["a2"][1]
    assert ci["a2"][1] - ci["a2"][0] < 0.08   # about 4·√(2/n)/2 for n = 5000
    assert ci["a4_sq_unbiased"][0] < 0.0 < ci["a4_sq_unbiased"][1]
    assert st.bootstrap_harmonics([1.0], [0.0]) == {}


def _p_t4(t):
    """Two-sided p of Student's t with 4 dof in closed form: 1 − (3u − u³)/2, u = t/√(t² + 4)."""
    u = abs(t) / math.sqrt(t * t + 4)
    return 1 - (3 * u - u ** 3) / 2


def test_single_value_p_and_the_holm_family_by_hand():
    # t = (9 − 3)/(√2.5·√1.2) = 2√3: p = 1 − 9√3/16 = 0.025721
    t, p = st.single_value_p([1, 2, 3, 4, 5], 9.0)
    assert t == pytest.approx(2 * math.sqrt(3), rel=1e-12)
    assert p == pytest.approx(1 - 9 * math.sqrt(3) / 16, rel=1e-9)
    # p < 0.05 exactly when the value is outside the 95 % prediction interval (±4.808935)
    assert st.single_value_p([1, 2, 3, 4, 5], 3 + 4.80)[1] > 0.05
    assert st.single_value_p([1, 2, 3, 4, 5], 3 + 4.82)[1] < 0.05
    # alike seeds: consistent only with their own value
    assert st.single_value_p([0, 0, 0], 0.0) == (0.0, 1.0)
    assert st.single_value_p([2, 2, 2], 0.0)[1] == 0.0
    assert math.isnan(st.single_value_p([1.0], 0.0)[1])
    # three values tested together: each outside alone, neither after Holm's adjustment
    t3 = 4.9 / math.sqrt(3.0)
    rows = st.single_value_family([([1, 2, 3, 4, 5], 9.0), ([1, 2, 3, 4, 5], 3.0),
                                   ([1, 2, 3, 4, 5], 7.9), ([5.0], 1.0)])
    assert rows[2]["p"] == pytest.approx(_p_t4(t3), rel=1e-9) and rows[2]["p"] < 0.05
    assert rows[0]["p_holm"] == pytest.approx(3 * (1 - 9 * math.sqrt(3) / 16), rel=1e-9)
    assert rows[2]["p_holm"] == pytest.approx(2 * _p_t4(t3), rel=1e-9)
    assert rows[1]["p_holm"] == 1.0
    assert [r["verdict"] for r in rows] == [st.CONSISTENT, st.CONSISTENT, st.CONSISTENT,
                                            st.INCONCLUSIVE]
    assert (rows[0]["low"], rows[0]["high"]) == pytest.approx((3 - 4.808935, 3 + 4.808935),
                                                              abs=1e-5)
    # and a value far outside stays outside after the adjustment
    far = st.single_value_family([([1, 2, 3, 4, 5], 30.0), ([1, 2, 3, 4, 5], 3.0)])
    assert far[0]["verdict"] == st.OUTSIDE and far[0]["p_holm"] == 2 * far[0]["p"]
