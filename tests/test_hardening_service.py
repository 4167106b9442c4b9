"""Issue 8, items 1 and 2 through the real service (uvicorn, SQLite file or PostgreSQL):
a server path in particles_csv and a work budget past its limit get a 422 naming the
field, store nothing, and the service keeps serving."""

import pytest

from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def service(tmp_path_factory, module_database_url):
    svc = Service(tmp_path_factory.mktemp("hardening"),
                  database_url=module_database_url).start()
    yield svc
    svc.stop()


def stored(service):
    return (len(service.get("/v1/jobs").json()), len(service.get("/v1/sweeps").json()))


def csv_job(text):
    return {"spec": {"specimen": {"particles_csv": text},
                     "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1}}}


CSV_LOC = ["body", "spec", "specimen", "particles_csv"]


def test_server_paths_in_particles_csv_get_the_same_422_and_nothing_is_stored(
        service, tmp_path):
    secret = tmp_path / "secret.csv"
    secret.write_text("x_mm,y_mm,r_mm\nTOPSECRET,1,1\n")
    before = stored(service)
    details = []
    for path in ["/dev/zero", "/etc", "/etc/passwd", str(secret), "/no/such/file"]:
        r = service.post("/v1/jobs", csv_job(path))
        assert r.status_code == 422, (path, r.text)
        assert "TOPSECRET" not in r.text
        details.append(r.json()["detail"])
    # no answer tells which paths exist: all five are the same "not CSV text"
    assert all(d == details[0] for d in details)
    assert details[0][0]["loc"] == CSV_LOC and "header" in details[0][0]["msg"]
    assert stored(service) == before
    assert service.get("/healthz").status_code == 200


@pytest.mark.parametrize("text, message", [
    ("x_mm,y_mm,r_mm\n", "no disks"),
    ("x_mm,y_mm,r_mm\n10,10,2\n20,10,-2\n", "row 2, line 3: r_mm must be positive"),
    ("x_mm,y_mm,r_mm\n10,NaN,2\n", "row 1, line 2: not finite (y_mm)"),
    ("garbage", "header"),
])
def test_bad_inline_csv_is_refused_at_submit(service, text, message):
    before = stored(service)
    r = service.post("/v1/jobs", csv_job(text))
    assert r.status_code == 422, r.text
    assert any(d["loc"] == CSV_LOC and message in d["msg"] for d in r.json()["detail"])
    assert stored(service) == before


def test_a_billion_ramp_levels_in_a_sweep_get_422_naming_the_field_and_limit(service):
    before = stored(service)
    base = tiny_spec(1, wet_at_mpa=[1000.0], ramp_increment_mpa=1e-9)
    r = service.post("/v1/sweeps", {"name": "huge", "base": base,
                                    "grid": {"specimen.seed": [1, 2]}})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    # once, on the sweep's base (where the field is set), not once per expanded job;
    # 1000 "MPa" named first as the likely kPa it is
    assert [d["loc"] for d in detail] == [["body", "base", "protocol", "wet_at_mpa"],
                                          ["body", "base", "protocol", "ramp_increment_mpa"]]
    assert detail[0]["msg"].startswith("1000 looks like kPa")
    assert "limit of 2000 (WETDEM_MAX_RAMP_LEVELS)" in detail[1]["msg"]
    assert stored(service) == before


def test_a_billion_ramp_levels_in_a_job_get_422_naming_the_field_and_limit(service):
    before = stored(service)
    spec = tiny_spec(1, wet_at_mpa=[1000.0], ramp_increment_mpa=1e-9)
    r = service.post("/v1/jobs", {"spec": spec})
    assert stored(service) == before
    assert r.status_code == 422, r.text
    hint, d = r.json()["detail"]
    assert hint["loc"] == ["body", "spec", "protocol", "wet_at_mpa"]
    assert hint["msg"] == "1000 looks like kPa; wet_at_mpa is in MPa (1000 kPa = 1 MPa)"
    assert d["loc"] == ["body", "spec", "protocol", "ramp_increment_mpa"]
    assert "limit of 2000 (WETDEM_MAX_RAMP_LEVELS)" in d["msg"]


def test_the_budget_follows_the_settings(tmp_path):
    svc = Service(tmp_path, env={"WETDEM_MAX_RAMP_LEVELS": "1",
                                 "WETDEM_MAX_WETTING_STRESSES": "1"}).start()
    try:
        ok = svc.post("/v1/sweeps", {"name": "one", "base": tiny_spec(1)})
        assert ok.status_code == 201, ok.text
        r = svc.post("/v1/sweeps", {"name": "two", "base": tiny_spec(
            1, wet_at_mpa=[0.1, 0.2])})
        assert r.status_code == 422, r.text
        msgs = {tuple(d["loc"]): d["msg"] for d in r.json()["detail"]}
        assert "limit of 1 " in msgs[("body", "base", "protocol", "ramp_increment_mpa")]
        assert "2 wetting stresses" in msgs[("body", "base", "protocol", "wet_at_mpa")]
        assert len(svc.get("/v1/sweeps").json()) == 1
    finally:
        svc.stop()
