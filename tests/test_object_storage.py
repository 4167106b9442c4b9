"""Results in S3-compatible object storage (issue 21), against the S3-compatible server
.ci/run starts (moto's; the service's client code is the one that talks to AWS, MinIO or
Ceph): a sweep on two real workers that hold only the service URL and worker token —
every results route answers, the downloaded HDF5 is the recorded SHA-256, the objects
are in the bucket, the workers' environment has no storage credential, deleting the
sweep deletes its objects; and, by a fake worker speaking the protocol by hand, what the
lease holder is granted (a presigned POST, its content-length-range policy, no secret),
a forged object (bytes that are not the declared SHA-256, a file the HDF5 gate refuses,
more bytes than allowed) refused, deleted and nothing recorded."""

import base64
import hashlib
import json

import h5py
import httpx
import pytest

import engine
from service.client import Client
from s3_helpers import SECRET, bucket  # noqa: F401  (the fixture)
from service_harness import tiny_spec
from untrusted_helpers import AUTH, claimed_job, start_service

MAX_UPLOAD = 4 * 1024 ** 2
ROUTES = ("results", "results/void-ratio", "results/stress-path", "results/k0",
          "results/wetting", "results/gsd", "results/fractal", "results/fabric")



@pytest.fixture(scope="module")
def svc(tmp_path_factory, bucket):
    s = start_service(tmp_path_factory.mktemp("s3"), None,
                      WETDEM_MAX_UPLOAD_BYTES=str(MAX_UPLOAD), **bucket.env("lab"))
    yield s
    s.stop()


def sha(data):
    return hashlib.sha256(data).hexdigest()


def test_a_sweep_on_two_workers_keeps_its_files_in_the_bucket(svc, bucket, tmp_path):
    for _ in range(2):
        svc.start_worker()
    sweep = svc.post("/v1/sweeps", {"name": "s3", "base": tiny_spec(2100),
                                    "grid": {"specimen.seed": [2100, 2101, 2102]}})
    assert sweep.status_code == 201, sweep.text
    sid = sweep.json()["id"]
    assert svc.wait_sweep(sid, timeout=180)["state"] == "succeeded"
    jobs = svc.get("/v1/jobs", params={"sweep": sid}).json()
    jobs = jobs["jobs"] if isinstance(jobs, dict) else jobs
    assert len(jobs) == 3
    for w in svc.workers:           # what the workers were started with
        environ = open(f"/proc/{w.pid}/environ", "rb").read()
        assert b"AWS_" not in environ and SECRET.encode() not in environ
        assert b"WETDEM_STORAGE_URL" not in environ
    for job in jobs:
        jid = job["id"]
        job = svc.get(f"/v1/jobs/{jid}").json()
        head = bucket.head(f"lab/results/{jid}.h5")
        assert head["Metadata"] == {"sha256": job["result_checksum"],
                                    "via": "presigned-post"}
        for route in ROUTES:
            r = svc.get(f"/v1/jobs/{jid}/{route}")
            assert r.status_code == 200, (route, r.text)
        names = svc.get(f"/v1/jobs/{jid}/plots").json()["plots"]
        assert names
        png = svc.get(f"/v1/jobs/{jid}/plots/{names[0]}.png")
        assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
        r = svc.get(f"/v1/jobs/{jid}/hdf5")
        assert r.status_code == 307 and SECRET not in r.headers["location"]
        assert r.headers["location"].startswith(f"{bucket.url}/{bucket.name}/lab/results/")
        data = httpx.get(r.headers["location"], timeout=30).content
        assert sha(data) == job["result_checksum"]
        with Client(svc.url) as c:      # wetdem fetch's download follows the redirect
            _, got, n = c.download(jid, tmp_path / f"{jid}.h5",
                                   expect_sha256=job["result_checksum"])
        assert got == job["result_checksum"] and n == len(data)
        assert svc.get(f"/jobs/{jid}").status_code == 200      # the job page
    # stage states stored through the service are written through to the bucket
    local = sorted(p.name for p in (svc.data_dir / "stages").iterdir()
                   if not p.name.startswith("."))
    assert local and [k.rsplit("/", 1)[1] for k in bucket.keys("lab/stages/")] == local
    summary = svc.get(f"/v1/sweeps/{sid}/summary", params={"format": "csv"})
    assert summary.status_code == 200 and len(summary.text.splitlines()) == 4
    assert bucket.keys("lab/uploads/") == []        # every upload checked and gone
    assert len(bucket.keys("lab/results/")) == 3
    assert svc.client.delete(f"/v1/sweeps/{sid}").status_code == 204
    assert [k for k in bucket.keys("lab/") if not k.startswith("lab/stages/")] == []
    assert not list((svc.data_dir / "objects" / "results").glob("*.h5"))


@pytest.fixture(scope="module")
def honest(tmp_path_factory):
    out = tmp_path_factory.mktemp("honest") / "honest.h5"
    summary = engine.run(tiny_spec(7), out)
    return out, json.dumps(summary).encode()


@pytest.fixture(scope="module")
def bare(tmp_path_factory, bucket):
    """A service on the bucket without workers (jobs claimed by hand)."""
    s = start_service(tmp_path_factory.mktemp("s3bare"), None,
                      WETDEM_MAX_UPLOAD_BYTES=str(MAX_UPLOAD), **bucket.env("bare"))
    yield s
    s.stop()


def grant(svc, jid, lease, data, what="results"):
    r = svc.client.post(f"/v1/worker/jobs/{jid}/upload-url",
                        json={"what": what, "sha256": sha(data), "bytes": len(data)},
                        headers={**AUTH, "x-wetdem-lease": lease})
    assert r.status_code == 200, r.text
    return r


def post(g, data):
    r = httpx.post(g["url"], data=g["fields"], files={"file": ("f", data)}, timeout=30)
    assert r.status_code in (200, 201, 204), r.text


def finish(svc, jid, lease, summary, declared, obj):
    return svc.client.post(f"/v1/worker/jobs/{jid}/finish", content=summary,
                           headers={**AUTH, "x-wetdem-lease": lease,
                                    "x-wetdem-summary-bytes": str(len(summary)),
                                    "x-wetdem-sha256": declared, "x-wetdem-object": obj})


def nothing_recorded(svc, bucket, jid):
    job = svc.get(f"/v1/jobs/{jid}").json()
    assert job["state"] == "running" and job["result_checksum"] is None
    assert bucket.keys(f"bare/uploads/{jid}/") == []
    assert bucket.keys(f"bare/results/{jid}") == []


def test_the_lease_holder_gets_a_presigned_post_and_no_credential(bare, honest):
    jid, lease = claimed_job(bare)
    data = honest[0].read_bytes()
    r = grant(bare, jid, lease, data)
    assert SECRET not in r.text
    g = r.json()
    assert g["method"] == "post" and g["max_bytes"] == MAX_UPLOAD
    assert set(g["fields"]) <= {"key", "AWSAccessKeyId", "policy", "signature",
                                "x-amz-algorithm", "x-amz-credential", "x-amz-date",
                                "x-amz-signature", "x-amz-security-token"}
    policy = json.loads(base64.b64decode(g["fields"]["policy"]))
    assert ["content-length-range", 1, MAX_UPLOAD] in policy["conditions"]
    assert g["fields"]["key"] == f"bare/uploads/{jid}/results-{g['object']}"
    # no grant without the lease, nor over the limit
    bad = bare.client.post(f"/v1/worker/jobs/{jid}/upload-url",
                           json={"what": "results", "sha256": sha(data), "bytes": 10},
                           headers={**AUTH, "x-wetdem-lease": "not-the-lease"})
    assert bad.status_code == 409
    big = bare.client.post(f"/v1/worker/jobs/{jid}/upload-url",
                           json={"what": "results", "sha256": sha(data),
                                 "bytes": MAX_UPLOAD + 1},
                           headers={**AUTH, "x-wetdem-lease": lease})
    assert big.status_code == 413 and "WETDEM_MAX_UPLOAD_BYTES" in big.text


def test_forged_objects_are_refused_deleted_and_not_recorded(bare, bucket, honest,
                                                             tmp_path):
    jid, lease = claimed_job(bare)
    data, summary = honest[0].read_bytes(), honest[1]
    # bytes that are not the declared SHA-256
    g = grant(bare, jid, lease, data).json()
    forged = data[:-1] + bytes([data[-1] ^ 0xFF])
    post(g, forged)
    assert bucket.keys(f"bare/uploads/{jid}/") == [f"bare/uploads/{jid}/results-{g['object']}"]
    r = finish(bare, jid, lease, summary, sha(data), g["object"])
    assert r.status_code == 422, r.text
    assert f"SHA-256 is {sha(forged)}, not the one sent" in r.text
    nothing_recorded(bare, bucket, jid)
    # the declared SHA-256, but a file the HDF5 gate refuses (an external link)
    evil = tmp_path / "evil.h5"
    evil.write_bytes(data)
    with h5py.File(evil, "a") as f:
        f["states/initial/stolen"] = h5py.ExternalLink("/etc/passwd", "/")
    g = grant(bare, jid, lease, evil.read_bytes()).json()
    post(g, evil.read_bytes())
    r = finish(bare, jid, lease, summary, sha(evil.read_bytes()), g["object"])
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "results"]
    assert "/states/initial/stolen: a ExternalLink" in r.text
    nothing_recorded(bare, bucket, jid)
    # more bytes than allowed: the policy's limit (which AWS, MinIO and Ceph enforce at
    # the POST; moto does not) is enforced again by the service's read
    g = grant(bare, jid, lease, data).json()
    post(g, b"\0" * (MAX_UPLOAD + 1))
    r = finish(bare, jid, lease, summary, sha(data), g["object"])
    assert r.status_code == 413 and "over the limit of" in r.text
    nothing_recorded(bare, bucket, jid)
    # a grant never used, a name that is no grant's
    g = grant(bare, jid, lease, data).json()
    r = finish(bare, jid, lease, summary, sha(data), g["object"])
    assert r.status_code == 422 and "nothing was uploaded" in r.text
    r = finish(bare, jid, lease, summary, sha(data), "../../results/x")
    assert r.status_code == 422 and "X-Wetdem-Object" in r.text
    # the honest file is taken, and served by a redirect
    g = grant(bare, jid, lease, data).json()
    post(g, data)
    r = finish(bare, jid, lease, summary, sha(data), g["object"])
    assert r.status_code == 200, r.text
    assert bucket.keys(f"bare/uploads/{jid}/") == []
    r = bare.get(f"/v1/jobs/{jid}/hdf5")
    assert r.status_code == 307
    assert sha(httpx.get(r.headers["location"], timeout=30).content) == sha(data)
