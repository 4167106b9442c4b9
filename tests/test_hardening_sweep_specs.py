"""Issue 17, item 6 (sweep amplification), on SQLite and PostgreSQL: a sweep's stored
spec bytes are bounded (WETDEM_MAX_SWEEP_SPEC_BYTES, 422 naming it, nothing stored); an
inline particles_csv shared by a sweep's jobs is stored once and parsed once, and every
reader (the job view, a worker's claim, the job itself) still gets the spec whose hash
is the job's."""

import hashlib
import json

import pytest
from sqlalchemy import create_engine, text

from engine.physics import particles_csv
from engine.identity import ENGINE_IDENTITY
from service.queue import spec_store
from service.sweeps.expansion import SweepError, expand
from service_harness import Service, tiny_spec

TABLES = ("jobs", "sweeps", "experiments", "spec_texts", "job_events")
LIMIT = 32 * 1024


def lattice_csv(nx=20, ny=15):
    """nx × ny disks of 3 and 2 mm on a lattice: 300 by default, a 5.4 KB text and a
    specimen that runs in a few seconds."""
    rows = ["x_mm,y_mm,r_mm"]
    for j in range(ny):
        for i in range(nx):
            rows.append(f"{3.1 + 6.2 * i:.3f},{3.1 + 6.2 * j:.3f},"
                        f"{3.0 if (i + j) % 2 == 0 else 2.0}")
    return "\n".join(rows) + "\n"


def csv_base(csv):
    return {"specimen": {"particles_csv": csv},
            "protocol": {"wet_at_mpa": [0.1], "ramp_increment_mpa": 0.1,
                         "equilibrium": {"tolerance": 0.01}}}


FRICTIONS = [round(0.2 + 0.01 * k, 2) for k in range(20)]


def canonical_hash(spec):
    return hashlib.sha256(json.dumps(spec, sort_keys=True, separators=(",", ":"))
                          .encode()).hexdigest()


# ---------------------------------------------------------------- without a service


def test_pack_and_expand_give_back_the_canonical_json_byte_for_byte():
    # a CSV with the escapes JSON has to write: BOM, CR LF, tabs, non-ASCII spaces
    csv = "\ufeffx_mm, y_mm ,r_mm\r\n" + "".join(f"{3 * k},1,1\r\n\t{3 * k + 1.5},4, 1\u00a0\n"
                                                for k in range(100))
    from engine.io.spec import canonical_json, load_spec

    js = canonical_json(load_spec(csv_base(csv)))
    stored, texts = spec_store.pack(js)
    digest = hashlib.sha256(csv.encode()).hexdigest()
    assert texts == {digest: csv} and csv not in stored and len(stored) < len(js)
    assert json.loads(stored)["specimen"]["particles_csv"] == {"sha256": digest}

    class Conn:                         # what expand asks the database for
        def execute(self, _sql, args):
            class R:
                def scalar(self):
                    return texts.get(args["h"])
            return R()

    assert spec_store.expand(Conn(), stored) == js
    # a spec without a CSV, or with a small one, is stored as it is
    for plain in (canonical_json(load_spec(tiny_spec(1))),
                  canonical_json(load_spec(csv_base("x_mm,y_mm,r_mm\n1,1,1\n")))):
        assert spec_store.pack(plain) == (plain, {})


def test_a_sweep_parses_each_distinct_csv_once(monkeypatch):
    calls = []
    real = particles_csv.parse_text
    monkeypatch.setattr(particles_csv, "parse_text", lambda t: calls.append(1) or real(t))
    a, b = lattice_csv(), lattice_csv(20, 5)
    jobs = expand(csv_base(a), {"material.friction": FRICTIONS[:10],
                                "specimen.particles_csv": [a, b]})
    assert len(jobs) == 20 and len(calls) == 2
    # a varied CSV is in the jobs' params by its SHA-256, not once more per job
    assert {p["specimen.particles_csv"] for p, *_ in jobs} == {
        "sha256:" + hashlib.sha256(t.encode()).hexdigest() for t in (a, b)}
    # and a bad CSV of the base is reported once, on the base, still parsed once
    calls.clear()
    with pytest.raises(SweepError) as exc:
        expand(csv_base("x_mm,y_mm,r_mm\n1,1,-1\n"), {"material.friction": FRICTIONS})
    assert len(calls) == 1
    [(loc, msg)] = exc.value.errors
    assert loc == ["body", "base", "specimen", "particles_csv"]
    assert "r_mm must be positive" in msg


# ---------------------------------------------------------------- through the service


@pytest.fixture(scope="module")
def service(tmp_path_factory, module_database_url):
    svc = Service(tmp_path_factory.mktemp("sweep_specs"), database_url=module_database_url,
                  env={"WETDEM_MAX_SWEEP_SPEC_BYTES": str(LIMIT)}).start()
    svc.db = create_engine(module_database_url or f"sqlite:///{svc.data_dir / 'wetdem.db'}")
    yield svc
    svc.db.dispose()
    svc.stop()


def counts(svc):
    with svc.db.connect() as c:
        return {t: c.execute(text(f"SELECT COUNT(*) FROM {t}")).scalar() for t in TABLES}


def test_sweep_spec_bytes_over_the_limit_get_422_naming_the_setting_and_store_nothing(
        service):
    before = counts(service)
    # Given a sweep whose specs would store more than the limit even with each CSV once:
    # 60 jobs over three 5 KB CSVs (15 KB of text, 60 specs of ~730 bytes)
    body = {"name": "too big", "base": csv_base(lattice_csv()),
            "grid": {"material.friction": FRICTIONS,
                     "specimen.particles_csv": [lattice_csv(20, n) for n in (15, 14, 13)]}}
    r = service.post("/v1/sweeps", body)
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body"] and f"WETDEM_MAX_SWEEP_SPEC_BYTES = {LIMIT}" in err["msg"]
    assert counts(service) == before
    # and one of many small specs too: 400 jobs of ~700 bytes
    r = service.post("/v1/sweeps", {"name": "many", "base": tiny_spec(1),
                                    "grid": {"specimen.seed": list(range(400))}})
    assert r.status_code == 422 and "WETDEM_MAX_SWEEP_SPEC_BYTES" in r.text
    assert counts(service) == before
    assert service.get("/healthz").status_code == 200


def test_a_sweep_of_one_csv_stores_it_once_and_its_jobs_run_with_their_spec_hashes(
        service):
    # Given a 20-job sweep sharing a 5.4 KB CSV: it fits the 32 KiB limit because the
    # CSV is counted (and stored) once, not 20 times (108 KB)
    csv = lattice_csv()
    assert 20 * len(csv) > 3 * LIMIT
    before = counts(service)
    r = service.post("/v1/sweeps", {"name": "one csv", "base": csv_base(csv),
                                    "grid": {"material.friction": FRICTIONS}})
    assert r.status_code == 201, r.text
    ids = r.json()["job_ids"]
    after = counts(service)
    assert after["experiments"] - before["experiments"] == 20
    assert after["spec_texts"] - before["spec_texts"] == 1
    with service.db.connect() as c:
        (stored_text,) = c.execute(text("SELECT text FROM spec_texts WHERE sha256 = :h"), {
            "h": hashlib.sha256(csv.encode()).hexdigest()}).scalars()
        specs = c.execute(text(
            "SELECT e.spec_json FROM experiments e JOIN jobs j ON j.spec_hash = e.spec_hash "
            "WHERE j.sweep_id = :s"), {"s": r.json()["id"]}).scalars().all()
        body = c.execute(text("SELECT body_json FROM sweeps WHERE id = :s"),
                         {"s": r.json()["id"]}).scalar()
    # Then the text is in the database once: not in any stored spec, nor in the body
    assert stored_text == csv and len(specs) == 20
    assert not any(csv in s for s in specs) and csv not in body
    assert sum(map(len, specs)) < 20 * 800
    # And each reader gets the spec whose hash is the job's: the job view ...
    jobs = {jid: service.get(f"/v1/jobs/{jid}").json() for jid in ids}
    for job in jobs.values():
        assert job["spec"]["specimen"]["particles_csv"] == csv
        assert canonical_hash(job["spec"]) == job["spec_hash"]
    assert len({j["spec_hash"] for j in jobs.values()}) == 20
    # ... a worker's claim (all 20 claimed by hand, then given back) ...
    claimed = [service.post("/v1/worker/claim", {"worker": "probe", "engine":
                                                 ENGINE_IDENTITY}).json()["job"] for _ in ids]
    assert {job["id"] for job in claimed} == set(ids)
    for job in claimed:
        assert hashlib.sha256(job["spec_json"].encode()).hexdigest() == job["spec_hash"]
        assert service.post(f"/v1/worker/jobs/{job['id']}/release", {"worker": "probe"},
                            headers={"x-wetdem-lease": job["lease_token"]}).status_code == 200
    # A sweep over two CSVs (one the text above) adds one text and keeps the CSVs out
    # of its jobs' params
    other = lattice_csv(20, 14)
    r2 = service.post("/v1/sweeps", {"name": "two csvs", "base": csv_base(csv), "grid": {
        "material.friction": FRICTIONS[:2], "specimen.particles_csv": [csv, other]}})
    assert r2.status_code == 201, r2.text
    assert counts(service)["spec_texts"] == after["spec_texts"] + 1
    with service.db.connect() as c:
        params = c.execute(text("SELECT params FROM jobs WHERE sweep_id = :s"),
                           {"s": r2.json()["id"]}).scalars().all()
    assert len(params) == 4 and not any(csv in str(p) or other in str(p) for p in params)
    for jid in r2.json()["job_ids"]:
        assert service.post(f"/v1/jobs/{jid}/cancel").status_code == 200
    # ... and the engine on a real worker, which hashes the spec it runs
    for jid in ids[2:]:
        assert service.post(f"/v1/jobs/{jid}/cancel").status_code == 200
    service.start_worker(burst=True)
    for jid in ids[:2]:
        assert service.wait_job(jid, timeout=300)["state"] == "succeeded"
        summary = service.get(f"/v1/jobs/{jid}/results").json()
        assert summary["spec_hash"] == jobs[jid]["spec_hash"]
