"""A sweep's `study` table: accepted by the service and the CLI, stored with the sweep
(GET /v1/sweeps/{id}), checked key by key (an unknown key is a 422 naming it), never part
of a spec hash — against a real service on SQLite and PostgreSQL.
"""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from service.contract.study import StudyIn, display, replicate_dims
from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parent.parent
STUDY = {"display": {"protocol.wetting.friction": {"name": "wet friction μw"},
                     "b_over_a_after": {"name": "b/a"},
                     "a_kn": {"name": "a", "unit": "kN"}},
         "replicates": ["specimen.seed"],
         "margins": {"lubrication.delta_e@0.4": 0.0016, "n": 2},
         "notes": "the friction of the wetted contacts against the dry one"}
BODY = {"name": "study", "base": tiny_spec(1, wetting={"kind": "lubrication",
                                                         "friction": 0.3}),
        "grid": {"protocol.wetting.friction": [0.2, 0.3], "specimen.seed": [1, 2]}}


@pytest.fixture(scope="module")
def svc(tmp_path_factory, module_database_url):
    s = Service(tmp_path_factory.mktemp("study"), database_url=module_database_url).start()
    try:
        yield s
    finally:
        s.stop()


def _hashes(svc, sweep_id):
    jobs = svc.get("/v1/jobs", params={"sweep": sweep_id}).json()
    return sorted((json.dumps(j["params"], sort_keys=True), j["spec_hash"]) for j in jobs)


def test_stored_with_the_sweep_and_in_no_spec_hash(svc):
    r = svc.post("/v1/sweeps", {**BODY, "study": STUDY})
    assert r.status_code == 201, r.text
    with_study = r.json()
    got = svc.get(f"/v1/sweeps/{with_study['id']}").json()
    assert got["study"]["display"]["a_kn"] == {"name": "a", "unit": "kN"}
    assert got["study"]["margins"] == {"lubrication.delta_e@0.4": 0.0016, "n": 2.0}
    assert got["study"]["notes"] == STUDY["notes"]
    assert got["replicates"] == ["specimen.seed"]
    listed = {s["id"]: s for s in svc.get("/v1/sweeps").json()}
    assert listed[with_study["id"]]["study"] == got["study"]
    plain = svc.post("/v1/sweeps", {**BODY, "force": True}).json()
    assert svc.get(f"/v1/sweeps/{plain['id']}").json()["study"] is None
    # the same four specs, hashed alike: the study is no part of any spec
    assert _hashes(svc, with_study["id"]) == _hashes(svc, plain["id"])
    for j in svc.get("/v1/jobs", params={"sweep": with_study["id"]}).json():
        spec = svc.get(f"/v1/jobs/{j['id']}").json()["spec"]
        assert "study" not in json.dumps(spec) and "μw" not in json.dumps(spec)


def test_replicates_default_to_the_seed_when_varied(svc):
    s = svc.post("/v1/sweeps", {**BODY, "study": {"notes": "x"}, "force": True}).json()
    assert s["replicates"] == ["specimen.seed"]
    one = {**BODY, "grid": {"protocol.wetting.friction": [0.2]}, "force": True}
    assert svc.post("/v1/sweeps", one).json()["replicates"] == []
    other = svc.post("/v1/sweeps", {**BODY, "force": True, "study": {
        "replicates": ["protocol.wetting.friction"]}}).json()
    assert other["replicates"] == ["protocol.wetting.friction"]


@pytest.mark.parametrize("study, loc, words", [
    ({"displays": {}, "margin": {}}, ["body", "study"], ["displays", "margin", "known:"]),
    ({"margins": {"x": -1.0}}, ["body", "study"], ["margins", "'x'", "≥ 0"]),
    ({"margins": {"x": "big"}}, ["body", "study", "margins", "x"], []),
    ({"display": {"a_kn": {"name": "a", "colour": "red"}}},
     ["body", "study", "display", "a_kn", "colour"], []),
    ({"display": {"a_kn": {"unit": "kN"}}}, ["body", "study", "display", "a_kn", "name"], []),
    ({"replicates": "specimen.seed"}, ["body", "study", "replicates"], []),
    ({"replicates": ["specimen.seed", "specimen.seed"]}, ["body", "study"], ["twice"]),
    ("seeds", ["body", "study"], []),
])
def test_bad_study_is_a_422_naming_the_key_and_stores_nothing(svc, study, loc, words):
    before = len(svc.get("/v1/sweeps").json())
    r = svc.post("/v1/sweeps", {**BODY, "study": study})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(d["loc"][:len(loc)] == loc and all(w in d["msg"] for w in words)
               for d in detail), detail
    assert len(svc.get("/v1/sweeps").json()) == before


def test_a_schedule_checks_its_study(svc):
    r = svc.post("/v1/schedules", {"name": "nightly", "cron": "0 3 * * *",
                                   "sweep": {**BODY, "study": {"nots": "x"}}})
    assert r.status_code == 422, r.text
    assert "nots" in r.text and r.json()["detail"][0]["loc"][:3] == ["body", "sweep",
                                                                     "study"]


def test_the_cli_submits_a_toml_sweep_with_its_study(svc, tmp_path):
    f = tmp_path / "friction.toml"
    f.write_text('name = "friction"\n[study]\nnotes = "from TOML"\nreplicates = '
                 '["specimen.seed"]\n[study.display]\n"protocol.wetting.friction" = '
                 '{ name = "wet friction", unit = "" }\n[study.margins]\n'
                 '"lubrication.delta_e@0.4" = 0.0016\n[base.specimen]\nradii_mm = [3.0, 2.0]'
                 '\nfractions = [1, 1]\ncount = 30\nwidth_mm = 30.0\nseed = 1\n'
                 '[base.protocol]\nwet_at_mpa = [0.1]\nramp_increment_mpa = 0.1\n'
                 '[base.protocol.wetting]\nkind = "lubrication"\nfriction = 0.3\n'
                 '[grid]\n"protocol.wetting.friction" = [0.2, 0.3]\n')
    p = subprocess.run([sys.executable, "-m", "service.cli", "submit", str(f), "--url",
                        svc.url], cwd=ROOT, env=svc.env, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    got = svc.get(f"/v1/sweeps/{p.stdout.strip()}").json()
    assert got["study"]["display"] == {"protocol.wetting.friction": {"name": "wet friction",
                                                                     "unit": ""}}
    assert got["study"]["notes"] == "from TOML"
    f.write_text(f.read_text().replace("notes =", "note ="))
    p = subprocess.run([sys.executable, "-m", "service.cli", "submit", str(f), "--url",
                        svc.url], cwd=ROOT, env=svc.env, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode != 0 and "note" in p.stderr and "known:" in p.stderr, p.stderr


@pytest.mark.parametrize("name", ["convergence_damping", "convergence_density",
                                  "convergence_tolerance", "convergence_loading",
                                  "convergence_relaxation"])
def test_the_convergence_sweeps_study_tables_validate(name):
    study = tomllib.loads((ROOT / "examples" / f"{name}.toml").read_text())["study"]
    got = StudyIn.model_validate(study).stored()
    assert got["margins"] == study["margins"] and got["parameter"] == study["parameter"]
    assert got["settings"] == study["settings"] and "replicates" not in got


def test_helpers():
    study = StudyIn.model_validate({"display": {"a_kn": {"name": "a", "unit": "kN"},
                                                "x": "the x"}}).stored()
    assert display(study) == {"a_kn": ("a", "kN"), "x": ("the x", "")}
    assert replicate_dims(None, ["override", "specimen.seed"]) == ["specimen.seed"]
    assert replicate_dims({"replicates": ["override"]}, ["override", "specimen.seed"]) == \
        ["override"]


def test_a_queued_sweep_has_null_rows_and_its_page_and_figures_answer(svc):
    from service.sweeps.tidy import COLUMNS

    s = svc.post("/v1/sweeps", {**BODY, "study": STUDY, "force": True}).json()
    rows = svc.get(f"/v1/sweeps/{s['id']}/results").json()   # no worker: all queued
    assert len(rows) == 4
    for r in rows:
        assert list(r) == ["job_id", "state", *BODY["grid"], *COLUMNS[2:]]
        assert r["state"] == "queued" and all(r[c] is None for c in COLUMNS[2:])
    page = svc.get(f"/sweeps/{s['id']}", headers={"Accept": "text/html"})
    assert page.status_code == 200 and 'data-state="queued"' in page.text
    assert "wet friction μw" in page.text
    assert svc.get(f"/v1/sweeps/{s['id']}/plots").json()["plots"] == []
