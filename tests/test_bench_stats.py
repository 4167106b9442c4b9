"""The statistics and the threshold measure of bench/paper.py --replicates."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
pytest.importorskip("scipy")

from replicates import (breakage_margin, ci, direction_verdict,  # noqa: E402
                        fractal_variants, value_verdict)

from engine.physics import breakage as brk  # noqa: E402
from engine.analysis import fractal_fit  # noqa: E402
from engine.physics.dynamics import contacts, wall_contacts  # noqa: E402
from engine.physics.material import Material  # noqa: E402
from engine.physics.specimen import dense_packing  # noqa: E402


def test_ci_is_student_t():
    m, h, n = ci([1.0, 2.0, 3.0, 4.0, 5.0, None])
    assert (m, n) == (3.0, 5)
    assert h == pytest.approx(2.7764451 * np.std([1, 2, 3, 4, 5], ddof=1) / np.sqrt(5))


def test_verdicts():
    assert direction_verdict([-0.1, -0.12, -0.09, -0.11, -0.1], -1, "x")[0] == "reproduced"
    assert direction_verdict([0.1, 0.12, 0.09, 0.11, 0.1], -1, "x")[0] == "not reproduced"
    assert direction_verdict([-0.1, 0.12, -0.09, 0.11, 0.0], -1, "x")[0] == "seed-dependent"
    assert value_verdict([0.75, 0.76, 0.74, 0.75, 0.77], 0.60, "K0")[0] == "not reproduced"
    assert value_verdict([0.59, 0.61, 0.60, 0.62, 0.58], 0.60, "K0")[0] == "reproduced"


def test_breakage_margin_agrees_with_the_engine():
    mat = Material(kn=3e8, kt=1e8, friction=0.286, density=2.7e6, damping=5.0,
                   mass_floor_radius=0.5e-3)
    s = dense_packing([5e-3, 4e-3, 3e-3], [1, 1, 1], 60, 60e-3, mat, seed=2, sigma_v=4e5,
                      tolerance=1e-2)
    st = {"contacts": contacts(s, mat), "wall_contacts": wall_contacts(s, mat), "r": s.r}
    seen = set()
    for tr in (0.5, 1.0, 2.0):
        crit = brk.Criterion(a=1, b=1, ref_radius=1e-3, strength=tr * 1e6, min_radius=5e-4)
        m = breakage_margin(st, 1.0, 1.0, 1.0, 0.5, tr)
        assert m["n_meeting"] == int(brk.breakable(s, mat, crit)[0].sum())
        seen.add(m["n_meeting"])
    assert len(seen) == 3  # the strengths tell the packings' grains apart
    top = m["tr_max_breaking_mpa"]
    for f, expect in ((1 - 1e-9, True), (1 + 1e-9, False)):
        crit = brk.Criterion(a=1, b=1, ref_radius=1e-3, strength=top * 1e6 * f,
                             min_radius=5e-4)
        assert bool(brk.breakable(s, mat, crit)[0].any()) is expect


def test_fractal_variants():
    # sizes in a geometric progression with N(d >= D) = D^-1.5 exactly
    d = np.array([0.5, 1.0, 2.0, 4.0, 8.0])
    counts = np.round(1000 * d ** -1.5).astype(int)
    n_of = np.r_[-np.diff(counts), counts[-1]]
    r = np.repeat(d / 2e3, n_of)
    f = fractal_fit(r)
    v = fractal_variants(f["points"])
    assert v["B_as_implemented"] == pytest.approx(f["B"], rel=1e-12)
    assert v["B_as_implemented"] == pytest.approx(1.5, abs=0.01)
    assert v["B_cutoff_1mm"] == pytest.approx(1.5, abs=0.02)
    # on a geometric size ladder N(d > D_k) = N(d >= 2 D_k): the same slope
    assert v["B_strict"] == pytest.approx(1.5, abs=0.02)
    # on irregular sizes the strict count shifts B
    r2 = np.repeat(np.array([0.5, 0.8, 3.0, 4.0]) / 2e3, [400, 100, 10, 3])
    v2 = fractal_variants(fractal_fit(r2)["points"])
    pts = np.array(fractal_fit(r2)["points"])
    expect = -np.polyfit(np.log10(pts[:-1, 0]), np.log10(pts[1:, 1]), 1)[0]
    assert v2["B_strict"] == pytest.approx(expect, rel=1e-12)
    assert abs(v2["B_strict"] - v2["B_as_implemented"]) > 0.05
