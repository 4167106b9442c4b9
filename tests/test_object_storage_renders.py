"""Exports and movies as objects of S3-compatible storage (issue 21), against the S3
server .ci/run starts (moto's): two real services on one database (SQLite, PostgreSQL)
and one bucket. An export and a movie are rendered once, by the replica asked first,
stored under a key of the result's checksum and what was asked, and then answered by
either replica as a 307 to a presigned GET of those bytes, the second replica rendering
nothing; deleting the sweep deletes them. And the bound on the local copies of objects
(WETDEM_OBJECT_CACHE_BYTES): the least recently used go, a copy pinned or open by a
reader survives or stays readable, a re-fetch checks the SHA-256 again."""

import hashlib
import io
import os
import time
import zipfile

import httpx
import pytest

from service.client import Client
from s3_helpers import SECRET, bucket  # noqa: F401  (the fixture)
from service_harness import Service, scaled, tiny_spec
from browser_harness import Watch, browser  # noqa: F401  (the browser fixture)

pytestmark = pytest.mark.integration


def sha(data):
    return hashlib.sha256(data).hexdigest()



@pytest.fixture(scope="module")
def replicas(tmp_path_factory, bucket, module_database_url):
    """Two services on one database and one bucket prefix, and a one-job sweep with
    wet snapshots run by a worker of the first: (a, b, sweep id, job)."""
    prefix = "pg" if module_database_url else "lite"
    root = tmp_path_factory.mktemp(f"renders-{prefix}")
    (root / "a").mkdir()
    (root / "b").mkdir()
    url = module_database_url or f"sqlite:///{root / 'a' / 'wetdem.db'}"
    env = {**bucket.env(prefix), "WETDEM_MAX_RENDERS": "2"}
    a = Service(root / "a", env=env, database_url=url).start()
    b = Service(root / "b", env=env, database_url=url).start()
    base = tiny_spec(4100, wetting={"kind": "lubrication", "friction": 0.286})
    base["output"] = {"snapshot_every_checks": 5, "snapshot_stages": ["wet"]}
    try:
        r = a.post("/v1/sweeps", {"name": "renders", "base": base,
                                  "grid": {"specimen.seed": [4100]}})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        a.start_worker(burst=True)
        assert a.wait_sweep(sid, timeout=scaled(180))["state"] == "succeeded"
        jobs = a.get("/v1/jobs", params={"sweep": sid}).json()
        jobs = jobs["jobs"] if isinstance(jobs, dict) else jobs
        job = a.get(f"/v1/jobs/{jobs[0]['id']}").json()
        yield a, b, sid, job, prefix, url
    finally:
        a.stop()
        b.stop()


def until_stored(svc, path, params):
    """Ask like a client: 202 until the answer is the stored output; (the answers'
    statuses, the last answer)."""
    seen = []
    deadline = time.monotonic() + scaled(120)
    while time.monotonic() < deadline:
        r = svc.get(path, params=params)
        seen.append(r.status_code)
        if r.status_code != 202:
            return seen, r
        time.sleep(0.2)
    raise AssertionError(f"{path} still 202 after {len(seen)} asks")


def test_exports_and_movies_are_rendered_once_and_served_from_the_bucket(replicas, bucket):
    a, b, sid, job, prefix, url = replicas
    jid, checksum = job["id"], job["result_checksum"]
    # the export: rendered by the replica asked first, stored once, a 307 to its bytes
    params = {"format": "vtk", "stage": "wet", "sigma": "0.1"}
    seen, r = until_stored(a, f"/v1/jobs/{jid}/export", params)
    assert seen[0] == 202 and r.status_code == 307, (seen, r.text)
    key = f"{prefix}/exports/{checksum}/vtk_wet_0.100MPa.v2.zip"
    location = r.headers["location"]
    assert location.startswith(f"{bucket.url}/{bucket.name}/{key}?")
    assert SECRET not in location
    got = httpx.get(location, timeout=30)
    assert got.status_code == 200
    assert got.headers["content-type"] == "application/zip"
    assert f'filename="{jid}_vtk_wet_0.100MPa.zip"' in got.headers["content-disposition"]
    names = zipfile.ZipFile(io.BytesIO(got.content)).namelist()
    assert names and all(n.startswith(f"{jid}/") for n in names)
    assert any(n.endswith(".pvd") for n in names) and any(n.endswith(".vtp") for n in names)
    head = bucket.head(key)
    assert head["Metadata"] == {"sha256": sha(got.content), "via": "service"}
    assert not list((a.data_dir / "exports").rglob("*.zip"))    # not kept locally
    # the other replica answers the stored object at once: no render there
    r = b.get(f"/v1/jobs/{jid}/export", params=params)
    assert r.status_code == 307 and r.headers["location"].split("?")[0] == location.split("?")[0]
    assert b.client.head(f"/v1/jobs/{jid}/export", params=params).status_code == 307
    assert not (b.data_dir / "exports").exists()
    with Client(b.url) as c:            # wetdem export JOB follows the redirect
        assert c.export(jid, "vtk", stage="wet", sigma=0.1, timeout=5) == got.content
    assert bucket.head(key)["LastModified"] == head["LastModified"]
    assert bucket.keys(f"{prefix}/exports/") == [key]

    # the movie: asked of the second replica first this time
    mparams = {"stage": "wet", "sigma": "0.1"}
    seen, r = until_stored(b, f"/v1/jobs/{jid}/movie.mp4", mparams)
    assert seen[0] == 202 and r.status_code == 307, (seen, r.text)
    assert r.headers["etag"] == f'"{checksum}-wet_0.100MPa_size"'
    mkey = f"{prefix}/movies/{checksum}/wet_0.100MPa_size.mp4"
    assert r.headers["location"].startswith(f"{bucket.url}/{bucket.name}/{mkey}?")
    movie = httpx.get(r.headers["location"], timeout=30)
    assert movie.status_code == 200 and movie.headers["content-type"] == "video/mp4"
    assert movie.content[4:8] == b"ftyp"
    assert bucket.head(mkey)["Metadata"]["sha256"] == sha(movie.content)
    assert not list((b.data_dir / "movies").rglob("*.mp4"))
    r = a.get(f"/v1/jobs/{jid}/movie.mp4", params=mparams)
    assert r.status_code == 307 and not (a.data_dir / "movies").exists()
    with Client(a.url) as c:
        assert c.movie(jid, "mp4", stage="wet", sigma=0.1, timeout=5) == movie.content
    # no render lock is left behind on the database the replicas share
    from service.db import Database
    from service.queue import render_locks

    db = Database(url)
    try:
        with db.read() as conn:
            assert render_locks.live(conn) == []
    finally:
        db.dispose()



def test_the_job_page_plays_and_downloads_them_from_the_bucket(replicas, browser):  # noqa: F811
    a, b, sid, job, prefix, url = replicas
    if prefix != "lite":
        pytest.skip("the page reads nothing of the database's kind: once, on SQLite")
    jid = job["id"]
    context = browser.new_context(viewport={"width": 1300, "height": 900},
                                  accept_downloads=True)
    watch = Watch(context)
    try:
        page = context.new_page()
        asked = []
        page.on("response", lambda r: ("/export" in r.url or "/movie." in r.url) and
                asked.append((r.request.method, r.status, r.url.split("?")[0])))
        page.goto(f"{b.url}/jobs/{jid}")
        page.wait_for_selector("figure.movie video[data-ready]", state="attached",
                               timeout=60_000)
        width = page.evaluate(
            "(() => { const e = document.querySelector('figure.movie video[data-ready]');"
            " return new Promise(ok => { if (e.readyState >= 1) ok(e.videoWidth);"
            " e.addEventListener('loadedmetadata', () => ok(e.videoWidth)); }); })()")
        assert width == 640
        assert ("HEAD", 307, f"{b.url}/v1/jobs/{jid}/movie.mp4") in asked, asked
        with page.expect_download(timeout=60_000) as dl:
            page.locator("a[data-export]").click()
        download = dl.value
        assert download.suggested_filename == f"{jid}_vtk_wet_0.100MPa.zip"
        with zipfile.ZipFile(download.path()) as z:
            assert f"{jid}/wet_0.100MPa.pvd" in z.namelist()
        assert ("HEAD", 307, f"{b.url}/v1/jobs/{jid}/export") in asked, asked
        assert page.text_content("[data-export-state]") == ""
        # the presigned GET (another origin) is a navigation turned into the download,
        # which Chromium reports as aborted: the download itself was read above
        zip_get = [f for f in watch.failed if f"/{prefix}/exports/" in f]
        assert len(zip_get) == 1 and zip_get[0].endswith("net::ERR_ABORTED"), watch.failed
        watch.failed.remove(zip_get[0])
        watch.assert_clean()
    finally:
        context.close()


def test_deleting_the_sweep_deletes_its_exports_and_movies(replicas, bucket):
    a, b, sid, job, prefix, url = replicas
    jid = job["id"]
    assert bucket.keys(f"{prefix}/exports/") and bucket.keys(f"{prefix}/movies/")
    assert a.client.delete(f"/v1/sweeps/{sid}").status_code == 204
    assert bucket.keys(f"{prefix}/exports/") == []
    assert bucket.keys(f"{prefix}/movies/") == []
    assert bucket.keys(f"{prefix}/results/") == []
    assert a.get(f"/v1/jobs/{jid}/export", params={"format": "vtk"}).status_code == 404


# -- the bound on the local copies of objects


@pytest.fixture
def store(bucket, tmp_path, monkeypatch):
    from service.storage.s3 import S3Storage

    for k, v in bucket.env("cache").items():
        monkeypatch.setenv(k, v)
    return S3Storage(f"s3://{bucket.name}/cache", tmp_path, cache_bytes=2500)


def put(bucket, key, data, recorded=None):
    bucket.s3.put_object(Bucket=bucket.name, Key=f"cache/{key}", Body=data,
                         Metadata={"sha256": recorded or sha(data)})


def test_local_copies_are_capped_least_recently_used_first(store, bucket):
    store.grace = 0.0
    data = {f"results/o{k}.h5": os.urandom(1000) for k in range(1, 5)}
    for key, blob in data.items():
        put(bucket, key, blob)
    path = {key: store.local_path(key) for key in data}
    o1, o2, o3, o4 = data
    assert open(store.local_file(o1), "rb").read() == data[o1]
    assert open(store.local_file(o2), "rb").read() == data[o2]
    reader = open(path[o1], "rb")       # a reader of the oldest copy, open
    store.local_file(o3)                # 3000 bytes > 2500: the oldest goes
    assert not path[o1].exists() and path[o2].exists() and path[o3].exists()
    assert reader.read() == data[o1]    # still readable through the open file
    reader.close()
    with store.pinned(o2) as held:      # o2 in use, and the oldest: o3 goes instead
        assert held == str(path[o2])
        os.utime(held, (1, 1))
        store.local_file(o4)
        assert path[o2].exists() and not path[o3].exists() and path[o4].exists()
        assert open(held, "rb").read() == data[o2]
    # a re-fetch checks the SHA-256 again: other bytes behind the key are refused
    put(bucket, o1, os.urandom(1000), recorded=sha(data[o1]))
    with pytest.raises(OSError, match="SHA-256"):
        store.local_file(o1)
    assert not path[o1].exists()
    put(bucket, o1, data[o1])
    assert open(store.local_file(o1), "rb").read() == data[o1]
    assert sorted(p.name for p in path.values() if p.exists()) == ["o1.h5", "o4.h5"]
    total = sum(p.stat().st_size for p in store.cache.rglob("*") if p.is_file())
    assert total == 2000


def test_copies_used_just_now_are_kept_past_the_cap(store, bucket):
    keys = [f"results/g{k}.h5" for k in range(4)]
    for key in keys:
        put(bucket, key, os.urandom(1000))
    for key in keys:
        store.local_file(key)
    assert all(store.local_path(k).exists() for k in keys)     # all within the grace
    store.grace, store.cache_bytes = 0.0, 3000
    os.utime(store.local_path(keys[0]), (1, 1))                # long unused
    store.local_path(keys[1]).unlink()
    store.local_file(keys[1])                                  # a fetch evicts
    assert not store.local_path(keys[0]).exists()
    assert [store.local_path(k).exists() for k in keys[1:]] == [True, True, True]


def test_the_cap_is_a_setting_of_2_gib_by_default(monkeypatch, tmp_path):
    from service.settings import Settings

    assert Settings(data_dir=tmp_path).object_cache_bytes == 2 * 1024 ** 3
    monkeypatch.setenv("WETDEM_OBJECT_CACHE_BYTES", "12345")
    assert Settings(data_dir=tmp_path).object_cache_bytes == 12345


def test_a_failed_render_is_recorded_in_the_store_and_answered_once(store, tmp_path):
    # what _failed_before reads: any replica takes the record once, the next asks again
    from service.storage.local import LocalStorage

    local = LocalStorage(tmp_path / "local")
    for backend in (store, local):
        key = "movies/abc/wet_0.100MPa_size.mp4"
        assert backend.take_text(f"{key}.error") is None
        backend.put_text(f"{key}.error", "ffmpeg: no such codec")
        assert backend.take_text(f"{key}.error") == "ffmpeg: no such codec"
        assert backend.take_text(f"{key}.error") is None
        out = tmp_path / f"{backend.kind}.mp4"
        out.write_bytes(b"movie bytes")
        backend.store_output(out, key)
        assert backend.exists(key) and not out.exists()
        assert open(backend.local_file(key), "rb").read() == b"movie bytes"
        backend.delete_tree("movies/abc")
        assert not backend.exists(key) and not backend.local_path(key).exists()


def test_a_copy_pinned_by_another_process_survives_and_readers_at_once_read_whole_files(
        store, bucket):
    import subprocess
    import sys
    import threading

    from service_harness import ROOT

    store.grace = 0.0
    data = {f"results/c{k}.h5": os.urandom(1000) for k in range(8)}
    for key, blob in data.items():
        put(bucket, key, blob)
    held = store.local_file("results/c0.h5")
    os.utime(held, (1, 1))              # the oldest
    pin = subprocess.Popen(            # another process of the data directory holds it
        [sys.executable, "-c", "import sys\nfrom service.storage import copies\n"
         "with copies.pinned(lambda: sys.argv[1]):\n"
         "    print('held', flush=True); sys.stdin.read()", held],
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert pin.stdout.readline() == "held\n"
        os.utime(held, (1, 1))
        for k in (1, 2, 3):
            store.local_file(f"results/c{k}.h5")
        assert os.path.exists(held)            # pinned: c1 went instead
        assert not store.local_path("results/c1.h5").exists()
    finally:
        pin.communicate("", timeout=30)
    # readers in threads, each fetching and reading under a pin while others evict
    errors, reads = [], []

    def reader(k):
        try:
            for i in range(12):
                key = f"results/c{(k + 3 * i) % 8}.h5"
                with store.pinned(key) as path:
                    with open(path, "rb") as f:
                        got = f.read()
                    if got != data[key]:
                        errors.append(f"{key}: other bytes")
                    reads.append(key)
        except Exception as exc:  # noqa: BLE001 - collected for the assertion
            errors.append(repr(exc))

    threads = [threading.Thread(target=reader, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert errors == [] and len(reads) == 48
    # once no reader holds one, the next fetch brings the copies back under the cap
    missing = [k for k in data if not store.local_path(k).exists()]
    assert missing
    assert open(store.local_file(missing[0]), "rb").read() == data[missing[0]]
    files = [p for p in store.cache.rglob("*") if p.is_file()]
    assert sum(p.stat().st_size for p in files) <= 2500
