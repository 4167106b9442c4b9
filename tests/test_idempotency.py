"""Idempotency-Key on POST /v1/jobs and POST /v1/sweeps (issue 8 item 6, service side),
on SQLite and PostgreSQL: a resent request gets the first answer and stores nothing, a
different body with the same key a 422, racing requests with one key store one job, and
the sweeper purges keys after WETDEM_IDEMPOTENCY_SECONDS."""

import concurrent.futures
import time

import pytest
import sqlalchemy as sa

from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration


@pytest.fixture
def service(tmp_path, database_url):
    svc = Service(tmp_path, env={"WETDEM_IDEMPOTENCY_SECONDS": "4"},
                  database_url=database_url).start()
    svc.database_url = database_url or f"sqlite:///{tmp_path / 'wetdem.db'}"
    yield svc
    svc.stop()


def rows(svc):
    """Rows of every table a submission writes, read from the database itself."""
    engine = sa.create_engine(svc.database_url)
    try:
        with engine.connect() as conn:
            return {t: conn.execute(sa.text(f"SELECT COUNT(*) FROM {t}")).scalar()
                    for t in ("jobs", "sweeps", "experiments", "job_events",
                              "idempotency_keys")}
    finally:
        engine.dispose()


def test_same_key_same_body_returns_the_first_answer_and_stores_nothing(service):
    key = {"Idempotency-Key": "3f1c9a2e-job-1"}
    first = service.post("/v1/jobs", {"spec": tiny_spec(1)}, headers=key)
    assert first.status_code == 201
    after_first = rows(service)
    assert after_first["jobs"] == 1 and after_first["idempotency_keys"] == 1
    again = service.post("/v1/jobs", {"spec": tiny_spec(1)}, headers=key)
    assert again.status_code == 201 and again.json() == first.json()
    assert again.headers["idempotent-replayed"] == "true"
    assert rows(service) == after_first
    # the same body with the default written out is the same request
    same = service.post("/v1/jobs", {"spec": tiny_spec(1), "priority": 0}, headers=key)
    assert same.status_code == 201 and same.json()["id"] == first.json()["id"]
    # a different body: 422 naming the header, nothing stored
    other = service.post("/v1/jobs", {"spec": tiny_spec(2)}, headers=key)
    assert other.status_code == 422
    (d,) = other.json()["detail"]
    assert d["loc"] == ["header", "Idempotency-Key"] and "different request body" in d["msg"]
    assert rows(service) == after_first
    # the key belongs to its route: a sweep with the same key is a new request
    sweep = {"name": "s", "base": tiny_spec(1), "grid": {"specimen.seed": [5, 6]}}
    s1 = service.post("/v1/sweeps", sweep, headers=key)
    assert s1.status_code == 201 and len(s1.json()["job_ids"]) == 2
    mid = rows(service)
    s2 = service.post("/v1/sweeps", sweep, headers=key)
    assert s2.status_code == 201 and s2.json() == s1.json()
    assert rows(service) == mid
    bad = service.post("/v1/sweeps", {**sweep, "name": "t"}, headers=key)
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["header",
                                                                         "Idempotency-Key"]
    # without a key, each request is new
    assert service.post("/v1/jobs", {"spec": tiny_spec(1)}).json()["id"] != first.json()["id"]
    # a rejected body does not take the key
    fresh = {"Idempotency-Key": "fresh-key"}
    assert service.post("/v1/jobs", {"spec": {"nope": 1}}, headers=fresh).status_code == 422
    assert service.post("/v1/jobs", {"spec": tiny_spec(9)}, headers=fresh).status_code == 201


def test_bad_keys_get_422(service):
    before = rows(service)
    for key in ("has space", "x" * 201, "tab\there"):
        r = service.post("/v1/jobs", {"spec": tiny_spec(1)}, headers={"Idempotency-Key": key})
        assert r.status_code == 422, key
        assert r.json()["detail"][0]["loc"][:2] == ["header", "Idempotency-Key"] or \
            r.json()["detail"][0]["loc"][0] == "header"
    assert rows(service) == before


def test_racing_requests_with_one_key_store_one_job(service):
    key = {"Idempotency-Key": "race-1"}
    with concurrent.futures.ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(lambda _: service.client.post(
            "/v1/jobs", json={"spec": tiny_spec(7)}, headers=key), range(8)))
    assert {r.status_code for r in answers} == {201}
    assert len({r.json()["id"] for r in answers}) == 1
    assert rows(service)["jobs"] == 1 and rows(service)["idempotency_keys"] == 1


def test_the_sweeper_purges_expired_keys(service):
    key = {"Idempotency-Key": "short-lived"}
    first = service.post("/v1/jobs", {"spec": tiny_spec(3)}, headers=key).json()
    deadline = time.time() + 15
    while rows(service)["idempotency_keys"]:
        assert time.time() < deadline, "the key was not purged"
        time.sleep(0.3)
    # expired: the key is free again and makes a new job
    again = service.post("/v1/jobs", {"spec": tiny_spec(3)}, headers=key)
    assert again.status_code == 201 and again.json()["id"] != first["id"]
    assert rows(service)["idempotency_keys"] == 1
