"""What the tests of untrusted uploads share: a service with a worker token, a fake worker
speaking the /v1/worker/ protocol by hand, an honest results file and tampered copies."""

import hashlib
import itertools
import shutil
import socket

import h5py

from service.client.worker import WorkerClient
from service_harness import Service, tiny_spec

WORKER_TOKEN = "worker-secret-" + "u" * 20
AUTH = {"authorization": f"Bearer {WORKER_TOKEN}"}
_seeds = itertools.count(1000)


def start_service(data_dir, database_url=None, **env):
    return Service(data_dir, env={"WETDEM_WORKER_TOKEN": WORKER_TOKEN,
                                  "WETDEM_LEASE_SECONDS": "120", **env},
                   database_url=database_url).start()


def client(svc, **kw):
    import engine

    return WorkerClient(svc.url, WORKER_TOKEN, "fake", engine.ENGINE_IDENTITY, **kw)


def claimed_job(svc):
    """A fresh job (its own seed, force: never a reused result), claimed by hand:
    (job id, lease token)."""
    jid = svc.post("/v1/jobs", {"spec": tiny_spec(next(_seeds)), "force": True}).json()["id"]
    job = client(svc).claim()["job"]
    assert job["id"] == jid
    return jid, job["lease_token"]


def sha(data):
    return hashlib.sha256(data).hexdigest()


def finish(svc, jid, lease, summary: bytes, path):
    body = path.read_bytes()
    return svc.client.post(f"/v1/worker/jobs/{jid}/finish", content=summary + body,
                           headers={**AUTH, "x-wetdem-lease": lease,
                                    "x-wetdem-summary-bytes": str(len(summary)),
                                    "x-wetdem-sha256": sha(body)})


def put_checkpoint(svc, jid, lease, path):
    body = path.read_bytes()
    return svc.client.put(f"/v1/worker/jobs/{jid}/checkpoint", content=body,
                          headers={**AUTH, "x-wetdem-lease": lease,
                                   "x-wetdem-sha256": sha(body)})


def stored_files(svc):
    """Every file under the service's results/, checkpoints/ and stages/ (temporary
    upload files included)."""
    out = []
    for d in ("results", "checkpoints", "stages"):
        root = svc.data_dir / d
        if root.exists():
            out += sorted(str(p.relative_to(svc.data_dir)) for p in root.rglob("*"))
    return out


def tampered(honest, path, change):
    """A copy of the honest results file with `change(f)` applied (h5py, append)."""
    shutil.copy(honest, path)
    with h5py.File(path, "a") as f:
        change(f)
    return path


def raw_request(svc, head: str):
    """Send only a request's head (no body) and return (status, headers) of the answer,
    or raise socket.timeout if the service waits for the body."""
    s = socket.create_connection(("127.0.0.1", svc.port), timeout=10)
    try:
        s.sendall(head.encode())
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    finally:
        s.close()
    lines = data.split(b"\r\n\r\n")[0].decode().split("\r\n")
    headers = dict(line.split(": ", 1) for line in lines[1:] if ": " in line)
    return int(lines[0].split()[1]), {k.lower(): v for k, v in headers.items()}


def upload_head(svc, method, path, lease, length, extra=""):
    return (f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{svc.port}\r\n"
            f"Authorization: Bearer {WORKER_TOKEN}\r\nX-Wetdem-Lease: {lease}\r\n"
            f"X-Wetdem-Sha256: {'0' * 64}\r\nContent-Type: application/octet-stream\r\n"
            f"Content-Length: {length}\r\n{extra}\r\n")
