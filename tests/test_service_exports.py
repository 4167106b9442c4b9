"""The export and movie routes on a real service (uvicorn, a worker process, SQLite):
zips that read back and movies, both written in a background process while the API
answers (202 with Retry-After, then the file), cached by result checksum, under one
render limit with identical requests sharing one render; and the 4xx of bad queries."""

import io
import json
import shutil
import subprocess
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from service_harness import Service, children_of, tiny_spec
from test_exports import parse_lammps_dump, read_vtp

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def svc(tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("svc"), env={"WETDEM_MAX_RENDERS": "1"}).start()
    snap = tiny_spec(1, wetting={"kind": "lubrication", "friction": 0.286})
    snap["output"] = {"snapshot_every_checks": 5, "snapshot_stages": ["wet"]}
    ids = []
    for spec in (snap, tiny_spec(2)):
        r = s.post("/v1/jobs", {"spec": spec})
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    s.start_worker(concurrency=2, burst=True)
    for jid in ids:
        assert s.wait_job(jid, timeout=300)["state"] == "succeeded"
    yield s, ids[0], ids[1]
    s.stop()


def renderers(servers, what):
    """PIDs of the `python -m engine.viz.<what>` children of the service processes
    (`what`: a name or a tuple of names)."""
    names = {f"engine.viz.{w}".encode() for w in ((what,) if isinstance(what, str) else what)}
    out = set()
    for server in servers:
        for pid in children_of(server.pid):
            try:
                argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if names & set(argv):
                out.add(pid)
    return out


class RenderWatch(threading.Thread):
    """Samples the renderer children of some service processes until stopped: every
    pid seen, and the most seen at once."""

    def __init__(self, servers, what):
        super().__init__(daemon=True)
        self.servers, self.what = servers, what
        self.seen, self.most, self.done = set(), 0, threading.Event()

    def run(self):
        while not self.done.is_set():
            now = renderers(self.servers, self.what)
            self.seen |= now
            self.most = max(self.most, len(now))
            time.sleep(0.01)

    def __exit__(self, *exc):
        self.done.set()
        self.join()

    def __enter__(self):
        self.start()
        return self


def wait_idle(s, database_url=None, timeout=60):
    """Until no render lock is held (a render that wrote its file may be exiting)."""
    import sqlalchemy as sa

    engine = sa.create_engine(database_url or f"sqlite:///{s.data_dir / 'wetdem.db'}")
    try:
        deadline = time.time() + timeout
        while time.time() < deadline:
            with engine.connect() as c:
                if not c.execute(sa.text("SELECT COUNT(*) FROM render_locks")).scalar():
                    return
            time.sleep(0.05)
        raise TimeoutError("render locks still held")
    finally:
        engine.dispose()


def fetch(s, url, params, timeout=240, state="rendering"):
    """Poll like a client: 202 + Retry-After until 200; the API answers meanwhile. (No
    other render holds the one slot when it starts.)"""
    wait_idle(s)
    first = s.get(url, params=params)
    assert first.status_code == 202, first.text
    assert first.headers["retry-after"] == "2" and first.json()["state"] == state
    deadline = time.time() + timeout
    while time.time() < deadline:
        t0 = time.perf_counter()
        assert s.get("/healthz").status_code == 200
        assert time.perf_counter() - t0 < 2.0       # the work is not in this process
        r = s.get(url, params=params)
        if r.status_code == 200:
            return r
        assert r.status_code == 202, r.text
        time.sleep(0.2)
    raise TimeoutError(url)


def test_vtk_and_lammps_exports_are_zips_that_read_back(svc, tmp_path):
    s, jid, _ = svc
    r = fetch(s, f"/v1/jobs/{jid}/export", {"format": "vtk"})
    assert r.headers["content-type"] == "application/zip"
    z = zipfile.ZipFile(io.BytesIO(r.content))
    names = z.namelist()
    assert f"{jid}/states.pvd" in names and f"{jid}/wet_0.100MPa.pvd" in names
    z.extractall(tmp_path)
    h5 = tmp_path / "r.h5"
    h5.write_bytes(s.get(f"/v1/jobs/{jid}/hdf5").content)
    from engine.io import snapshots

    frames = snapshots.read(h5, "wet_0.100MPa")
    vtps = sorted(n for n in names if n.startswith(f"{jid}/wet_0.100MPa/")
                  and not n.endswith(("_contacts.vtp", "_walls.vtp")))
    assert len(vtps) == len(frames) > 1
    poly, to_np = read_vtp(tmp_path / vtps[-1])
    assert np.array_equal(to_np(poly.GetPointData().GetArray("radius")), frames[-1]["r"])
    # the same result again comes from the cache, byte for byte
    assert s.get(f"/v1/jobs/{jid}/export", params={"format": "vtk"}).content == r.content
    # one series, as a LAMMPS dump
    r = fetch(s, f"/v1/jobs/{jid}/export",
              {"format": "lammps-dump", "stage": "wet", "sigma": 0.1})
    z = zipfile.ZipFile(io.BytesIO(r.content))
    assert z.namelist() == [f"{jid}/wet_0.100MPa.dump"]
    dump = parse_lammps_dump(z.read(f"{jid}/wet_0.100MPa.dump").decode())
    assert [d["n"] for d in dump] == [len(f["r"]) for f in frames]
    # VTKHDF: three files for the series, however many snapshots it holds
    r = fetch(s, f"/v1/jobs/{jid}/export", {"format": "vtkhdf", "stage": "wet", "sigma": 0.1})
    assert sorted(zipfile.ZipFile(io.BytesIO(r.content)).namelist()) == [
        f"{jid}/wet_0.100MPa{role}.vtkhdf" for role in ("", "_contacts", "_walls")]


@pytest.mark.parametrize("params, loc", [
    ({"format": "xyz"}, ["query", "format"]),
    ({"format": "vtk", "stage": "dry"}, ["query", "stage"]),
    ({"format": "vtk", "stage": "wet"}, ["query", "sigma"]),
    ({"format": "vtk", "sigma": 0.1}, ["query", "stage"]),
    ({"format": "vtk", "stage": "wet", "sigma": -1}, ["query", "sigma"]),
    ({"format": "vtk", "stage": "compress", "sigma": 0.1}, ["query", "sigma"]),
])
def test_bad_export_queries_name_the_field(svc, params, loc):
    s, jid, _ = svc
    r = s.get(f"/v1/jobs/{jid}/export", params=params)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == loc


def test_missing_snapshots_and_jobs_are_404(svc):
    s, jid, plain = svc
    r = s.get(f"/v1/jobs/{plain}/movie.mp4", params={"stage": "wet", "sigma": 0.1})
    assert r.status_code == 404 and "snapshot_every_checks" in r.json()["detail"]
    r = s.get(f"/v1/jobs/{jid}/movie.mp4", params={"stage": "wet", "sigma": 0.4})
    assert r.status_code == 404 and "wet_0.100MPa" in r.json()["detail"]
    assert s.get("/v1/jobs/jnope/export", params={"format": "vtk"}).status_code == 404
    assert s.get(f"/v1/jobs/{jid}/movie.avi", params={"sigma": 0.1}).status_code == 422
    r = s.get(f"/v1/jobs/{jid}/movie.mp4", params={"sigma": 0.1, "color_by": "mass"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "color_by"]


def test_identical_concurrent_exports_share_one_render(svc):
    # Given six identical export requests at once (before: six engine.viz.export processes)
    s, jid, _ = svc
    wait_idle(s)
    url, params = f"/v1/jobs/{jid}/export", {"format": "lammps-dump"}
    answers = []
    barrier = threading.Barrier(6)

    def ask():
        barrier.wait()
        answers.append(s.client.get(url, params=params))

    with RenderWatch([s.server], "export") as watch:
        threads = [threading.Thread(target=ask) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        # Then each is told to come back (202, Retry-After) and one process writes it
        assert [(a.status_code, a.headers["retry-after"], a.json()["state"])
                for a in answers] == [(202, "2", "rendering")] * 6
        deadline = time.time() + 240
        while (r := s.get(url, params=params)).status_code == 202:
            assert time.time() < deadline
            time.sleep(0.2)
    assert r.status_code == 200, r.text
    assert len(watch.seen) == 1 and watch.most == 1
    z = zipfile.ZipFile(io.BytesIO(r.content))
    assert f"{jid}/wet_0.100MPa.dump" in z.namelist()
    # and once written it is served at once, to everyone, with no new process
    with RenderWatch([s.server], "export") as watch:
        again = [s.get(url, params=params) for _ in range(3)]
    assert [a.status_code for a in again] == [200] * 3 and not watch.seen
    assert all(a.content == r.content for a in again)


fetch_movie = fetch


@pytest.mark.skipif(shutil.which("ffprobe") is None, reason="ffmpeg is not installed")
def test_movie_is_rendered_in_the_background_and_cached(svc, tmp_path):
    s, jid, _ = svc
    params = {"stage": "wet", "sigma": 0.1, "force_chains": "true"}
    url = f"/v1/jobs/{jid}/movie.mp4"
    r = fetch_movie(s, url, params)
    assert r.headers["content-type"] == "video/mp4"
    out = tmp_path / "m.mp4"
    out.write_bytes(r.content)
    h5 = tmp_path / "r.h5"
    h5.write_bytes(s.get(f"/v1/jobs/{jid}/hdf5").content)
    from engine.io import snapshots

    n = snapshots.groups(h5)["wet_0.100MPa"]
    probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams",
                            "v:0", "-show_entries", "stream=nb_read_frames", "-of",
                            "json", str(out)], capture_output=True, text=True, check=True)
    assert int(json.loads(probe.stdout)["streams"][0]["nb_read_frames"]) == n
    # cached by the result's checksum: at once, the same bytes; HEAD says it is there
    job = s.get(f"/v1/jobs/{jid}").json()
    cached = list((s.data_dir / "movies" / job["result_checksum"]).glob("*.mp4"))
    assert [p.name for p in cached] == ["wet_0.100MPa_size_chains.mp4"]
    again = s.get(url, params=params)
    assert again.status_code == 200 and again.content == r.content
    assert s.client.head(url, params=params).status_code == 200


def test_renders_beyond_the_limit_wait_their_turn(svc):
    # Given WETDEM_MAX_RENDERS=1 and two movies and an export asked for at once
    s, jid, _ = svc
    wait_idle(s)
    url = f"/v1/jobs/{jid}/movie.mp4"
    export = (f"/v1/jobs/{jid}/export", {"format": "vtk", "stage": "wet", "sigma": 0.1})
    with RenderWatch([s.server], ("movie", "export")) as watch:
        a = s.get(url, params={"sigma": 0.1, "color_by": "omega"})
        b = s.get(url, params={"sigma": 0.1, "color_by": "speed"})
        c = s.get(export[0], params=export[1])
        # Then the first renders, the others wait (202 too), and all arrive in turn
        assert (a.status_code, a.json()["state"]) == (202, "rendering")
        assert (b.status_code, b.json()["state"]) == (202, "queued")
        assert (c.status_code, c.json()["state"]) == (202, "queued")
        assert c.headers["retry-after"] == "2"
        deadline = time.time() + 240
        pending = {"omega", "speed", "export"}
        while pending and time.time() < deadline:
            for field in sorted(pending):
                r = (s.get(export[0], params=export[1]) if field == "export" else
                     s.get(url, params={"sigma": 0.1, "color_by": field}))
                assert r.status_code in (200, 202), r.text
                if r.status_code == 200:
                    assert r.content[:2] == b"PK" if field == "export" else \
                        r.content[4:8] == b"ftyp"          # a zip, an MP4 container
                    pending.discard(field)
            time.sleep(0.2)
        assert not pending
    # three renders, one after the other: movies and exports share the one slot
    assert len(watch.seen) == 3 and watch.most == 1


def test_gif_movie(svc):
    from PIL import Image

    s, jid, _ = svc
    wait_idle(s)
    r = fetch_movie(s, f"/v1/jobs/{jid}/movie.gif", {"stage": "wet", "sigma": 0.1})
    assert r.headers["content-type"] == "image/gif"
    with Image.open(io.BytesIO(r.content)) as im:
        assert im.n_frames > 1


# ---------------------------------------------------------------- the command line


def wetdem(*args, url=None):
    import sys

    from service_harness import ROOT

    cmd = [sys.executable, "-m", "service.cli", *args] + (["--url", url] if url else [])
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_cli_export_and_movie_of_a_job(svc, tmp_path):
    s, jid, plain = svc
    p = wetdem("export", jid, "--format", "vtk", "--out", str(tmp_path / "vtk"), url=s.url)
    assert p.returncode == 0, p.stderr
    assert str(tmp_path / "vtk" / "wet_0.100MPa.pvd") in p.stdout.split()
    assert (tmp_path / "vtk" / "states" / "initial.vtp").exists()
    p = wetdem("export", jid, "--format", "lammps-dump", "--stage", "wet", "--sigma", "0.1",
               "--out", str(tmp_path / "lmp"), url=s.url)
    assert p.returncode == 0, p.stderr
    assert [f.name for f in (tmp_path / "lmp").iterdir()] == ["wet_0.100MPa.dump"]
    p = wetdem("movie", jid, "--sigma", "0.1", "--color-by", "speed", "--out",
               str(tmp_path / "m.gif"), url=s.url)
    assert p.returncode == 0, p.stderr
    from PIL import Image

    with Image.open(tmp_path / "m.gif") as im:
        assert im.n_frames > 1
    # no snapshots in the other job: not found; a bad option: bad input
    p = wetdem("movie", plain, "--sigma", "0.1", "--out", str(tmp_path / "x.gif"), url=s.url)
    assert p.returncode == 4 and "snapshot_every_checks" in p.stderr
    p = wetdem("export", jid, "--format", "xyz", "--out", str(tmp_path / "x"), url=s.url)
    assert p.returncode == 2 and "--format" in p.stderr
