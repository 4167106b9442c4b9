"""The worker's side of the verification routes (service/routes/verify.py), over a
WorkerClient: claim a stored stage to recompute, renew its lease, fetch the entry and
its inputs, send the verdict. Errors as in service/client/worker.py (LeaseLost: the
verification is not this lease's any more; ServiceDown: try again later)."""

import hashlib

import httpx

from .worker import LEASE_HEADER, SHA_HEADER, ServiceDown

BASE = "/v1/worker/verify"


def claim(client):
    """{"task": {id, key, sha256, engine, spec_json, lease_token, …} | None, …}."""
    return client._json("POST", f"{BASE}/claim",
                        json={"worker": client.worker, "engine": client.engine})


def heartbeat(client, vid, token):
    return client._json("POST", f"{BASE}/{vid}/heartbeat", token)


def get_stage(client, vid, token, key):
    """The bytes of the entry under test or of one of its inputs (SHA-256 checked), or
    None if the service does not hold it (any more)."""
    try:
        resp = client.http.get(f"{BASE}/{vid}/stages/{key}", headers={LEASE_HEADER: token})
    except httpx.TransportError as exc:
        raise ServiceDown(f"{type(exc).__name__}: {exc}") from None
    if resp.status_code == 404 and "no stage" in resp.text:
        return None
    client._check(resp, True)
    if hashlib.sha256(resp.content).hexdigest() != resp.headers.get(SHA_HEADER):
        raise ServiceDown(f"stage {key}: the download's SHA-256 is not the service's")
    return resp.content


def result(client, vid, token, verdict, detail=""):
    return client._json("POST", f"{BASE}/{vid}/result", token,
                        json={"worker": client.worker, "verdict": verdict,
                              "detail": detail[:4000]})
