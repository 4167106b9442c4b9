"""The OpenAPI document: one operation id per operation, and the same document in every
process (schema clients and the fuzz test key on operation ids)."""

import json
import re
import subprocess
import sys

from service_harness import ROOT

DUMP = ("import json, sys\n"
        "from service.app import create_app\n"
        "from service.settings import Settings\n"
        "print(json.dumps(create_app(Settings(data_dir=sys.argv[1])).openapi(), "
        "sort_keys=True))")


def openapi(tmp_path, hash_seed):
    out = subprocess.run([sys.executable, "-W", "error::UserWarning", "-c", DUMP,
                          str(tmp_path / f"d{hash_seed}")], cwd=ROOT, check=True,
                         capture_output=True, text=True,
                         env={"PYTHONHASHSEED": str(hash_seed), "PATH": "/usr/bin:/bin"})
    return json.loads(out.stdout)


def test_operation_ids_are_unique_and_the_document_is_the_same_in_every_process(tmp_path):
    docs = [openapi(tmp_path, seed) for seed in (1, 2, 3, 4)]
    assert all(d == docs[0] for d in docs[1:])
    ids = [op["operationId"] for path in docs[0]["paths"].values()
           for op in path.values() if isinstance(op, dict) and "operationId" in op]
    assert len(ids) == len(set(ids)), sorted(i for i in ids if ids.count(i) > 1)
    movie = docs[0]["paths"]["/v1/jobs/{job_id}/movie.{ext}"]
    assert list(movie) == ["get"]   # HEAD is served, not listed


def test_the_document_says_what_the_routes_answer(tmp_path):
    doc = openapi(tmp_path, 0)
    paths = doc["paths"]
    ok = {p: paths[p]["get"]["responses"]["200"]["content"] for p in (
        "/metrics", "/v1/jobs/{job_id}/hdf5", "/v1/jobs/{job_id}/export",
        "/v1/jobs/{job_id}/plots/{filename}", "/v1/sweeps/{sweep_id}/results")}
    assert list(ok["/metrics"]) == ["text/plain"]
    assert list(ok["/v1/jobs/{job_id}/hdf5"]) == ["application/x-hdf5"]
    assert list(ok["/v1/jobs/{job_id}/export"]) == ["application/zip"]
    assert set(ok["/v1/jobs/{job_id}/plots/{filename}"]) == {"image/png", "image/svg+xml",
                                                             "application/pdf"}
    assert set(ok["/v1/sweeps/{sweep_id}/results"]) == {"application/json", "text/csv"}
    assert "Retry-After" in paths["/v1/jobs/{job_id}/export"]["get"]["responses"]["202"][
        "headers"]
    for p in ("/v1/jobs/{job_id}/results", "/v1/jobs/{job_id}/results/gsd",
              "/v1/jobs/{job_id}/results/k0", "/v1/jobs/{job_id}/results/fabric",
              "/v1/sweeps/{sweep_id}/results"):
        assert len(paths[p]["get"].get("description", "")) > 40, p
    for path, item in paths.items():
        for method, op in item.items():
            codes = set(op["responses"])
            if path != "/healthz":
                assert {"401", "403"} <= codes, (method, path)
            if "{" in path:
                assert "404" in codes, (method, path)
            if "requestBody" in op:
                assert {"413", "422"} <= codes, (method, path)
            if path.startswith("/v1/worker/jobs/{job_id}"):
                assert "409" in codes, (method, path)
    assert doc["components"]["schemas"]["Error"]["required"] == ["detail"]


def test_a_jobs_spec_is_described_by_the_models_that_validate_it(tmp_path):
    from engine.io.spec import Experiment

    schemas = openapi(tmp_path, 0)["components"]["schemas"]
    assert schemas["JobIn"]["properties"]["spec"]["$ref"] == \
        "#/components/schemas/SpecExperiment"
    spec = schemas["SpecExperiment"]
    assert set(spec["properties"]) == set(Experiment.model_fields)
    specimen = schemas["SpecSpecimen"]["properties"]
    assert {"radii_mm", "fractions", "count", "width_mm", "seed"} <= set(specimen)
    # every reference resolves inside the document
    text = json.dumps(schemas)
    for ref in set(re.findall(r'"#/components/schemas/([^"]+)"', text)):
        assert ref in schemas, ref


def test_a_405_allows_every_method_the_document_lists_for_its_path(tmp_path):
    # the document is the independent truth; Starlette's own 405 named only the first
    # route of a path (`Allow: POST` on /v1/jobs, which takes GET too)
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    app = create_app(Settings(data_dir=str(tmp_path / "d")))
    doc = app.openapi()
    verbs = {"get", "post", "put", "patch", "delete"}
    checked = 0
    with TestClient(app, base_url="http://127.0.0.1") as client:
        for path, item in doc["paths"].items():
            listed = {m.upper() for m in item if m in verbs}
            unlisted = sorted(verbs - {m.lower() for m in listed})
            url = re.sub(r"\{ext\}", "mp4", re.sub(r"\{[a-z_]+\}", "x1", path))
            r = client.request(unlisted[0].upper(), url)
            assert r.status_code == 405, (path, unlisted[0], r.status_code)
            allow = {m.strip() for m in r.headers["allow"].split(",")}
            assert listed <= allow <= listed | {"HEAD"}, (path, listed, allow)
            checked += 1
    assert checked >= 25
    assert {m.strip() for m in _allow(app, "DELETE", "/v1/jobs")} == {"GET", "POST"}


def _allow(app, method, url):
    from fastapi.testclient import TestClient
    with TestClient(app, base_url="http://127.0.0.1") as client:
        return client.request(method, url).headers["allow"].split(",")
