"""A stored summary → its rows of the results table (service/queue/results_table.py):
one per wetting entry that is an object, the values the tidy columns pick from it
(tidy.PATHS) with their types (a number or null, converged a boolean, kind a string),
as the summary has them (the tidy rows null the breakage-only ones of a lubrication
run and derive b_over_a when they are read). Also used by migrations 0012 and 0013."""

from ..contract.summary_check import stored
from ..contract.tidy_columns import PICKED
from .tidy import PATHS, _number, _pick


def result_rows(summary):
    s = stored(summary)
    warnings = s.get("warnings")
    n_warnings = len(warnings) if isinstance(warnings, list) else None
    out = []
    wetting = s.get("wetting")
    for k, w in enumerate(wetting if isinstance(wetting, list) else []):
        if not isinstance(w, dict):
            continue
        vals = [_pick(w, p) for p in PATHS]
        conv, kind = vals[-2], vals[-1]
        row = {"k": k, "sigma_v_mpa": _number(vals[0]), "n_warnings": n_warnings,
               "converged": conv if isinstance(conv, bool) else None,
               "kind": kind if isinstance(kind, str) else None}
        mask = 0
        for i, m in enumerate(PICKED):
            x = _number(vals[i + 1])
            if isinstance(x, int):
                mask |= 1 << i
            row[m] = None if x is None else float(x)
        if isinstance(row["sigma_v_mpa"], int):
            mask |= 1 << len(PICKED)
            row["sigma_v_mpa"] = float(row["sigma_v_mpa"])
        row["int_mask"] = mask
        out.append(row)
    return out
