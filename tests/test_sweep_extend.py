"""Sweeps that grow, and jobs listed by state point, against a real service and worker
on SQLite and PostgreSQL: POST /v1/sweeps/{id}/extend (and `wetdem extend`) adds seeds
or grid values, the existing jobs keep their ids and results, only the new state points
run (one whose spec has a result reuses it), the tidy table has the union, the budget
applies to the extended total, bad extensions are 422s naming the field and store
nothing; GET /v1/jobs?where=PATH=VALUE (and `wetdem ls --where`) filters on the spec,
numbers numerically."""

import json
import os
import subprocess
import sys

import pytest

from service_harness import ROOT, Service, tiny_spec

pytestmark = pytest.mark.integration

WET = {"kind": "lubrication", "friction": 0.286}
BASE = tiny_spec(1, count=24, wetting=WET)
FRICTIONS = [0.2, 0.3]


@pytest.fixture(scope="module")
def svc(tmp_path_factory, module_database_url):
    s = Service(tmp_path_factory.mktemp("extend"), env={"WETDEM_MAX_SWEEP_JOBS": "6"},
                database_url=module_database_url).start()
    try:
        yield s
    finally:
        s.stop()


@pytest.fixture(scope="module")
def ran(svc):
    """A 2-seed × 2-friction sweep and a lone job (seed 3, friction 0.2), all run."""
    r = svc.post("/v1/sweeps", {"name": "grow", "base": BASE, "grid": {
        "specimen.seed": [1, 2], "protocol.wetting.friction": FRICTIONS},
        "study": {"display": {"specimen.seed": {"name": "seed"}}}})
    assert r.status_code == 201, r.text
    sweep = r.json()
    lone = tiny_spec(3, count=24, wetting={**WET, "friction": 0.2})
    r = svc.post("/v1/jobs", {"spec": lone})
    assert r.status_code == 201, r.text
    svc.start_worker()
    assert svc.wait_sweep(sweep["id"], timeout=600)["state"] == "succeeded"
    assert svc.wait_job(r.json()["id"], timeout=300)["state"] == "succeeded"
    return sweep, r.json()["id"]


def jobs_of(svc, sid):
    r = svc.get("/v1/jobs", params={"sweep": sid, "limit": 1000})
    assert r.status_code == 200, r.text
    return {j["id"]: j for j in r.json()}


def extend(svc, sid, body, **kw):
    return svc.post(f"/v1/sweeps/{sid}/extend", body, **kw)


def test_bad_extensions_are_422s_naming_the_field_and_store_nothing(svc, ran):
    sweep, _ = ran
    sid = sweep["id"]
    before = jobs_of(svc, sid)
    cases = [
        ({"grid": {"material.friction": [0.5]}}, ["body", "grid", "material.friction"],
         "is not a grid axis of this sweep"),
        ({"grid": {"specimen.seed": [5, 2]}}, ["body", "grid", "specimen.seed", 1],
         "specimen.seed = 2 is in the sweep already"),
        ({"grid": {"protocol.wetting.friction": [0.20]}},
         ["body", "grid", "protocol.wetting.friction", 0], "is in the sweep already"),
        ({"grid": {"specimen.seed": [4, 4]}}, ["body", "grid", "specimen.seed", 1],
         "is given twice"),
        ({"grid": {"specimen.seed": ["x"]}}, ["body", "grid", "specimen.seed", 0],
         "integer"),
        ({"zip": {"specimen.seed": [4]}}, ["body", "zip", "specimen.seed"],
         "not a zip axis"),
        ({}, ["body"], "nothing to add"),
        # 2 × 4 seeds = 8 jobs > WETDEM_MAX_SWEEP_JOBS = 6
        ({"grid": {"specimen.seed": [3, 4]}}, ["body"],
         "with the extension the sweep expands to 8 jobs, more than the limit of 6"),
    ]
    for body, loc, msg in cases:
        r = extend(svc, sid, body)
        assert r.status_code == 422, (body, r.text)
        detail = r.json()["detail"]
        assert any(d["loc"] == loc and msg in d["msg"] for d in detail), (body, detail)
    r = extend(svc, sid, {"grid": {"specimen.seed": [3]}, "bogus": 1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "bogus"]
    assert extend(svc, "s0000000000000000", {"grid": {"specimen.seed": [3]}}) \
        .status_code == 404
    assert jobs_of(svc, sid) == before
    assert svc.get(f"/v1/sweeps/{sid}").json()["n_jobs"] == 4


def test_extended_sweep_computes_only_the_new_jobs(svc, ran):
    sweep, lone = ran
    sid = sweep["id"]
    before = jobs_of(svc, sid)
    assert sum(j["attempts"] for j in before.values()) == 4
    key = {"Idempotency-Key": "grow-by-seed-3"}
    r = extend(svc, sid, {"grid": {"specimen.seed": [3]}}, headers=key)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["n_jobs"] == 6 and len(out["job_ids"]) == 2 and out["reused"] == 1
    assert out["varied"] == sweep["varied"] and out["study"] == sweep["study"]
    again = extend(svc, sid, {"grid": {"specimen.seed": [3]}}, headers=key)
    assert again.status_code == 200 and again.json() == out
    assert again.headers["Idempotent-Replayed"] == "true"
    assert svc.wait_sweep(sid, timeout=300)["state"] == "succeeded"
    after = jobs_of(svc, sid)
    assert set(after) == set(before) | set(out["job_ids"])
    for jid, j in before.items():         # untouched: the same attempt, the same result
        assert after[jid]["attempts"] == j["attempts"] == 1
        assert after[jid]["finished_at"] == j["finished_at"]
    new = [after[j] for j in out["job_ids"]]
    by_friction = {svc.get(f"/v1/jobs/{j['id']}").json()["spec"]["protocol"]["wetting"]
                   ["friction"]: j for j in new}
    assert by_friction[0.2]["reused_from"] == lone and by_friction[0.2]["attempts"] == 0
    assert by_friction[0.3]["reused_from"] is None and by_friction[0.3]["attempts"] == 1
    # the engine ran one more job (the stored dry ramp of seed 3 is shared, so it may
    # compute fewer steps than a fresh job), none again
    assert sum(j["attempts"] for j in after.values()) == 5
    rows = svc.get(f"/v1/sweeps/{sid}/results").json()
    points = [(r["specimen.seed"], r["protocol.wetting.friction"]) for r in rows]
    # the sweep's order: its first jobs, then the extension's
    assert points == [(s, f) for s in (1, 2, 3) for f in FRICTIONS]
    assert {r["job_id"] for r in rows} == set(after)
    wide = svc.get(f"/v1/sweeps/{sid}/summary").json()
    assert len(wide["rows"]) == 6
    plot = svc.get(f"/v1/sweeps/{sid}/plots/trend_delta_e.png",
                   params={"x": "specimen.seed"})
    assert plot.status_code == 200 and plot.content[:4] == b"\x89PNG"


def test_where_filters_jobs_by_spec_values(svc, ran):
    sweep, lone = ran

    def where(*filters, **params):
        return svc.get("/v1/jobs", params={"where": list(filters), **params})

    r = where("protocol.wetting.friction=0.20")
    assert r.status_code == 200, r.text
    ids = {j["id"] for j in r.json()}
    specs = {j: svc.get(f"/v1/jobs/{j}").json()["spec"] for j in ids}
    assert lone in ids and len(ids) >= 3
    assert all(s["protocol"]["wetting"]["friction"] == 0.2 for s in specs.values())
    both = {j["id"] for j in where("protocol.wetting.friction=2e-1", "specimen.seed=2",
                                   sweep=sweep["id"]).json()}
    assert len(both) == 1 and both < ids
    assert where("protocol.wetting.kind=lubrication").json() == \
        svc.get("/v1/jobs").json()
    assert where("protocol.wetting.kind=breakage").json() == []
    # left out of the canonical spec at its default, still matched
    assert len(where("material.rolling_friction=0").json()) == len(svc.get("/v1/jobs")
                                                                    .json())
    for bad, msg in [("protocol.wetting.frction=0.2", "did you mean 'friction'"),
                     ("protocol.wetting=1", "is a table"),
                     ("specimen.seed", "is not PATH=VALUE"),
                     ("protocol.wet_at_mpa=0.1", "is a list")]:
        r = where(bad)
        assert r.status_code == 422, r.text
        d = r.json()["detail"][0]
        assert d["loc"] == ["query", "where"] and msg in d["msg"], d


def cli(svc, *args):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "WETDEM_URL": svc.url}
    return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_extend_and_ls_where(svc, ran, tmp_path):
    sweep, _ = ran
    sid = sweep["id"]
    p = cli(svc, "ls", "--sweep", sid, "--where", "specimen.seed=1", "--where",
            "protocol.wetting.friction=0.3", "--json")
    assert p.returncode == 0, p.stderr
    (one,) = json.loads(p.stdout)
    assert svc.get(f"/v1/jobs/{one['id']}").json()["spec"]["specimen"]["seed"] == 1
    p = cli(svc, "ls", "--where", "specimen.sed=1")
    assert p.returncode == 2 and "did you mean 'seed'" in p.stderr, p.stderr
    p = cli(svc, "extend", sid, "--set", "specimen.seed=1,9")
    assert p.returncode == 2 and "specimen.seed = 1 is in the sweep already" in p.stderr
    p = cli(svc, "extend", sid, "--seeds", "x-2")
    assert p.returncode == 2 and "--seeds takes integers" in p.stderr
    n = svc.get(f"/v1/sweeps/{sid}").json()["n_jobs"]
    f = tmp_path / "more.toml"
    f.write_text('[grid]\n"protocol.wetting.friction" = [0.4]\n')
    p = cli(svc, "extend", sid, str(f), "--json")
    assert p.returncode in (0, 2), p.stderr
    if n == 4:      # run alone: 2 seeds × 3 frictions = 6 jobs, within the limit
        assert p.returncode == 0, p.stderr
        out = json.loads(p.stdout)
        assert out["n_jobs"] == 6 and len(out["job_ids"]) == 2
    else:           # after the seed extension: 3 × 3 = 9 > 6
        assert "more than the limit of 6" in p.stderr


# ------------------------------------------------------------------ the study bundle


def test_bundle_is_an_ro_crate_that_reproduces_its_figures(svc, ran, tmp_path):
    import hashlib
    import zipfile

    import h5py

    from service.client.crate import check_metadata

    sweep, _ = ran
    sid = sweep["id"]
    zpath = tmp_path / "study.zip"
    p = cli(svc, "bundle", sid, "--out", str(zpath))
    assert p.returncode == 0, p.stderr
    jobs = jobs_of(svc, sid)
    main = svc.get(f"/v1/sweeps/{sid}/plots").json()["main"]
    assert main
    with zipfile.ZipFile(zpath) as z:
        members = {n: z.read(n) for n in z.namelist()}
    meta = json.loads(members["ro-crate-metadata.json"])
    assert check_metadata(meta) == []
    graph = {e["@id"]: e for e in meta["@graph"]}
    files = {i: e for i, e in graph.items() if e["@type"] == "File"}
    assert set(files) == set(members) - {"ro-crate-metadata.json"}
    for name, e in files.items():
        assert e["sha256"] == hashlib.sha256(members[name]).hexdigest(), name
        assert e["contentSize"] == str(len(members[name]))
    assert files["tidy.csv"]["encodingFormat"] == "text/csv"
    assert {f"specs/{j}.json" for j in jobs} <= set(members)
    for jid, j in jobs.items():     # each spec is the job's canonical spec
        spec = json.loads(members[f"specs/{jid}.json"])
        canon = json.dumps(spec, sort_keys=True, separators=(",", ":"))
        assert hashlib.sha256(canon.encode()).hexdigest() == j["spec_hash"]
    h5 = [n for n in members if n.startswith("results/")]
    assert h5 and all(files[n]["encodingFormat"] == "application/x-hdf5" for n in h5)
    (tmp_path / "one.h5").write_bytes(members[h5[0]])
    with h5py.File(tmp_path / "one.h5", "r") as f:
        prov = dict(f["provenance"].attrs)
    engine = graph["#wetdem"]
    assert engine["@type"] == "SoftwareApplication"
    assert engine["identifier"] == next(iter(jobs.values()))["engine_version"]
    assert graph["#numpy"]["version"] == str(prov["numpy"])
    assert graph["#numba"]["version"] == str(prov["numba"])
    assert graph["#python"]["version"] == str(prov["python"])
    assert members["tidy.csv"] == svc.get(f"/v1/sweeps/{sid}/results",
                                          params={"format": "csv"}).content
    assert json.loads(members["study.json"]) == sweep["study"]
    for name in main:
        for fmt in ("png", "svg"):
            assert members[f"figures/{name}.{fmt}"] == \
                svc.get(f"/v1/sweeps/{sid}/plots/{name}.{fmt}").content
    png, svg = members[f"figures/{main[0]}.png"], members[f"figures/{main[0]}.svg"]
    assert b"Software" not in png and b"<dc:date>" not in svg
    readme = members["README.md"].decode()
    assert sid in readme and all(n in readme for n in main)
    assert "wetdem unbundle" in readme and str(prov["numba"]) in readme

    # unpacked in a fresh directory, without the service: the same figures, byte for byte
    fresh = tmp_path / "fresh"
    env_less = subprocess.run(
        [sys.executable, "-m", "service.cli", "unbundle", str(zpath), "--out", str(fresh)],
        cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT),
                           "WETDEM_URL": "http://127.0.0.1:9"},
        capture_output=True, text=True, timeout=300)
    assert env_less.returncode == 0, env_less.stderr
    lines = env_less.stdout.split("\n")
    assert sorted(ln for ln in lines if ln) == sorted(
        f"same\tfigures/{n}.{f}" for n in main for f in ("png", "svg"))
    for name in main:
        for fmt in ("png", "svg"):
            assert (fresh / "reproduced" / "figures" / f"{name}.{fmt}").read_bytes() == \
                members[f"figures/{name}.{fmt}"]

    # a changed byte is found, and named
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(bad, "w") as z:
        for n, data in members.items():
            z.writestr(n, data.replace(b"succeeded", b"succeedeD", 1)
                       if n == "jobs.json" else data)
    p = subprocess.run([sys.executable, "-m", "service.cli", "unbundle", str(bad), "--out",
                        str(tmp_path / "bad")], cwd=tmp_path,
                       env={**os.environ, "PYTHONPATH": str(ROOT)},
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "jobs.json: sha256" in p.stderr, p.stderr
    assert check_metadata({"@context": "x", "@graph": [{"@id": "a.csv", "@type": "File"}]})
