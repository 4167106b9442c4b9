"""The OpenAPI document: one operation id per operation, and the same document in every
process (schema clients and the fuzz test key on operation ids)."""

import json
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
