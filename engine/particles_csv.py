"""The particles CSV (`x_mm,y_mm,r_mm`): parsed from text only, every row checked.

A spec carries the CSV inline (`specimen.particles_csv`); a string is never taken for a
file path, so a spec cannot make the engine or the service read a file.
"""

import math

import numpy as np

CSV_HEADER = "x_mm,y_mm,r_mm"
MAX_REPORTED = 5  # bad rows named in one error


class CsvError(ValueError):
    """Bad particles CSV; `problems` lists one message per bad row (the first few)."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


def _row_problem(row, line, parts):
    if len(parts) != 3:
        return f"row {row}, line {line}: expected 3 values (x_mm,y_mm,r_mm), got {len(parts)}"
    vals = []
    for name, p in zip(("x_mm", "y_mm", "r_mm"), parts):
        try:
            v = float(p)
        except ValueError:
            return f"row {row}, line {line}: not a number ({name})"
        if not math.isfinite(v):
            return f"row {row}, line {line}: not finite ({name}); NaN and infinity are refused"
        vals.append(v)
    if vals[2] <= 0:
        return f"row {row}, line {line}: r_mm must be positive"
    return None


def parse(text):
    """The disks of a particles CSV text as an (n, 3) float array [mm]: x, y, r.

    The header `x_mm,y_mm,r_mm` is required, then at least one row of three finite
    numbers with a positive radius; blank lines are skipped. Raises CsvError naming the
    bad rows (row 1 is the first after the header) and their line numbers."""
    if not isinstance(text, str):
        raise CsvError([f"must be CSV text, got {type(text).__name__}"])
    lines = text.splitlines()
    numbered = [(k, ln) for k, ln in enumerate(lines, start=1) if ln.strip()]
    if not numbered or numbered[0][1].strip().lstrip("\ufeff").replace(" ", "") != CSV_HEADER:
        raise CsvError([f"the first line must be the header '{CSV_HEADER}'"])
    body = numbered[1:]
    if not body:
        raise CsvError([f"no disks: give at least one row after the header '{CSV_HEADER}'"])
    fields = [ln.split(",") for _, ln in body]
    widths = np.fromiter(map(len, fields), dtype=np.int64, count=len(fields))
    values = None
    if np.all(widths == 3):
        try:
            values = np.array(list(map(float, (p for f in fields for p in f))),
                              dtype=np.float64).reshape(-1, 3)
        except ValueError:
            values = None
    if values is not None:
        bad = ~np.isfinite(values).all(axis=1) | (values[:, 2] <= 0)
        if not bad.any():
            return values
        suspects = np.flatnonzero(bad)
    else:
        suspects = range(len(body))
    problems = []
    for i in suspects:  # only on the error path, and stops after MAX_REPORTED
        msg = _row_problem(i + 1, body[i][0], fields[i])
        if msg is None:
            continue
        if len(problems) == MAX_REPORTED:
            problems.append(f"(only the first {MAX_REPORTED} bad rows are named)")
            break
        problems.append(msg)
    raise CsvError(problems)
