"""Tidy sweep results: one row per (job, wetting stress), the varied parameters under
their dotted paths, then the summary's own names (docs/results.md, "The tidy rows"), and
the fold over replicates (engine.analysis.replicates: mean, std, n, 95 % CI with scipy's
t quantile).
"""

import csv
import io
import json
import math
from types import SimpleNamespace

from engine.analysis.replicates import aggregate as fold

from ..contract.summary_check import stored

from ..contract.tidy_columns import (BREAKAGE_ONLY, DERIVED, FLAGS,  # noqa: F401
                                     METRICS, PICKED)

# + the varied paths after state; kind (lubrication, breakage, none) last
COLUMNS = ("job_id", "state", "sigma_v_mpa") + METRICS + FLAGS + ("kind",)
NUMERIC = METRICS + ("n_warnings",)
REPLICATE = "specimen.seed"  # the replicate axis of the trend figures, when varied


# what the database picks from each wetting entry (queue.sweep_result_rows), in the
# order of the tidy columns from sigma_v_mpa to converged, then kind
_PATH = {"fractal_B": "fractal_after.B", "fractal_r2": "fractal_after.r2",
         "a_kn": "fabric_fit_after.a_kn", "b_kn": "fabric_fit_after.b_kn",
         "c_kn": "fabric_fit_after.c_kn", "c_abs_kn": "fabric_fit_after.c_abs_kn"}
PATHS = ("sigma_v_mpa", *(_PATH.get(m, m) for m in PICKED), "converged", "kind")
_LUBRICATION_NULL = tuple(PICKED.index(m) + 1 for m in BREAKAGE_ONLY)
_A, _B = PICKED.index("a_kn") + 1, PICKED.index("b_kn") + 1


def read(conn, sweep_id, varied, compression=False):
    """(lean job rows, tidy rows) of a sweep: from the results table; with compression
    (the overlay figure's curves), from the summaries."""
    from .. import queue

    if not compression:
        return from_table(queue.sweep_table_rows(conn, sweep_id), varied)
    lean = queue.sweep_result_rows(conn, sweep_id, PATHS, compression=compression)
    if lean is None:   # a summary the database cannot parse: pick the values here
        lean = lean_rows(queue.sweep_summaries(conn, sweep_id), compression)
    return lean, rows(lean, varied)


def from_table(table, varied):
    """(lean job rows, tidy rows) of results-table rows (queue.sweep_table_rows), the
    same as rows() gives from the summaries (b_over_a derived here): `vals` of a lean
    row is True for a stored wetting entry."""
    names = ["job_id", "state", *varied, *COLUMNS[2:]]
    nm = len(PICKED)
    empty = [None] * (len(COLUMNS) - 2)
    breakage = [PICKED.index(m) for m in BREAKAGE_ONLY]
    ia, ib = _A - 1, _B - 1
    texts = {r.id: r.params for r in table if isinstance(r.params, str)}
    params = {r.id: r.params or {} for r in table if not isinstance(r.params, str)}
    params.update(zip(texts, _all_json(texts.values())))
    bits = {}    # int_mask → the metrics stored as integers (bit nm: sigma_v_mpa)
    lean, out, done, head_of = [], [], set(), (None, None)
    for k, r in enumerate(table):
        # sweep_table_rows' columns: id, state, params, seq, result_checksum, error,
        # k, sigma_v_mpa, int_mask, converged, kind, n_warnings, the picked metrics
        jid = r[0]
        lean.append(SimpleNamespace(id=jid, state=r[1], vals=r[6] is not None))
        if head_of[0] != jid:
            pv = params[jid] if isinstance(params[jid], dict) else {}
            head_of = (jid, [jid, r[1], *(pv.get(p) for p in varied)])
        head = head_of[1]
        if r[6] is not None and r[7] is not None:
            vals = list(r[12:12 + nm])
            mask = r[8] or 0
            if mask:
                ints = bits.get(mask)
                if ints is None:
                    ints = bits[mask] = [i for i in range(nm) if mask >> i & 1]
                for i in ints:
                    if vals[i] is not None:
                        vals[i] = int(vals[i])
            if r[10] == "lubrication":
                for i in breakage:
                    vals[i] = None
            a, b = vals[ia], vals[ib]
            ratio = b / a if a and b is not None and math.isfinite(b / a) else None
            sigma = int(r[7]) if mask >> nm & 1 else r[7]
            conv = None if r[9] is None else bool(r[9])
            out.append(dict(zip(names, [*head, sigma, *vals, ratio, conv, r[11], r[10]])))
            done.add(jid)
        elif jid not in done and (k + 1 == len(table) or table[k + 1][0] != jid):
            out.append(dict(zip(names, [*head, *empty])))
    return lean, out


def _pick(entry, path):
    for part in path.split("."):
        entry = entry.get(part) if isinstance(entry, dict) else None
    return entry


def lean_rows(jobs, compression=False):
    """What queue.sweep_result_rows gives, from the jobs' summary texts (through the
    summary contract: what it refuses reads as null)."""
    out = []
    for j in jobs:
        s = stored(j.summary_json)
        base = {"id": j.id, "state": j.state, "params": j.params, "seq": j.seq,
                "result_checksum": j.result_checksum,
                "n_warnings": len(s["warnings"]) if s.get("warnings") is not None
                else None}
        if compression:
            base["compression"] = s.get("compression")
        entries = s.get("wetting") or [None]
        for w in entries:
            vals = None if w is None else json.dumps([_pick(w, p) for p in PATHS])
            out.append(SimpleNamespace(**base, vals=vals))
    return out


def _number(v):
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) and \
        math.isfinite(v) else None


def _clean(v):
    """The picked values of one wetting entry with the types of the tidy columns (a
    malformed stored summary gives nulls); None if its sigma_v_mpa is no number."""
    if not isinstance(v, list) or len(v) != len(PATHS) or _number(v[0]) is None:
        return None
    out = [_number(x) for x in v[:-2]]
    out.append(v[-2] if isinstance(v[-2], bool) else None)
    out.append(v[-1] if isinstance(v[-1], str) else None)
    return out


def _all_json(texts):
    """Parse many JSON texts in one call (C speed), not one call each."""
    return json.loads("[" + ",".join(texts) + "]")


def rows(lean, varied):
    """Tidy rows of lean rows (queue.sweep_result_rows), in the sweep's order. A job
    without results (queued, running, failed) has one row with null metrics;
    breakage-only metrics are null on a lubrication run."""
    names = ["job_id", "state", *varied, "sigma_v_mpa", *PICKED, "converged", *DERIVED,
             "n_warnings", "kind"]
    empty = [None] * (len(PATHS) + len(DERIVED) + 1)   # sigma_v_mpa … kind
    params = {}
    texts = {}
    for j in lean:
        p = j.params
        if isinstance(p, str):
            texts.setdefault(j.id, p)
        else:
            params[j.id] = p or {}
    params.update(zip(texts, _all_json(texts.values())))
    vals = iter(_all_json([j.vals for j in lean if j.vals]))
    out, done = [], set()
    for k, j in enumerate(lean):
        pv = params[j.id] if isinstance(params[j.id], dict) else {}
        v = _clean(next(vals)) if j.vals else None
        if v is not None:
            if v[-1] == "lubrication":
                for i in _LUBRICATION_NULL:
                    v[i] = None
            a, b = v[_A], v[_B]
            ratio = b / a if a and b is not None and math.isfinite(b / a) else None
            out.append(_ordered(dict(zip(names, [
                j.id, j.state, *(pv.get(p) for p in varied), *v[:-1], ratio,
                _number(j.n_warnings), v[-1]])), varied))
            done.add(j.id)
        elif j.id not in done and (k + 1 == len(lean) or lean[k + 1].id != j.id):
            # no (usable) wetting entry: one row of nulls for the job
            out.append(_ordered(dict(zip(names, [j.id, j.state,
                                                 *(pv.get(p) for p in varied), *empty])),
                                varied))
    return out


def _ordered(row, varied):
    """A tidy row in the column order: job_id, state, varied, then COLUMNS[2:]."""
    return {c: row[c] for c in ("job_id", "state", *varied, *COLUMNS[2:])}


def aggregate(tidy, over, varied):
    """One row per (the other varied parameters, sigma_v_mpa): n_jobs and for each
    numeric metric m_mean, m_std, m_n, m_ci95_low, m_ci95_high."""
    return fold(tidy, over, list(varied), NUMERIC)


def to_csv(rows_, columns=None):
    cols = list(columns or [])
    for r in rows_:
        for c in r:
            if c not in cols:
                cols.append(c)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows_:
        w.writerow([_cell(r.get(c)) for c in cols])
    return buf.getvalue()


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, list):
        return ";".join(map(str, v))
    if isinstance(v, float):
        return repr(v)
    return v
