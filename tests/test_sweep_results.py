"""Tidy sweep results, their aggregate over replicates, the sweep figures, the wetting
route and figure, and the pandas API — against a real service, a real worker and a real
SQLite file, on a small sweep of a lubrication and a breakage experiment × three seeds.
"""

import csv
import io
import math

import numpy as np
import pytest
from scipy import stats

from engine.viz import plots, sweep_plots
from engine.analysis.replicates import aggregate
from engine.io.results import load
from service.client import Client
from service.sweeps.tidy import METRICS, NUMERIC
from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration

SEEDS = [1, 2, 3]
BASE = tiny_spec(1, wet_at_mpa=[0.1, 0.2])
OVERRIDES = [
    {"label": "lubrication",
     "protocol": {"wetting": {"kind": "lubrication", "friction": 0.3}}},
    {"label": "breakage", "material": {"breakage": {"ref_strength_mpa": 10.0}},
     "protocol": {"wetting": {"kind": "breakage", "ref_strength_mpa": 0.5}}},
]
VARIED = ["override", "specimen.seed"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("sweep_results")).start()
    try:
        r = svc.post("/v1/sweeps", {"name": "tidy", "base": BASE, "overrides": OVERRIDES,
                                    "grid": {"specimen.seed": SEEDS}})
        assert r.status_code == 201, r.text
        s = r.json()
        svc.start_worker(concurrency=2)
        done = svc.wait_sweep(s["id"], timeout=900)
        assert done["state"] == "succeeded", done
        yield svc, s
    finally:
        svc.stop()


def get(svc, path, **params):
    r = svc.get(path, params=params)
    assert r.status_code == 200, r.text
    return r


# ------------------------------------------------------------------ the tidy rows


def test_tidy_rows_one_per_job_and_stress(sweep):
    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    assert len(rows) == 6 * 2
    assert list(rows[0]) == ["job_id", "state", "override", "specimen.seed", "sigma_v_mpa",
                             *METRICS, "converged", "n_warnings", "kind"]
    assert [r["job_id"] for r in rows[::2]] == s["job_ids"]
    assert [r["sigma_v_mpa"] for r in rows[:2]] == [0.1, 0.2]
    # the override column holds the override's label; params by their dotted path
    assert [r["override"] for r in rows[::2]] == ["lubrication"] * 3 + ["breakage"] * 3
    assert [r["specimen.seed"] for r in rows[::2]] == SEEDS * 2
    for r in rows:
        assert r["state"] == "succeeded" and isinstance(r["converged"], bool)
        assert isinstance(r["n_warnings"], int)
        assert r["delta_e"] == pytest.approx(r["e_after"] - r["e_before"], abs=1e-12)
        if r["override"] == "lubrication":
            # breakage-only metrics are null on lubrication rows; no grain broke
            assert r["n_breakage_events"] is None
            assert r["fractal_B"] is None and r["fractal_r2"] is None
            assert r["n_particles_after"] == r["n_particles_before"]
        elif r["n_particles_after"] == r["n_particles_before"]:
            assert r["n_breakage_events"] == 0 and r["fractal_B"] is None
        else:
            assert r["n_breakage_events"] > 0 and r["fractal_B"] > 0
    assert any(r["fractal_B"] for r in rows)  # some grain broke somewhere


def test_tidy_rows_match_each_job_summary(sweep):
    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    for r in rows:
        summary = get(svc, f"/v1/jobs/{r['job_id']}/results").json()
        (w,) = [w for w in summary["wetting"] if w["sigma_v_mpa"] == r["sigma_v_mpa"]]
        for k in ("delta_e", "e_before", "k0_after", "vertical_strain", "k0_eq10_after"):
            assert r[k] == w[k]
        assert r["a_kn"] == w["fabric_fit_after"]["a_kn"]
        assert r["n_warnings"] == len(summary["warnings"])
        assert r["converged"] == w["converged"]
        # summary hygiene: no fractal fit where no grain broke
        assert (w["fractal_after"] is None) == (w["n_particles_after"] ==
                                                 summary["compression"]["n_particles"][0])


def test_csv_is_the_same_table(sweep):
    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    r = get(svc, f"/v1/sweeps/{s['id']}/results", format="csv")
    assert r.headers["content-type"].startswith("text/csv")
    table = list(csv.DictReader(io.StringIO(r.text)))
    assert list(table[0]) == list(rows[0])
    for a, b in zip(rows, table):
        for k, v in a.items():
            if v is None:
                assert b[k] == ""
            elif isinstance(v, float):
                assert float(b[k]) == v  # repr: every digit survives
            else:
                assert b[k] == str(v)


def independent(rows, metric):
    """{(override, σ): (mean, std, n, lo, hi)} with numpy and scipy's t quantile."""
    out = {}
    for key in {(r["override"], r["sigma_v_mpa"]) for r in rows}:
        v = np.array([r[metric] for r in rows if (r["override"], r["sigma_v_mpa"]) == key
                      and r[metric] is not None], float)
        if len(v) < 2:
            out[key] = (v.mean() if len(v) else None, None, len(v), None, None)
            continue
        m, sd = v.mean(), v.std(ddof=1)
        h = stats.t.ppf(0.975, len(v) - 1) * sd / math.sqrt(len(v))
        out[key] = (m, sd, len(v), m - h, m + h)
    return out


def test_aggregate_against_an_independent_computation(sweep):
    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    agg = get(svc, f"/v1/sweeps/{s['id']}/results", aggregate="specimen.seed").json()
    assert len(agg) == 2 * 2
    for a in agg:
        assert a["n_jobs"] == 3 and sorted(a["specimen.seed"]) == SEEDS
        assert "job_id" not in a
    for metric in NUMERIC:
        ref = independent(rows, metric)
        for a in agg:
            mean, sd, n, lo, hi = ref[(a["override"], a["sigma_v_mpa"])]
            assert a[f"{metric}_n"] == n
            for got, want in ((a[f"{metric}_mean"], mean), (a[f"{metric}_std"], sd),
                              (a[f"{metric}_ci95_low"], lo), (a[f"{metric}_ci95_high"], hi)):
                if want is None:
                    assert got is None, (metric, a)
                else:
                    assert got == pytest.approx(want, rel=1e-9, abs=1e-15), (metric, a)
    # fractal_B of lubrication: no values, so no statistics at all
    lub = [a for a in agg if a["override"] == "lubrication"]
    assert all(a["fractal_B_n"] == 0 and a["fractal_B_mean"] is None for a in lub)


def test_wide_summary_uses_the_same_quantile(sweep):
    svc, s = sweep
    agg = get(svc, f"/v1/sweeps/{s['id']}/results", aggregate="specimen.seed").json()
    wide = get(svc, f"/v1/sweeps/{s['id']}/summary", aggregate="specimen.seed").json()
    by = {(r["override"]): r for r in wide["rows"]}
    for a in agg:
        col = f"delta_e@{a['sigma_v_mpa']:g}MPa"
        w = by[a["override"]]
        assert w[f"{col}:ci95_high"] == pytest.approx(a["delta_e_ci95_high"], rel=1e-12)
        assert w[f"{col}:ci95_low"] == pytest.approx(a["delta_e_ci95_low"], rel=1e-12)


def test_bad_queries_name_the_field(sweep):
    svc, s = sweep
    r = svc.get(f"/v1/sweeps/{s['id']}/results", params={"aggregate": "material.friction"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["query", "aggregate"]
    assert "not varied" in r.json()["detail"][0]["msg"]
    assert svc.get(f"/v1/sweeps/{s['id']}/results", params={"format": "xml"}).status_code \
        == 422
    assert svc.get("/v1/sweeps/snope/results").status_code == 404
    assert svc.get("/v1/sweeps/snope/plots").status_code == 404
    assert svc.get(f"/v1/sweeps/{s['id']}/plots/trend_delta_e.gif").status_code == 404
    assert svc.get(f"/v1/sweeps/{s['id']}/plots/trend_nothing.png").status_code == 404


@pytest.mark.parametrize("label, msg", [(7, "non-empty string"), ("", "non-empty string"),
                                        ("lubrication", "another override")])
def test_override_label_is_checked(sweep, label, msg):
    svc, _ = sweep
    over = [OVERRIDES[0], {**OVERRIDES[1], "label": label}]
    r = svc.post("/v1/sweeps", {"name": "bad", "base": BASE, "overrides": over})
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "overrides", 1, "label"] and msg in err["msg"]


# ------------------------------------------------------------------ the figures


def test_sweep_figures_in_three_formats(sweep):
    svc, s = sweep
    names = get(svc, f"/v1/sweeps/{s['id']}/plots").json()["plots"]
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    # a trend (and a map) for every numeric tidy metric that has a value, none else
    with_values = [m for m in METRICS if any(r[m] is not None for r in rows)]
    assert set(with_values) >= {"delta_e", "a_kn", "b_over_a", "c_abs_kn",
                                "k0_eq10_abs_after", "mean_fn_after_kn",
                                "mean_abs_ft_after_kn", "coordination_after", "fractal_B"}
    trends = [n for n in names if n.startswith("trend_")]
    assert sorted(trends) == sorted(f"trend_{m}" for m in with_values)
    assert trends[:5] == ["trend_delta_e", "trend_vertical_strain", "trend_k0_after",
                          "trend_n_particles_after", "trend_fractal_B"]
    assert names[len(trends)] == "compression_overlay"
    # a map for each of the page's first metrics (sweep_plots.PRIMARY)
    assert names[len(trends) + 1:] == [n.replace("trend_", "map_") for n in trends
                                       if n[len("trend_"):] in sweep_plots.PRIMARY]
    assert "map_delta_e" in names and "map_fractal_B" in names
    magic = {"png": b"\x89PNG", "svg": b"<?xml", "pdf": b"%PDF"}
    media = {"png": "image/png", "svg": "image/svg+xml", "pdf": "application/pdf"}
    for name in ("trend_delta_e", "compression_overlay", "map_delta_e"):
        for fmt in ("png", "svg", "pdf"):
            r = get(svc, f"/v1/sweeps/{s['id']}/plots/{name}.{fmt}")
            assert r.headers["content-type"].startswith(media[fmt])
            assert r.content.startswith(magic[fmt]), (name, fmt)
    # the same request again is served from the cache, byte for byte
    a = get(svc, f"/v1/sweeps/{s['id']}/plots/trend_delta_e.png").content
    assert get(svc, f"/v1/sweeps/{s['id']}/plots/trend_delta_e.png").content == a


def test_trend_figure_draws_the_aggregate_numbers(sweep):
    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    agg = get(svc, f"/v1/sweeps/{s['id']}/results", aggregate="specimen.seed").json()
    for metric in ("delta_e", "k0_after", "fractal_B"):
        fig = sweep_plots.figure(f"trend_{metric}", rows, VARIED)
        (ax,) = fig.axes
        drawn = {}
        for c in ax.containers:  # one ErrorbarContainer per line
            line = c.lines[0]
            halves = {}
            for seg in c.lines[2][0].get_segments() if c.lines[2] else []:
                if len(seg) != 2:  # no error bar (one value: no CI)
                    continue
                (x0, y0), (_x1, y1) = seg
                halves[float(x0)] = (y1 - y0) / 2
            # dodged: the drawn x is σv + the line's own offset, the bars at the points
            drawn[c.get_label()] = [(float(x) - c.dodge, float(y), halves.get(float(x)))
                                    for x, y in zip(line.get_xdata(), line.get_ydata())]
        offsets = [c.dodge for c in ax.containers]
        assert len(set(offsets)) == len(offsets) and all(abs(o) < 0.05 for o in offsets)
        for a in agg:
            mean = a[f"{metric}_mean"]
            if mean is None:
                continue
            pts = drawn[f"override = {a['override']}"]
            (x, y, half) = [p for p in pts if p[0] == pytest.approx(a["sigma_v_mpa"],
                                                                   abs=1e-12)][0]
            assert y == pytest.approx(mean, rel=1e-12)
            if a[f"{metric}_ci95_high"] is None:  # one value: no error bar
                assert half is None or math.isnan(half)
            else:
                assert half == pytest.approx(a[f"{metric}_ci95_high"] - mean, rel=1e-9)
        assert "95 % CI" in fig.get_supxlabel() and "mean over seed (n = " in \
            fig.get_supxlabel()
        if metric == "fractal_B":   # no empty legend entry: lubrication has no B
            assert list(drawn) == ["override = breakage"]
        # and each seed's own value is a dot beside its point: the spread behind the CI
        dots = {ln.get_gid(): ln for ln in ax.lines
                if (ln.get_gid() or "").endswith(" per specimen.seed")}
        assert dots, "no per-seed dots drawn"
        for label in {r["override"] for r in rows}:
            want = sorted((r["sigma_v_mpa"], r[metric]) for r in rows
                          if r["override"] == label and r[metric] is not None)
            if not want:  # e.g. fractal_B of lubrication: nothing to draw
                assert f"override = {label} per specimen.seed" not in dots
                continue
            ln = dots[f"override = {label} per specimen.seed"]
            xs, ys = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
            assert sorted(ys.tolist()) == sorted(v for _, v in want)
            dodge = next(c.dodge for c in ax.containers
                         if c.get_label() == f"override = {label}")
            for sigma in {w[0] for w in want}:  # beside their σv, right of their mean
                near = ys[(xs > sigma + dodge) & (xs < sigma + dodge + 0.05)]
                assert sorted(near.tolist()) == sorted(v for s_, v in want if s_ == sigma)


def test_figures_from_a_dataframe_equal_those_from_rows(sweep):
    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    with Client(svc.url) as c:
        df = c.sweep_results(s["id"])
        agg_df = c.sweep_results(s["id"], aggregate="specimen.seed")
    assert list(df.columns) == list(rows[0]) and len(df) == len(rows)
    assert df["delta_e"].tolist() == [r["delta_e"] for r in rows]
    assert len(agg_df) == 4 and "delta_e_ci95_low" in agg_df.columns
    a = plots.save(sweep_plots.figure("trend_delta_e", df, VARIED), "svg")
    b = plots.save(sweep_plots.figure("trend_delta_e", rows, VARIED), "svg")
    assert a == b


# ------------------------------------------------------------------ the collapse


def breakage_job(svc, s):
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    return next(r["job_id"] for r in rows if r["override"] == "breakage"
                and r["n_breakage_events"])


def test_wetting_route_on_a_breakage_job(sweep):
    svc, s = sweep
    jid = breakage_job(svc, s)
    wet = get(svc, f"/v1/jobs/{jid}/results/wetting").json()["wetting"]
    summary = get(svc, f"/v1/jobs/{jid}/results").json()
    assert [w["sigma_v_mpa"] for w in wet] == [w["sigma_v_mpa"] for w in summary["wetting"]]
    cols = ("step", "round", "e", "sigma_v_mpa", "sigma_h_mpa", "k0", "coordination",
            "n_particles", "unbalanced")
    for w, sw in zip(wet, summary["wetting"]):
        series = w["series"]
        assert tuple(series) == cols
        n = len(series["step"])
        assert n > 1 and all(len(series[k]) == n for k in cols)
        assert series["step"] == sorted(series["step"])
        assert series["round"] == sorted(series["round"])
        assert series["round"][-1] == sw["breakage_rounds"] == w["breakage_rounds"]
        assert series["e"][-1] == pytest.approx(sw["e_after"], abs=1e-12)
        assert series["n_particles"][-1] == sw["n_particles_after"]
        assert all(isinstance(v, int) for v in series["n_particles"])
    broke = [w for w in wet if w["breakage_rounds"]]
    assert broke and broke[0]["series"]["n_particles"][-1] > broke[0]["series"][
        "n_particles"][0]


def test_wetting_figure_and_job_figures_as_svg_and_pdf(sweep):
    svc, s = sweep
    jid = breakage_job(svc, s)
    names = get(svc, f"/v1/jobs/{jid}/plots").json()["plots"]
    assert {"wetting_0.100MPa", "wetting_0.200MPa"} <= set(names)
    for fmt, magic in (("png", b"\x89PNG"), ("svg", b"<?xml"), ("pdf", b"%PDF")):
        for name in ("wetting_0.200MPa", "compression"):
            r = get(svc, f"/v1/jobs/{jid}/plots/{name}.{fmt}")
            assert r.content.startswith(magic), (name, fmt)
    assert svc.get(f"/v1/jobs/{jid}/plots/compression.bmp").status_code == 404
    # the figure draws the series of the route, and marks every breakage round
    res = load(_path(svc, jid))
    wet = get(svc, f"/v1/jobs/{jid}/results/wetting").json()["wetting"]
    w = [w for w in wet if w["breakage_rounds"]][0]
    fig = plots.figure(res, f"wetting_{w['label']}")
    ax_e, ax_n = fig.axes
    assert list(ax_e.lines[0].get_ydata()) == w["series"]["e"]
    assert list(ax_n.lines[0].get_ydata()) == w["series"]["n_particles"]
    marks = [ln for ln in ax_e.lines[1:] if ln.get_linestyle() == "--"]
    assert len(marks) == w["breakage_rounds"]
    assert "breakage rounds" in ax_e.get_title()


def _path(svc, jid):
    """The job's results file, downloaded through the API."""
    out = svc.data_dir / f"{jid}.h5"
    if not out.exists():
        out.write_bytes(get(svc, f"/v1/jobs/{jid}/hdf5").content)
    return out


# ------------------------------------------------------------------ pandas


def test_results_file_as_dataframes(sweep):
    svc, s = sweep
    jid = breakage_job(svc, s)
    res = load(_path(svc, jid))
    comp = res.compression()
    assert list(comp.columns)[:5] == ["target_mpa", "sigma_v_mpa", "sigma_h_mpa", "k0", "e"]
    assert comp["e"].tolist() == res.summary["compression"]["e"]
    wet = res.wetting(0.2)
    assert wet["e"].iloc[-1] == pytest.approx(res.summary["wetting"][1]["e_after"])
    assert res.wetting("0.200MPa").equals(wet)
    p = res.particles("0.200MPa_after")
    assert list(p.columns) == ["x", "y", "r", "vx", "vy", "omega"]
    assert len(p) == res.summary["wetting"][1]["n_particles_after"]
    c = res.contacts("0.200MPa_after")
    assert list(c.columns) == ["i", "j", "fn", "ft", "nx", "ny"]
    assert (c["i"] < len(p)).all() and (c["j"] < len(p)).all()
    with pytest.raises(KeyError, match="available: 0.100MPa, 0.200MPa"):
        res.wetting(0.3)
    with pytest.raises(KeyError, match="no state"):
        res.particles("nope")


def test_engine_import_stays_light():
    import subprocess
    import sys

    code = "import sys, engine, engine.io.results; print('pandas' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False"]


# ------------------------------------------------------------------ replicates, alone


def test_replicates_fold_against_numpy():
    rng = np.random.default_rng(7)
    rows = []
    for a in ("x", "y"):
        for seed in range(6):
            for sv in (0.4, 0.8):
                v = None if (a == "y" and seed < 5) else float(rng.normal())
                rows.append({"job_id": f"{a}{seed}", "a": a, "seed": seed, "sigma_v_mpa": sv,
                             "m": v})
    rows.append({"job_id": "q", "a": "x", "seed": 9, "sigma_v_mpa": None, "m": None})
    out = aggregate(rows, "seed", ["a", "seed"], ["m"])
    assert [(o["a"], o["sigma_v_mpa"], o["n_jobs"]) for o in out] == [
        ("x", 0.4, 6), ("x", 0.8, 6), ("y", 0.4, 6), ("y", 0.8, 6)]
    for o in out:
        v = np.array([r["m"] for r in rows if r["a"] == o["a"] and r["sigma_v_mpa"] ==
                      o["sigma_v_mpa"] and r["m"] is not None])
        assert o["m_n"] == len(v)
        assert o["m_mean"] == pytest.approx(v.mean(), rel=1e-12)
        if len(v) < 2:  # one value: a mean, no spread
            assert o["m_std"] is None and o["m_ci95_low"] is None
            continue
        lo, hi = stats.t.interval(0.95, len(v) - 1, loc=v.mean(),
                                  scale=v.std(ddof=1) / math.sqrt(len(v)))
        assert o["m_std"] == pytest.approx(v.std(ddof=1), rel=1e-12)
        assert (o["m_ci95_low"], o["m_ci95_high"]) == pytest.approx((lo, hi), rel=1e-12)


# ------------------------------------------------------------------ the terminal


def in_pty(argv, cols, rows=60):
    """Run argv with a pseudo-terminal of `cols` columns as stdin/stdout/stderr."""
    import fcntl
    import os
    import select
    import struct
    import subprocess
    import sys
    import termios

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    p = subprocess.Popen([sys.executable, "-m", "service.cli", *argv], stdin=slave,
                         stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    out = b""
    while True:
        ready, _, _ = select.select([master], [], [], 120)
        if not ready:
            break
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        out += chunk
    assert p.wait(60) == 0, out.decode()
    os.close(master)
    return out.decode().replace("\r\n", "\n")


def parse_screen(text):
    """[{header: cell text}] of a table (spans from its rule of dashes) or of records
    ("field  value" lines, blank-line separated); the title line and the left-out note
    are skipped."""
    lines = [ln for ln in text.split("\n")]
    rule = next((k for k, ln in enumerate(lines) if ln and set(ln) <= {"-", " "}), None)
    if rule is not None:
        spans = [(m.start(), m.end()) for m in __import__("re").finditer(r"-+", lines[rule])]
        spans = [(a, spans[i + 1][0] - 2 if i + 1 < len(spans) else None)
                 for i, (a, _b) in enumerate(spans)]
        heads = [lines[rule - 1][a:b].strip() for a, b in spans]
        out = []
        for ln in lines[rule + 1:]:
            if not ln.strip() or ln.startswith("("):
                break
            out.append({h: ln[a:b].strip() for h, (a, b) in zip(heads, spans)})
        return out
    out, rec = [], {}
    for ln in lines[1:]:
        if not ln.strip():
            if rec:
                out.append(rec)
            rec = {}
            continue
        key, _, value = ln.partition("  ")
        rec[key.strip()] = value.strip()
    if rec:
        out.append(rec)
    return out


@pytest.mark.parametrize("cols", [60, 80, 120])
def test_terminal_tables_never_cut_a_number(sweep, cols):
    from service.cli.headers import display
    from service.cli.tables import cell, number

    svc, s = sweep
    tidy_rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    agg = get(svc, f"/v1/sweeps/{s['id']}/results", aggregate="specimen.seed").json()
    wide = get(svc, f"/v1/sweeps/{s['id']}/summary").json()["rows"]
    url = ["--url", svc.url]
    # on a terminal the headers are the short display names (service/cli/headers.py)
    tidy_names = dict(zip(display(list(tidy_rows[0])), tidy_rows[0]))
    wide_names = dict(zip(display(list(wide[0])), wide[0]))
    cases = [(["results", s["id"], "--tidy"], tidy_rows, tidy_names, ["Δe"]),
             (["results", s["id"]], wide, wide_names, ["Δe@0.1MPa", "Δe@0.2MPa"])]
    for argv, truth, names, de_cols in cases:
        text = in_pty(argv + url, cols)
        body = [ln for ln in text.split("\n") if not ln.startswith(("(", "  "))]
        assert all(len(ln) <= cols for ln in body), text  # nothing wraps, nothing cut
        shown = parse_screen(text)
        assert len(shown) == len(truth), text
        for got, want in zip(shown, truth):
            assert set(de_cols) <= set(got), (de_cols, text)  # Δe is never left out
            for head, value in got.items():
                assert value == cell(want[names[head]]), (head, value, text)
            for c in de_cols:
                assert float(got[c]) == pytest.approx(want[names[c]], rel=5e-3)
    # the aggregate: mean ± 95 % CI half-width, said in the header
    text = in_pty(["results", s["id"], "--tidy", "--aggregate", "specimen.seed"] + url, cols)
    assert "95 % CI" in text
    shown = parse_screen(text)
    assert len(shown) == len(agg)
    for got, want in zip(shown, agg):
        v = got["Δe (± 95% CI)"]
        mean, half = (float(x) for x in v.split(" ± "))
        assert v == f"{number(want['delta_e_mean'])} ± " \
                    f"{number(want['delta_e_ci95_high'] - want['delta_e_mean'])}"
        assert mean == pytest.approx(want["delta_e_mean"], rel=5e-3)
        assert half == pytest.approx(want["delta_e_ci95_high"] - want["delta_e_mean"],
                                     rel=5e-3)


def test_tidy_csv_and_json_from_the_cli(sweep):
    import json
    import subprocess
    import sys

    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()

    def cli(*argv):
        return subprocess.run([sys.executable, "-m", "service.cli", *argv, "--url", svc.url],
                              capture_output=True, text=True, check=True).stdout

    assert json.loads(cli("results", s["id"], "--tidy", "--json")) == rows
    assert cli("results", s["id"], "--tidy", "--csv") == \
        get(svc, f"/v1/sweeps/{s['id']}/results", format="csv").text
    agg = json.loads(cli("results", s["id"], "--tidy", "--aggregate", "specimen.seed",
                         "--json"))
    assert agg == get(svc, f"/v1/sweeps/{s['id']}/results", aggregate="specimen.seed").json()
    # without --tidy, --aggregate keeps its meaning: the wide table folded
    wide = json.loads(cli("results", s["id"], "--aggregate", "specimen.seed", "--json"))
    assert "rows" in wide and "delta_e@0.1MPa:mean" in wide["rows"][0]


def test_plot_a_sweep_into_folders(sweep, tmp_path):
    import subprocess
    import sys

    svc, s = sweep
    out = tmp_path / "figs"
    subprocess.run([sys.executable, "-m", "service.cli", "plot", s["id"], "--out", str(out),
                    "--format", "png,svg", "--url", svc.url], capture_output=True, text=True,
                   check=True)
    names = get(svc, f"/v1/sweeps/{s['id']}/plots").json()["plots"]
    main = get(svc, f"/v1/sweeps/{s['id']}/plots").json()["main"]   # --all-metrics: all
    assert main == sweep_plots.main_names(get(svc, f"/v1/sweeps/{s['id']}/results").json(),
                                          VARIED, {"x": 1})
    assert "trend_b_over_a" in main and "trend_a_kn" not in main
    for n in names:
        for fmt in ("png", "svg", "pdf"):
            assert (out / f"{n}.{fmt}").exists() == (n in main)
            if n in main:
                assert (out / f"{n}.{fmt}").stat().st_size > 0
    index = list(csv.DictReader(io.StringIO((out / "index.csv").read_text())))
    assert [r["job_id"] for r in index] == s["job_ids"]
    for r in index:
        folder = out / r["folder"]
        assert r["folder"] == f"{r['job_id']}_override={r['override']}_specimen.seed=" \
                              f"{r['specimen.seed']}"
        assert (folder / "compression.png").exists() and (folder / "compression.svg").exists()
        assert not (folder / "compression.pdf").exists()


# ------------------------------------------------------------------ maps, nulls


def test_maps_one_colour_scale_per_kind_and_na_cells(sweep):
    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    for metric in ("delta_e", "fractal_B"):
        fig = sweep_plots.figure(f"map_{metric}", rows, VARIED)
        panels = [a for a in fig.axes if hasattr(a, "grid_values")]
        assert [a.get_title() for a in panels] == ["lubrication", "breakage"]
        for ax in panels:
            kind = ax.get_title()
            sub = [r for r in rows if r["kind"] == kind]
            want = {}
            for r in sub:
                if r[metric] is not None:
                    want.setdefault(r["sigma_v_mpa"], []).append(r[metric])
            grid = ax.grid_values          # one row (this kind's override) × σv
            sigmas = sorted({r["sigma_v_mpa"] for r in sub})
            for j, sigma in enumerate(sigmas):
                if sigma in want:
                    assert grid[0, j] == pytest.approx(np.mean(want[sigma]), rel=1e-12)
                else:
                    assert np.isnan(grid[0, j])
            na = [t for t in ax.texts if t.get_text() == "n/a"]
            assert len(na) == int(np.isnan(grid).sum())
            meshes = ax.collections
            if np.isfinite(grid).any():   # its own scale: this kind's values only
                lo, hi = meshes[0].get_clim()
                assert (lo, hi) == pytest.approx((np.nanmin(grid), np.nanmax(grid)))
            else:
                assert not meshes
        if metric == "fractal_B":   # lubrication: every cell said n/a, no scale
            assert len([t for t in panels[0].texts if t.get_text() == "n/a"]) == 2


def test_wide_summary_says_null_not_zero_on_lubrication(sweep):
    svc, s = sweep
    wide = get(svc, f"/v1/sweeps/{s['id']}/summary").json()["rows"]
    tidy_rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    for w in wide:
        for sigma in (0.1, 0.2):
            t = [r for r in tidy_rows if r["job_id"] == w["job_id"]
                 and r["sigma_v_mpa"] == sigma][0]
            assert w[f"n_breakage_events@{sigma:g}MPa"] == t["n_breakage_events"]
            ratio = w[f"b_over_a@{sigma:g}MPa"]
            assert ratio is None if t["b_over_a"] is None else \
                ratio == pytest.approx(t["b_over_a"], rel=1e-15)
            assert w[f"mean_abs_ft_after_kn@{sigma:g}MPa"] == t["mean_abs_ft_after_kn"]
            if w["override"] == "lubrication":
                assert w[f"n_breakage_events@{sigma:g}MPa"] is None


def test_tidy_dataframe_is_numeric_with_nan(sweep):
    svc, s = sweep
    rows = get(svc, f"/v1/sweeps/{s['id']}/results").json()
    with Client(svc.url) as c:
        df = c.sweep_results(s["id"])
    for m in METRICS:
        assert df[m].dtype == np.float64, m
        want = [np.nan if r[m] is None else float(r[m]) for r in rows]
        np.testing.assert_array_equal(df[m].to_numpy(), np.array(want))
    lub = df[df["override"] == "lubrication"]
    assert lub["fractal_B"].isna().all() and lub["n_breakage_events"].isna().all()
    assert df["fractal_B"].mean() == pytest.approx(np.mean(
        [r["fractal_B"] for r in rows if r["fractal_B"] is not None]))
    assert df["kind"].tolist() == [r["kind"] for r in rows]
