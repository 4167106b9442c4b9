"""The particles CSV (`x_mm,y_mm,r_mm`): parsed from text only, every row checked.

A spec carries the CSV inline (`specimen.particles_csv`); a string is never taken for a
file path, so a spec cannot make the engine or the service read a file.
"""

import contextlib
import contextvars
import math
import re

import numpy as np

CSV_HEADER = "x_mm,y_mm,r_mm"
MAX_REPORTED = 5  # bad rows named in one error


class CsvError(ValueError):
    """Bad particles CSV; `problems` lists one message per bad row (the first few)."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


_NUMBER = re.compile(r"\s*[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf|infinity)\s*",
                     re.IGNORECASE)


def _row_problem(row, line, parts):
    if len(parts) != 3:
        return f"row {row}, line {line}: expected 3 values (x_mm,y_mm,r_mm), got {len(parts)}"
    vals = []
    for name, p in zip(("x_mm", "y_mm", "r_mm"), parts):
        if not _NUMBER.fullmatch(p):
            return f"row {row}, line {line}: not a number ({name})"
        v = float(p)
        if not math.isfinite(v):
            return f"row {row}, line {line}: not finite ({name}); NaN and infinity are refused"
        vals.append(v)
    if vals[2] <= 0:
        return f"row {row}, line {line}: r_mm must be positive"
    return None


def _header_problem(first):
    msg = f"the first line must be the header '{CSV_HEADER}'"
    if "," not in first:
        msg += " (particles_csv is the CSV text itself, not a file name)"
    return msg


_MEMO = contextvars.ContextVar("particles_csv_memo", default=None)


@contextlib.contextmanager
def parse_once():
    """Within it, parse() reads each distinct text once (the jobs of a sweep share one
    CSV): later calls get the same read-only array, or the same error."""
    token = _MEMO.set({})
    try:
        yield
    finally:
        _MEMO.reset(token)


def parse(text):
    """parse_text, remembered per text inside parse_once()."""
    memo = _MEMO.get()
    if memo is None or not isinstance(text, str):
        return parse_text(text)
    hit = memo.get(text)
    if hit is None:
        try:
            values = parse_text(text)
            values.flags.writeable = False
            hit = memo[text] = (values, None)
        except CsvError as exc:
            hit = memo[text] = (None, exc.problems)
    if hit[1] is not None:
        raise CsvError(hit[1])
    return hit[0]


def parse_text(text):
    """The disks of a particles CSV text as an (n, 3) float array [mm]: x, y, r.

    The header `x_mm,y_mm,r_mm` is required, then at least one row of three finite
    numbers with a positive radius; blank lines are skipped. Raises CsvError naming the
    bad rows (row 1 is the first after the header) and their line numbers."""
    if not isinstance(text, str):
        raise CsvError([f"must be CSV text, got {type(text).__name__}"])
    lines = [ln for ln in text.splitlines() if ln and not ln.isspace()]
    if not lines or lines[0].strip().lstrip("\ufeff").replace(" ", "") != CSV_HEADER:
        raise CsvError([_header_problem(lines[0] if lines else "")])
    if len(lines) == 1:
        raise CsvError([f"no disks: give at least one row after the header '{CSV_HEADER}'"])
    try:  # the fast path, in C
        values = np.loadtxt(lines[1:], delimiter=",", comments=None, ndmin=2,
                            dtype=np.float64)
    except ValueError:
        values = None
    if values is not None and values.shape[1] == 3:
        bad = ~np.isfinite(values).all(axis=1) | (values[:, 2] <= 0)
        if not bad.any():
            return values
        suspects = np.flatnonzero(bad).tolist()
    else:
        suspects = None
    return _slow(text, suspects)


def _slow(text, suspects):
    """Name the bad rows (only on the error path); rows None = look at every row."""
    body = [(k, ln) for k, ln in enumerate(text.splitlines(), start=1)
            if ln and not ln.isspace()][1:]
    problems = []
    for i in (range(len(body)) if suspects is None else suspects):
        msg = _row_problem(i + 1, body[i][0], body[i][1].split(","))
        if msg is None:
            continue
        if len(problems) == MAX_REPORTED:
            problems.append(f"(only the first {MAX_REPORTED} bad rows are named)")
            break
        problems.append(msg)
    if problems:
        raise CsvError(problems)
    # every row is a plain number that the fast path still refused: parse them here
    return np.array([[float(p) for p in ln.split(",")] for _, ln in body], dtype=np.float64)
