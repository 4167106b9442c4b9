"""bench/sensitivity_report.py: the p-values of the sensitivity effects, their Holm and
Benjamini–Hochberg adjustment across the table, and the committed table read back."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
pytest.importorskip("scipy")

import sensitivity_report as sr  # noqa: E402

TABLE = """
| choice | experiment | alternative | quantity | default | alternative | effect (alt − default) | moves? |
| --- | --- | --- | --- | --- | --- | --- | --- |
| a | lubrication | x = 1 | q1 | 1 ± 1 | 1 ± 1 | +0.500 ± 0.500 (paired, n = 3) | moves |
| a | lubrication | x = 1 | q2 | 1 ± 1 | 1 ± 1 | -0.010 ± 0.001 (paired, n = 10) | moves |
| b | breakage | count = 360 | q3 \\| with a bar | 1 ± 1 | 1 ± 1 | +0.000 ± 0.000 (paired, n = 3) | — |
| size | breakage | count = 360 | q4 | 1 ± 1 | 1 ± 1 | -0.100 ± 0.300 (Welch) | — |
"""


def test_p_from_a_mean_and_its_half_width():
    # the mean equal to its 95 % half-width is p = 0.05 exactly, whatever the dof
    assert sr._p(0.5, 0.5, 2) == pytest.approx(0.05, abs=1e-12)
    assert sr._p(-3.0, 3.0, 9) == pytest.approx(0.05, abs=1e-12)
    # half the half-width: t = t(0.975, 2)/2 = 2.1513, two-sided p with 2 dof
    assert sr._p(0.25, 0.5, 2) == pytest.approx(0.16438, abs=1e-5)
    assert sr._p(0.0, 0.0, 2) == 1.0 and sr._p(0.1, 0.0, 2) == 0.0


def test_the_committed_table_read_back_and_adjusted():
    rows = sr.rows_from_markdown(TABLE)
    assert [(r[1], r[2], r[3]) for r in rows] == [(0.5, 0.5, 2), (-0.01, 0.001, 9),
                                                  (0.0, 0.0, 2), (-0.1, 0.3, 2)]
    assert rows[2][0][3] == "q3 \\| with a bar"
    out = sr.adjusted_table(TABLE)
    lines = [x for x in out.splitlines() if x.startswith("| a ")]
    # q1: p = 0.05, Holm over 4: the smallest p (q2's) × 4, then 0.05 × 3 = 0.15
    assert "| 0.05 | 0.15 |" in lines[0]
    assert "not confirmed (not after adjustment)" in lines[0]
    assert "not confirmed (lead; moves after Holm)" in lines[1]
    assert out.rstrip().endswith("4 effects; 2 with a CI excluding 0; 1 after Holm, "
                                 "1 after BH (5 %); none confirmed on fresh seeds.")
