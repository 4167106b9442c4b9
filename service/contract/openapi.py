"""What the OpenAPI document says beyond what FastAPI infers from the routes: the error
statuses each operation answers (the guards' 401 and 403, the body limits' 413, the
JSON guard's 422, 404 for the resource its path names, 409 and 410 for a job without
results or a lease that is not its own, 429 for the uploads), the 202 of the renders,
the 307 of downloads from object storage, the media types of the routes that answer
files or text, the descriptions of the user result routes, and the spec's JSON schema
(engine.io.spec's pydantic models, the ones that validate it) for a job's `spec`.
`install(app)` makes `app.openapi()` return the completed document."""

import copy

ERROR = {"title": "Error", "type": "object", "required": ["detail"],
         "properties": {"detail": {"anyOf": [
             {"type": "string"},
             {"type": "array", "items": {"type": "object"}}]}}}
BINARY = {"type": "string", "format": "binary"}
TEXT = {"type": "string"}
FIGURES = {"image/png": {"schema": BINARY}, "image/svg+xml": {"schema": TEXT},
           "application/pdf": {"schema": BINARY}}
PENDING = {"description": "being rendered or queued for a renderer: ask again after "
                          "`Retry-After` seconds",
           "headers": {"Retry-After": {"schema": {"type": "integer"}}},
           "content": {"application/json": {"schema": {"type": "object"}}}}
REDIRECT = {"description": "with object storage (WETDEM_STORAGE_URL): the file is at "
                           "`Location`, a presigned GET good for 15 minutes",
            "headers": {"Location": {"schema": {"type": "string", "format": "uri"}}}}
REDIRECTED = ("/v1/jobs/{job_id}/hdf5", "/v1/jobs/{job_id}/export",
              "/v1/jobs/{job_id}/movie.{ext}")
# the 200 answer of the routes that are not plain JSON
MEDIA = {
    "/metrics": {"text/plain": {"schema": TEXT}},
    "/v1/jobs/{job_id}/hdf5": {"application/x-hdf5": {"schema": BINARY}},
    "/v1/jobs/{job_id}/export": {"application/zip": {"schema": BINARY}},
    "/v1/jobs/{job_id}/movie.{ext}": {"video/mp4": {"schema": BINARY},
                                      "image/gif": {"schema": BINARY}},
    "/v1/jobs/{job_id}/plots/{filename}": FIGURES,
    "/v1/sweeps/{sweep_id}/plots/{filename}": FIGURES,
}
ALSO_CSV = ("/v1/sweeps/{sweep_id}/results", "/v1/sweeps/{sweep_id}/summary")
DESCRIBED = {
    "/v1/jobs/{job_id}/results": "The job's summary (docs/spec.md, \"The summary\"): "
                                 "the compression curve, one entry per wetting stress, the "
                                 "quasi-static measures, warnings and timing.",
    "/v1/jobs/{job_id}/results/gsd": "The grain size distribution of each stored state: "
                                     "diameters [mm], counts, percent finer by mass and "
                                     "by number.",
    "/v1/jobs/{job_id}/results/k0": "K0 = σh/σv along the compression and before and "
                                    "after each wetting, with eq. (10)'s K0.",
    "/v1/jobs/{job_id}/results/fabric": "The contact-angle histograms (10° bins) and the "
                                        "polar mean forces of each stored state, with the "
                                        "fits of eqs. (5)–(6).",
    "/v1/sweeps/{sweep_id}/results": "The sweep's tidy table: one row per (job, wetting "
                                     "stress) with every varied parameter, `sigma_v_mpa` "
                                     "and the summary's metrics (docs/results.md); "
                                     "`format=csv` for CSV, `aggregate` folds replicates.",
}
RESULTS = ("/results", "/plots", "/hdf5", "/export", "/movie.", "/stages")
CONFLICTS = ("/cancel", "/retry", "/extend")


def error(description):
    return {"description": description,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}


def statuses(path, method, op):
    """{status: response} of the errors this operation answers besides those declared."""
    out = {}
    if path != "/healthz":
        out["401"] = error("no token, or a wrong one, where the service has one")
        out["403"] = error("the other token's route, or a stage not the job's own")
    if "{" in path:
        out["404"] = error("no such resource")
    if "requestBody" in op or method in ("post", "put", "patch"):
        out["413"] = error("the body is over the limit (WETDEM_MAX_BODY_BYTES, or "
                           "WETDEM_MAX_UPLOAD_BYTES for uploads)")
        out["422"] = error("the body is not valid: each field named")
    if path.startswith("/v1/worker/") or path.startswith("/v1/stages"):
        out["409"] = error("the lease is not the job's (or the verification's) any more")
        out["429"] = error("too many uploads of this worker token at once: retry after "
                           "`Retry-After`")
    if path.startswith("/v1/jobs/{job_id}") and any(p in path for p in RESULTS):
        out["409"] = error("the job has no results (yet)")
        out["410"] = error("the job's results file is gone")
    if any(path.endswith(c) for c in CONFLICTS) or (
            method == "delete" and path.startswith("/v1/sweeps/")):
        out["409"] = error("not in a state that allows it")
    if path.startswith("/v1/schedules") or path.startswith("/v1/jobs") \
            or path.startswith("/v1/sweeps"):
        if method == "post" and "{" not in path:
            out["429"] = error("too many requests")
    return out


def spec_schemas():
    """{name: schema} of the spec's models, named Spec<Model> in the components."""
    from engine.io.spec import Experiment

    top = Experiment.model_json_schema(ref_template="#/components/schemas/Spec{model}")
    defs = top.pop("$defs", {})
    return {"SpecExperiment": top, **{f"Spec{k}": v for k, v in defs.items()}}


def complete(doc):
    """The document with every operation's statuses and media types (a deep copy)."""
    doc = copy.deepcopy(doc)
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    schemas["Error"] = ERROR
    if "JobIn" in schemas:
        schemas.update(spec_schemas())
        spec = schemas["JobIn"]["properties"]["spec"]
        schemas["JobIn"]["properties"]["spec"] = {
            "$ref": "#/components/schemas/SpecExperiment",
            "description": spec.get("description", "the experiment (docs/spec.md)")}
    for path, item in doc.get("paths", {}).items():
        for method, op in item.items():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            responses = op["responses"]
            for status, response in statuses(path, method, op).items():
                responses.setdefault(status, response)
            ok = responses.get("200")
            if path in MEDIA and ok is not None:
                ok["content"] = copy.deepcopy(MEDIA[path])
            if path in ALSO_CSV and ok is not None:
                ok.setdefault("content", {})["text/csv"] = {"schema": TEXT}
            if path.endswith("/export") or "/movie." in path:
                responses.setdefault("202", PENDING)
            if path in REDIRECTED and method == "get":
                responses.setdefault("307", REDIRECT)
            if path in DESCRIBED and method == "get":
                op["description"] = DESCRIBED[path]
                if ok is not None:
                    ok["description"] = DESCRIBED[path].split(":")[0].split(" (")[0]
    return doc


def install(app):
    """app.openapi() returns the completed document, built once."""
    plain = app.openapi

    def openapi():
        if app.openapi_schema is None:
            app.openapi_schema = complete(plain())
        return app.openapi_schema

    app.openapi = openapi
