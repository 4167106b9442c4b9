"""Sweep figures of any tidy metric against any varied path, with a study's display names
and replicate dimensions — checked against the tidy rows they draw, on a real service
and worker: a lubrication sweep of the wet friction × seeds.
"""

import math

import numpy as np
import pytest
from scipy import stats

from engine.viz import sweep_plots
from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration

FRICTIONS = [0.2, 0.4]
SEEDS = [1, 2]
MU = "protocol.wetting.friction"
VARIED = [MU, "specimen.seed"]
STUDY = {"display": {MU: {"name": "wet friction μw"},
                     "b_over_a": {"name": "b/a of the normal-force fit"},
                     "delta_e": {"name": "Δe", "unit": "-"}},
         "notes": "does the wet friction move b/a?"}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("sweep_figures")).start()
    try:
        base = tiny_spec(1, wet_at_mpa=[0.1, 0.2],
                         wetting={"kind": "lubrication", "friction": 0.3})
        r = svc.post("/v1/sweeps", {"name": "friction", "base": base, "study": STUDY,
                                    "grid": {MU: FRICTIONS, "specimen.seed": SEEDS}})
        assert r.status_code == 201, r.text
        s = r.json()
        svc.start_worker(concurrency=2)
        done = svc.wait_sweep(s["id"], timeout=900)
        assert done["state"] == "succeeded", done
        rows = svc.get(f"/v1/sweeps/{s['id']}/results").json()
        yield svc, s, rows
    finally:
        svc.stop()


def drawn(ax):
    """{legend label: [(x without the dodge, y, CI half-width or None)]} of a trend."""
    out = {}
    for c in ax.containers:
        line = c.lines[0]
        halves = {}
        for seg in c.lines[2][0].get_segments() if c.lines[2] else []:
            if len(seg) != 2:   # no bar (no CI)
                continue
            (x0, y0), (_x1, y1) = seg
            halves[float(x0)] = (y1 - y0) / 2
        out[c.get_label()] = [(float(x) - c.dodge, float(y), halves.get(float(x)))
                              for x, y in zip(line.get_xdata(), line.get_ydata())]
    return out


def by_hand(rows, metric, key):
    """{key(row): (mean, 95 % CI half-width or None)} over the seeds, with numpy."""
    out = {}
    for k in {key(r) for r in rows}:
        v = np.array([r[metric] for r in rows if key(r) == k and r[metric] is not None])
        half = (stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))
                if len(v) > 1 else None)
        out[k] = (v.mean(), half)
    return out


def test_tidy_rows_have_b_over_a_and_the_paper_quantities(sweep):
    svc, s, rows = sweep
    assert len(rows) == len(FRICTIONS) * len(SEEDS) * 2
    for r in rows:
        summary = svc.get(f"/v1/jobs/{r['job_id']}/results").json()
        (w,) = [w for w in summary["wetting"] if w["sigma_v_mpa"] == r["sigma_v_mpa"]]
        assert r["b_over_a"] == pytest.approx(r["b_kn"] / r["a_kn"], rel=1e-15)
        assert r["c_abs_kn"] == w["fabric_fit_after"]["c_abs_kn"]
        for k in ("k0_eq10_abs_after", "mean_fn_after_kn", "mean_abs_ft_before_kn",
                  "coordination_after"):
            assert r[k] == w[k] and isinstance(r[k], float), k
        assert r["kind"] == "lubrication" and r["n_breakage_events"] is None


def test_b_over_a_against_the_wet_friction_draws_the_seed_means(sweep):
    svc, s, rows = sweep
    fig = sweep_plots.figure("trend_b_over_a", rows, VARIED, x=MU, by="sigma_v_mpa",
                             display=STUDY["display"])
    (ax,) = [a for a in fig.axes if a.containers]
    assert ax.get_xlabel() == "wet friction μw [-]"
    assert ax.get_ylabel() == "b/a of the normal-force fit [-]"
    lines = drawn(ax)
    assert sorted(lines) == ["wetting stress σv = 0.1 MPa", "wetting stress σv = 0.2 MPa"]
    want = by_hand(rows, "b_over_a", lambda r: (r["sigma_v_mpa"], r[MU]))
    for label, pts in lines.items():
        sigma = float(label.split("= ")[1].split()[0])
        assert [p[0] for p in pts] == pytest.approx(FRICTIONS, abs=1e-12)
        for x, y, half in pts:
            mean, h = want[(sigma, round(x, 12))]
            assert y == pytest.approx(mean, rel=1e-12)
            assert half == pytest.approx(h, rel=1e-9)
    # the two lines' points side by side, not on top of each other
    assert len({c.dodge for c in ax.containers}) == 2
    cap = fig.get_supxlabel()
    assert "mean over seed (n = 2)" in cap and "95 % CI" in cap and "each seed alone" in cap


def test_the_route_draws_what_the_tidy_rows_and_study_give(sweep):
    svc, s, rows = sweep
    got = svc.get(f"/v1/sweeps/{s['id']}").json()
    assert got["study"]["display"][MU] == {"name": "wet friction μw"}
    r = svc.get(f"/v1/sweeps/{s['id']}/plots/trend_b_over_a.png",
                params={"x": MU, "by": "sigma_v_mpa"})
    assert r.status_code == 200, r.text
    local = sweep_plots.render("trend_b_over_a", rows, got["varied"], "png", x=MU,
                               by="sigma_v_mpa", display=got["study"]["display"],
                               replicates=got["replicates"])
    assert r.content == local
    # another x is another figure, not the cached one
    other = svc.get(f"/v1/sweeps/{s['id']}/plots/trend_b_over_a.png")
    assert other.status_code == 200 and other.content != r.content


@pytest.mark.parametrize("params, field, words", [
    ({"x": "material.friction"}, "x", ["material.friction", "sigma_v_mpa", MU,
                                       "specimen.seed"]),
    ({"by": "override"}, "by", ["override", MU]),
    ({"x": MU, "by": MU}, "by", ["x axis too"]),
])
def test_a_bad_x_or_by_is_a_422_naming_the_varied_paths(sweep, params, field, words):
    svc, s, _ = sweep
    r = svc.get(f"/v1/sweeps/{s['id']}/plots/trend_delta_e.png", params=params)
    assert r.status_code == 422, r.text
    (d,) = r.json()["detail"]
    assert d["loc"] == ["query", field] and all(w in d["msg"] for w in words), d


def test_default_x_is_sigma_v_with_a_line_per_friction(sweep):
    svc, s, rows = sweep
    fig = sweep_plots.figure("trend_delta_e", rows, VARIED, display=STUDY["display"])
    ax = fig.axes[0]
    assert ax.get_xlabel() == "wetting stress σv [MPa]" and ax.get_ylabel() == "Δe [-]"
    lines = drawn(ax)
    assert sorted(lines) == ["wet friction μw = 0.2", "wet friction μw = 0.4"]
    want = by_hand(rows, "delta_e", lambda r: (r[MU], r["sigma_v_mpa"]))
    for label, pts in lines.items():
        mu = float(label.split("= ")[1])
        for x, y, half in pts:
            assert (y, half) == pytest.approx(want[(mu, round(x, 12))], rel=1e-9)


def test_no_replicates_means_no_bars_and_says_so(sweep):
    svc, s, rows = sweep
    fig = sweep_plots.figure("trend_delta_e", rows, VARIED, replicates=[])
    ax = fig.axes[0]
    # each job alone: a line per (friction, seed), its points the jobs' own values
    assert len(ax.containers) == len(FRICTIONS) * len(SEEDS)
    assert all(h is None for pts in drawn(ax).values() for _, _, h in pts)
    assert "no replicate dimension is varied" in fig.get_supxlabel()
    assert "no error bars" in sweep_plots.caption("trend_delta_e", rows, VARIED,
                                                  replicates=[])
    values = sorted(y for pts in drawn(ax).values() for _, y, _ in pts)
    assert values == pytest.approx(sorted(r["delta_e"] for r in rows), rel=1e-12)


def test_overlay_a_line_style_per_seed_and_shared_ramps_once(sweep):
    svc, s, rows = sweep
    curves = {}
    for r in rows:
        c = svc.get(f"/v1/jobs/{r['job_id']}/results").json()["compression"]
        curves[r["job_id"]] = {"sigma_v_mpa": c["sigma_v_mpa"], "e": c["e"]}
    fig = sweep_plots.figure("compression_overlay", rows, VARIED, curves,
                             display=STUDY["display"])
    ax = fig.axes[0]
    distinct = {(tuple(c["sigma_v_mpa"]), tuple(c["e"])) for c in curves.values()}
    assert len(ax.lines) == len(distinct)     # a curve several jobs share, drawn once
    seed_of = {r["job_id"]: r["specimen.seed"] for r in rows}
    styles = {}
    for ln in ax.lines:
        jobs = ln.get_gid().removeprefix("shared by ").split(", ")
        seeds = {seed_of[j] for j in jobs}
        assert len(seeds) == 1            # only jobs of one seed share a curve
        styles.setdefault(seeds.pop(), set()).add(ln.get_linestyle())
    assert all(len(v) == 1 for v in styles.values())
    assert len({next(iter(v)) for v in styles.values()}) == len(SEEDS)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "seed = 1" in legend and "wet friction μw = 0.2" in legend


def test_the_page_offers_means_over_replicates_only(sweep):
    svc, s, _ = sweep
    page = svc.get(f"/sweeps/{s['id']}", headers={"Accept": "text/html"}).text
    assert "mean over seed" in page and "mean over wet friction" not in page
    assert "?aggregate=specimen.seed" in page and f"?aggregate={MU}" not in page
    assert "wet friction μw" in page and STUDY["notes"] in page
    assert "mean over seed (n = 2)" in page           # the captions say what bars are
    treat = svc.get(f"/sweeps/{s['id']}", params={"aggregate": MU}).text
    assert "is a treatment" in treat and 'class="data aggregate"' not in treat
    # the route still takes any varied path, as documented
    assert svc.get(f"/v1/sweeps/{s['id']}/summary", params={"aggregate": MU}).status_code \
        == 200
    assert svc.get(f"/v1/sweeps/{s['id']}/results", params={"aggregate": MU}).status_code \
        == 200
    drawn_x = svc.get(f"/sweeps/{s['id']}", params={"x": MU}).text
    assert f"trend_b_over_a.png?x={MU}" in drawn_x
    bad = svc.get(f"/sweeps/{s['id']}", params={"x": "nope"}).text
    assert "x=nope is neither sigma_v_mpa nor varied" in bad


# ------------------------------------------------------------------ scripting


def test_client_submits_a_toml_file_waits_and_loads_results(sweep, tmp_path):
    from service.client import Client, Unreachable

    svc, s, rows = sweep
    f = tmp_path / "again.toml"
    f.write_text('[base.specimen]\nradii_mm = [3.0, 2.0]\nfractions = [1, 1]\ncount = 30\n'
                 'width_mm = 30.0\nseed = 1\n[base.protocol]\nwet_at_mpa = [0.1, 0.2]\n'
                 'ramp_increment_mpa = 0.1\nequilibrium = { tolerance = 0.01 }\n'
                 'wetting = { kind = "lubrication", friction = 0.3 }\n[grid]\n'
                 f'"{MU}" = [0.2]\n"specimen.seed" = [1]\n')
    with Client(svc.url) as c:
        again = c.submit_sweep(f)
        assert again["name"] == "again" and again["n_jobs"] == 1
        done = c.wait(again["id"], timeout=120)
        assert done["state"] == "succeeded"
        (job,) = c.jobs(sweep=again["id"])
        same = [r for r in rows if r[MU] == 0.2 and r["specimen.seed"] == 1][0]
        assert job["reused_from"] == same["job_id"]     # the same spec, from a file
        assert c.wait(job["id"])["state"] == "succeeded"
        res = c.load(same["job_id"])
        summary = c.results(same["job_id"])
        with pytest.raises(TimeoutError, match="still"):
            c.wait(c.submit_job(svc.get(f"/v1/jobs/{same['job_id']}").json()["spec"],
                                force=True)["id"], timeout=0.01)
    text = repr(res)
    assert text.startswith("<Results ") and "30 disks" in text and \
        "lubrication wetting at 0.1, 0.2 MPa" in text and "0.100MPa_after" in text
    # state labels from a stress and a side
    p = res.particles(0.1, "after")
    assert p.equals(res.particles("0.100MPa_after")) and p.equals(res.particles("0.1MPa_after"))
    mm = res.particles(0.1, "after", units="mm")
    assert list(mm.columns) == ["x_mm", "y_mm", "r_mm", "vx_mm_s", "vy_mm_s", "omega"]
    np.testing.assert_allclose(mm["r_mm"], p["r"] * 1e3, rtol=1e-15)
    kn = res.contacts(0.2, "before", units="kn")
    np.testing.assert_allclose(kn["fn_kn"], res.contacts(0.2, "before")["fn"] / 1e3)
    # the per-stress summary: numbers as the summary's, NaN (float) where missing
    sf = res.summary_frame()
    assert sf["sigma_v_mpa"].tolist() == [0.1, 0.2]
    for k, w in enumerate(summary["wetting"]):
        assert sf["delta_e"][k] == w["delta_e"]
        assert sf["a_kn_after"][k] == w["fabric_fit_after"]["a_kn"]
        assert sf["c_abs_kn_before"][k] == w["fabric_fit_before"]["c_abs_kn"]
        assert sf["coordination_after"][k] == w["coordination_after"]
    for c in ("n_breakage_events", "fractal_B"):
        assert sf[c].dtype == np.float64 and sf[c].isna().all()
    assert (sf["kind"] == "lubrication").all()
    # GSD, fabric, fractal: the stored analysis tables, one state or all
    an = res.analysis["0.100MPa_after"]
    g = res.gsd(0.1, "after")
    assert g["percent_finer_by_mass"].tolist() == list(an["gsd"]["percent_finer_by_mass"])
    assert set(res.gsd()["state"]) == set(res.analysis)
    fab = res.fabric(0.1, "after")
    assert fab["count"].tolist() == list(an["fabric"]["count"])
    assert fab["count"].sum() == len(res.contacts(0.1, "after"))
    fr = res.fractal(0.1, "after")
    np.testing.assert_array_equal(fr[["D_mm", "N"]].to_numpy(float),
                                  np.asarray(an["fractal"]["points"], float).reshape(-1, 2))
    with pytest.raises(KeyError, match="side"):
        res.particles(0.1)
    with pytest.raises(Unreachable, match="http://127.0.0.1:9"):
        Client("http://127.0.0.1:9").health()


def test_sweep_dataset_when_xarray_is_installed(sweep):
    pytest.importorskip("xarray")
    from service.client import Client

    svc, s, rows = sweep
    with Client(svc.url) as c:
        ds = c.sweep_dataset(s["id"])
    assert ds["delta_e"].dims == (MU, "specimen.seed", "sigma_v_mpa")
    for r in rows:
        got = ds["delta_e"].sel({MU: r[MU], "specimen.seed": r["specimen.seed"],
                                 "sigma_v_mpa": r["sigma_v_mpa"]}).item()
        assert got == r["delta_e"]


def test_wetdem_plot_draws_b_over_a_against_the_wet_friction(sweep, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    svc, s, _ = sweep
    root = Path(__file__).resolve().parent.parent

    def wetdem(*args):
        return subprocess.run([sys.executable, "-m", "service.cli", *args, "--url", svc.url],
                              cwd=root, env=svc.env, capture_output=True, text=True,
                              timeout=120)

    p = wetdem("plot", s["id"], "--out", str(tmp_path), "--figure", "trend_b_over_a",
               "--x", MU, "--by", "sigma_v_mpa", "--format", "png,svg")
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["trend_b_over_a.png",
                                                          "trend_b_over_a.svg"]
    route = svc.get(f"/v1/sweeps/{s['id']}/plots/trend_b_over_a.png",
                    params={"x": MU, "by": "sigma_v_mpa"}).content
    assert (tmp_path / "trend_b_over_a.png").read_bytes() == route
    bad = wetdem("plot", s["id"], "--out", str(tmp_path), "--figure", "trend_b_over_a",
                 "--x", "material.friction")
    assert bad.returncode == 2 and "material.friction" in bad.stderr and MU in bad.stderr


def test_figure_size_dpi_and_style_on_the_routes(sweep):
    import io

    import matplotlib.image as mpimg

    svc, s, rows = sweep
    jid = rows[0]["job_id"]
    r = svc.get(f"/v1/jobs/{jid}/plots/compression.png",
                params={"width": 3, "height": 2, "dpi": 100, "style": "paper"})
    assert r.status_code == 200, r.text
    assert mpimg.imread(io.BytesIO(r.content)).shape[:2] == (200, 300)
    plain = svc.get(f"/v1/jobs/{jid}/plots/compression.png").content
    assert mpimg.imread(io.BytesIO(plain)).shape[:2] == (495, 660) and plain != r.content
    r = svc.get(f"/v1/sweeps/{s['id']}/plots/trend_b_over_a.png",
                params={"x": MU, "width": 4, "height": 3, "dpi": 50})
    assert r.status_code == 200 and mpimg.imread(io.BytesIO(r.content)).shape[:2] == (150, 200)
    for params, field in (({"width": 3}, "height"), ({"dpi": 5000}, "dpi"),
                          ({"style": "neon"}, "style")):
        bad = svc.get(f"/v1/jobs/{jid}/plots/compression.png", params=params)
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", field]
