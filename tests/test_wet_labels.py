"""Wetting stresses whose labels collide (0.1001 and 0.1004 MPa are both "0.100MPa" in the
results) are refused when the spec is read: by the CLI before anything runs, by the
service with a 422 naming them and nothing stored (SQLite, PostgreSQL)."""

import json
import subprocess
import sys

import pytest

from engine.io.spec import Experiment
from service_harness import ROOT, Service, tiny_spec


def colliding(seed=1):
    spec = tiny_spec(seed)
    spec["protocol"]["wet_at_mpa"] = [0.1001, 0.2, 0.1004]
    return spec


def test_the_spec_refuses_colliding_labels_and_keeps_close_distinct_ones():
    with pytest.raises(ValueError) as e:
        Experiment.model_validate(colliding())
    msg = str(e.value)
    assert "wet_at_mpa" in msg and "0.1001 and 0.1004 would both be named 0.100MPa" in msg
    ok = tiny_spec(1)
    ok["protocol"]["wet_at_mpa"] = [0.1, 0.101, 0.2]
    assert Experiment.model_validate(ok).protocol.wet_at_mpa == [0.1, 0.101, 0.2]
    three = tiny_spec(1)
    three["protocol"]["wet_at_mpa"] = [0.3001, 0.3002, 0.3003]
    with pytest.raises(ValueError, match="0.3001 and 0.3002 and 0.3003 would all be "
                                         "named 0.300MPa"):
        Experiment.model_validate(three)


def test_the_cli_refuses_them_before_running(tmp_path):
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(colliding()))
    out = tmp_path / "out.h5"
    r = subprocess.run([sys.executable, "-m", "service.cli", "run", str(spec), "-o",
                        str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    assert "0.1001 and 0.1004 would both be named 0.100MPa" in r.stdout + r.stderr
    assert not out.exists()


@pytest.fixture
def service(tmp_path, database_url):
    svc = Service(tmp_path, database_url=database_url).start()
    yield svc
    svc.stop()


def test_the_service_answers_422_naming_them_and_stores_nothing(service):
    r = service.post("/v1/jobs", {"spec": colliding()})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any("wet_at_mpa" in [str(x) for x in d["loc"]] and
               "0.1001 and 0.1004 would both be named 0.100MPa" in d["msg"]
               for d in detail), detail
    assert service.get("/v1/jobs").json() == []
