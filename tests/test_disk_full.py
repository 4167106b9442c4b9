"""A full disk (issue 8 item 6, service side): on a small tmpfs mounted by the test, a
write answers 507 with a clear message and stores nothing, /healthz keeps answering 200
but says "degraded" with the reason and the free bytes (also in /metrics), and the
service serves again once there is room. CI runs as root and mounts; elsewhere the test
skips with the reason."""

import errno
import os
import subprocess
import time

import pytest

from service_harness import Service, tiny_spec

pytestmark = pytest.mark.integration

MiB = 1024 * 1024


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        if os.environ.get("CI") == "true" and os.geteuid() == 0:
            pytest.fail(f"CI runs as root and must mount a tmpfs: {p.stderr.strip()}")
        pytest.skip(f"cannot mount a tmpfs here ({p.stderr.strip() or p.returncode}); "
                    f"CI runs as root and does")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def fill(path):
    """Write zeros until the file system is full; returns the filler file."""
    filler = path / "filler"
    with open(filler, "wb", buffering=0) as f:
        for block in (b"\0" * MiB, b"\0" * 4096):
            try:
                while True:
                    f.write(block)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
    return filler


def test_a_full_disk_answers_507_and_healthz_says_degraded(small_disk):
    data = small_disk / "data"
    data.mkdir()
    svc = Service(data, env={"WETDEM_MIN_FREE_BYTES": str(4 * MiB)}).start()
    try:
        assert svc.post("/v1/jobs", {"spec": tiny_spec(1)}).status_code == 201
        h = svc.get("/healthz").json()
        assert h["status"] == "ok" and h["free_bytes"] > 4 * MiB
        filler = fill(small_disk)
        # a stream of new specs (each a new experiment row) until SQLite needs a page
        codes = []
        for seed in range(2, 40):
            r = svc.post("/v1/jobs", {"spec": tiny_spec(seed, count=20 + seed)})
            codes.append(r.status_code)
            if r.status_code != 201:
                break
        assert codes[-1] == 507, codes
        assert "disk is full" in r.json()["detail"] and "nothing was stored" in r.json()[
            "detail"]
        stored = sum(c == 201 for c in codes) + 1
        sweep = svc.post("/v1/sweeps", {"name": "s", "base": tiny_spec(100),
                                        "grid": {"specimen.seed": list(range(100, 140))}})
        assert sweep.status_code == 507
        h = svc.get("/healthz")
        assert h.status_code == 200
        h = h.json()
        assert h["status"] == "degraded" and h["free_bytes"] < 4 * MiB
        assert "WETDEM_MIN_FREE_BYTES" in h["reason"] and "full disk" in h["reason"]
        metrics = svc.get("/metrics").text
        line = next(x for x in metrics.splitlines()
                    if x.startswith("wetdem_data_dir_free_bytes "))
        assert float(line.split()[1]) < 4 * MiB
        # reads still work, nothing half-stored
        assert len(svc.get("/v1/jobs").json()) == stored
        assert svc.get("/v1/sweeps").json() == []
        # room again: the service writes again, and health recovers
        os.unlink(filler)
        again = svc.post("/v1/jobs", {"spec": tiny_spec(500)})
        assert again.status_code == 201
        deadline = time.time() + 30
        while svc.get("/healthz").json()["status"] != "ok":
            assert time.time() < deadline, svc.get("/healthz").json()
            time.sleep(0.5)
    finally:
        svc.stop()


def test_healthz_says_down_with_503_when_the_database_does_not_answer(tmp_path):
    import contextlib

    import sqlalchemy.exc
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    class Gone:
        @contextlib.contextmanager
        def read(self):
            raise sqlalchemy.exc.OperationalError("SELECT 1", {}, OSError("refused"))
            yield

    app = create_app(Settings(data_dir=tmp_path))
    app.state.db = Gone()                  # no lifespan: the database is this stub
    r = TestClient(app, base_url="http://127.0.0.1").get("/healthz")
    assert r.status_code == 503
    assert r.json()["status"] == "down" and "OperationalError" in r.json()["reason"]
