"""Files a worker sends are untrusted (issue 17, items 1, 3 and 4), reproduced as an
attacker holding only the worker token would, by a fake worker speaking the protocol by
hand against a real service: results files and checkpoints that make the service read
other files (external storage of /proc/self/environ, an external link, a soft link, a
virtual dataset) or inflate (a gzip dataset declaring 1 GiB) are refused with 422 and
nothing is kept; a stored bomb is not inflated by any route; uploads for a job that does
not exist, or with a wrong lease, are answered before their body is read; concurrent
uploads per worker token are bounded (429 + Retry-After, which the worker client waits
out); stale temporary upload files go at start-up; a worker sets aside a downloaded
checkpoint the gate refuses and starts the job over. On SQLite and PostgreSQL."""

import json
import os
import threading
import time

import h5py
import numpy as np
import pytest

import engine
from engine.io.state_io import save_atomic
from service.client.worker import Busy, UnsafeCheckpoint
from service_harness import tiny_spec
from untrusted_helpers import (claimed_job, client, finish, put_checkpoint, raw_request,
                               start_service, stored_files, tampered, upload_head)

GiB = 1024 ** 3


@pytest.fixture(scope="module")
def honest(tmp_path_factory):
    """An honest results file and its summary (engine.run of a tiny spec)."""
    out = tmp_path_factory.mktemp("honest") / "honest.h5"
    summary = engine.run(tiny_spec(7), out)
    return out, summary


@pytest.fixture(scope="module")
def svc(tmp_path_factory, module_database_url):
    s = start_service(tmp_path_factory.mktemp("untrusted"), module_database_url,
                      WETDEM_MAX_CONCURRENT_UPLOADS="2")
    yield s
    s.stop()


def _external_storage(f):
    f.create_dataset("leak", shape=(16384,), dtype="u1",
                     external=[("/proc/self/environ", 0, 16384)])


def _external_link(f):
    f["states/initial/stolen"] = h5py.ExternalLink("/etc/passwd", "/")


def _soft_link(f):
    f["analysis/initial/alias"] = h5py.SoftLink("/spec")


def _virtual(f):
    layout = h5py.VirtualLayout(shape=(16,), dtype="f8")
    layout[:] = h5py.VirtualSource("/var/lib/other.h5", "data", shape=(16,))
    f.create_virtual_dataset("curves/mirror", layout)


def _gzip_bomb(f):
    d = f.create_dataset("analysis/initial/bomb", shape=(GiB,), dtype="u1",
                         chunks=(1 << 22,), compression="gzip", fillvalue=0)
    d[: 1 << 22] = 0          # one real chunk; the rest inflates from the fill value


ATTACKS = {"external storage": (_external_storage, "/leak: a dataset with external storage"),
           "external link": (_external_link, "/states/initial/stolen: a ExternalLink"),
           "soft link": (_soft_link, "/analysis/initial/alias: a SoftLink"),
           "virtual dataset": (_virtual, "/curves/mirror: a virtual dataset"),
           "gzip bomb": (_gzip_bomb, f"/analysis/initial/bomb: declares {GiB} bytes")}


@pytest.mark.parametrize("attack", list(ATTACKS))
def test_unsafe_hdf5_is_refused_at_finish_and_checkpoint_and_nothing_is_kept(
        svc, honest, tmp_path, attack):
    change, message = ATTACKS[attack]
    path = tampered(honest[0], tmp_path / "evil.h5", change)
    if attack == "gzip bomb":
        assert path.stat().st_size < 2 * 1024 ** 2     # a small file declaring 1 GiB
    jid, lease = claimed_job(svc)
    before = stored_files(svc)
    r = put_checkpoint(svc, jid, lease, path)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "checkpoint"]
    assert message in r.json()["detail"][0]["msg"]
    r = finish(svc, jid, lease, json.dumps(honest[1]).encode(), path)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "results"]
    assert message in r.json()["detail"][0]["msg"]
    assert stored_files(svc) == before          # no file, no temporary file
    job = svc.get(f"/v1/jobs/{jid}").json()
    assert job["state"] == "running" and job["result_checksum"] is None
    # the lease still holds: the honest file is taken, and serves no byte of the host
    r = finish(svc, jid, lease, json.dumps(honest[1]).encode(), honest[0])
    assert r.status_code == 200, r.text
    gsd = svc.get(f"/v1/jobs/{jid}/results/gsd")
    assert gsd.status_code == 200 and "WETDEM" not in gsd.text


def _rss(pid):
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def test_a_stored_bomb_is_not_inflated_by_any_route(svc, honest, tmp_path):
    # a results file that reached the disk another way (an older service): the gate
    # runs on read too, so no route inflates its 1 GiB
    jid, lease = claimed_job(svc)
    own = tampered(honest[0], tmp_path / "own.h5", lambda f: f.attrs.create("job", jid))
    assert finish(svc, jid, lease, json.dumps(honest[1]).encode(), own).status_code == 200
    tampered(own, svc.data_dir / "results" / f"{jid}.h5", _gzip_bomb)   # never read yet
    rss = _rss(svc.server.pid)
    for route in ("results/gsd", "results/fabric", "results/fractal", "results/wetting",
                  "plots", "plots/compression.png"):
        r = svc.get(f"/v1/jobs/{jid}/{route}")
        assert r.status_code == 409, (route, r.status_code, r.text[:300])
        assert "refused by the HDF5 gate" in r.json()["detail"]
        assert "declares 1073741824 bytes" in r.json()["detail"]
    page = svc.get(f"/jobs/{jid}")
    assert page.status_code == 200 and "The results file cannot be read" in page.text
    assert _rss(svc.server.pid) - rss < 200 * 1024 ** 2


def test_uploads_are_answered_before_their_body_is_read(svc):
    # 256 MiB announced, not one byte sent: the answer must come without the body
    jid, lease = claimed_job(svc)
    before = stored_files(svc)
    big = 256 * 1024 ** 2
    summary_head = "X-Wetdem-Summary-Bytes: 2\r\n"
    for job, token, want in (("jNOSUCHJOB", lease, 404), (jid, "wrong-lease", 409)):
        for method, route, extra in (("PUT", "checkpoint", ""),
                                     ("POST", "finish", summary_head)):
            head = upload_head(svc, method, f"/v1/worker/jobs/{job}/{route}", token, big,
                               extra)
            t0 = time.monotonic()
            status, headers = raw_request(svc, head)
            assert status == want, (job, route, status)
            assert headers.get("connection") == "close"
            assert time.monotonic() - t0 < 10
    assert stored_files(svc) == before
    assert svc.get(f"/v1/jobs/{jid}").json()["state"] == "running"


def _hold_upload(svc, jid, lease):
    """A checkpoint upload that announces 64 MiB and sends 1 KiB: it holds its slot."""
    import socket

    s = socket.create_connection(("127.0.0.1", svc.port), timeout=30)
    s.sendall(upload_head(svc, "PUT", f"/v1/worker/jobs/{jid}/checkpoint", lease,
                          64 * 1024 ** 2).encode() + b"\0" * 1024)
    return s


def test_concurrent_uploads_per_token_are_bounded_and_the_client_waits(svc, tmp_path):
    jid, lease = claimed_job(svc)
    ckpt = tmp_path / "c.ckpt"      # a checkpoint of this job (its id and spec hash)
    save_atomic(ckpt, {"spec": "{}", "job": jid, "pad": np.arange(1000.0),
                       "spec_hash": svc.get(f"/v1/jobs/{jid}").json()["spec_hash"]})
    held = [_hold_upload(svc, jid, lease) for _ in range(2)]     # the limit is 2
    try:
        deadline = time.time() + 20   # until both stream into their temporary files
        while sum(p.endswith(".tmp") for p in stored_files(svc)) < 2:
            assert time.time() < deadline, stored_files(svc)
            time.sleep(0.05)
        r = put_checkpoint(svc, jid, lease, ckpt)
        assert r.status_code == 429, r.text
        assert r.headers["retry-after"] == "1"
        assert "WETDEM_MAX_CONCURRENT_UPLOADS" in r.json()["detail"]
        with pytest.raises(Busy) as exc:      # a caller that must not block is told when
            client(svc, busy_wait_s=0).put_checkpoint(jid, lease, ckpt)
        assert exc.value.retry_after == 1.0
        closer = threading.Timer(1.5, lambda: [s.close() for s in held])
        closer.start()
        t0 = time.monotonic()
        digest = client(svc, busy_wait_s=30).put_checkpoint(jid, lease, ckpt)
        assert time.monotonic() - t0 >= 1.0      # it waited for a slot, then sent
        closer.join()
    finally:
        for s in held:
            s.close()
    stored = svc.data_dir / "checkpoints" / f"{jid}.ckpt"
    assert stored.read_bytes() == ckpt.read_bytes() and digest
    deadline = time.time() + 10   # the aborted uploads' temporary files are gone
    while any(p.endswith(".tmp") for p in stored_files(svc)):
        assert time.time() < deadline, stored_files(svc)
        time.sleep(0.1)


def test_stale_temporary_uploads_are_removed_at_start_up(tmp_path, database_url):
    s = start_service(tmp_path, database_url)
    s.stop_server()
    old = time.time() - 3600
    stale = [s.data_dir / d / f".{n}.{h}.tmp" for d, n, h in
             (("results", "j1.h5", "0a1b2c3d"), ("checkpoints", "j1.ckpt", "deadbeef"),
              ("stages", "k" * 64, "01234567"))]
    fresh = s.data_dir / "results" / ".j2.h5.89abcdef.tmp"   # a live upload's, maybe
    other = s.data_dir / "results" / "j3.h5"
    for p in (*stale, fresh, other):
        p.write_bytes(b"x" * 100)
    for p in stale:
        os.utime(p, (old, old))
    os.utime(other, (old, old))
    s.start()
    try:
        assert not any(p.exists() for p in stale)
        assert fresh.exists() and other.exists()
    finally:
        s.stop()


def test_worker_sets_aside_a_checkpoint_the_gate_refuses_and_starts_over(
        svc, honest, tmp_path):
    spec = tiny_spec(4242)
    jid = svc.post("/v1/jobs", {"spec": spec, "force": True}).json()["id"]
    # the service's checkpoint of the job, as an older service might have kept it
    tampered(honest[0], svc.data_dir / "checkpoints" / f"{jid}.ckpt", _external_storage)
    c = client(svc)
    job = c.claim()["job"]
    with pytest.raises(UnsafeCheckpoint, match="external storage"):
        c.get_checkpoint(jid, job["lease_token"], tmp_path / "got.ckpt")
    assert not (tmp_path / "got.ckpt").exists()
    assert (tmp_path / "got.ckpt.unsafe").exists()
    c.release(jid, job["lease_token"], "test")
    # a real worker: the same refusal, noted in the job's events, then the job runs anew
    svc.start_worker()
    done = svc.wait_job(jid, timeout=300)
    svc.workers.pop().terminate()
    assert done["state"] == "succeeded", done
    events = [e for e in done["events"] if e["event"] == "checkpoint_unsafe"]
    assert events and "external storage" in events[0]["detail"]["error"]
    expect = engine.run(spec, tmp_path / "ref.h5")
    got = svc.get(f"/v1/jobs/{jid}/results").json()
    assert got["wetting"][0]["e_after"] == expect["wetting"][0]["e_after"]
